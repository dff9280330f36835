"""An :class:`Endpoint` is one node's end of the data plane: its outputs, listeners and links."""

from __future__ import annotations

import asyncio
import functools
import logging
from collections.abc import Awaitable, Callable, Sequence
from typing import Any

from rpv_async._exceptions import TransportError
from rpv_async.channel._link import Link, LinkHandler
from rpv_async.channel._output import OutputChannel
from rpv_async.transport import (
    Listener,
    Transport,
    connect_tcp,
    connect_unix,
    listen_tcp,
    listen_unix,
)

__all__ = ["Endpoint"]

log = logging.getLogger(__name__)


class Endpoint:
    """A node's data plane: outputs it produces, listeners its consumers connect to, and
    links (connections) in both directions.

    Args:
        cluster: cluster name; peers of another cluster are refused.
        pc: this node's PC number (sent in every handshake).
        secret: the cluster secret (``rpv_async.wire.load_secret``); never empty.
        handler: default :class:`LinkHandler` for every link (``link.handler`` overrides).
        handshake_timeout: seconds a new connection may take to authenticate.
        authorize: optional check of who may connect, called after the peer proved the
            secret with its PC and request (``want``: ``kind``, ``output``, ``input``, ...);
            returns None to accept or the reason to refuse (logged, sent to the peer).

    Single event loop; every method that is not ``async`` is non-blocking.
    """

    def __init__(self, *, cluster: str, pc: int, secret: bytes,
                 handler: LinkHandler | None = None, handshake_timeout: float = 5.0,
                 authorize: Callable[[int, dict[str, Any]], str | None] | None = None) -> None:
        if not secret:
            raise ValueError("Endpoint: the cluster secret must not be empty")
        self.cluster = cluster
        self.pc = pc
        self.secret = bytes(secret)
        self.handler = handler or LinkHandler()
        self.handshake_timeout = handshake_timeout
        #: ``authorize(peer_pc, want) -> None`` to accept an authenticated peer, or a reason
        #: string to refuse it (e.g. "PC 7 is not a consumer of 1.out in this cluster").
        self.authorize = authorize
        self.outputs: dict[str, OutputChannel] = {}
        #: Open links (handshake done), in the order they opened.
        self.links: list[Link] = []
        self._pending: set[Link] = set()
        self._listeners: list[Listener] = []
        self.refused = 0
        self._closed = False
        self._link_waiters: list[asyncio.Future[None]] = []

    # -- outputs ------------------------------------------------------------------------

    def add_output(self, name: str, shape: Sequence[int], dtype: str,
                   buffers: int) -> OutputChannel:
        """Declare frame output ``name`` (``buffers`` shared-memory slots)."""
        if name in self.outputs:
            raise ValueError(f"PC {self.pc}: output {name!r} declared twice")
        out = OutputChannel(name, tuple(int(s) for s in shape), dtype, buffers, pc=self.pc)
        self.outputs[name] = out
        return out

    # -- listening ----------------------------------------------------------------------

    async def listen(self, start: Callable[[Callable[[Transport], Link]], Awaitable[Listener]]
                     ) -> Listener:
        """Accept consumers on the listener ``start(self.accept)`` makes — any transport's
        ``listen_*`` with its address bound, e.g. ``functools.partial(listen_unix, path)``.
        Returns it once ready; :meth:`aclose` closes it."""
        listener = await start(self.accept)
        self._listeners.append(listener)
        log.info("endpoint.listening pc=%s address=%s", self.pc, listener.address)
        return listener

    async def listen_unix(self, path: str) -> str:
        """Accept consumers on the Unix socket ``path`` (same host: shared-memory links).
        Returns the bound path once ready."""
        return str((await self.listen(functools.partial(listen_unix, path))).address)

    async def listen_tcp(self, host: str, port: int) -> tuple[str, int]:
        """Accept consumers on exactly ``host:port`` (0 = any free port). Returns the bound
        ``(host, port)`` once ready."""
        address = (await self.listen(functools.partial(listen_tcp, host, port))).address
        return str(address[0]), int(address[1])

    def accept(self, transport: Transport) -> Link:
        """Run the server side of the handshake on a new connection (any transport). The
        link appears in ``links`` and ``handler.on_link`` is called when it succeeds."""
        if self._closed:
            transport.close()
            raise TransportError("endpoint is closed", peer=transport.extra("peer"))
        link = Link(self, transport, "server", handshake_timeout=self.handshake_timeout)
        if link.state == "handshake":
            self._pending.add(link)
        return link

    # -- connecting ---------------------------------------------------------------------

    async def connect(self, transport: Transport, *, output: str | None = None,
                      input: str | None = None, shape: Sequence[int] | None = None,
                      dtype: str | None = None) -> Link:
        """Run the client handshake on ``transport`` and return the open link.

        What the link is for:

        * frames: ``output=`` the producer's output, ``input=`` our input, ``shape=`` and
          ``dtype=`` what our connection file says the edge carries → ``link.input``;
        * control only (FSS, CONTROL, ASYNC values): no ``output``. Async data rides the
          control links (``Link.send_async``; the receiver's ``LinkHandler.on_async``).

        Raises :class:`~rpv_async.HandshakeError` (wrong secret, cluster, version, no such
        output), :class:`~rpv_async.FrameMismatchError` (shape/dtype disagree) or
        :class:`~rpv_async.TransportError`; the transport is closed then.
        """
        want: dict[str, Any]
        if output is None:
            want = {"kind": "control"}
        else:
            if shape is None or dtype is None:
                raise ValueError("connect: a frame link needs shape= and dtype=")
            want = {"kind": "frames", "output": output, "input": input or output,
                    "shape": [int(s) for s in shape], "dtype": str(dtype)}
        link = Link(self, transport, "client", want=want,
                    handshake_timeout=self.handshake_timeout)
        self._pending.add(link)
        try:
            return await link.ready
        except BaseException:
            transport.close()
            raise

    async def connect_unix(self, path: str, **want: Any) -> Link:
        """:meth:`connect` over a Unix socket (shared-memory link)."""
        return await self.connect(await connect_unix(path), **want)

    async def connect_tcp(self, host: str, port: int, **want: Any) -> Link:
        """:meth:`connect` over TCP (payload copied into our receive pool)."""
        return await self.connect(await connect_tcp(host, port), **want)

    # -- lifetime -----------------------------------------------------------------------

    async def aclose(self, *, close_timeout: float = 2.0) -> None:
        """Stop listening, close every link (flushing queued bytes, at most
        ``close_timeout`` s) and every output; wait for the connections to end."""
        self._closed = True
        waiters, self._link_waiters = self._link_waiters, []
        for fut in waiters:
            if not fut.done():
                fut.set_exception(TransportError(f"PC {self.pc}: endpoint closed"))
        for listener in self._listeners:
            listener.close()
        for listener in self._listeners:
            await listener.wait_closed()
        self._listeners.clear()
        links = list(self.links) + list(self._pending)
        for link in links:
            link.close()
        if links:
            # A graceful close flushes what is queued; a peer that stopped reading must not
            # hold us forever.
            _, stuck = await asyncio.wait([asyncio.ensure_future(lk.wait_closed())
                                           for lk in links], timeout=close_timeout)
            for link in links:
                if not link.transport.closed:
                    link.transport.abort(None)
            for fut in stuck:
                await fut
        for out in self.outputs.values():
            out.close()

    async def __aenter__(self) -> Endpoint:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()

    def statistics(self) -> dict[str, Any]:
        """Per output and link statistics, and the refused-connection count."""
        return {
            "pc": self.pc,
            "outputs": {n: o.statistics() for n, o in self.outputs.items()},
            "links": [link.statistics() for link in self.links],
            "refused": self.refused,
        }

    async def wait_links(self, n: int, *, kind: str | None = None,
                         role: str | None = None) -> list[Link]:
        """Wait until at least ``n`` open links (optionally of ``kind`` ``"frames"``
        or ``"control"`` and/or ``role`` ``"server"``/``"client"``) exist; return
        them. For "every expected peer has connected" before the epoch broadcast."""

        def matching() -> list[Link]:
            return [lk for lk in self.links if (kind is None or lk.kind == kind)
                    and (role is None or lk.role == role)]

        while len(found := matching()) < n:
            fut: asyncio.Future[None] = asyncio.get_running_loop().create_future()
            self._link_waiters.append(fut)
            await fut
        return found

    def links_to(self, pc: int) -> list[Link]:
        """Open links whose peer is PC ``pc``."""
        return [link for link in self.links if link.peer_pc == pc]

    # -- called by links ----------------------------------------------------------------

    def _link_opened(self, link: Link) -> None:
        self._pending.discard(link)
        self.links.append(link)
        waiters, self._link_waiters = self._link_waiters, []
        for fut in waiters:
            if not fut.done():
                fut.set_result(None)
        log.info("link.open link=%s mode=%s peer=%s", link.name, link.mode,
                 link.transport.extra("peer"))

    def _link_closed(self, link: Link) -> None:
        if link in self._pending:
            self._pending.discard(link)
            if link.role == "server":
                self.refused += 1
        if link in self.links:
            self.links.remove(link)
            log.info("link.closed link=%s error=%s", link.name, link.error)


