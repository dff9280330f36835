"""The frame policy on its own (issue 16): event sequences in, actions and verdicts out.

No sockets, no threads, no real clock: :class:`Harness` is a stand-in driver that carries
out the policy's actions at once (a publish is sent when asked, a drop or a fallback is a
verdict) on a fake clock, and delivers the events each table row lists. The rows are the
paper's timing cases: Fig. 7 (processing and sending, with and without overlap), Fig. 8
(a: late transfer, b: late processing) and Fig. 9 (what each error mode does about them),
plus the rules this runtime adds (the overload hold, catch-up bursts, frame windows,
temporal-parallel residues, peer loss).

The node under test is PC 2 of a 4-PC pipeline (sync 0 → camera 1 → 2 → sink 3) at 8 fps,
so every time in the tables is exact in binary floating point. Its lag is 1: frame f is due
at FSS f + 1, i.e. at time f + 1 (times are in frame times, 1 = 125 ms).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rpv_async.channel import FrameMeta
from rpv_async.config import ErrorMode, build_plan, load_connection, loads_connection
from rpv_async.config._models import OutputRef
from rpv_async.node import Node
from rpv_async.node import _actions as act
from rpv_async.node._actions import Action, describe
from rpv_async.node._book import DueFrames, FrameBook
from rpv_async.node._liveness import PEER_STALLED
from rpv_async.node._policy import FramePolicy, PolicySettings, make_policy

DATA = Path(__file__).parent / "data" / "node"
RATE = 8
P = 1 / RATE  # 0.125 s, exact

PIPELINE = """
cluster: {{name: policy, frame_rate: 8, sync: 0}}
nodes:
  0: {{keyword: rpv.sync}}
  1: {{keyword: rpv.source, outputs: {{out: {{shape: [4], dtype: uint8}}}}}}
  2:
    keyword: rpv.burn
    inputs: {{in: {{from: 1.out, frames: {frames}}}}}
    outputs: {{out: {{shape: [4], dtype: uint8}}}}
    overlap: {overlap}
    on_full: {on_full}
  3: {{keyword: rpv.sink, inputs: {{in: {{from: 2.out}}}}}}
