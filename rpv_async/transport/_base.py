"""The transport interface every byte-mover implements (Unix socket, TCP, in-memory).

A transport moves bytes (and, where ``supports_fds``, file descriptors) between two ends of
one connection. It is deliberately tiny:

* ``send(*chunks, fds=())`` — non-blocking: what the OS does not take at once is queued;
  ``await drain()`` waits until the queue is below the high-water mark.
* receiving is *push* style into a :class:`Receiver` (``start(receiver)``): the transport asks
  the receiver for a buffer (``get_buffer``) and reads straight into it, so a receiver that
  knows where a frame's payload belongs (the wire decoder) gets zero-copy reception. For
  simple use and the conformance tests there is also *pull* style: ``await receive()`` /
  ``await receive_into(buf)`` and ``take_fds()``.
* ``close()`` / ``await wait_closed()``; ``extra(name)`` for ``"peer"``, ``"sockname"``,
  ``"supports_fds"``, ``"kind"`` (``"unix"``, ``"tcp"``, ``"memory"``).

Received file descriptors are owned by whoever takes them (``fds_received`` / ``take_fds``);
the transport closes those nobody took when it closes.
"""

from __future__ import annotations

import abc
import asyncio
import logging
import os
from collections.abc import Callable
from typing import Any, Protocol

from rpv_async._exceptions import TransportError

__all__ = ["HIGH_WATER", "BytesLike", "Receiver", "Transport"]

log = logging.getLogger(__name__)

#: What ``send`` accepts (wrap numpy arrays in ``memoryview``).
BytesLike = bytes | bytearray | memoryview

#: Default write-queue size (bytes) above which ``drain`` waits and ``busy`` is True.
HIGH_WATER = 1 << 16


class Receiver(Protocol):
    """What a transport delivers into. Called on the event loop thread, never concurrently."""

    def get_buffer(self) -> memoryview:
        """A writable, non-empty buffer for the next received bytes."""
        ...

    def buffer_updated(self, nbytes: int) -> None:
        """``nbytes`` were written at the start of the last buffer from ``get_buffer``."""
        ...

    def fds_received(self, fds: list[int]) -> None:
        """File descriptors arrived (before the bytes they were sent with); now owned."""
        ...

    def connection_lost(self, exc: BaseException | None) -> None:
        """The connection ended: ``None`` for a clean end of stream / local close."""
        ...

    # Optional (looked up with getattr, so not part of the structural type):
    #
    # def pending_bytes(self) -> int:
    #     """Bytes the receiver is certain to need before it can complete anything (the
    #     rest of a payload whose length it already knows); 0 when it does not know. A
    #     transport may then wait until that many are readable instead of calling
    #     ``buffer_updated`` for every segment (TCP uses ``SO_RCVLOWAT``)."""


class _PullReceiver:
    """Buffers received bytes for ``Transport.receive`` / ``receive_into``."""

    def __init__(self) -> None:
        self._chunk = bytearray(1 << 16)
        self._view = memoryview(self._chunk)
        self.data = bytearray()
        self.fds: list[int] = []
        self.eof = False
        self.exc: BaseException | None = None
        self.waiter: asyncio.Future[None] | None = None

    def get_buffer(self) -> memoryview:
        return self._view

    def _wake(self) -> None:
        if self.waiter is not None and not self.waiter.done():
            self.waiter.set_result(None)

    def buffer_updated(self, nbytes: int) -> None:
        self.data += self._view[:nbytes]
        self._wake()

    def fds_received(self, fds: list[int]) -> None:
        self.fds.extend(fds)
        self._wake()

    def connection_lost(self, exc: BaseException | None) -> None:
        self.eof = True
        self.exc = exc
        self._wake()


class Listener(Protocol):
    """What every transport's ``listen_*`` returns: its bound ``address``, ``close()`` (stop
    accepting; open connections stay up) and ``wait_closed()``."""

    @property
    def address(self) -> Any: ...

    def close(self) -> None: ...

    async def wait_closed(self) -> None: ...


