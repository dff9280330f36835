"""The one exception tree of rpv_async.

::

    RpvError                    base of everything we raise on purpose
    ├── ConfigError             a connection file is wrong (file:line:col: field.path: message)
    ├── TransportError          a connection could not be made, or broke
    │   └── HandshakeError      a peer failed the version / cluster / secret handshake
    ├── ProtocolError           bytes on a connection that do not follow the wire format
    │   └── FrameMismatchError  a frame whose size, shape or dtype disagrees with the edge
    ├── BufferPoolError            shared-memory buffers exhausted or misused
    ├── DeadlineError           a real-time guarantee could not be kept (e.g. queue overflow
    │                           in complete_queuing with on_full: error)
    ├── TaskError               a user task raised; carries the node and frame
    └── NodeFailed              a node of the cluster ended abnormally; carries its reason

Third-party exceptions are translated once, at the boundary, with ``raise ... from``.
Every error builds its message from structured attributes so tests and tools can assert on
the attributes rather than on text.
"""

from __future__ import annotations

from typing import Any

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
]


class RpvError(Exception):
    """Base class of every error rpv_async raises on purpose."""


class ConfigError(RpvError):
    """A connection file is wrong.

    Attributes:
        file: path of the file (or ``"<string>"``).
        line, column: 1-based position of the offending YAML node (or table cell); ``None``
            when the problem has no single place (for example, a cycle).
        path: the field path, e.g. ``"nodes[3].inputs.in.from"``.
        reason: what is wrong, with the fix where it is obvious.
        kind: a short stable identifier of the error class, e.g. ``"unknown_pc"``,
            ``"sync_cycle"``; tests assert on it.
        details: extra structured facts (``cycle=[1, 2, 1]``, ``expected=..``, ...).
    """

    def __init__(
        self,
        reason: str,
        *,
        file: str | None = None,
        line: int | None = None,
        column: int | None = None,
        path: str = "",
        kind: str = "invalid",
        **details: Any,
    ) -> None:
        self.reason = reason
        self.file = file
        self.line = line
        self.column = column
        self.path = path
        self.kind = kind
        self.details = details
        super().__init__(self._format())

    def _format(self) -> str:
        where = self.file or "<config>"
        if self.line is not None:
            where += f":{self.line}"
            if self.column is not None:
                where += f":{self.column}"
        field = f" {self.path}:" if self.path else ""
        return f"{where}:{field} {self.reason}"


class TransportError(RpvError):
    """A connection could not be made, or broke.

    Attributes: ``peer`` (address or PC), ``edge`` (e.g. ``"2.out->5.in"``) where known.
    """

    def __init__(self, reason: str, *, peer: object = None, edge: str | None = None) -> None:
        self.reason = reason
        self.peer = peer
        self.edge = edge
        prefix = f"edge {edge}: " if edge else ""
        suffix = f" (peer {peer})" if peer is not None else ""
        super().__init__(f"{prefix}{reason}{suffix}")


class HandshakeError(TransportError):
    """A peer failed the handshake (protocol version, cluster name, PC or secret)."""


class ProtocolError(RpvError):
    """Bytes on a connection that do not follow the wire format."""

    def __init__(self, reason: str, *, edge: str | None = None) -> None:
        self.reason = reason
        self.edge = edge
        super().__init__(f"edge {edge}: {reason}" if edge else reason)


class FrameMismatchError(ProtocolError):
    """A frame whose size, shape or dtype disagrees with its edge's declaration.

    Message: ``edge 2.out->5.in: expected 240x320x2 uint8, got 480x640x2 uint8``.
    """

    def __init__(self, *, edge: str | None, expected: str, actual: str) -> None:
        self.expected = expected
        self.actual = actual
        super().__init__(f"expected {expected}, got {actual}", edge=edge)


class BufferPoolError(RpvError):
    """Shared-memory buffers exhausted or misused (double release, foreign index, ...)."""


class DeadlineError(RpvError):
    """A real-time guarantee could not be kept and the node was configured to stop."""

    def __init__(self, reason: str, *, node: int | None = None, frame: int | None = None) -> None:
        self.reason = reason
        self.node = node
        self.frame = frame
        where = f"node {node}" if node is not None else "node"
        at = f" at frame {frame}" if frame is not None else ""
        super().__init__(f"{where}{at}: {reason}")


class TaskError(RpvError):
    """A user task (pre, user or post) raised; the original is the ``__cause__``."""

    def __init__(self, reason: str, *, node: int | None = None, frame: int | None = None,
                 phase: str = "user") -> None:
        self.reason = reason
        self.node = node
        self.frame = frame
        self.phase = phase
        at = f" frame {frame}" if frame is not None else ""
        super().__init__(f"node {node} {phase}{at}: {reason}")


class NodeFailed(RpvError):
    """A node of the cluster ended abnormally (crash, kill, task error, lost peer)."""

    def __init__(self, reason: str, *, node: int | None = None,
                 exit_code: int | None = None) -> None:
        self.reason = reason
        self.node = node
        self.exit_code = exit_code
        code = f" (exit code {exit_code})" if exit_code is not None else ""
        super().__init__(f"node {node} failed: {reason}{code}")
