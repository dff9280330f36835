"""Unix-domain stream sockets with SCM_RIGHTS file-descriptor passing.

asyncio's stream transports cannot pass fds, so this transport drives a non-blocking socket
directly with ``loop.add_reader`` / ``add_writer`` and ``recvmsg_into`` / ``sendmsg``
(works on the default loop and on uvloop). Reads go straight into the receiver's buffer.
"""

from __future__ import annotations

import array
import asyncio
import contextlib
import logging
import os
import socket
import stat
from collections import deque
from collections.abc import Callable
from typing import Any

from rpv_async._exceptions import TransportError
from rpv_async.transport._base import BytesLike, Receiver, Transport

__all__ = ["UnixListener", "UnixTransport", "connect_unix", "listen_unix"]

log = logging.getLogger(__name__)

_MAX_FDS = 16
_ANC = socket.CMSG_SPACE(_MAX_FDS * array.array("i").itemsize)
# sun_path is 108 bytes on Linux, including the terminating NUL.
_MAX_PATH = 107


class UnixTransport(Transport):
    """A connected ``AF_UNIX`` ``SOCK_STREAM`` socket (``supports_fds`` is True)."""

    kind = "unix"
    supports_fds = True

    def __init__(self, sock: socket.socket, *, peer: str) -> None:
        super().__init__()
        sock.setblocking(False)
        self._sock = sock
        self._fd = sock.fileno()
        self._loop = asyncio.get_running_loop()
        self._peer = peer
        self._queue: deque[memoryview] = deque()
        self._queued = 0
        self._reading = False
        self._writing = False
        self._closing = False
        self._finished = False
        #: Whether reads use recvmsg (accepting SCM_RIGHTS); a link turns this off once
        #: its handshake has delivered the fds it expects.
        self.receive_fds = True

    def _extra(self, name: str, default: Any) -> Any:
        if name == "peer":
            return self._peer
        if name == "sockname":
            return self._sock.getsockname() if not self._finished else default
        if name == "socket":
            return self._sock
        return default

    # -- receiving ----------------------------------------------------------------------

    def _start_reading(self) -> None:
        if self._closing:
            return
        self._reading = True
        self._loop.add_reader(self._fd, self._on_readable)

    def _on_readable(self) -> None:
        receiver = self._receiver
        assert receiver is not None
        if not self.receive_fds:
            # Fast path once no fds are expected (any that arrive anyway are discarded by
            # the kernel, which closes them).
            try:
                n = self._sock.recv_into(receiver.get_buffer())
            except (BlockingIOError, InterruptedError):
                return
            except Exception as exc:
                self._abort(exc)
                return
            self._received(receiver, n)
            return
        try:
            buf = receiver.get_buffer()
            n, anc, flags, _ = self._sock.recvmsg_into([buf], _ANC)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            self._abort(exc)
            return
        except Exception as exc:  # the receiver's get_buffer failed (protocol error)
            self._abort(exc)
            return
        if anc:
            fds = _fds_from(anc)
            if fds:
                receiver.fds_received(fds)
        if flags & socket.MSG_CTRUNC:
            self._abort(TransportError("too many file descriptors in one message",
                                       peer=self._peer))
            return
        self._received(receiver, n)

    def _received(self, receiver: Receiver, n: int) -> None:
        """Hand ``n`` bytes just read into ``receiver``'s buffer over; 0 means EOF."""
        if n == 0:
            self._abort(None)
        else:
            self._hand_over(receiver, n)

    # -- sending ------------------------------------------------------------------------

    def send(self, *chunks: BytesLike, fds: tuple[int, ...] | list[int] = ()) -> None:
        if self._closing:
            raise TransportError("send on a closed connection", peer=self._peer)
        if not fds and not self._queue and len(chunks) == 1:
            # Fast path: one chunk, nothing queued (descriptors, credits, FSS).
            data = chunks[0]
            try:
                sent = self._sock.send(data)
            except (BlockingIOError, InterruptedError):
                sent = 0
            except OSError as exc:
                self._abort(exc)
                raise TransportError(f"send failed: {exc}", peer=self._peer) from exc
            size = len(data) if not isinstance(data, memoryview) else data.nbytes
            self.bytes_sent += size
            if sent < size:
                self._enqueue([memoryview(data).cast("B")[sent:]])
            return
        views = [memoryview(c).cast("B") for c in chunks]
        total = sum(len(v) for v in views)
        if fds and total == 0:
            raise TransportError("fds must travel with at least one byte", peer=self._peer)
        self.bytes_sent += total
        if self._queue:
            if fds:
                raise TransportError("cannot pass fds while the write queue is non-empty",
                                     peer=self._peer)
            self._enqueue(views)
            return
        anc = [(socket.SOL_SOCKET, socket.SCM_RIGHTS, array.array("i", fds))] if fds else []
        try:
            sent = self._sock.sendmsg(views, anc)
        except (BlockingIOError, InterruptedError):
            if fds:
                raise TransportError("socket not writable while passing fds",
                                     peer=self._peer) from None
            sent = 0
        except OSError as exc:
            self._abort(exc)
            raise TransportError(f"send failed: {exc}", peer=self._peer) from exc
        if sent < total:
            self._enqueue(_skip(views, sent))

    def _enqueue(self, views: list[memoryview]) -> None:
        # Copy: the caller may reuse its buffers as soon as send() returns.
        for v in views:
            if len(v):
                self._queue.append(memoryview(bytes(v)))
                self._queued += len(v)
        if not self._writing and self._queue:
            self._writing = True
            self._loop.add_writer(self._fd, self._on_writable)

    def _on_writable(self) -> None:
        while self._queue:
            try:
                sent = self._sock.sendmsg(list(self._queue)[:64])
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                self._abort(exc)
                return
            self._queued -= sent
            while sent and self._queue:
                head = self._queue[0]
                if sent >= len(head):
                    sent -= len(head)
                    self._queue.popleft()
                else:
                    self._queue[0] = head[sent:]
                    sent = 0
        self._writing = False
        self._loop.remove_writer(self._fd)
        if self._closing:
            self._abort(None)  # a graceful close() was waiting for this
            return
        self._writable()

    def write_buffer_size(self) -> int:
        return self._queued

    # -- closing ------------------------------------------------------------------------

    def is_closing(self) -> bool:
        return self._closing

    def close(self) -> None:
        """Close after flushing what is queued (``abort`` drops it). Idempotent."""
        if self._closing:
            return
        if not self._queue:
            self._abort(None)
            return
        self._closing = True  # refuse new sends; _on_writable finishes once drained
        if self._reading:
            self._reading = False
            self._loop.remove_reader(self._fd)

    def _abort(self, exc: BaseException | None) -> None:
        if self._finished:
            return
        self._finished = True
        self._closing = True
        if self._reading:
            self._loop.remove_reader(self._fd)
        if self._writing:
            self._loop.remove_writer(self._fd)
        self._queue.clear()
        self._queued = 0
        self._sock.close()
        self._finish(exc)


