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

Precise waits: libuv (uvloop) timers have 1 ms granularity and ``loop.call_at`` fires ~0.7 ms
late at the median. On Linux :class:`MonotonicClock` arms one ``timerfd`` per event loop
(``CLOCK_MONOTONIC``, absolute deadline, an hrtimer: microseconds late) that the loop watches
like a socket, so the kernel wakes the loop thread itself at the deadline: one wake-up per
wait. Elsewhere (or if ``timerfd_create`` fails) a daemon thread waits with a timed
condition wait and wakes the loop with ``call_soon_threadsafe`` — two wake-ups, the second
often on the other CPU, and a GIL hand-off (on the sync PC at 1000 fps that was ~0.05 ms of
CPU per FSS more). The loop thread never spins except for ``spin_s``, so receiving and
sending go on while a node waits for its next deadline. Measured lateness is in
``scripts/bench_cluster.py``.
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import ctypes.util
import heapq
import itertools
import os
import sys
import threading
import time
import weakref
from collections.abc import AsyncIterator
from typing import Any, Protocol, runtime_checkable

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


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class _Itimerspec(ctypes.Structure):
    _fields_ = [("it_interval", _Timespec), ("it_value", _Timespec)]


_CLOCK_MONOTONIC = 1
_TFD_TIMER_ABSTIME = 1
_TFD_NONBLOCK = os.O_NONBLOCK
_TFD_CLOEXEC = os.O_CLOEXEC


def _load_libc() -> Any:
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        libc.timerfd_create.argtypes = [ctypes.c_int, ctypes.c_int]
        libc.timerfd_settime.argtypes = [ctypes.c_int, ctypes.c_int,
                                         ctypes.POINTER(_Itimerspec), ctypes.c_void_p]
    except (OSError, AttributeError):
        return None
    return libc


_LIBC = _load_libc()


class _LoopTimer:
    """One timerfd watched by one event loop: precise wake-ups on the loop thread itself.

    Waits are kept in a heap; the timerfd is armed (absolute ``CLOCK_MONOTONIC``, the clock of
    ``time.monotonic()``) for the earliest one. When it fires, every due future is completed
    and the fd is re-armed for the next. Loop thread only.
    """

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        fd = _LIBC.timerfd_create(_CLOCK_MONOTONIC, _TFD_NONBLOCK | _TFD_CLOEXEC)
        if fd < 0:
            raise OSError(ctypes.get_errno(), "timerfd_create failed")
        self.fd = fd
        self.loop = loop
        self._heap: list[tuple[float, int, asyncio.Future[None]]] = []
        self._seq = itertools.count()
        self._armed: float | None = None
        self._spec = _Itimerspec()
        loop.add_reader(fd, self._fire)

    def schedule(self, deadline: float, fut: asyncio.Future[None]) -> None:
        heapq.heappush(self._heap, (deadline, next(self._seq), fut))
        if self._armed is None or deadline < self._armed:
            self._arm(deadline)

    def _arm(self, deadline: float) -> None:
        sec = int(deadline)
        value = self._spec.it_value
        value.tv_sec, value.tv_nsec = sec, min(999_999_999, max(1, int((deadline - sec) * 1e9)))
        if _LIBC.timerfd_settime(self.fd, _TFD_TIMER_ABSTIME, ctypes.byref(self._spec),
                                 None) != 0:
            raise OSError(ctypes.get_errno(), "timerfd_settime failed")
        self._armed = deadline

    def _fire(self) -> None:
        try:
            os.read(self.fd, 8)
        except (BlockingIOError, InterruptedError):
            pass
        self._armed = None
        now = time.monotonic()
        heap = self._heap
        while heap and heap[0][0] <= now:
            fut = heapq.heappop(heap)[2]
            if not fut.done():
                fut.set_result(None)
        while heap and heap[0][2].done():  # cancelled waits: drop, do not arm for them
            heapq.heappop(heap)
        if heap:
            self._arm(heap[0][0])

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.loop.remove_reader(self.fd)
        with contextlib.suppress(OSError):
            os.close(self.fd)


_LOOP_TIMERS: weakref.WeakKeyDictionary[asyncio.AbstractEventLoop, _LoopTimer | None] = (
    weakref.WeakKeyDictionary())


def _loop_timer(loop: asyncio.AbstractEventLoop) -> _LoopTimer | None:
    """This loop's timerfd (made on first use; None where timerfd is not available)."""
    try:
        return _LOOP_TIMERS[loop]
    except KeyError:
        pass
    timer: _LoopTimer | None = None
    if _LIBC is not None:
        try:
            timer = _LoopTimer(loop)
        except (OSError, NotImplementedError, RuntimeError):
            timer = None
    _LOOP_TIMERS[loop] = timer
    if timer is not None:
        weakref.finalize(loop, timer.close)
    return timer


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
            loop = asyncio.get_running_loop()
            fut: asyncio.Future[None] = loop.create_future()
            timer = _loop_timer(loop)
            if timer is not None:
                timer.schedule(deadline - self.spin_s, fut)
            else:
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
