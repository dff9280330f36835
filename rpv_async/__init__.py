"""rpv_async: a real-time dataflow runtime for multi-camera clusters (the paper's RPV).

The public API is re-exported here; everything else is internal. Layers, lowest first:
``config`` (connection file) → ``wire`` (sans-I/O codec) → ``transport`` → ``channel``
(shared-memory buffers and credits) → ``node`` (DRM/DPM/DSM/FSM service) → ``launcher`` /
``cli``. A lower layer never imports an upper one, and nothing here imports ``mocap`` or cv2.
"""

from __future__ import annotations

from rpv_async._exceptions import (
    BufferPoolError,
    ConfigError,
    DeadlineError,
    FrameMismatchError,
    HandshakeError,
    NodeFailed,
    ProtocolError,
    RpvError,
    TaskError,
    TransportError,
)

__version__ = "0.1.0"

__all__ = [
    "BufferPoolError",
    "ConfigError",
    "DeadlineError",
    "FrameMismatchError",
    "HandshakeError",
    "NodeFailed",
    "ProtocolError",
    "RpvError",
    "TaskError",
    "TransportError",
    "__version__",
]