def _skip(views: list[memoryview], n: int) -> list[memoryview]:
    out: list[memoryview] = []
    for v in views:
        if n >= len(v):
            n -= len(v)
            continue
        out.append(v[n:])
        n = 0
    return out


def _fds_from(anc: list[tuple[int, int, bytes]]) -> list[int]:
    fds: list[int] = []
    for level, kind, data in anc:
        if level == socket.SOL_SOCKET and kind == socket.SCM_RIGHTS:
            arr = array.array("i")
            arr.frombytes(data[: len(data) - len(data) % arr.itemsize])
            fds.extend(arr)
    return fds


def _check_path(path: str) -> None:
    if len(os.fsencode(path)) > _MAX_PATH:
        raise TransportError(f"Unix socket path too long ({len(os.fsencode(path))} bytes, "
                             f"limit {_MAX_PATH}): use a shorter run directory", peer=path)


async def connect_unix(path: str) -> UnixTransport:
    """Connect to the listener at ``path``; :class:`TransportError` if nobody listens."""
    _check_path(path)
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.setblocking(False)
    try:
        await asyncio.get_running_loop().sock_connect(sock, path)
    except OSError as exc:
        sock.close()
        raise TransportError(f"cannot connect: {exc.strerror or exc}", peer=path) from exc
    return UnixTransport(sock, peer=path)


class UnixListener:
    """A listening Unix socket; calls ``on_connection(transport)`` for each accepted peer."""

    def __init__(self, sock: socket.socket, path: str,
                 on_connection: Callable[[UnixTransport], object]) -> None:
        self._sock = sock
        self.address = path
        self._on_connection = on_connection
        self._loop = asyncio.get_running_loop()
        self._ino = os.stat(path).st_ino
        self._closed = False
        self._loop.add_reader(sock.fileno(), self._on_accept)

    def _on_accept(self) -> None:
        for _ in range(64):
            try:
                conn, _addr = self._sock.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                log.warning("transport.accept_failed path=%s error=%s", self.address, exc)
                return
            try:
                self._on_connection(UnixTransport(conn, peer=f"unix:{self.address}"))
            except Exception:
                log.exception("transport.on_connection_failed path=%s", self.address)

    def close(self) -> None:
        """Stop accepting and remove the socket file (if it is still ours). Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._loop.remove_reader(self._sock.fileno())
        self._sock.close()
        with contextlib.suppress(OSError):
            if os.stat(self.address).st_ino == self._ino:
                os.unlink(self.address)

    async def wait_closed(self) -> None:
        """Nothing to wait for: :meth:`close` is synchronous (the :class:`Listener` protocol)."""


async def listen_unix(path: str, on_connection: Callable[[UnixTransport], object], *,
                      backlog: int = 64) -> UnixListener:
    """Listen at exactly ``path``. A stale socket file (nobody accepting) is replaced; a live
    one or any other file raises :class:`TransportError`. Ready when this returns."""
    _check_path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        pass
    else:
        if not stat.S_ISSOCK(st.st_mode):
            raise TransportError("path exists and is not a socket", peer=path)
        probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            probe.connect(path)
        except OSError:
            os.unlink(path)  # stale: left by a killed process
        else:
            raise TransportError("another process is listening on this path", peer=path)
        finally:
            probe.close()
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        sock.bind(path)
        sock.listen(backlog)
        sock.setblocking(False)
    except OSError as exc:
        sock.close()
        raise TransportError(f"cannot listen: {exc.strerror or exc}", peer=path) from exc
    return UnixListener(sock, path, on_connection)