"""


@dataclass
class Frame:
    """A received frame as the book files it (``_book.Filed``): no channel behind it."""

    meta: FrameMeta
    array: np.ndarray[Any, Any]
    source: OutputRef
    arrival: float
    on_release: Callable[[], None]

    def release(self) -> None:
        self.on_release()


class Harness:
    """A fake driver for one policy: times in frame times, verdicts by frame."""

    def __init__(self, policy: FramePolicy, book: FrameBook, lag: int, *, buffers: int = 8
                 ) -> None:
        self.policy = policy
        self.book = book
        self.lag = lag
        self.buffers = buffers  # free send buffers
        self.now = 0.0
        self.verdicts: dict[int, str] = {}
        self.sent_at: dict[int, float] = {}
        self.trace: list[tuple[Any, ...]] = []
        self.actions: list[Action] = []
        self.timer: tuple[int, float] | None = None
        self.released: list[int] = []
        self.running: set[int] = set()

    # -- the driver's side --------------------------------------------------------------
    def deliver(self, actions: list[Action]) -> None:
        todo = list(actions)
        while todo:
            a = todo.pop(0)
            self.actions.append(a)
            self.trace += describe([a])
            todo += self.carry_out(a)

    def judge(self, frame: int, outcome: str) -> None:
        assert frame not in self.verdicts, f"two verdicts for frame {frame}"
        self.verdicts[frame] = outcome

    def carry_out(self, a: Action) -> list[Action]:
        if isinstance(a, act.Start):
            if self.buffers == 0:
                return self.policy.on_no_buffer(a, self.now * P)
            self.buffers -= 1
            self.running.add(a.frame)
        elif isinstance(a, act.Drop | act.Discard):
            if isinstance(a, act.Discard):
                self.buffers += 1
            self.judge(a.frame, f"dropped:{a.reason}")
        elif isinstance(a, act.Publish):
            self.buffers += 1  # the consumer releases it at once in this harness
            self.judge(a.frame, "processed")
            self.sent_at[a.frame] = self.now
            return self.policy.on_sent(a.frame, self.now * P)
        elif isinstance(a, act.SendFallback):
            self.judge(a.frame, "incomplete")
            self.sent_at[a.frame] = self.now
        elif isinstance(a, act.Prune):
            for name, k in self.policy.windows.items():
                self.book.release_below(name, a.frame - k + 2, {}, {})
        elif isinstance(a, act.WakeAt):
            self.timer = (a.frame, a.at / P)
        elif isinstance(a, act.Abandon):
            self.buffers += 1
        return []

    def advance(self, to: float) -> None:
        assert to >= self.now, f"events out of order: {to} after {self.now}"
        while self.timer is not None and self.timer[1] <= to:
            frame, at = self.timer
            self.timer = None
            self.now = max(self.now, at)
            self.deliver(self.policy.on_deadline(frame, self.now * P))
        self.now = to

    # -- events -------------------------------------------------------------------------
    def fss(self, f: int, late: float = 0.0) -> None:
        t = f + self.lag
        self.advance(t + late)
        self.deliver(self.policy.on_send_point(t))
        self.deliver(self.policy.on_fss(t, t * P, (t + late) * P))

    def arrive(self, f: int, at: float, source: OutputRef | None = None,
               input_name: str = "in") -> None:
        self.advance(at)
        src = source or self.book.sources[input_name][0]
        rf = Frame(FrameMeta(f, 0.0, [], 0), np.zeros(4, np.uint8), src, at * P,
                           lambda: self.released.append(f))
        if self.policy.is_stale(input_name, f):
            rf.release()
            return
        self.book.file(input_name, rf)
        if self.policy.waits_for_arrivals():
            self.deliver(self.policy.on_arrival(at * P))

    def done(self, f: int, at: float, skipped: str | None = None) -> None:
        self.advance(at)
        assert f in self.running, f"frame {f} is not running"
        self.running.discard(f)
        self.deliver(self.policy.on_user_done(f, skipped, at * P))

    def run(self, events: list[tuple[Any, ...]]) -> None:
        for kind, *args in events:
            getattr(self, kind)(*args)


def pipeline(mode: ErrorMode, *, overlap: bool = False, frames: int = 1,
             on_full: str = "backpressure", pc: int = 2, inline: bool = False,
             buffers: int = 8, **settings: Any) -> Harness:
    text = PIPELINE.format(frames=frames, overlap=str(overlap).lower(), on_full=on_full)
    conn = loads_connection(text, file="policy.yaml")
    return harness(conn, pc, mode, inline=inline, buffers=buffers, **settings)


def harness(conn: Any, pc: int, mode: ErrorMode, *, inline: bool = False, buffers: int = 8,
            **settings: Any) -> Harness:
    plan = build_plan(conn)
    me, spec = plan.node(pc), conn.node(pc)
    due = DueFrames(plan, pc, frames=0, idle=False)
    book = FrameBook(spec, due)
    policy = make_policy(mode, replace(PolicySettings.of(me, spec, 1 / conn.cluster.frame_rate),
                                       **settings), book)
    policy.inline = inline
    return Harness(policy, book, me.lag, buffers=buffers)


DM, CQ, ID = ErrorMode.DATA_MISSING, ErrorMode.COMPLETE_QUEUING, ErrorMode.INCOMPLETE_DATA
OK = "processed"

# (case, mode, options, events, verdicts). Frame f's FSS is at time f + 1.
CASES: list[tuple[str, ErrorMode, dict[str, Any], list[tuple[Any, ...]], dict[int, str]]] = [
    ("fig7a: on time", DM, {},
     [("arrive", 0, 0.5), ("fss", 0), ("done", 0, 1.5), ("arrive", 1, 1.6), ("fss", 1),
      ("done", 1, 2.5)],
     {0: OK, 1: OK}),
    ("fig8a/9a: late transfer drops the frame, the next is processed", DM, {},
     [("fss", 0), ("arrive", 0, 1.2), ("arrive", 1, 1.6), ("fss", 1), ("done", 1, 2.5)],
     {0: "dropped:late_transfer", 1: OK}),
    ("fss exactly a quarter frame late is on time: late transfer", DM, {},
     [("fss", 0, 0.25), ("arrive", 0, 1.3)],
     {0: "dropped:late_transfer"}),
    ("catch-up burst: an FSS over a quarter frame late waits for its data", DM, {},
     [("fss", 0, 0.375), ("arrive", 0, 1.5), ("done", 0, 1.75)],
     {0: OK}),
    ("catch-up burst superseded: the held frame is a late transfer", DM, {},
     [("fss", 0, 0.5), ("arrive", 1, 1.75), ("fss", 1), ("done", 1, 2.5)],
     {0: "dropped:late_transfer", 1: OK}),
    ("fig8b/9a: late processing holds the newest frame behind the worker", DM, {},
     [("arrive", 0, 0.5), ("fss", 0), ("arrive", 1, 1.5), ("fss", 1), ("done", 0, 2.5),
      ("arrive", 2, 2.6), ("fss", 2), ("arrive", 3, 3.5), ("fss", 3), ("done", 1, 4.25),
      ("done", 3, 4.5)],
     {0: OK, 1: OK, 2: "dropped:late_processing", 3: OK}),
    ("overload: a held frame's data missing at its on-time FSS is a late transfer", DM, {},
     [("arrive", 0, 0.5), ("fss", 0), ("fss", 1), ("done", 0, 2.5)],
     {0: OK, 1: "dropped:late_transfer"}),
    ("user skips the frame", DM, {},
     [("arrive", 0, 0.5), ("fss", 0), ("done", 0, 1.5, "injected_drop")],
     {0: "dropped:injected_drop"}),
    ("no free send buffer", DM, {"buffers": 0},
     [("arrive", 0, 0.5), ("fss", 0)],
     {0: "dropped:no_buffer"}),
    ("fig9c: late transfer waits, late processing finishes, every frame in order", CQ, {},
     [("fss", 0), ("arrive", 0, 1.5), ("arrive", 1, 1.75), ("fss", 1), ("fss", 2),
      ("done", 0, 3.5), ("arrive", 2, 3.6), ("done", 1, 3.75), ("done", 2, 4.0)],
     {0: OK, 1: OK, 2: OK}),
    ("fig9b: late transfer waits up to the deadline", ID, {},
     [("fss", 0), ("arrive", 0, 1.5), ("done", 0, 1.75)],
     {0: OK}),
    ("fig9b: data never comes: the fallback at the deadline", ID, {},
     [("fss", 0), ("arrive", 1, 1.9), ("fss", 1), ("done", 1, 2.75)],
     {0: "incomplete", 1: OK}),
    ("fig9b: late processing is aborted at the deadline", ID, {},
     [("arrive", 0, 0.5), ("fss", 0), ("arrive", 1, 1.5), ("fss", 1), ("done", 0, 2.5),
      ("done", 1, 2.75)],
     {0: "incomplete", 1: OK}),
    ("an aborted call that outlasts the next deadline: both fall back", ID, {},
     [("arrive", 0, 0.5), ("fss", 0), ("arrive", 1, 1.5), ("fss", 1), ("arrive", 2, 2.5),
      ("fss", 2), ("done", 0, 3.25), ("done", 2, 3.5)],
     {0: "incomplete", 1: "incomplete", 2: OK}),
]


@pytest.mark.parametrize(("case", "mode", "options", "events", "verdicts"), CASES,
                         ids=[c[0] for c in CASES])
def test_timing_cases(case: str, mode: ErrorMode, options: dict[str, Any],
                      events: list[tuple[Any, ...]], verdicts: dict[int, str]) -> None:
    h = pipeline(mode, **options)
    h.run(events)
    assert h.verdicts == verdicts, h.trace
    assert not h.running or mode is ErrorMode.INCOMPLETE_DATA


def test_late_processing_actions() -> None:
    # The action trace of Fig. 8b under data_missing: frame 1 is held (no action at its
    # FSS), starts the moment frame 0's send is done, and the pruning follows each start.
    h = pipeline(DM)
    h.run([("arrive", 0, 0.5), ("fss", 0), ("arrive", 1, 1.5), ("fss", 1)])
    assert h.trace == [("Start", 0), ("Prune", 0)]
    h.done(0, 2.5)
    assert h.trace[2:] == [("Publish", 0), ("Start", 1), ("Prune", 1)]


def test_source_busy_drops_its_capture() -> None:
    # A source never holds a capture behind a busy worker: consumers expect it by their
    # next FSS. PC 1 (lag 0): frame f's FSS is at time f.
    h = pipeline(DM, pc=1)
    h.run([("fss", 0), ("fss", 1), ("done", 0, 1.5), ("fss", 2), ("done", 2, 2.5)])
    assert h.verdicts == {0: OK, 1: "dropped:late_processing", 2: OK}


def test_inline_task_is_never_busy() -> None:
    # An inline call runs to its end inside the act.Start action: the policy never holds a
    # frame behind it.
    h = pipeline(DM, inline=True)
    h.run([("arrive", 0, 0.5), ("fss", 0)])
    assert h.policy.busy is None  # type: ignore[attr-defined]
    h.run([("arrive", 1, 1.5), ("done", 0, 1.75), ("fss", 1)])
    assert ("Start", 1) in h.trace


@pytest.mark.parametrize("mode", [DM, CQ, ID])
def test_upstream_skip(mode: ErrorMode) -> None:
    # A producer that said it will never send a frame: no mode waits for it.
    h = pipeline(mode)
    h.book.skip("in", 0, "upstream")
    h.fss(0)
    assert h.verdicts == {0: "incomplete" if mode is ID else "dropped:upstream"}


@pytest.mark.parametrize(("overlap", "sent_at"), [(False, {0: 1.5, 1: 2.5}),
                                                  (True, {0: 2.0, 1: 3.0})])
def test_fig7_overlap_sends_at_the_next_fss(overlap: bool, sent_at: dict[int, float]
                                             ) -> None:
    # Fig. 7a: the DSM sends when processing ends; 7b: frame t-1 is sent while t is
    # processed, i.e. at the next FSS (one frame more latency, the DPM free at once).
    h = pipeline(DM, overlap=overlap)
    h.run([("arrive", 0, 0.5), ("fss", 0), ("done", 0, 1.5), ("arrive", 1, 1.6),
           ("fss", 1), ("done", 1, 2.5), ("fss", 2)])
    assert h.sent_at == sent_at
    assert ("Publish", 0) in h.trace


def test_overlap_late_frame_is_sent_at_once() -> None:
    h = pipeline(DM, overlap=True)
    h.run([("arrive", 0, 0.5), ("fss", 0), ("fss", 1), ("done", 0, 2.25)])
    assert h.sent_at == {0: 2.25}


def test_complete_queuing_starts_in_order_and_fails_when_full() -> None:
    h = pipeline(CQ)
    h.run([("arrive", 0, 0.5), ("arrive", 1, 0.6), ("fss", 0), ("fss", 1), ("fss", 2)])
    assert [a for a in h.trace if a[0] == "Start"] == [("Start", 0)]
    assert h.policy.backlog() == 2
    h.done(0, 3.5)
    assert [a for a in h.trace if a[0] == "Start"] == [("Start", 0), ("Start", 1)]
    assert all(a.if_full == act.FULL_WAIT for a in starts(h))  # backpressure: wait for one
    # on_full: error: the start asks the driver to fail when no buffer is free.
    strict = pipeline(CQ, on_full="error")
    strict.arrive(0, 0.5)
    strict.fss(0)
    assert [a.if_full for a in starts(strict)] == [act.FULL_FAIL]


def starts(h: Harness) -> list[act.Start]:
    return [a for a in h.actions if isinstance(a, act.Start)]


def test_incomplete_data_actions_on_abort() -> None:
    # Fig. 9b, late processing: at the deadline the call is cancelled and the fallback
    # (with its partial output) sent; the late result is abandoned, never sent.
    h = pipeline(ID, keep_previous=True)
    h.run([("arrive", 0, 0.5), ("fss", 0), ("arrive", 1, 1.5), ("fss", 1),
           ("done", 0, 2.5), ("done", 1, 2.75)])
    kinds = [a for a in h.trace if a[0] in ("Cancel", "SendFallback", "Abandon", "Start",
                                             "KeepPrevious")]
    assert kinds == [("Start", 0), ("Cancel", 0), ("SendFallback", 0), ("Abandon", 0),
                     ("Start", 1), ("KeepPrevious", 1)]
    deadline = next(a for a in h.trace if a[0] == "WakeAt")
    assert deadline == ("WakeAt", 0)
    assert h.policy.on_deadline(7, 0.0) == []  # a stale wake-up: nothing


def test_frame_window_pruning_and_staleness() -> None:
    # i_num = 3: a call of frame f reads f-2..f, so once f is decided frames below f-1 are
    # released (the next call, f+1, reads f-1..f+1) and a frame older than that that
    # arrives late is stale (released at once, no verdict).
    h = pipeline(DM, frames=3)
    for f in range(5):
        h.arrive(f, f + 0.5)
        h.fss(f)
        h.done(f, f + 1.5)
    assert sorted(h.released) == [0, 1, 2]
    assert sorted(h.book.store["in"]) == [3, 4]
    assert h.policy.is_stale("in", 2) and not h.policy.is_stale("in", 3)
    assert h.verdicts == dict.fromkeys(range(5), OK)


def test_temporal_parallel_residues() -> None:
    # temporal.yaml: frame t goes to worker 2 + (t mod 2); the merger 4 takes each frame
    # from the one worker that has it.
    conn = load_connection(DATA / "temporal.yaml")
    lag2 = build_plan(conn).node(2).lag
    worker = harness(conn, 2, DM)
    worker.deliver(worker.policy.on_fss(1 + lag2, 0.0, 0.0))  # an odd frame: not due
    assert worker.trace == []
    assert [f for f in range(6) if worker.book.due.is_due(f)] == [0, 2, 4]
    merger = harness(conn, 4, DM)
    w3 = merger.book.sources["in"][1]
    assert w3.pc == 3
    merger.arrive(1, 0.5 + merger.lag, source=w3)
    merger.fss(1)
    assert merger.trace[0] == ("Start", 1)


OPTIONAL = """
cluster: {name: loss, frame_rate: 8, sync: 0}
nodes:
  0: {keyword: rpv.sync}
  1: {keyword: rpv.source, optional: true, outputs: {out: {shape: [4], dtype: uint8}}}
  2: {keyword: rpv.source, optional: true, outputs: {out: {shape: [4], dtype: uint8}}}
  3:
    keyword: rpv.sink
    inputs: {in: {from: [1.out, 2.out]}}
    MIN
