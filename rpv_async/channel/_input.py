"""The consumer end of one edge: a queue of readable frames, each holding one producer buffer."""

from __future__ import annotations

import asyncio
import logging
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

from rpv_async._exceptions import ProtocolError, TransportError
from rpv_async.channel._meta import FrameMeta, ReceivedFrame
from rpv_async.channel._pool import BufferPool
from rpv_async.wire import FLAG_SHM, FrameHeader, FrameSpec

__all__ = ["InputChannel"]

log = logging.getLogger(__name__)


class InputChannel:
    """Frames of one edge (``edge`` = ``"1.out->2.in"``), oldest first.

    Made by a consumer :class:`~rpv_async.channel.Link` when its handshake completes. The
    queue can hold at most the producer's buffer count (credits bound it), so it needs no
    policy of its own: a consumer that does not release stalls its producer (backpressure);
    :meth:`try_receive_latest` is the data-missing policy (take the newest, release and count
    the older ones as ``superseded``).

    After the link closes, queued frames can still be received; then ``receive`` raises
    :class:`~rpv_async.TransportError`.
    """

    def __init__(self, edge: str, spec: FrameSpec, pool: BufferPool, mode: str,
                 send_credit: Callable[[int], None]) -> None:
        self.edge = edge
        self.spec = spec
        self.pool = pool
        self.mode = mode
        self._send_credit = send_credit
        self._ro = [pool.readonly(i) for i in range(pool.count)]
        self._views = pool.views
        self._nbytes = spec.nbytes
        self._release_cb = self._release  # bound once: every frame carries it
        self._queue: deque[ReceivedFrame] = deque()
        self._held = [False] * pool.count
        self._waiter: asyncio.Future[None] | None = None
        self._callback: Callable[[ReceivedFrame], None] | None = None
        self._closed: BaseException | None = None
        self.is_closed = False
        #: Copied to every frame's ``source`` (the consumer's tag for this edge).
        self.source: Any = None
        # statistics
        self.frames = 0
        self.bytes = 0
        self.peak = 0
        self.dropped: dict[str, int] = {}
        self.last_latency = 0.0

    # -- consumer API -------------------------------------------------------------------

    async def receive(self) -> ReceivedFrame:
        """The oldest readable frame; waits for one. Raises TransportError once the link
        is closed and the queue is empty."""
        while not self._queue:
            if self.is_closed:
                raise TransportError("link closed", edge=self.edge) from self._closed
            self._waiter = asyncio.get_running_loop().create_future()
            try:
                await self._waiter
            finally:
                self._waiter = None
        return self._queue.popleft()

    def try_receive(self) -> ReceivedFrame | None:
        """The oldest readable frame, or None."""
        return self._queue.popleft() if self._queue else None

    def try_receive_latest(self) -> ReceivedFrame | None:
        """The newest readable frame, or None; older queued frames are released and counted
        as dropped (``superseded``)."""
        if not self._queue:
            return None
        while len(self._queue) > 1:
            self._queue.popleft().release()
            self._drop("superseded")
        return self._queue.popleft()

    def set_callback(self, callback: Callable[[ReceivedFrame], None] | None) -> None:
        """Deliver every frame to ``callback(frame)`` the moment it is complete, on the
        event-loop thread, instead of queueing it (saves a coroutine wake-up per frame, e.g.
        for a DRM that only files frames). Frames already queued are delivered first.
        ``None`` goes back to queueing. An exception from ``callback`` is logged; the frame
        is then released."""
        self._callback = callback
        while callback is not None and self._queue:
            self._deliver(callback, self._queue.popleft())

    def _deliver(self, callback: Callable[[ReceivedFrame], None], frame: ReceivedFrame) -> None:
        try:
            callback(frame)
        except Exception:
            log.exception("channel.callback_failed edge=%s frame=%d", self.edge, frame.frame)
            frame.release()

    def __len__(self) -> int:
        return len(self._queue)

    def __aiter__(self) -> InputChannel:
        return self

    async def __anext__(self) -> ReceivedFrame:
        try:
            return await self.receive()
        except TransportError:
            raise StopAsyncIteration from None

    def statistics(self) -> dict[str, Any]:
        """Counters: depth (queued), peak, frames, bytes, held (received, not released),
        dropped by reason, last hop latency (s)."""
        return {
            "edge": self.edge,
            "shape": list(self.spec.shape),
            "dtype": np.dtype(self.spec.dtype).name,
            "mode": self.mode,
            "depth": len(self._queue),
            "peak": self.peak,
            "frames": self.frames,
            "bytes": self.bytes,
            "held": sum(self._held),
            "dropped": dict(self.dropped),
            "last_latency_s": self.last_latency,
            "closed": self.is_closed,
        }

    # -- used by the link ---------------------------------------------------------------

    def _check_free(self, h: FrameHeader) -> None:
        """Refuse a frame whose buffer this consumer still holds (a producer bug/attack)."""
        if self._held[h.index]:
            raise ProtocolError(f"producer reused buffer {h.index} before its credit "
                                f"(frame {h.frame})", edge=self.edge)

    def _payload_target(self, header: FrameHeader) -> memoryview:
        # Checked before the payload lands, so a bad producer cannot overwrite a held frame.
        if self._held[header.index]:
            self._check_free(header)  # raises
        return self._views[header.index]

    def _on_frame(self, h: FrameHeader) -> None:
        # Once per frame; the held check again here: shm frames have no payload, so
        # _payload_target never saw them.
        index = h.index
        held = self._held
        if held[index]:
            self._check_free(h)  # raises, with the message
        now = time.monotonic()
        held[index] = True
        flags = h.flags
        meta = FrameMeta(h.frame, h.capture_ts, h.hops, flags & ~FLAG_SHM if flags else 0)
        frame = ReceivedFrame(meta, self._ro[index], index, h.sent_ts, now, self.edge,
                              self._release_cb, self.source)
        self.frames += 1
        self.bytes += self._nbytes
        self.last_latency = now - h.sent_ts
        if self._callback is not None:
            self._deliver(self._callback, frame)
            return
        queue = self._queue
        queue.append(frame)
        if len(queue) > self.peak:
            self.peak = len(queue)
        waiter = self._waiter
        if waiter is not None and not waiter.done():
            waiter.set_result(None)

    def _release(self, frame: ReceivedFrame) -> None:
        self._held[frame.index] = False
        if not self.is_closed:
            self._send_credit(frame.index)

    def _close(self, exc: BaseException | None) -> None:
        if self.is_closed:
            return
        self.is_closed = True
        self._closed = exc
        if self._waiter is not None and not self._waiter.done():
            self._waiter.set_result(None)

    def _drop(self, reason: str) -> None:
        self.dropped[reason] = self.dropped.get(reason, 0) + 1
