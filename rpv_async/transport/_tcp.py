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
from rpv_async.transport._base import BytesLike, Transport

__all__ = ["TcpListener", "TcpTransport", "connect_tcp", "listen_tcp"]

log = logging.getLogger(__name__)


class _Protocol(asyncio.BufferedProtocol):
    def __init__(self, on_made: Callable[[TcpTransport], object] | None = None) -> None:
        self.owner: TcpTransport | None = None
        self._on_made = on_made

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

    def get_buffer(self, sizehint: int) -> memoryview:
        owner = self.owner
        assert owner is not None and owner._receiver is not None
        return owner._receiver.get_buffer()

    def buffer_updated(self, nbytes: int) -> None:
        owner = self.owner
        assert owner is not None and owner._receiver is not None
        owner._hand_over(owner._receiver, nbytes)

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
    """A TCP connection (``supports_fds`` is False: payloads travel as bytes)."""

    kind = "tcp"

    def __init__(self, transport: asyncio.Transport, protocol: _Protocol) -> None:
        super().__init__()
        self._t = transport
        self._protocol = protocol
        self._closing = False
        self._error: BaseException | None = None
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
        if not self._closing:
            self._t.resume_reading()

    def send(self, *chunks: BytesLike, fds: tuple[int, ...] | list[int] = ()) -> None:
        if fds:
            raise TransportError("TCP cannot pass file descriptors", peer=self.extra("peer"))
        if self._closing or self._t.is_closing():
            raise TransportError("send on a closed connection", peer=self.extra("peer"))
        for c in chunks:
            self.bytes_sent += len(c) if not isinstance(c, memoryview) else c.nbytes
        if len(chunks) == 1:
            self._t.write(chunks[0])
        else:
            self._t.writelines(chunks)  # uvloop: one writev for header + payload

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