"""


@pytest.mark.parametrize(("minimum", "skip", "verdict"), [
    (False, "lost", "dropped:upstream"),
    (False, PEER_STALLED, "dropped:peer_stalled"),
    (True, "lost", OK),
])
def test_peer_loss(minimum: bool, skip: str, verdict: str) -> None:
    # PC 1 is lost (or stalled): its frames are marked skipped upstream, so the gather
    # does not wait for them -- it drops the frame, or with min_sources proceeds without.
    text = OPTIONAL.replace("MIN", "min_sources: 1" if minimum else "")
    conn = loads_connection(text, file="loss.yaml")
    node = Node(conn, 3, secret=b"s", run_dir=None)
    try:
        h = Harness(node.dpm.policy, node.book, node.me.lag)
        assert node.peer_loss.on_lost(1, "killed", skip=skip)
        w2 = node.book.sources["in"][1]
        h.arrive(0, h.lag - 0.5, source=w2)
        node.peer_loss.on_fss(h.lag)  # the FSM files the lost parts before the DPM's turn
        h.fss(0)
        if h.running:
            h.done(0, h.lag + 0.5)
        outcome = node.liveness.outcome(0, h.verdicts[0])
        assert outcome == verdict, h.trace
        assert node.peer_loss.gone(1) and not node.peer_loss.gone(2)
    finally:
        node.executor.shutdown()


def test_actions_are_frozen() -> None:
    a = act.Drop(1, "late_transfer", 0.0)
    with pytest.raises(AttributeError):
        a.frame = 2  # type: ignore[misc]
    assert describe([a, act.Prune(1), act.Cancel(1), act.KeepPrevious(1)]) == [
        ("Drop", 1, "late_transfer"), ("Prune", 1), ("Cancel", 1), ("KeepPrevious", 1)]
