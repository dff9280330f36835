"""The producer end of one output: a shared-memory send pool fanned out to N consumers.

Life of a buffer (slot)::

    free --try_acquire()/acquire()--> writing --publish(slot, meta)--> held by k consumers
      ^                                  |                                  |
      +------------ discard(slot) -------+        each CREDIT: k -= 1; k == 0 --> free

A slot is never handed out again while any consumer still holds it, so a producer cannot
overwrite a frame a consumer is reading. With no consumer attached, ``publish`` frees the slot
at once and counts the frame as dropped (``no_consumer``).
"""

from __future__ import annotations

import asyncio
import time
from collections import deque
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from rpv_async._exceptions import BufferPoolError, TransportError
from rpv_async.channel._meta import FrameMeta
from rpv_async.channel._pool import BufferPool
from rpv_async.wire import FLAG_SHM, encode_frame_header

if TYPE_CHECKING:
    from rpv_async.channel._link import Link

__all__ = ["OutputChannel", "WriteSlot"]


class WriteSlot:
    """A free send buffer handed to the producer; ``array`` IS the shared-memory buffer.

    Valid until :meth:`OutputChannel.publish` or :meth:`OutputChannel.discard`; using it
    after that raises :class:`BufferPoolError`.
    """

    __slots__ = ("_live", "array", "index", "owner")

    def __init__(self, owner: OutputChannel, index: int, array: NDArray[Any]) -> None:
        self.owner = owner
        self.index = index
        self.array = array
        self._live = True

    def __repr__(self) -> str:
        return f"WriteSlot({self.owner.name!r}, index={self.index}, live={self._live})"