class Transport(abc.ABC):
    """One end of a byte-stream connection. Subclasses implement the ``_``-methods."""

    kind = "abstract"
    supports_fds = False

    def __init__(self) -> None:
        self._receiver: Receiver | None = None
        self._pull: _PullReceiver | None = None
        self._drain_waiters: list[asyncio.Future[None]] = []
        self._ready_callbacks: list[Callable[[], None]] = []
        self._closed = asyncio.get_running_loop().create_future()
        self.high_water = HIGH_WATER
        self.bytes_sent = 0
        self.bytes_received = 0

    # -- the interface ------------------------------------------------------------------

    def start(self, receiver: Receiver) -> None:
        """Begin delivering received bytes to ``receiver`` (once per transport)."""
        if self._receiver is not None:
            raise TransportError("transport already started", peer=self.extra("peer"))
        self._receiver = receiver
        if self._closed.done():
            # Closed before anyone listened: the receiver still learns the stream ended.
            asyncio.get_running_loop().call_soon(receiver.connection_lost, None)
            return
        self._start_reading()

    @abc.abstractmethod
    def send(self, *chunks: BytesLike, fds: tuple[int, ...] | list[int] = ()) -> None:
        """Send ``chunks`` in order (and ``fds`` with the first byte); never blocks.

        Raises :class:`TransportError` if the transport is closed or cannot pass fds.
        ``bytes`` chunks may be reused at once. A ``memoryview`` of a buffer the caller
        will overwrite must stay unchanged until the peer has the bytes: TCP hands it to
        the kernel without a copy, possibly later (the Unix transport copies what it
        queues). The channels send only immutable headers and credit-protected payloads.
        """

    @abc.abstractmethod
    def write_buffer_size(self) -> int:
        """Bytes queued locally, not yet taken by the OS / the peer."""

    @property
    def busy(self) -> bool:
        """True while the write queue is above the high-water mark."""
        return self.write_buffer_size() > self.high_water

    async def drain(self) -> None:
        """Wait until the write queue is at or below the high-water mark.

        Raises :class:`TransportError` if the connection closes meanwhile.
        """
        while self.busy:
            if self.is_closing():
                raise TransportError("connection closed", peer=self.extra("peer"))
            fut = asyncio.get_running_loop().create_future()
            self._drain_waiters.append(fut)
            await fut

    def when_writable(self, callback: Callable[[], None]) -> None:
        """Call ``callback()`` once, as soon as the write queue drops to the high-water mark
        (immediately, via ``call_soon``, if it already has)."""
        if not self.busy:
            asyncio.get_running_loop().call_soon(callback)
        else:
            self._ready_callbacks.append(callback)

    def close(self) -> None:
        """Close (TCP flushes what is queued first); idempotent. The receiver gets
        ``connection_lost(None)``."""
        self._abort(None)

    def abort(self, exc: BaseException | None = None) -> None:
        """Close now, dropping queued bytes; the receiver gets ``connection_lost(exc)``."""
        self._abort(exc)

    @abc.abstractmethod
    def _abort(self, exc: BaseException | None) -> None: ...

    @abc.abstractmethod
    def is_closing(self) -> bool: ...

    @property
    def closed(self) -> bool:
        """True once the connection is fully closed (``connection_lost`` was delivered)."""
        return self._closed.done()

    async def wait_closed(self) -> None:
        """Wait until the connection is fully closed (by either side)."""
        await asyncio.shield(self._closed)

    def extra(self, name: str, default: Any = None) -> Any:
        """Transport attributes: ``peer``, ``sockname``, ``socket``, ``supports_fds``,
        ``kind``, ``fds`` (received, not yet taken); ``default`` for anything else."""
        if name == "supports_fds":
            return self.supports_fds
        if name == "kind":
            return self.kind
        if name == "fds":
            # Received fds not yet taken (pull style; a push receiver owns its fds at once).
            return list(self._pull.fds) if self._pull is not None else []
        return self._extra(name, default)

    def _extra(self, name: str, default: Any) -> Any:
        return default

    # -- pull-style helpers -------------------------------------------------------------

    def _pull_receiver(self) -> _PullReceiver:
        if self._pull is None:
            if self._receiver is not None:
                raise TransportError("transport is started with a push receiver",
                                     peer=self.extra("peer"))
            self._pull = _PullReceiver()
            self.start(self._pull)
        return self._pull

    async def _wait_pull(self, pull: _PullReceiver) -> None:
        pull.waiter = asyncio.get_running_loop().create_future()
        try:
            await pull.waiter
        finally:
            pull.waiter = None

    async def receive(self, max_bytes: int = 1 << 16) -> bytes:
        """Up to ``max_bytes`` received bytes; ``b""`` at end of stream."""
        pull = self._pull_receiver()
        while not pull.data and not pull.eof:
            await self._wait_pull(pull)
        if not pull.data and pull.exc is not None:
            raise TransportError(f"connection lost: {pull.exc}",
                                 peer=self.extra("peer")) from pull.exc
        out = bytes(pull.data[:max_bytes])
        del pull.data[:max_bytes]
        return out

    async def receive_into(self, buf: bytearray | memoryview) -> int:
        """Receive up to ``len(buf)`` bytes into ``buf``; 0 at end of stream."""
        pull = self._pull_receiver()
        view = memoryview(buf).cast("B")
        while not pull.data and not pull.eof:
            await self._wait_pull(pull)
        if not pull.data and pull.exc is not None:
            raise TransportError(f"connection lost: {pull.exc}",
                                 peer=self.extra("peer")) from pull.exc
        n = min(len(view), len(pull.data))
        view[:n] = pull.data[:n]
        del pull.data[:n]
        return n

    async def receive_exactly(self, nbytes: int) -> bytes:
        """Exactly ``nbytes`` bytes; :class:`TransportError` if the stream ends first."""
        out = bytearray()
        while len(out) < nbytes:
            chunk = await self.receive(nbytes - len(out))
            if not chunk:
                raise TransportError(f"end of stream after {len(out)} of {nbytes} bytes",
                                     peer=self.extra("peer"))
            out += chunk
        return bytes(out)

    async def take_fds(self, count: int = 1) -> list[int]:
        """Wait for ``count`` received fds and take ownership of them."""
        pull = self._pull_receiver()
        while len(pull.fds) < count:
            if pull.eof:
                raise TransportError(f"end of stream before {count} fds arrived",
                                     peer=self.extra("peer"))
            await self._wait_pull(pull)
        out, pull.fds[:] = pull.fds[:count], pull.fds[count:]
        return out

    # -- for subclasses -----------------------------------------------------------------

    @abc.abstractmethod
    def _start_reading(self) -> None: ...

    def _writable(self) -> None:
        """Subclasses call this when the write queue dropped to/below the high-water mark."""
        waiters, self._drain_waiters = self._drain_waiters, []
        for fut in waiters:
            if not fut.done():
                fut.set_result(None)
        callbacks, self._ready_callbacks = self._ready_callbacks, []
        for cb in callbacks:
            cb()

    def _hand_over(self, receiver: Receiver, n: int) -> bool:
        """Count ``n`` bytes just written into ``receiver``'s buffer and tell it.

        A receiver that raises (a protocol error) aborts the connection; returns False
        then, so the caller stops reading.
        """
        self.bytes_received += n
        try:
            receiver.buffer_updated(n)
        except Exception as exc:
            self._abort(exc)
            return False
        return True

    def _finish(self, exc: BaseException | None) -> None:
        """Subclasses call this exactly once when the connection is gone."""
        if self._closed.done():
            return
        self._closed.set_result(None)
        waiters, self._drain_waiters = self._drain_waiters, []
        for fut in waiters:
            if not fut.done():
                fut.set_result(None)  # drain() re-checks and raises
        self._ready_callbacks.clear()
        if self._pull is not None:
            for fd in self._pull.fds:
                os.close(fd)
            self._pull.fds.clear()
        if self._receiver is not None:
            try:
                self._receiver.connection_lost(exc)
            except Exception:
                log.exception("transport.receiver_failed event=connection_lost")
