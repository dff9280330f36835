"""TCP via ``asyncio.BufferedProtocol``: the loop reads straight into the receiver's buffer.

``TCP_NODELAY`` is set on every connection (frames and credits are latency-critical, and
Nagle would hold a credit back until the next frame). Listeners bind exactly the host and
port given (port 0 picks a free one) and report the bound address.
"""

from __future__ import annotations

import asyncio
import logging
import socket
from collections.abc import Callable
from typing import Any, cast

from rpv_async._exceptions import TransportError
from rpv_async.transport._base import BytesLike, Receiver, Transport

__all__ = ["LOWAT_MIN", "TcpListener", "TcpTransport", "connect_tcp", "listen_tcp"]

log = logging.getLogger(__name__)

#: Smallest outstanding payload (bytes) for which reception waits with ``SO_RCVLOWAT``.
#: Measured on loopback (scripts/bench_transport.py): for 1.2 MB frames waiting for the
#: whole rest doubles throughput and lowers latency (~20 wake-ups per frame saved); for
#: 150-300 KB frames it costs throughput (the consumer's copy no longer overlaps the
#: producer's); at ~600 KB it is even.
LOWAT_MIN = 512 * 1024


def _not_started(*_: object) -> Any:
    raise TransportError("TCP transport read before start()")


def _pending_hint(receiver: Receiver) -> Callable[[], int] | None:
    """The receiver's optional ``pending_bytes()`` (see :class:`Receiver`)."""
    hint = getattr(receiver, "pending_bytes", None)
    return hint if callable(hint) else None


class _Protocol(asyncio.BufferedProtocol):
    """The asyncio side of a :class:`TcpTransport`: hands each read straight to the
    receiver (its methods are bound once, in ``bind``: this runs once per ``recv``)."""

    def __init__(self, on_made: Callable[[TcpTransport], object] | None = None) -> None:
        self.owner: TcpTransport | None = None
        self._on_made = on_made
        self._get: Callable[[], memoryview] = _not_started
        self._updated: Callable[[int], None] = _not_started
        self._pending: Callable[[], int] | None = None
        self._lowat = 1
        self._in_payload = False

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        # uvloop's transports implement asyncio.Transport without subclassing it.
        transport = cast(asyncio.Transport, transport)
        sock = transport.get_extra_info("socket")
        if sock is not None:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        transport.pause_reading()  # until the owner has a receiver
        self.owner = TcpTransport(transport, self)
        if self._on_made is not None:
            try:
                self._on_made(self.owner)
            except Exception:
                log.exception("transport.on_connection_failed")

    def bind(self, receiver: Receiver) -> None:
        self._get = receiver.get_buffer
        self._updated = receiver.buffer_updated
        self._pending = _pending_hint(receiver)

    def get_buffer(self, sizehint: int) -> memoryview:
        return self._get()

    def buffer_updated(self, nbytes: int) -> None:
        owner = self.owner
        assert owner is not None
        owner.bytes_received += nbytes
        try:
            self._updated(nbytes)
        except Exception as exc:  # a protocol error: this connection ends, the loop goes on
            owner._abort(exc)
            return
        if self._pending is None:
            return
        pending = self._pending()
        # SO_RCVLOWAT: while a payload of known length is arriving, have the loop wake us
        # when the rest of it is here, not for every segment (a 1.2 MB frame is ~20
        # loopback segments; each wake-up costs both processes a context switch and us a
        # Python read callback). Back to 1 as soon as the payload is complete, so a small
        # message after it is never held back.
        want = pending if pending >= LOWAT_MIN else 1
        if want != self._lowat:
            self._lowat = want
            owner._set_rcvlowat(want)
        if pending:
            self._in_payload = True
        elif self._in_payload:
            # A payload that took more than one read just completed. Stop reading until
            # the next loop iteration, so the consumer runs (and its credit leaves) before
            # we copy the next frame, instead of after a burst of them: with a few credits
            # in flight, a burst makes producer and consumer take turns, each waiting for
            # the other to wake up. (uvloop would otherwise go on reading in this call.)
            self._in_payload = False
            owner._t.pause_reading()
            asyncio.get_running_loop().call_soon(self._resume)

    def _resume(self) -> None:
        owner = self.owner
        if owner is not None and not owner._closing:
            owner._t.resume_reading()

    def eof_received(self) -> bool:
        return False  # close our side too

    def connection_lost(self, exc: Exception | None) -> None:
        if self.owner is not None:
            self.owner._lost(exc)

    def pause_writing(self) -> None:
        pass  # ``busy`` reads the buffer size directly

    def resume_writing(self) -> None:
        if self.owner is not None:
            self.owner._writable()


