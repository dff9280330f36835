"""The node service: DRM, DPM, DSM and FSM of one PC (paper 2.2.1), as asyncio coroutines.

One :class:`Node` runs one PC of a connection file. Its loops are children of one
``asyncio.TaskGroup``; the first that fails cancels the others and its exception becomes the
node's :class:`~rpv_async.NodeFailed` reason.

* **FSM** (frame sync): receives FSS t (from the sync PC or its sync predecessors; duplicates
  from several predecessors are dropped), forwards it to its successors at once, then tells
  the DPM. On the sync PC the FSS comes from the :class:`~rpv_async.clock.VsyncClock`.
* **DRM** (receive): frames arrive on the shared-memory channels
  (:mod:`rpv_async.node._channel_links`) and are filed by frame number for the DPM as their
  descriptor is decoded; stale ones are released at once (credit).
* **DPM** (process): at FSS t it is due frame ``t - lag`` (lag from the plan); it runs the two
  sync checks and the node's error mode (:mod:`rpv_async.node._modes`) and runs ``user`` in a
  worker thread so receiving and sending go on meanwhile.
* **DSM** (send): publishes the send buffers ``user`` wrote (they ARE the buffers, no copy) —
  right away, or at the next FSS with ``overlap: true`` (sending t-1 while processing t).

Start-up: every node connects to its peers and reports ``ready`` to the sync PC; when all have,
the sync PC broadcasts an ``epoch`` a little in the future and FSS 0 is due then, so frame 0
loses nothing. Completion: after its last due frame a node runs ``post`` and reports ``done``;
when every node has, the sync PC broadcasts ``finish``. A node failure is broadcast as
``abort`` and fails every node with that node's reason — except the loss of a node marked
``optional``, which its peers survive (:mod:`rpv_async.node._peer_loss`: consumers stop
waiting for it, the FSS is re-routed around it, a restarted one rejoins).
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import gc
import logging
import os
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from rpv_async import wire
from rpv_async._exceptions import NodeFailed, RpvError, TaskError
from rpv_async.clock import Clock, MonotonicClock, VsyncClock, monotonic_clock
from rpv_async.config import Connection, ErrorMode, Plan, build_plan
from rpv_async.node._channel_links import ChannelLinks
from rpv_async.node._context import TaskContext, task_args
from rpv_async.node._linktypes import ReceivedFrame
from rpv_async.node._liveness import PEER_STALLED, Liveness
from rpv_async.node._options import RuntimeOptions
from rpv_async.node._peer_loss import PeerLoss
from rpv_async.node._task import (
    AsyncInputs,
    AsyncValue,
    TaskDef,
    check_args,
    decode_value,
    encode_value,
    resolve_task,
)
from rpv_async.node._verdict import CpuMeter, NodeCounters, Verdict, percentiles

__all__ = ["Node", "NodeResult"]

log = logging.getLogger(__name__)

@dataclass
class NodeResult:
    """How a node ended. ``summary`` is :meth:`NodeCounters.summary` plus ``post`` output."""

    pc: int
    keyword: str
    ok: bool
    reason: str | None = None
    summary: dict[str, Any] = field(default_factory=dict)
    cluster: dict[int, dict[str, Any]] = field(default_factory=dict)


class Node:
    """One PC of a cluster. ``await node.run()`` returns a :class:`NodeResult` or raises
    :class:`~rpv_async.NodeFailed`.

    Args:
        conn: the validated connection; ``pc``: which node this is.
        task: the task to run (default: resolved from the node's keyword).
        secret: the cluster secret (bytes). ``run_dir``: where Unix sockets live.
        frames: override of ``cluster.frames`` (0 = until :meth:`stop`).
        clock: time source for the sync PC's vertical-sync clock.
        on_verdict: called with every :class:`Verdict` (``--trace``).
        on_progress: called about twice a second with :meth:`snapshot`.
        options: the process's :class:`RuntimeOptions` (``rpv-node`` builds them).
    """

    START_MARGIN_S = 0.15
    #: Sync PC: seconds before each FSS deadline that the clock stops sleeping and spins on
    #: the loop (bounded to 3 % of a period; see ``_clock_loop``).
    EMIT_SPIN_S = 0.001

    def __init__(self, conn: Connection, pc: int, *, secret: bytes, run_dir: str | None,
                 task: TaskDef | None = None, frames: int | None = None,
                 clock: Clock = monotonic_clock, plan: Plan | None = None,
                 mode: ErrorMode | None = None,
                 on_verdict: Callable[[Verdict], None] | None = None,
                 on_progress: Callable[[dict[str, Any]], None] | None = None,
                 options: RuntimeOptions | None = None) -> None:
        self.conn = conn
        self.options = options or RuntimeOptions()
        self.pc = pc
        # The plan decides every link's transport; without a run directory there are no
        # Unix sockets, so it plans TCP for every link.
        self.plan = plan or build_plan(conn, local_sockets=run_dir is not None)
        self._residues: dict[int, tuple[tuple[tuple[int, int | None], ...], ...]] = {}
        self.me = self.plan.node(pc)
        self.spec = conn.node(pc)
        self.mode = mode or self.me.error_mode
        # Losses of optional peers (killed camera nodes): degrade instead of failing.
        self.peer_loss = PeerLoss(self)
        self.join_frame = 0  # first due frame; later for a restarted node that rejoins
        self.task = self.peer_loss.wrap(task or resolve_task(self.spec.keyword))
        self.frames = conn.cluster.frames if frames is None else frames
        self.rate = conn.cluster.frame_rate
        self.period = 1.0 / self.rate
        self.clock = clock
        self.on_verdict = on_verdict
        self.on_progress = on_progress
        self.counters = NodeCounters(pc)
        self.links = ChannelLinks(
            conn, self.plan, pc, secret, run_dir, on_message=self._on_message,
            on_frame=self._on_frame, on_lost=self._on_lost, on_fss=self._on_fss)
        # DRM state: input name -> frame number -> received frames (one per source).
        self.store: dict[str, dict[int, list[ReceivedFrame]]] = {n: {} for n in self.spec.inputs}
        self.skipped: dict[str, dict[int, str]] = {n: {} for n in self.spec.inputs}
        self.arrived = asyncio.Event()
        self.async_values: dict[str, deque[AsyncValue]] = {
            n: deque(maxlen=a.num) for n, a in self.spec.async_inputs.items()}
        # FSM -> DPM
        self.fss_queue: asyncio.Queue[tuple[int, float, float]] = asyncio.Queue()
        self.last_fss = -1
        self.last_fss_at: float | None = None  # when FSS ``last_fss`` arrived (monotonic s)
        # control state
        self._ready: set[int] = set()
        self._done: dict[int, dict[str, Any]] = {}
        self._all_ready = asyncio.Event()
        self._epoch: asyncio.Future[float] | None = None
        self._finish: asyncio.Future[None] | None = None
        self._fatal: asyncio.Future[None] | None = None
        self._finished_frames = False
        self._stopping = False
        self.executor = concurrent.futures.ThreadPoolExecutor(
            max_workers=1, thread_name_prefix=f"rpv-user-{pc}")
        self.state: Any = None
        self.inline = False  # decided at start-up (see _inline)
        self.cpu = CpuMeter()  # CPU seconds from the epoch to the last verdict
        self.post_result: dict[str, Any] | None = None
        self.vsync: VsyncClock | None = None
        self.due_frames = self._count_due()
        self._processes = not (self.me.is_sync and self.task.user is None
                               and not self.spec.outputs)
        self._fps_mark = (time.monotonic(), 0)
        self.stale = 0
        self.async_delays: list[float] = []
        self.fss_late: list[float] = []  # per FSS tick seen: arrival (emission) minus due, s
        # Estimated (sync PC's clock - ours) and the round trip it was measured over, s.
        self.clock_offset: float | None = 0.0 if self.me.is_sync else None
        self.clock_rtt: float | None = None
        self.epoch: float | None = None
        self._stop_requested = asyncio.Event()
        self.finished_at: float | None = None
        from rpv_async.node._modes import make_processor  # the DPM policies

        self.dpm = make_processor(self)
        # Frozen peers (no FSS, data or heartbeat for N frame times): _liveness.
        self.liveness = Liveness(self)
        self._judged: set[int] = set()  # frames with a verdict (recent ones; see verdict)
        self._stall_since: float | None = None

    # -- plan helpers -------------------------------------------------------------------
    @property
    def max_lag(self) -> int:
        return max(n.lag + int(n.overlap) for n in self.plan.nodes.values())

    def is_due(self, frame: int) -> bool:
        """Whether this node processes ``frame``: every sync input has a source that sends
        it (a round-robin worker gets every k-th frame; its merger gets them all)."""
        if frame < self.join_frame or (self.frames and frame >= self.frames):
            return False
        if self.me.is_sync and self.task.user is None and not self.spec.outputs:
            return False  # a pure sync PC emits the FSS and is due no frames
        return self.produces(self.pc, frame)

    def produces(self, pc: int, frame: int) -> bool:
        """Whether node ``pc`` is due ``frame`` (judged from the plan's edge residues)."""
        rules = self._residues.get(pc)
        if rules is None:
            rules = self._residues[pc] = self._residue_rules(pc)
        # Every input needs one edge that carries the frame (an empty input list: due).
        return all(any(m <= 1 or r is None or frame % m == r for m, r in edges)
                   for edges in rules)

    def _residue_rules(self, pc: int) -> tuple[tuple[tuple[int, int | None], ...], ...]:
        """Per sync input of ``pc``, its edges' ``(modulus, residue)``. The plan is fixed for
        the node's life and ``produces`` runs several times per frame, so the plan's edges are
        walked once (measured 1.15 -> 0.84 us per call; small, but on every frame)."""
        by_input: dict[str, list[tuple[int, int | None]]] = {}
        for edge in self.plan.edges_into(pc, is_async=False):
            by_input.setdefault(edge.input, []).append((edge.modulus, edge.residue))
        return tuple(tuple(v) for v in by_input.values())

    def _count_due(self) -> int:
        if self.me.is_sync and self.task.user is None and not self.spec.outputs:
            return 0
        if not self.frames:
            return 0
        return sum(1 for f in range(self.frames) if self.is_due(f))

    def source_expected(self, pc: int, frame: int) -> bool:
        """Whether producer ``pc`` will ever send ``frame`` (it may be a round-robin worker)."""
        return self.produces(pc, frame)

    # -- FSM ----------------------------------------------------------------------------
    def _fss(self, t: int, due: float) -> None:
        if t <= self.last_fss:
            return  # the same FSS from another predecessor
        if 0 <= self.last_fss < t - 1 and self.peer_loss.current:
            # Ticks lost while the FSS was re-routed around lost forwarders: judge their
            # frames too (each due frame needs its verdict, or the run never completes).
            log.warning("fss.gap pc=%d ticks=%d..%d", self.pc, self.last_fss + 1, t - 1)
            for g in range(self.last_fss + 1, t):
                self._fss(g, due - (t - g) * self.period)
        self.last_fss = t
        now = time.monotonic()
        for pc in self.me.fss_to:
            self.links.send_fss(pc, t, due)
        for pc in self.peer_loss.extra_fss_to:  # sync PC: nodes whose forwarders are lost
            self.links.send_fss(pc, t, due)
        if self.me.fss_to:
            # Unix-socket sends wake the reader with the "sync" hint: the kernel may queue
            # it on our CPU, behind the work of this tick that we are about to do. Yielding
            # once lets a successor queued here forward the FSS first; ~1 us when nothing
            # else is runnable (measured: docs/runtime.md, "FSS hops").
            os.sched_yield()
        self.peer_loss.on_fss(t)
        self.last_fss_at = now
        self.fss_late.append(now - due)
        self.dpm.on_fss(t, due, now)
        if not self._processes:  # a pure sync PC is due no frame: no DPM wake-up per FSS
            return
        if (self.dpm.ticks_on_fss and self.fss_queue.empty() and self._epoch is not None
                and self._epoch.done()):
            # (Not before the epoch: a restarted node learns its join frame from it. FSS
            # queued before then are the DPM loop's, in order, before any ticked here.)
            try:  # this runs in a link callback, which would only log the exception
                self.dpm.tick(t, due, now)
            except Exception as exc:
                self._fail(_reason(exc))
            return
        self.fss_queue.put_nowait((t, due, now))

    async def _clock_loop(self) -> None:
        """Sync PC only: emit FSS 0.. on the vertical-sync clock from the epoch."""
        assert self._epoch is not None
        epoch = await self._epoch
        clock = self.clock
        spin = min(self.EMIT_SPIN_S, 0.03 * self.period)
        if clock is monotonic_clock and clock.spin_s < spin:
            # Be awake and on a CPU before each deadline: on a loaded machine the wake-up of
            # the timer thread and the loop is the p99 of emission lateness. Spin at most 3 %
            # of a frame period (30 fps: the default 1 ms; high rates keep the shared 0.2 ms).
            clock = MonotonicClock(spin_s=spin)
        self.vsync = VsyncClock(self.rate, epoch, clock)
        count = None if not self.frames else self.frames + self.max_lag
        async for t, due in self.vsync.ticks(0, count):
            self._fss(t, due)
        log.info("fss.ended pc=%d ticks=%s", self.pc, count)

    # -- DRM ----------------------------------------------------------------------------
    def _on_frame(self, input_name: str, frame: ReceivedFrame) -> None:
        if self.dpm.is_stale(input_name, frame.meta.frame):
            # A frame that arrived after its verdict: counted, never a second verdict.
            self.stale += 1
            frame.release()
            return
        self.store[input_name].setdefault(frame.meta.frame, []).append(frame)
        if self.dpm.waits_for_arrivals():  # else no task wakes for nothing, every frame
            self.arrived.set()

    def release_below(self, input_name: str, frame: int, in_use: dict[int, ReceivedFrame],
                      deferred: dict[int, ReceivedFrame]) -> None:
        """Release every stored frame of ``input_name`` older than ``frame``; frames a
        running ``user`` call still reads (``in_use``) move to ``deferred`` instead."""
        frames = self.store[input_name]
        for f in [f for f in frames if f < frame]:
            for rf in frames.pop(f):
                if id(rf) in in_use:
                    deferred[id(rf)] = rf
                else:
                    rf.release()
        skipped = self.skipped[input_name]
        for f in [f for f in skipped if f < frame]:
            del skipped[f]

    # -- control messages ---------------------------------------------------------------
    def _on_fss(self, pc: int, t: int, due: float) -> None:
        """FSS ``t`` from PC ``pc``, called as it is decoded (forwarded before anything else
        of the tick happens)."""
        if pc in self.me.fss_from or self.peer_loss.accepts_fss_from(pc):
            self._fss(t, due)

    def _on_message(self, pc: int, ev: wire.AsyncMessage | wire.Control) -> None:
        if isinstance(ev, wire.AsyncMessage):
            value = AsyncValue(decode_value(ev.value), ev.ts, pc)
            self.async_delays.append(time.monotonic() - ev.ts)
            for name, aspec in self.spec.async_inputs.items():
                if any(s.pc == pc and s.output == ev.name for s in aspec.sources):
                    self.async_values[name].appendleft(value)
            return
        kind, data = ev.kind, ev.data
        if kind == "ready":
            self._ready.add(pc)
            if "t0" in data:  # NTP-style: answer with our clock at receipt
                self.links.send_control(pc, "clock", {"t0": data["t0"], "t1": time.monotonic()})
            self._check_ready()
            self.peer_loss.sync_rejoin(pc)  # a lost node that restarted: it joins now
        elif kind == "clock":
            # offset = sync clock - ours, assuming a symmetric path (NTP's estimate).
            t2 = time.monotonic()
            t0, t1 = float(data["t0"]), float(data["t1"])
            self.clock_offset = t1 - (t0 + t2) / 2
            self.clock_rtt = t2 - t0
        elif kind == "epoch":
            if self._epoch is not None and not self._epoch.done():
                if "join_fss" in data:  # we restarted: due from the join FSS's frame on
                    self.join_frame = max(0, int(data["join_fss"]) - self.me.lag)
                    self.due_frames = self._count_due()
                    log.warning("node.rejoining pc=%d frame=%d", self.pc, self.join_frame)
                self._epoch.set_result(float(data["epoch"]))
        elif kind == "rejoined":
            self.peer_loss.on_rejoined(int(data["pc"]), int(data["frame"]))
        elif kind == "skip":
            for name, ispec in self.spec.inputs.items():
                if any(s.pc == pc and s.output == data["output"] for s in ispec.sources):
                    self.skipped[name][int(data["frame"])] = str(data.get("reason", "upstream"))
                    self.arrived.set()
        elif kind == "done":
            self._done[pc] = data
            self._check_done()
        elif kind == "finish":
            if self._finish is not None and not self._finish.done():
                self._finish.set_result(None)
        elif kind == "failed":
            reason = f"node {data.get('pc', pc)} failed: {data.get('reason')}"
            if self.me.is_sync and self.peer_loss.on_lost(int(data.get("pc", pc)), reason):
                self._check_done()  # an optional node: the others carry on
                return
            if self.me.is_sync:
                for other in self.conn.nodes:
                    if other not in (self.pc, pc):
                        self.links.send_control(other, "abort", data)
            self._fail(reason)
        elif kind == "abort":
            self._fail(f"node {data.get('pc')} failed: {data.get('reason')}")
        elif kind in ("stalled", "resumed") and self.me.is_sync:
            self.liveness.report(int(data["pc"]), kind, str(data.get("reason", "")))

    def fail_stalled(self, reason: str, *, since: float) -> None:
        """A required peer stalled (``_liveness``): frames due since ``since`` (monotonic s)
        are judged ``peer_stalled`` when the node fails, and the node fails."""
        self._stall_since = since
        self._fail(reason)

    def judge_rest(self) -> None:
        """The node is failing: every due frame still without a verdict gets one —
        ``dropped:peer_stalled`` if it fell due while a required peer was stalled,
        ``dropped:cancelled`` otherwise (the run stopped before its turn)."""
        if self.epoch is None:
            return
        now = time.monotonic()
        lag, period = self.me.lag, self.period
        last = self.frames if self.frames else max(0, int((now - self.epoch) / period) - lag + 1)
        first = max(self.join_frame, min(self._judged, default=0))
        judged = self._judged
        for f in range(first, last):
            if f in judged or not self.is_due(f):
                continue
            due_at = self.epoch + (f + lag) * period
            stalled = self._stall_since is not None and self._stall_since <= due_at <= now
            self.verdict(Verdict(self.pc, f, f"dropped:{PEER_STALLED if stalled else 'cancelled'}"))

    def _fail(self, reason: str) -> None:
        if self._fatal is not None and not self._fatal.done():
            self._fatal.set_exception(NodeFailed(reason, node=self.pc))

    def _on_lost(self, pc: int, why: str) -> None:
        if self._stopping or (self._finish is not None and self._finish.done()):
            return
        if self._finished_frames and pc != self.conn.cluster.sync and not self.me.is_sync:
            return  # a peer that finished before us; the sync PC decides the outcome
        if self.peer_loss.on_lost(pc, why):
            self._check_done()  # an optional peer: degrade, and do not wait for its done
            return
        if self._finished_frames and pc != self.conn.cluster.sync:
            return
        self._fail(why)

    def _check_ready(self) -> None:
        if self.me.is_sync and self._ready >= set(self.conn.nodes):
            self._all_ready.set()

    def _check_done(self) -> None:
        expected = set(self.conn.nodes) - self.peer_loss.gone_now()
        if self.me.is_sync and set(self._done) >= expected:
            for pc in self.conn.nodes:
                if pc != self.pc:
                    self.links.send_control(pc, "finish", {})
            if self._finish is not None and not self._finish.done():
                self._finish.set_result(None)

    def _report_to_sync(self, kind: str, data: dict[str, Any]) -> None:
        if self.me.is_sync:
            self._on_message(self.pc, wire.Control(kind, data))
        else:
            self.links.send_control(self.conn.cluster.sync, kind, data)

    # -- async data ---------------------------------------------------------------------
    def send_async(self, name: str, value: Any) -> None:
        """Thread-safe: queue ``value`` on async output ``name`` (never blocks)."""
        out = self.spec.outputs.get(name)
        if out is None or not out.is_async:
            raise KeyError(f"node {self.pc} has no async output {name!r}")
        ts = time.monotonic()
        payload = encode_value(value)
        self.loop.call_soon_threadsafe(self._send_async_now, name, payload, ts)

    def _send_async_now(self, name: str, payload: Any, ts: float) -> None:
        for c in self.me.outputs[name].consumers:
            self.links.send_async(c.pc, name, payload, ts)

    def async_snapshot(self) -> AsyncInputs:
        values: dict[str, Any] = {}
        for name, aspec in self.spec.async_inputs.items():
            q = self.async_values[name]
            values[name] = (q[0] if q else None) if aspec.num == 1 else tuple(q)
        return AsyncInputs(values)

    # -- verdicts and progress ----------------------------------------------------------
    def verdict(self, v: Verdict) -> None:
        if self.liveness.stall_frames:
            v.outcome = self.liveness.outcome(v.frame, v.outcome)
        judged = self._judged
        judged.add(v.frame)
        if len(judged) > 4096:  # only the frames near the DPM's can still lack a verdict
            floor = v.frame - 2048
            self._judged = {f for f in judged if f >= floor}
        self.counters.add(v)
        if v.outcome.startswith("dropped:"):
            log.debug("frame.dropped pc=%d frame=%d reason=%s", self.pc, v.frame,
                      v.outcome.split(":", 1)[1])
        if self.on_verdict is not None:
            self.on_verdict(v)
        if self.frames and self.counters.due >= self.due_frames:
            self._finished_frames = True
            self.all_verdicts.set()

    def skip_downstream(self, frame: int, reason: str) -> None:
        """Tell consumers that ``frame`` will never come from us (they stop waiting)."""
        for name, oplan in self.me.outputs.items():
            if oplan.is_async:
                continue
            for c in oplan.consumers:
                if c.gets(frame):
                    self.links.send_control(c.pc, "skip", {"output": name, "frame": frame,
                                                           "reason": reason})

    def snapshot(self) -> dict[str, Any]:
        now = time.monotonic()
        t0, n0 = self._fps_mark
        n = self.counters.processed + self.counters.incomplete
        fps = (n - n0) / (now - t0) if now > t0 else 0.0
        self._fps_mark = (now, n)
        recent = self.counters.latencies[-60:]
        snap = {"pc": self.pc, "keyword": self.spec.keyword, "due": self.counters.due,
                "processed": self.counters.processed, "incomplete": self.counters.incomplete,
                "dropped": self.counters.dropped(), "fps": round(fps, 2),
                "latency_ms": percentiles(recent)["p50"], "last_fss": self.last_fss}
        if self.vsync is not None:
            snap["fss_late_ms"] = percentiles(self.vsync.lateness[-200:])["p99"]
        return snap

    def summary(self) -> dict[str, Any]:
        s: dict[str, Any] = {"pc": self.pc, "keyword": self.spec.keyword,
                             "error_mode": str(self.mode), "lag": self.me.lag,
                             **self.counters.summary(), "stale_frames": self.stale,
                             "links": self.links.statistics(),
                             "options": self.options.summary()}
        if self.me.is_sync and self.epoch is not None and self.finished_at is not None:
            s["run_s"] = round(self.finished_at - self.epoch, 4)
        if self.vsync is not None:
            s["fss_ticks"] = len(self.vsync.lateness)
            s["fss_lateness_ms"] = percentiles(self.vsync.lateness)
        if self.clock_offset is not None:
            s["clock_offset_ms"] = round(self.clock_offset * 1000, 4)
            if self.clock_rtt is not None:
                s["clock_rtt_ms"] = round(self.clock_rtt * 1000, 4)
        if self.fss_late:
            s["fss_received"] = len(self.fss_late)
            s["fss_arrival_late_ms"] = percentiles(self.fss_late)
        if self.async_delays:
            s["async_received"] = len(self.async_delays)
            s["async_delay_ms"] = percentiles(self.async_delays)
        if self.post_result:
            s["post"] = self.post_result
        cpu = self.cpu.summary(max(self.counters.due, len(self.fss_late), 1))
        if cpu is not None:
            s["cpu"] = {**cpu, "inline_user": self.inline}
        loss = self.peer_loss.summary()
        if loss is not None:
            s["peer_loss"] = loss
        stalls = self.liveness.summary()
        if stalls is not None:
            s["liveness"] = stalls
        return s

    def statistics(self) -> dict[str, Any]:
        """Counters by reason, queue depths and link statistics (see :meth:`summary`)."""
        return {**self.summary(), "fss_queue": self.fss_queue.qsize()}

    PROGRESS_S = 0.5  # seconds between progress snapshots

    async def _progress_loop(self) -> None:
        while True:
            await asyncio.sleep(self.PROGRESS_S)
            if self.on_progress is not None:
                await asyncio.sleep(self._quiet_delay())
                self.on_progress(self.snapshot())

    def _quiet_delay(self) -> float:
        """Seconds until the middle of a frame period, measured from the latest FSS this
        node saw (the time furthest from any FSS), so a progress snapshot — and the launcher
        process it wakes to read it — does not compete with the FSS chain or with the frame
        work that starts at an FSS. 0 when the period is too short to have a quiet middle
        (asyncio timers are ~1 ms coarse), so long (below 10 fps) that a collision is
        unlikely and the wait would slow the reports, or before the first FSS."""
        period = self.period
        seen = self.last_fss_at
        if seen is None or not 0.008 <= period <= 0.1:
            return 0.0
        delay = (0.5 * period - (time.monotonic() - seen)) % period
        if delay < 0.001:  # at (or just past) the middle already: take the next one
            delay += period
        return min(delay, period)

    # -- running ------------------------------------------------------------------------
    async def run_in_worker(self, fn: Callable[..., Any], *args: Any) -> Any:
        return await self.loop.run_in_executor(self.executor, fn, *args)

    def stop(self) -> None:
        """Ask the node to stop (Ctrl-C).

        With ``frames: 0`` (run until stopped) the first stop is the normal end: the DPM
        stops, ``post`` runs, the node reports done and the run ends when every node has.
        With a frame count, or on a second stop, the node ends with
        ``NodeFailed("interrupted")``.
        """
        if not self.frames and not self._stop_requested.is_set():
            self._stop_requested.set()
            self._finished_frames = True  # peers stopping before us are not failures
            return
        self._fail("interrupted")

    async def run(self) -> NodeResult:
        self.loop = asyncio.get_running_loop()
        self._epoch = self.loop.create_future()
        self._finish = self.loop.create_future()
        self._fatal = self.loop.create_future()
        self.all_verdicts = asyncio.Event()
        tg_clock: list[asyncio.Task[None]] = []
        if self.due_frames == 0 and self.frames:
            self._finished_frames = True
            self.all_verdicts.set()
        log.info("node.starting pc=%d keyword=%s mode=%s lag=%d", self.pc, self.spec.keyword,
                 self.mode, self.me.lag)
        try:
            async with asyncio.TaskGroup() as tg:
                watcher = tg.create_task(self._watch_fatal(), name="fatal")
                await self._race(self.links.start())
                drm = tg.create_task(self.links.run_drm(), name="DRM")
                args = task_args(self.spec.args, TaskContext.of_node(
                    self.conn, self.pc, lag=self.me.lag, frames=self.frames,
                    drop_counts=self.counters.dropped))
                args = check_args(self.task, args, pc=self.pc)
                self.inline = self._inline(args)
                if self.task.pre is not None:
                    self.state = await self._race(self.run_in_worker(self._call, "pre",
                                                                    self.task.pre, args))
                else:
                    self.state = args
                await self._race(self.run_in_worker(self._warm_up))
                # Everything allocated so far (modules, config, buffers) lives for the whole
                # run: move it out of the collector's sight so a full collection during the
                # run scans only new objects (a full scan of ~10^5 objects stalls ~5 ms).
                gc.collect()
                gc.freeze()
                self._report_to_sync("ready", {"pc": self.pc, "t0": time.monotonic()})
                if self.me.is_sync:
                    await self._race(self._all_ready.wait())
                    epoch = time.monotonic() + max(self.START_MARGIN_S, 3 * self.period)
                    for pc in self.conn.nodes:
                        if pc != self.pc:
                            self.links.send_control(pc, "epoch", {"epoch": epoch})
                    self._epoch.set_result(epoch)
                    self.epoch = epoch
                    self.liveness.start(epoch)
                    self.cpu.start()
                    tg_clock.append(tg.create_task(self._clock_loop(), name="FSM-clock"))
                else:
                    self.epoch = await self._race(self._epoch)
                    self.liveness.start(self.epoch)
                    self.cpu.start()
                    if self.frames and self.counters.due >= self.due_frames:
                        self._finished_frames = True  # rejoined after our last frame
                        self.all_verdicts.set()
                progress = tg.create_task(self._progress_loop(), name="progress")
                dpm = tg.create_task(self.dpm.run(), name="DPM")
                if self.frames:
                    await self._race(self.all_verdicts.wait())
                    await self._race(self.dpm.drain())
                    dpm.cancel()
                else:
                    await self._race(self._stop_requested.wait())
                    dpm.cancel()
                    for child in tg_clock:
                        child.cancel()
                if self.due_frames:
                    self.cpu.stop()
                if self.task.post is not None:
                    self.post_result = await self._race(self.run_in_worker(
                        self._call, "post", self.task.post, self.state))
                self._report_to_sync("done", self.summary())
                await self._race(self._finish)
                self.finished_at = time.monotonic()
                if not self.due_frames:  # the sync PC: its work ends with the cluster's
                    self.cpu.stop()
                self._stopping = True
                for child in (progress, watcher, drm):
                    child.cancel()
        except BaseExceptionGroup as group:
            exc = _first_cause(group)
            reason = _reason(exc)
            self._stopping = True
            self.liveness.stop()
            with contextlib.suppress(Exception):
                self.judge_rest()
            with contextlib.suppress(Exception):
                self._report_to_sync("failed", {"pc": self.pc, "reason": reason})
                await asyncio.sleep(0.05)  # let the report leave before the links close
            raise NodeFailed(reason, node=self.pc) from exc
        finally:
            self._stopping = True
            self.liveness.stop()
            await self.links.close()
            self.executor.shutdown(wait=False, cancel_futures=True)
        cluster = {int(pc): d for pc, d in self._done.items()} if self.me.is_sync else {}
        if self.on_progress is not None:
            self.on_progress(self.snapshot())
        return NodeResult(self.pc, self.spec.keyword, True, None, self.summary(), cluster)

    async def _watch_fatal(self) -> None:
        assert self._fatal is not None
        await self._fatal

    async def _race(self, aw: Any) -> Any:
        """Await ``aw`` but raise at once if the node is failing meanwhile."""
        assert self._fatal is not None
        task = asyncio.ensure_future(aw)
        done, _ = await asyncio.wait({task, self._fatal}, return_when=asyncio.FIRST_COMPLETED)
        if task in done:
            return task.result()
        task.cancel()
        with contextlib.suppress(BaseException):
            await task
        self._fatal.result()  # raises NodeFailed
        raise AssertionError("unreachable")

    def _inline(self, args: dict[str, Any]) -> bool:
        """Whether ``user`` runs on the loop thread (:attr:`TaskDef.inline`)."""
        if self.task.user is None:
            return False
        inline = self.task.inline
        return bool(inline(args)) if callable(inline) else bool(inline)

    def _warm_up(self) -> None:
        """Before the epoch: start the worker thread and fault in every send buffer's pages,
        so frame 0 does not pay for them."""
        for port in self.links.outputs.values():
            port.warm()

    def _call(self, phase: str, fn: Callable[..., Any], *args: Any, frame: int | None = None
              ) -> Any:
        try:
            return fn(*args)
        except Exception as exc:
            raise TaskError(f"{type(exc).__name__}: {exc}", node=self.pc, phase=phase,
                            frame=frame) from exc


def _first_cause(group: BaseExceptionGroup[Any]) -> BaseException:
    for exc in group.exceptions:
        if isinstance(exc, BaseExceptionGroup):
            return _first_cause(exc)
        if not isinstance(exc, asyncio.CancelledError):
            return exc
    return group.exceptions[0]


def _reason(exc: BaseException) -> str:
    if isinstance(exc, NodeFailed):
        return exc.reason
    if isinstance(exc, RpvError):
        return str(exc)
    return f"{type(exc).__name__}: {exc}"
