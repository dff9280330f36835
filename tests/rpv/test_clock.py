"""The vertical-sync clock on absolute deadlines, driven by the fake clock (no sleeps)."""

from __future__ import annotations

import asyncio
import sys
import time

import pytest

from rpv_async.clock import Clock, MonotonicClock, VsyncClock, _loop_timer
from rpv_async.testing import FakeClock


def test_due_times_are_absolute_no_drift() -> None:
    clock = VsyncClock(30.0, epoch=1000.0, clock=FakeClock(1000.0))
    # Frame 10,000 is due at epoch + 10000/rate exactly: computed, never accumulated.
    assert clock.due(10_000) == pytest.approx(1000.0 + 10_000 / 30.0, abs=1e-9)
    assert clock.tick_at(1000.0 + 10_000 / 30.0 + 1e-6) == 10_000
    assert clock.tick_at(999.0) == -1


def test_rate_must_be_positive() -> None:
    with pytest.raises(ValueError, match="rate must be > 0"):
        VsyncClock(0.0, epoch=0.0)


def test_fake_clock_satisfies_the_clock_protocol() -> None:
    assert isinstance(FakeClock(), Clock)
    assert isinstance(MonotonicClock(), Clock)


async def test_ticks_fire_at_their_due_times() -> None:
    fake = FakeClock(50.0)
    vsync = VsyncClock(10.0, epoch=50.0, clock=fake)
    seen: list[tuple[int, float, float]] = []

    async def consume() -> None:
        async for t, due in vsync.ticks(0, 5):
            seen.append((t, due, fake.now()))

    task = asyncio.create_task(consume())
    await fake.advance(0.0)
    assert [s[0] for s in seen] == [0]  # tick 0 is due at the epoch itself
    await fake.advance(0.25)
    assert [s[0] for s in seen] == [0, 1, 2]  # due at 50.1 and 50.2, not 50.3 yet
    await fake.advance(1.0)
    await task
    assert [s[0] for s in seen] == [0, 1, 2, 3, 4]
    for t, due, now in seen:
        assert due == pytest.approx(50.0 + t / 10.0)
        assert now == pytest.approx(due)  # the fake wakes each wait exactly at its deadline
    assert vsync.lateness == pytest.approx([0.0] * 5)


async def test_a_slow_consumer_gets_late_ticks_at_once_and_none_skipped() -> None:
    fake = FakeClock(0.0)
    vsync = VsyncClock(100.0, epoch=0.0, clock=fake)
    got: list[int] = []
    gen = vsync.ticks(0, 4)
    got.append((await gen.__anext__())[0])
    await fake.advance_to(0.035)  # the consumer was busy for 3.5 periods
    for _ in range(3):
        got.append((await gen.__anext__())[0])
    assert got == [0, 1, 2, 3]
    # Ticks 1..3 were yielded late (at 0.035) but their due times stayed on the grid.
    assert vsync.lateness[1:] == pytest.approx([0.025, 0.015, 0.005])
    assert vsync.due(3) == pytest.approx(0.03)


async def test_cancelled_wait_leaves_nothing_pending() -> None:
    fake = FakeClock(0.0)
    task = asyncio.create_task(fake.wait_until(5.0))
    await asyncio.sleep(0)
    assert fake.pending == 1
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    assert fake.pending == 0
    await fake.advance(10.0)  # waking a cancelled wait must not raise


async def test_real_clock_never_wakes_early() -> None:
    # Real time (about 30 ms): the precise wait must never return before its deadline. Its
    # lateness is a benchmark figure (scripts/bench_cluster.py), not asserted here, because
    # this 2-core machine is shared and any latency bound would be flaky.
    clock = MonotonicClock(spin_s=0.0002)
    for i in range(10):
        deadline = time.monotonic() + 0.002 + i * 0.0003
        await clock.wait_until(deadline)
        assert time.monotonic() >= deadline
    await clock.wait_until(time.monotonic() - 1.0)  # a past deadline returns at once


async def _waits_in_deadline_order(clock: MonotonicClock, step: float) -> list[int]:
    """Three concurrent waits ``step`` apart armed out of order, plus one cancelled while it
    is the earliest: the order in which the three return (each checked never early)."""
    base = time.monotonic()
    order: list[int] = []

    async def wait(i: int, offset: float) -> None:
        await clock.wait_until(base + offset)
        assert time.monotonic() >= base + offset
        order.append(i)

    cancelled = asyncio.ensure_future(clock.wait_until(base + step / 2))
    tasks = [asyncio.ensure_future(wait(i, (i + 1) * step)) for i in (2, 0, 1)]
    await asyncio.sleep(0)  # every wait armed
    cancelled.cancel()
    await asyncio.gather(*tasks)
    return order


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="timerfd is Linux-only")
async def test_timerfd_waits_complete_in_deadline_order_and_survive_a_cancel() -> None:
    # The loop's timerfd (one wake-up per wait, no helper thread) serves concurrent waits:
    # each returns at or after its own deadline, in deadline order, whatever order they
    # were armed in; a cancelled wait that was the armed one leaves the others served.
    assert _loop_timer(asyncio.get_running_loop()) is not None
    assert await _waits_in_deadline_order(MonotonicClock(), 0.001) == [0, 1, 2]


async def test_without_timerfd_the_timer_thread_serves_the_waits(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # Where timerfd is missing (not Linux, or timerfd_create fails) the loop has no timerfd
    # and a helper thread completes the waits, with the same guarantees.
    import rpv_async.clock as clock_module

    monkeypatch.setattr(clock_module, "_LIBC", None)
    loop = asyncio.get_running_loop()
    monkeypatch.delitem(clock_module._LOOP_TIMERS, loop, raising=False)
    assert _loop_timer(loop) is None
    clock = MonotonicClock()
    await clock.wait_until(time.monotonic() + 0.001)  # the helper thread is up
    # 30 ms apart: the order holds unless this shared machine stalls the loop that long.
    assert await _waits_in_deadline_order(clock, 0.03) == [0, 1, 2]
    clock_module._LOOP_TIMERS.pop(loop, None)  # this loop's "no timerfd" is the test's