class TcpTransport(Transport):
    """A TCP connection (``supports_fds`` is False: payloads travel as bytes).

    ``send`` hands memoryviews to the loop without copying (one ``writev`` for a frame's
    header and payload); the loop holds them until the kernel has the bytes, so the caller
    must leave a sent buffer unchanged until then (the channel's credit protocol does:
    a send buffer is reused only after the consumer's credit, which follows the bytes).
    Reception: see ``_Protocol.buffer_updated`` (``SO_RCVLOWAT`` while a payload of known
    length arrives, one payload per loop iteration).
    """

    kind = "tcp"

    def __init__(self, transport: asyncio.Transport, protocol: _Protocol) -> None:
        super().__init__()
        self._t = transport
        self._protocol = protocol
        self._closing = False
        self._error: BaseException | None = None
        #: For SO_RCVLOWAT (uvloop's socket stand-in; None where the loop has none).
        self._sock = transport.get_extra_info("socket")
        # Our own high-water mark doubles as the asyncio one, so resume_writing means
        # "below high_water" for drain() and when_writable().
        transport.set_write_buffer_limits(high=self.high_water)

    def _extra(self, name: str, default: Any) -> Any:
        if name == "peer":
            return self._t.get_extra_info("peername", default)
        if name == "sockname":
            return self._t.get_extra_info("sockname", default)
        if name == "socket":
            return self._t.get_extra_info("socket", default)
        return default

    def _start_reading(self) -> None:
        assert self._receiver is not None
        self._protocol.bind(self._receiver)
        if not self._closing:
            self._t.resume_reading()

    def _set_rcvlowat(self, nbytes: int) -> None:
        """Make the socket readable (for the loop) only once ``nbytes`` are queued."""
        if self._sock is None:
            return
        try:
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVLOWAT, nbytes)
        except OSError:
            pass  # closing; the loop reports the connection's end

    def send(self, *chunks: BytesLike, fds: tuple[int, ...] | list[int] = ()) -> None:
        if fds:
            raise TransportError("TCP cannot pass file descriptors", peer=self.extra("peer"))
        if self._closing or self._t.is_closing():
            raise TransportError("send on a closed connection", peer=self.extra("peer"))
        if len(chunks) == 1:
            data = chunks[0]
            self.bytes_sent += data.nbytes if type(data) is memoryview else len(data)
            self._t.write(data)
            return
        for c in chunks:
            self.bytes_sent += c.nbytes if type(c) is memoryview else len(c)
        # uvloop: one writev for header + payload, the payload memoryview passed without a
        # copy (uvloop keeps a reference until the kernel has it; the producer's buffer is
        # not reused before the consumer's credit, which comes after the bytes).
        self._t.writelines(chunks)

    def write_buffer_size(self) -> int:
        return self._t.get_write_buffer_size()

    def is_closing(self) -> bool:
        return self._closing

    def close(self) -> None:
        if self._closing:
            return
        self._closing = True
        self._t.close()  # flushes queued bytes; connection_lost follows from the loop

    def _abort(self, exc: BaseException | None) -> None:
        if self._closing and exc is None:
            return
        self._closing = True
        if self._error is None:
            self._error = exc
        self._t.abort()  # drop queued bytes; connection_lost follows from the loop

    def _lost(self, exc: BaseException | None) -> None:
        self._closing = True
        self._finish(self._error if self._error is not None else exc)


async def connect_tcp(host: str, port: int) -> TcpTransport:
    """Connect to ``host:port``; :class:`TransportError` if that fails."""
    loop = asyncio.get_running_loop()
    try:
        _, protocol = await loop.create_connection(_Protocol, host, port)
    except OSError as exc:
        raise TransportError(f"cannot connect: {exc.strerror or exc}",
                             peer=f"{host}:{port}") from exc
    assert protocol.owner is not None
    return protocol.owner


class TcpListener:
    """A listening TCP socket; ``address`` is the bound ``(host, port)``."""

    def __init__(self, server: asyncio.Server) -> None:
        self._server = server
        name = server.sockets[0].getsockname()
        self.address: tuple[str, int] = (name[0], name[1])

    def close(self) -> None:
        """Stop accepting (open connections stay up). Idempotent."""
        self._server.close()

    async def wait_closed(self) -> None:
        await self._server.wait_closed()


async def listen_tcp(host: str, port: int, on_connection: Callable[[TcpTransport], object], *,
                     backlog: int = 64) -> TcpListener:
    """Listen on exactly ``host:port`` (``port`` 0: any free port; see ``address``)."""
    loop = asyncio.get_running_loop()
    try:
        server = await loop.create_server(lambda: _Protocol(on_connection), host, port,
                                          backlog=backlog, reuse_address=True)
    except OSError as exc:
        raise TransportError(f"cannot listen: {exc.strerror or exc}",
                             peer=f"{host}:{port}") from exc
    return TcpListener(server)
