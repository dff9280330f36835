"""rpv_async: a real-time dataflow runtime for multi-camera clusters (the paper's RPV).

The public API is re-exported here; everything else is internal. Layers, lowest first:
``config`` (connection file) → ``wire`` (sans-I/O codec) → ``transport`` → ``channel``
(shared-memory buffers and credits) → ``node`` (DRM/DPM/DSM/FSM service) → ``tasks`` (the
built-in ``rpv.*`` tasks) → ``launcher`` / ``cli``. A lower layer never imports an upper one, and nothing here imports ``mocap`` or cv2.

Test doubles (fake clock, in-memory transports, a whole-cluster harness) live in
``rpv_async.testing``.
"""

from __future__ import annotations

# The built-in ``rpv.*`` tasks register with the node's registry on import (the node layer
# never imports the task layer above it).
from rpv_async import tasks as _tasks  # noqa: F401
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
from rpv_async.channel import FrameMeta
from rpv_async.clock import Clock, MonotonicClock, VsyncClock
from rpv_async.config import (
    Connection,
    ErrorMode,
    Fallback,
    Plan,
    build_plan,
    load_connection,
    loads_connection,
)
from rpv_async.launcher import SimResult, simulate
from rpv_async.node import (
    AsyncInputs,
    AsyncValue,
    FrameWindow,
    Inputs,
    Node,
    NodeCounters,
    NodeResult,
    Outputs,
    TaskContext,
    TaskDef,
    Verdict,
    invoke,
    register,
    registered_tasks,
    resolve_task,
    run_node,
    task,
    task_context,
)

__version__ = "0.1.0"

__all__ = [
    "AsyncInputs",
    "AsyncValue",
    "BufferPoolError",
    "Clock",
    "ConfigError",
    "Connection",
    "DeadlineError",
    "ErrorMode",
    "Fallback",
    "FrameMeta",
    "FrameMismatchError",
    "FrameWindow",
    "HandshakeError",
    "Inputs",
    "MonotonicClock",
    "Node",
    "NodeCounters",
    "NodeFailed",
    "NodeResult",
    "Outputs",
    "Plan",
    "ProtocolError",
    "RpvError",
    "SimResult",
    "TaskContext",
    "TaskDef",
    "TaskError",
    "TransportError",
    "Verdict",
    "VsyncClock",
    "__version__",
    "build_plan",
    "invoke",
    "load_connection",
    "loads_connection",
    "register",
    "registered_tasks",
    "resolve_task",
    "run_node",
    "simulate",
    "task",
    "task_context",
]
