"""The vertical-sync clock: FSS number t is due at ``epoch + t / rate``, with no drift.

The paper's cameras share an external vertical-sync signal; here the sync node simulates it.
Two pieces:

* :class:`Clock` — the injectable time source every node uses: ``now()`` in seconds on
  ``CLOCK_MONOTONIC`` (the same time base for every process on one host) and
  ``wait_until(deadline)``. :class:`MonotonicClock` is the real one; ``rpv_async.testing``
  ships a :class:`~rpv_async.testing.FakeClock` that tests advance by hand.
* :class:`VsyncClock` — yields ``(t, due)`` for t = first, first+1, ... on absolute deadlines.
  Each deadline is computed from the epoch, never from the previous tick, so frame 10,000 is
  due at ``epoch + 10000 / rate`` however late earlier ticks were.

Why a helper thread: libuv (uvloop) timers have 1 ms granularity and ``loop.call_at`` fires
~0.7 ms late at the median. :class:`MonotonicClock` hands each wait to one daemon thread that
waits with a timed condition wait (tens of microseconds late) and then
wakes the loop with ``call_soon_threadsafe``. The loop thread never spins, so receiving and
sending go on while a node waits for its next deadline. Measured lateness is in
``scripts/bench_cluster.py``.
"""

from __future__ import annotations

import asyncio
import heapq
import itertools
import threading
import time
from collections.abc import AsyncIterator
from typing import Protocol, runtime_checkable

__all__ = ["Clock", "MonotonicClock", "VsyncClock", "monotonic_clock"]


@runtime_checkable
class Clock(Protocol):
    """A time source: seconds on one monotonic time base, and a wait on an absolute deadline."""

    def now(self) -> float:
        """Current time in seconds (CLOCK_MONOTONIC for the real clock)."""
        ...

    async def wait_until(self, deadline: float) -> None:
        """Return at (not before) ``deadline``; at once when it has passed.

        Cancellation: cancelling the waiting task cancels the wait; nothing is left pending.
        """
        ...


class _TimerThread:
    """One daemon thread that wakes asyncio futures at precise deadlines.

    Waits are kept in a heap; the thread waits on a condition until the earliest deadline and
    completes each due future on its own loop with ``call_soon_threadsafe``. A new earlier
    wait interrupts the wait via ``notify``.
    """

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._heap: list[tuple[float, int, asyncio.AbstractEventLoop, asyncio.Future[None]]] = []
        self._seq = itertools.count()
        self._thread: threading.Thread | None = None

    def _ensure_started(self) -> None:
        if self._thread is None or not self._thread.is_alive():
            self._thread = threading.Thread(target=self._run, name="rpv-clock", daemon=True)
            self._thread.start()

    def schedule(self, deadline: float, fut: asyncio.Future[None]) -> None:
        loop = fut.get_loop()
        with self._cond:
            self._ensure_started()
            heapq.heappush(self._heap, (deadline, next(self._seq), loop, fut))
            self._cond.notify()

    @staticmethod
    def _wake(fut: asyncio.Future[None]) -> None:
        if not fut.done():
            fut.set_result(None)

    def _run(self) -> None:
        while True:
            with self._cond:
                while True:
                    if not self._heap:
                        self._cond.wait()
                        continue
                    delay = self._heap[0][0] - time.monotonic()
                    if delay <= 0:
                        break
                    # A timed condition wait (pthread_cond_timedwait / sem_clockwait) is as
                    # precise as clock_nanosleep here, and an earlier new deadline's notify
                    # interrupts it.
                    self._cond.wait(delay)
                now = time.monotonic()
                due: list[tuple[asyncio.AbstractEventLoop, asyncio.Future[None]]] = []
                while self._heap and self._heap[0][0] <= now:
                    _, _, loop, fut = heapq.heappop(self._heap)
                    due.append((loop, fut))
            for loop, fut in due:
                if fut.done() or loop.is_closed():
                    continue
                try:
                    loop.call_soon_threadsafe(self._wake, fut)
                except RuntimeError:  # loop closed between the check and the call
                    pass


_TIMER = _TimerThread()


class MonotonicClock:
    """The real clock: ``time.monotonic()`` and a precise wait (see the module docstring).

    ``spin_s``: waits shorter than this are finished by yielding to the loop
    (``asyncio.sleep(0)``) instead of the timer thread; 0 (the default) never spins.
    """

    def __init__(self, *, spin_s: float = 0.0) -> None:
        self.spin_s = spin_s

    def now(self) -> float:
        return time.monotonic()

    async def wait_until(self, deadline: float) -> None:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return
        if remaining > self.spin_s:
            fut: asyncio.Future[None] = asyncio.get_running_loop().create_future()
            _TIMER.schedule(deadline - self.spin_s, fut)
            await fut
        while time.monotonic() < deadline:
            await asyncio.sleep(0)


monotonic_clock = MonotonicClock(spin_s=0.0002)
"""The shared real clock instance nodes use unless a test injects another."""


class VsyncClock:
    """A drift-free periodic clock: tick t is due at ``epoch + t / rate``.

    Args:
        rate: ticks per second (the cluster's frame rate), > 0.
        epoch: due time of tick 0, on ``clock``'s time base (seconds).
        clock: the time source (real or fake).

    ``lateness`` collects, per emitted tick, ``emitted - due`` in seconds (>= 0) so the
    benchmark and the node statistics can report emission lateness.
    """

    def __init__(self, rate: float, epoch: float, clock: Clock = monotonic_clock) -> None:
        if not rate > 0:
            raise ValueError(f"rate must be > 0 ticks per second, got {rate!r}")
        self.rate = float(rate)
        self.epoch = float(epoch)
        self.clock = clock
        self.lateness: list[float] = []

    @property
    def period(self) -> float:
        """Seconds between ticks."""
        return 1.0 / self.rate

    def due(self, t: int) -> float:
        """Absolute due time of tick ``t`` (computed from the epoch: no accumulated drift)."""
        return self.epoch + t / self.rate

    def tick_at(self, when: float) -> int:
        """The last tick due at or before ``when`` (-1 before the epoch)."""
        if when < self.epoch:
            return -1
        return int((when - self.epoch) * self.rate)

    async def ticks(self, first: int = 0, count: int | None = None) -> AsyncIterator[tuple[int, float]]:
        """Yield ``(t, due)`` for ``count`` ticks from ``first`` (forever when ``None``).

        Each tick is yielded at its due time; a tick whose due time has already passed (the
        consumer was slow) is yielded at once, so ticks are never skipped — the FSS stream has
        no gaps and downstream nodes decide what a late tick means.
        """
        t = first
        end = None if count is None else first + count
        while end is None or t < end:
            due = self.due(t)
            await self.clock.wait_until(due)
            self.lateness.append(max(0.0, self.clock.now() - due))
            yield t, due
            t += 1
