"""The DPM driver on its own: the frame policy's actions carried out against fake send
buffers, a real worker thread and the real clock -- no sockets, no cluster.

The node under test is PC 2 of a 4-PC pipeline (8 fps, lag 1). Times are generous:
the only real-time case waits for a deadline about a quarter second away.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import time
from types import SimpleNamespace
from typing import Any, cast

import numpy as np

from rpv_async import wire
from rpv_async.channel import FrameMeta
from rpv_async.clock import monotonic_clock
from rpv_async.config import ErrorMode, build_plan, loads_connection
from rpv_async.node._book import DueFrames, Filed, FrameBook
from rpv_async.node._dpm import DpmDriver
from rpv_async.node._policy import PolicySettings, make_policy
from rpv_async.node._task import Inputs, Outputs
from rpv_async.node._verdict import Verdict

P = 1 / 8
# The pipeline of test_policy (sync 0 -> camera 1 -> PC 2 -> sink 3), in flow style.
CONN = """
cluster: {name: driver, frame_rate: 8, sync: 0}
nodes:
  0: {keyword: rpv.sync}
  1: {keyword: rpv.source, outputs: {out: {shape: [4], dtype: uint8}}}
  2: {keyword: rpv.burn, inputs: {in: {from: 1.out}}, outputs: {out: {shape: [4], dtype: uint8}}}
  3: {keyword: rpv.sink, inputs: {in: {from: 2.out}}}
"""


class FakeSlot:
    def __init__(self, index: int) -> None:
        self.index = index
        self.array = np.zeros(4, np.uint8)


class FakePort:
    """Send buffers of one output: ``free`` of them, publishes recorded."""

    def __init__(self, free: int) -> None:
        self.pool = [FakeSlot(i) for i in range(free)]
        self.published: list[tuple[int, int, int]] = []  # frame, flags, first byte

    def try_acquire(self) -> Any:
        return self.pool.pop() if self.pool else None

    async def acquire(self) -> Any:
        while not self.pool:
            await asyncio.sleep(0.001)
        return self.pool.pop()

    def give_back(self, slot: Any) -> None:
        self.pool.append(slot)

    def publish(self, slot: Any, meta: FrameMeta) -> int:
        self.published.append((meta.frame, meta.flags, int(slot.array[0])))
        self.pool.append(slot)  # the consumer releases it at once here
        return 1


class Rig:
    def __init__(self, mode: ErrorMode, user: Any, *, free: int = 3, inline: bool = False
                 ) -> None:
        conn = loads_connection(CONN, file="driver.yaml")
        plan = build_plan(conn)
        me, spec = plan.node(2), conn.node(2)
        self.book = FrameBook(spec, DueFrames(plan, 2, frames=0, idle=False))
        self.policy = make_policy(mode, PolicySettings.of(me, spec, P), self.book)
        self.port = FakePort(free)
        self.verdicts: list[Verdict] = []
        self.skips: list[tuple[int, str]] = []
        self.released: list[int] = []
        self.executor = concurrent.futures.ThreadPoolExecutor(max_workers=1)
        self.driver = DpmDriver(
            self.policy, self.book, {"out": self.port}, pc=2, spec=spec, period=P,
            executor=self.executor, clock=monotonic_clock, verdict=self.verdicts.append,
            skip_downstream=lambda f, why: self.skips.append((f, why)), call_user=user,
            send_async=lambda name, value: None)
        self.driver.set_inline(inline)

    def arrive(self, f: int) -> None:
        src = self.book.sources["in"][0]
        frame = SimpleNamespace(meta=FrameMeta(f, time.monotonic(), [], 0),
                                array=np.full(4, f, np.uint8), source=src,
                                arrival=time.monotonic(),
                                release=lambda: self.released.append(f))
        self.driver.on_frame("in", cast(Filed, frame))

    def fss(self, f: int, due: float | None = None) -> None:
        t = f + 1
        now = time.monotonic()
        self.driver.send_point(t)
        self.driver.turn(t, now if due is None else due, now, started=True)

    async def until(self, done: Any, timeout: float = 2.0) -> None:
        end = time.monotonic() + timeout
        while not done() and time.monotonic() < end:
            await asyncio.sleep(0.002)

    def outcomes(self) -> dict[int, str]:
        return {v.frame: v.outcome for v in self.verdicts}


def copy_input(inputs: Inputs, outputs: Outputs) -> None:
    outputs["out"][...] = inputs["in"]


async def test_inline_frame_is_published_and_its_credit_returned() -> None:
    rig = Rig(ErrorMode.DATA_MISSING, copy_input, inline=True)
    dpm = asyncio.create_task(rig.driver.run())
    try:
        for f in range(3):
            rig.arrive(f)
            rig.fss(f)
        await rig.until(lambda: len(rig.verdicts) == 3)
        assert rig.outcomes() == {0: "processed", 1: "processed", 2: "processed"}
        # The outputs ARE what user wrote; pruning after frame f returns f's credit (i_num 1).
        assert rig.port.published == [(0, 0, 0), (1, 0, 1), (2, 0, 2)]
        assert rig.released == [0, 1, 2] and len(rig.port.pool) == 3
        assert rig.driver.jobs == {} and rig.driver.in_use == {}
    finally:
        dpm.cancel()
        rig.executor.shutdown()


async def test_no_free_buffer_is_a_counted_drop_announced_downstream() -> None:
    rig = Rig(ErrorMode.DATA_MISSING, copy_input, free=0)
    dpm = asyncio.create_task(rig.driver.run())
    try:
        rig.arrive(0)
        rig.fss(0)
        await rig.until(lambda: bool(rig.verdicts))
        assert rig.outcomes() == {0: "dropped:no_buffer"}
        assert rig.skips == [(0, "no_buffer")] and rig.port.published == []
    finally:
        dpm.cancel()
        rig.executor.shutdown()


async def test_incomplete_data_aborts_at_the_deadline_and_abandons_the_late_result() -> None:
    # A user call in the worker thread that only ends when cancelled: at the deadline (one
    # frame time after the due time, less 3 ms) the driver sets the flag, publishes the
    # fallback marked INCOMPLETE, and gives the late call's buffer back unsent.
    def stubborn(inputs: Inputs, outputs: Outputs) -> None:
        outputs["out"][...] = 9
        assert outputs.wait_cancelled(5.0)

    rig = Rig(ErrorMode.INCOMPLETE_DATA, stubborn)
    dpm = asyncio.create_task(rig.driver.run())
    try:
        rig.arrive(0)
        start = time.monotonic()
        rig.fss(0, due=start)
        await rig.until(lambda: bool(rig.verdicts) and not rig.driver.jobs)
        took = time.monotonic() - start
        assert rig.outcomes() == {0: "incomplete"}
        # The previous-frame fallback before any result is zeros; 9 is never sent.
        assert rig.port.published == [(0, wire.FLAG_INCOMPLETE, 0)]
        assert len(rig.port.pool) == 3  # the aborted call's buffer came back
        assert took >= P - 0.003 - 0.001  # not before the deadline
    finally:
        dpm.cancel()
        rig.executor.shutdown()
