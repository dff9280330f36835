"""A fake :class:`~rpv_async.clock.Clock` for unit tests: time moves only when told to."""

from __future__ import annotations

import asyncio
import heapq
import itertools

__all__ = ["FakeClock"]


class FakeClock:
    """A clock whose time advances only through :meth:`advance` / :meth:`advance_to`.

    ``wait_until`` parks the caller until the fake time reaches its deadline. Tests drive
    deadlines without sleeping::

        clock = FakeClock(start=100.0)
        task = asyncio.create_task(clock.wait_until(100.5))
        await clock.advance(0.5)      # task is now done

    ``advance`` wakes waiters in deadline order and yields to the loop after each so woken
    coroutines run (and may register new waits) before time moves further.
    """

    def __init__(self, start: float = 0.0) -> None:
        self._now = float(start)
        self._waiters: list[tuple[float, int, asyncio.Future[None]]] = []
        self._seq = itertools.count()

    def now(self) -> float:
        return self._now

    async def wait_until(self, deadline: float) -> None:
        if deadline <= self._now:
            return
        fut: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        heapq.heappush(self._waiters, (deadline, next(self._seq), fut))
        await fut

    @property
    def pending(self) -> int:
        """How many waits are parked (cancelled ones excluded)."""
        return sum(1 for _, _, f in self._waiters if not f.done())

    async def advance(self, seconds: float) -> None:
        """Move time forward by ``seconds`` (>= 0), waking every wait that falls due."""
        if seconds < 0:
            raise ValueError(f"seconds must be >= 0, got {seconds!r}")
        await self.advance_to(self._now + seconds)

    async def advance_to(self, when: float) -> None:
        """Move time forward to ``when``, waking due waits in deadline order."""
        # Let freshly started tasks register their waits before we look at the heap.
        for _ in range(3):
            await asyncio.sleep(0)
        while self._waiters and self._waiters[0][0] <= when:
            deadline, _, fut = heapq.heappop(self._waiters)
            self._now = max(self._now, deadline)
            if not fut.done():
                fut.set_result(None)
            for _ in range(3):
                await asyncio.sleep(0)
        self._now = max(self._now, when)