class OutputChannel:
    """Producer end of output ``name``: ``buffers`` slots of ``shape``/``dtype``.

    Made by :meth:`rpv_async.channel.Endpoint.add_output`; consumers attach by connecting to
    the endpoint and asking for this output. Call its methods on the event-loop thread; a
    worker thread may write into ``WriteSlot.array`` between acquire and publish.
    """

    def __init__(self, name: str, shape: tuple[int, ...], dtype: str, buffers: int, *,
                 pc: int | None = None) -> None:
        self.name = name
        self.pc = pc
        self.pool = BufferPool(shape, dtype, buffers, name=f"rpv-{pc}-{name}")
        self.spec = self.pool.spec
        self.buffers = buffers
        self._views = self.pool.views
        self._arrays = self.pool.arrays
        self._free: deque[int] = deque(range(buffers))
        self._refs = [0] * buffers
        self._writing = [False] * buffers
        self._waiters: deque[asyncio.Future[None]] = deque()
        self._sub_waiters: list[tuple[int, asyncio.Future[None]]] = []
        #: Consumer links and, per link, the slots it still holds.
        self.subscribers: dict[Link, set[int]] = {}
        self._closed = False
        # statistics
        self.frames = 0
        self.bytes = 0
        self.deliveries = 0
        self.dropped: dict[str, int] = {}
        self.acquire_waits = 0

    # -- producer API -------------------------------------------------------------------

    def try_acquire(self) -> WriteSlot | None:
        """A free slot, or None if every slot is held (by the producer or consumers)."""
        if self._closed:
            raise BufferPoolError(f"output {self.name!r} is closed")
        if not self._free:
            return None
        index = self._free.popleft()
        self._writing[index] = True
        return WriteSlot(self, index, self._arrays[index])

    async def acquire(self) -> WriteSlot:
        """Wait for a free slot (credits returning). Cancellation-safe: a cancelled wait
        takes no slot."""
        slot = self.try_acquire()
        if slot is not None:
            return slot
        self.acquire_waits += 1
        loop = asyncio.get_running_loop()
        while True:
            fut: asyncio.Future[None] = loop.create_future()
            self._waiters.append(fut)
            try:
                await fut
            except asyncio.CancelledError:
                if fut.done() and not fut.cancelled():
                    self._wake_one()  # we were woken, then cancelled: pass the wake-up on
                raise
            slot = self.try_acquire()
            if slot is not None:
                return slot

    def publish(self, slot: WriteSlot, meta: FrameMeta, *,
                to: Iterable[Link] | None = None,
                hops: list[tuple[int, float]] | None = None) -> int:
        """Send the frame in ``slot`` to every consumer (or only those in ``to``, e.g. for
        round-robin distribution). Never blocks. Returns how many consumers it went to; the
        slot is free again once each has released it (at once when 0). ``hops``: sent
        instead of ``meta.hops`` (the node adds its own hop without copying ``meta``).
        """
        # Once per frame on the producer's loop: attribute lookups hoisted, each header
        # encoded at most once per mode however many consumers there are.
        index = self._take(slot)
        subscribers = self.subscribers
        # A copy: a failing send can close its link, which detaches it from ``subscribers``.
        targets = list(subscribers) if to is None else [
            link for link in to if link in subscribers]
        spec = self.spec
        now = time.monotonic()
        if hops is None:
            hops = meta.hops
        shm_header: bytes | None = None
        copy_header: bytes | None = None
        sent = 0
        for link in targets:
            try:
                if link.mode == "shm":
                    if shm_header is None:
                        shm_header = encode_frame_header(
                            meta.frame, meta.capture_ts, hops, meta.flags | FLAG_SHM,
                            spec.shape, spec.dtype, index, now, 0)
                    link._send_frame(shm_header, None)
                else:
                    if copy_header is None:
                        copy_header = encode_frame_header(
                            meta.frame, meta.capture_ts, hops, meta.flags,
                            spec.shape, spec.dtype, index, now, spec.nbytes)
                    link._send_frame(copy_header, self._views[index])
            except TransportError:
                continue  # the link is closing; its on_closed path tidies up
            subscribers[link].add(index)
            sent += 1
        self.frames += 1
        self.bytes += spec.nbytes
        self.deliveries += sent
        self._refs[index] = sent
        if sent == 0:
            self._drop("no_consumer")
            self._release_slot(index)
        return sent

    def discard(self, slot: WriteSlot) -> None:
        """Give an acquired slot back unsent."""
        self._release_slot(self._take(slot))

    async def wait_subscribers(self, n: int) -> None:
        """Wait until at least ``n`` consumers are attached (readiness before the epoch)."""
        if len(self.subscribers) >= n:
            return
        fut: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        self._sub_waiters.append((n, fut))
        await fut

    def statistics(self) -> dict[str, Any]:
        """Counters: frames published, bytes, deliveries, slots free/held, credits
        outstanding per consumer, dropped by reason."""
        return {
            "name": self.name,
            "shape": list(self.spec.shape),
            "dtype": np.dtype(self.spec.dtype).name,
            "buffers": self.buffers,
            "free": len(self._free),
            "writing": sum(self._writing),
            "consumers": len(self.subscribers),
            "frames": self.frames,
            "bytes": self.bytes,
            "deliveries": self.deliveries,
            "credits_outstanding": {link.name: len(held)
                                    for link, held in self.subscribers.items()},
            "acquire_waits": self.acquire_waits,
            "dropped": dict(self.dropped),
        }

    def close(self) -> None:
        """Detach and unmap. Waiting ``acquire`` / ``wait_subscribers`` calls raise
        :class:`BufferPoolError` (not CancelledError: their tasks were not cancelled)."""
        if self._closed:
            return
        self._closed = True
        for fut in [*self._waiters, *(f for _, f in self._sub_waiters)]:
            if not fut.done():
                fut.set_exception(BufferPoolError(f"output {self.name!r} was closed"))
        self.subscribers.clear()
        self.pool.close()

    # -- used by links ------------------------------------------------------------------

    def _attach(self, link: Link) -> None:
        self.subscribers[link] = set()
        keep = []
        for n, fut in self._sub_waiters:
            if len(self.subscribers) >= n:
                if not fut.done():
                    fut.set_result(None)
            else:
                keep.append((n, fut))
        self._sub_waiters = keep

    def _detach(self, link: Link) -> None:
        held = self.subscribers.pop(link, set())
        for index in held:
            self._unref(index)

    def _credit(self, link: Link, index: int) -> bool:
        """A CREDIT from ``link``; False if ``link`` does not hold ``index`` (a bad peer)."""
        held = self.subscribers.get(link)
        if held is None or index not in held:
            return False
        held.discard(index)
        # _unref inlined: this runs once per frame and consumer.
        refs = self._refs
        refs[index] -= 1
        if refs[index] == 0:
            self._free.append(index)
            if self._waiters:
                self._wake_one()
        return True

    # -- internals ----------------------------------------------------------------------

    def _take(self, slot: WriteSlot) -> int:
        if slot.owner is not self or not slot._live:
            raise BufferPoolError(f"{slot!r} is not a live slot of output {self.name!r}")
        slot._live = False
        self._writing[slot.index] = False
        return slot.index

    def _unref(self, index: int) -> None:
        self._refs[index] -= 1
        if self._refs[index] == 0:
            self._release_slot(index)

    def _release_slot(self, index: int) -> None:
        self._free.append(index)
        self._wake_one()

    def _wake_one(self) -> None:
        while self._waiters:
            fut = self._waiters.popleft()
            if not fut.done():
                fut.set_result(None)
                break

    def _drop(self, reason: str) -> None:
        self.dropped[reason] = self.dropped.get(reason, 0) + 1
