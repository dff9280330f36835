"""The DPM's policies: the two sync checks and the three error modes (paper 2.2.4-2.2.5).

At FSS t a node is due frame ``f = t - lag``. Two checks decide what happens:

* *data-transfer sync*: has every sync input's frame ``f`` arrived (matched by frame number
  across the sources of a gathering input)?
* *data-processing sync*: has the previous ``user`` call returned?

=================  =============================  ======================================
mode               late transfer                  late processing
=================  =============================  ======================================
data_missing       drop f (``late_transfer``)     let it finish, then take the newest
                                                  due frame; each frame superseded
                                                  meanwhile is dropped
                                                  (``late_processing``)
incomplete_data    wait, up to the deadline       at the deadline: cancel, send the
                                                  fallback marked INCOMPLETE
complete_queuing   wait                           wait; every frame in order
=================  =============================  ======================================

The deadline of frame f is the due time of the FSS that makes the next frame due,
``due(t) + deadline_frames / rate``, less a small margin so the output is on the wire before
the consumer's next FSS. Every due frame gets exactly one verdict (see ``_verdict``).

The DSM is the ``_dsm`` loop: it publishes finished send buffers in order. Without overlap a
frame's ``user`` call is not finished (for the processing check) until its send is; with
``overlap: true`` the frame is handed to the DSM at the next FSS and the DPM is free at once.
``args.dsm_ms`` simulates a DSM that spends that many milliseconds sending each frame (the
paper's PM library split images into 8 KB packets), for overlap experiments.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from rpv_async import wire
from rpv_async._exceptions import DeadlineError
from rpv_async.config import ErrorMode, Fallback
from rpv_async.node._linktypes import FrameMeta, ReceivedFrame, WriteSlot
from rpv_async.node._task import FrameWindow, Inputs, Outputs
from rpv_async.node._verdict import Verdict

if TYPE_CHECKING:
    from rpv_async.node._service import Node

__all__ = ["make_processor"]


@dataclass
class _Job:
    """One ``user`` call and what it needs to be sent."""

    frame: int
    fss: float
    due: float
    slots: dict[str, WriteSlot]
    inputs: Inputs
    capture_ts: float
    hops: list[tuple[int, float]]
    flags: int
    arrivals: dict[str, float]
    cancel: threading.Event = field(default_factory=threading.Event)
    start: float | None = None
    end: float | None = None
    skipped: bool = False
    skip_reason: str = "skipped_by_task"
    sent: asyncio.Event = field(default_factory=asyncio.Event)
    outcome: str = "processed"
    held: list[ReceivedFrame] = field(default_factory=list)  # inputs user reads (in_use)


class _Processor:
    """Shared machinery of the three modes."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self.lag = node.me.lag
        self.decided = -1  # the newest frame that has a verdict (or is being processed)
        self.window = {n: s.frames for n, s in node.spec.inputs.items()}
        self.send_queue: asyncio.Queue[_Job] = asyncio.Queue()
        self.overlap_pending: list[_Job] = []
        self.dsm_s = float(node.spec.args.get("dsm_ms", 0)) / 1000.0
        # Frames a running user call reads: pruning defers their release until it returns.
        self.in_use: dict[int, ReceivedFrame] = {}
        self.deferred: dict[int, ReceivedFrame] = {}
        self.prev: dict[str, np.ndarray[Any, Any]] | None = None
        self.is_source = not node.spec.inputs

    # -- FSM hook and DSM -------------------------------------------------------------
    def on_fss(self, t: int, due: float, now: float) -> None:
        """Called by the FSM on each new FSS, before the DPM sees it (overlap send point)."""
        pending, self.overlap_pending = self.overlap_pending, []
        for job in pending:
            self.send_queue.put_nowait(job)

    async def _dsm(self) -> None:
        while True:
            job = await self.send_queue.get()
            if self.dsm_s:
                await asyncio.sleep(self.dsm_s)
            self._publish(job)

    def _publish(self, job: _Job) -> None:
        send = time.monotonic()
        meta = FrameMeta(job.frame, job.capture_ts, job.hops, job.flags)
        for name, slot in job.slots.items():
            self.node.links.outputs[name].publish(slot, meta)
        job.sent.set()
        self.node.verdict(Verdict(
            self.node.pc, job.frame, job.outcome, job.fss, job.arrivals, job.start, job.end,
            send, send - job.capture_ts if job.capture_ts else None, self._queued(job),
            time.monotonic()))

    def _queued(self, job: _Job) -> int:
        if job.start is None:
            return 0
        return max(0, int((job.start - job.fss) / self.node.period))

    def waits_for_arrivals(self) -> bool:
        """Whether a frame arriving now may unblock the DPM (then ``node.arrived`` is set)."""
        return True

    @property
    def ticks_on_fss(self) -> bool:
        """Whether the FSM calls :meth:`tick` itself instead of queueing the FSS."""
        return False

    def tick(self, t: int, due: float, fss: float) -> None:
        raise NotImplementedError

    # -- checks -------------------------------------------------------------------------
    def is_stale(self, name: str, frame: int) -> bool:
        """A frame arriving now that no future ``user`` call can use."""
        return frame < self.decided - self.window[name] + 2

    def transfer_check(self, f: int, *, minimum: bool) -> tuple[str, dict[str, float]]:
        """``("ok" | "missing" | "upstream", arrivals)`` for frame ``f`` on every input."""
        node = self.node
        arrivals: dict[str, float] = {}
        status = "ok"
        for name, ispec in node.spec.inputs.items():
            have = node.store[name].get(f, [])
            got = {rf.source for rf in have}
            if have:
                arrivals[name] = max(rf.arrival for rf in have)
            expected = [s for s in ispec.sources if node.source_expected(s.pc, f)]
            missing = [s for s in expected if s not in got]
            if not missing:
                continue
            need = len(expected)
            if minimum and node.spec.min_sources is not None:
                need = min(need, node.spec.min_sources)
            if len(got) >= need:
                continue
            if f not in node.skipped[name]:
                status = "missing"  # outranks "upstream": the frame may still come
            elif status == "ok":
                status = "upstream"
        return status, arrivals

    def build_inputs(self, f: int) -> tuple[Inputs, float, list[tuple[int, float]], int]:
        """Inputs of frame f, its capture time, the hops so far and the INCOMPLETE flag."""
        node = self.node
        arrays: dict[str, Any] = {}
        metas: dict[str, Any] = {}
        missing: dict[str, tuple[str, ...]] = {}
        for name, ispec in node.spec.inputs.items():
            frames = node.store[name]

            def pick(n: int, sources: tuple[Any, ...] = ispec.sources,
                     frames: dict[int, list[ReceivedFrame]] = frames) -> Any:
                by_src = {rf.source: rf for rf in frames.get(n, [])}
                if len(sources) == 1:
                    rf = by_src.get(sources[0])
                    return None if rf is None else rf.array
                present = [by_src[s].array if s in by_src else None for s in sources]
                # Round-robin merge (temporal parallelism): exactly one source has the frame.
                if sum(a is not None for a in present) == 1 and not all(
                        node.source_expected(s.pc, n) for s in sources):
                    return next(a for a in present if a is not None)
                return tuple(present)

            if ispec.frames == 1:
                arrays[name] = pick(f)
            else:
                numbers = [n for n in range(f, f - ispec.frames, -1) if n in frames]
                arrays[name] = FrameWindow([pick(n) for n in numbers], numbers)
            due = frames.get(f, [])
            got = {rf.source for rf in due}
            absent = tuple(str(s) for s in ispec.sources
                           if s not in got and node.source_expected(s.pc, f))
            if absent:
                missing[name] = absent
            if due:
                metas[name] = due[0].meta
        capture, hops, flags = self.origin(f)
        return Inputs(f, arrays, metas, bool(flags), missing), capture, hops, flags

    def origin(self, f: int) -> tuple[float, list[tuple[int, float]], int]:
        """Frame f's earliest capture time (0.0: none), that frame's hops, INCOMPLETE flag."""
        capture = 0.0
        hops: list[tuple[int, float]] = []
        flags = 0
        for frames in self.node.store.values():
            due = frames.get(f)
            if not due:
                continue
            first = min(due, key=lambda rf: rf.meta.capture_ts)
            if not capture or first.meta.capture_ts < capture:
                capture = first.meta.capture_ts
                hops = list(first.meta.hops)
            for rf in due:
                flags |= rf.meta.flags & wire.FLAG_INCOMPLETE
        return capture, hops, flags

    def prune(self, f: int) -> None:
        """Release frames no ``user`` call will need after frame ``f`` was decided."""
        self.decided = max(self.decided, f)
        for name, k in self.window.items():
            self.node.release_below(name, f - k + 2, self.in_use, self.deferred)

    # -- outputs ------------------------------------------------------------------------
    def try_slots(self) -> dict[str, WriteSlot] | None:
        slots: dict[str, WriteSlot] = {}
        for name, port in self.node.links.outputs.items():
            slot = port.try_acquire()
            if slot is None:
                self.give_back(slots)
                return None
            slots[name] = slot
        return slots

    async def wait_slots(self) -> dict[str, WriteSlot]:
        slots: dict[str, WriteSlot] = {}
        for name, port in self.node.links.outputs.items():
            slots[name] = await port.acquire()
        return slots

    def give_back(self, slots: dict[str, WriteSlot]) -> None:
        for name, slot in slots.items():
            self.node.links.outputs[name].give_back(slot)

    def drop(self, f: int, reason: str, fss: float, arrivals: dict[str, float] | None = None
             ) -> None:
        self.node.verdict(Verdict(self.node.pc, f, f"dropped:{reason}", fss, arrivals or {}))
        self.node.skip_downstream(f, reason)

    # -- running user -------------------------------------------------------------------
    def try_job(self, f: int, fss: float, due: float, arrivals: dict[str, float]
                ) -> _Job | None:
        """The job of frame f if a send buffer is free now; else f is pruned and dropped."""
        slots = self.try_slots()
        if slots is None:
            self.prune(f)
            self.drop(f, "not_captured" if self.is_source else "no_buffer", fss, arrivals)
            return None
        return self.make_job(f, fss, due, slots, arrivals)

    def make_job(self, f: int, fss: float, due: float, slots: dict[str, WriteSlot],
                 arrivals: dict[str, float]) -> _Job:
        inputs, capture, hops, flags = self.build_inputs(f)
        if self.is_source:
            capture = due  # the camera captured frame f at its vertical sync
        job = _Job(f, fss, due, slots, inputs, capture, hops, flags, arrivals)
        # The frames this call reads are protected from pruning from now on, not from when
        # its task first runs: data_missing prunes right after creating the task, and a
        # credit returned then let the producer overwrite the input while user read it
        # (seen as half-old frames behind round-robin workers slower than a frame time).
        node = self.node
        job.held = [rf for name, k in self.window.items()
                    for n in range(f - k + 1, f + 1) for rf in node.store[name].get(n, [])]
        for rf in job.held:
            self.in_use[id(rf)] = rf
        return job

    def _user(self, job: _Job) -> None:
        node = self.node
        outputs = Outputs(job.frame, {n: s.array for n, s in job.slots.items()},
                          node.send_async, job.cancel)
        job.start = time.monotonic()
        try:
            if node.task.user is not None:
                node.task.user(job.inputs, outputs, node.async_snapshot(), node.state)
        finally:
            job.end = time.monotonic()
        job.skipped = outputs.skipped
        job.skip_reason = outputs.skip_reason

    async def run_user(self, job: _Job) -> None:
        """Run ``user`` for ``job`` in the worker thread, or on the loop for an inline task
        (raises TaskError on failure)."""
        node = self.node
        if node.inline:
            self.run_inline(job)
            return
        try:
            await node.loop.run_in_executor(
                node.executor, lambda: node._call("user", self._user, job, frame=job.frame))
        finally:
            self._unhold(job)

    def run_inline(self, job: _Job) -> None:
        """Run ``user`` on the loop thread now (TaskDef.inline: no thread hand-off)."""
        try:
            self.node._call("user", self._user, job, frame=job.frame)
        finally:
            self._unhold(job)

    def _unhold(self, job: _Job) -> None:
        for rf in job.held:  # registered in in_use by make_job
            self.in_use.pop(id(rf), None)
            if self.deferred.pop(id(rf), None) is not None:
                rf.release()

    def finish(self, job: _Job, *, overlap: bool) -> None:
        """Hand a finished job to the DSM (now, or at the next FSS with overlap)."""
        if job.skipped:
            self.give_back(job.slots)
            self.drop(job.frame, job.skip_reason, job.fss, job.arrivals)
            job.sent.set()
            return
        if overlap and self.node.last_fss <= job.frame + self.lag:
            self.overlap_pending.append(job)  # sent when the next FSS arrives
        elif not self.dsm_s and self.send_queue.empty():
            # Nothing queued before it (order kept) and no simulated DSM time: publish now
            # rather than wake the DSM task (one loop iteration less per frame).
            self._publish(job)
        else:  # no overlap, or the next FSS has come already (a late job): send now
            self.send_queue.put_nowait(job)

    async def drain(self) -> None:
        """Send what overlap still holds and wait until the DSM queue is empty."""
        for job in self.overlap_pending:
            self.send_queue.put_nowait(job)
        self.overlap_pending = []
        while not self.send_queue.empty():
            await asyncio.sleep(0.001)

    async def run(self) -> None:
        async with asyncio.TaskGroup() as tg:
            tg.create_task(self._dsm(), name=f"DSM-{self.node.pc}")
            await self.loop(tg)

    async def loop(self, tg: asyncio.TaskGroup) -> None:
        raise NotImplementedError


class _DataMissing(_Processor):
    """Late transfer: drop the frame. Late processing: let it finish, then take the newest.

    Both checks are made when the FSS arrives. A node with inputs *holds* a frame whose data
    is there while the worker is still busy with an earlier one (:meth:`hold_behind`; a
    source drops it: its next FSS captures the newest frame). When the worker frees, the
    held frame starts at once, unless a newer due frame superseded it first -- then the held one is
    dropped as ``late_processing`` and the newer one waits instead. So a node slower than the
    frame period stays current: it always works on the newest complete frame set, skipping
    (and counting) what it cannot do, and a frame's start is at most one ``user`` call
    after its FSS (docs/runtime.md, "Overload policy"). One refinement keeps a stalled sync PC from
    turning into drops: an FSS that arrives more than a quarter frame time after its due time
    belongs to a *catch-up burst* (the clock, or the node forwarding it, was descheduled and
    the ticks come back to back). Its frame is not judged against a busy worker or data still
    in flight from a producer that is catching up too: it waits — until the worker is free
    and its data is there, or until a newer FSS supersedes it (then it is dropped with the
    reason that held it back). On-time FSS keep the strict paper semantics.
    """

    CATCHUP = 0.25  # frame times of FSS lateness that mark a catch-up burst

    def __init__(self, node: Node) -> None:
        super().__init__(node)
        self.busy: asyncio.Task[None] | None = None
        self.pending: tuple[int, float, float, str] | None = None
        self.tg: asyncio.TaskGroup | None = None
        self.catchup_s = self.CATCHUP * node.period

    @property
    def ticks_on_fss(self) -> bool:
        """A source's inline tick runs in the FSS callback itself (see :meth:`tick`). A node
        with inputs keeps the queue: its tick then runs after every socket of the poll
        batch has been read, so a frame read in the same batch as the FSS counts."""
        return self.node.inline and self.is_source

    async def loop(self, tg: asyncio.TaskGroup) -> None:
        node = self.node
        self.tg = tg
        tg.create_task(self._arrivals(), name=f"DPM-wait-{node.pc}")
        while True:
            self.tick(*await node.fss_queue.get())

    def tick(self, t: int, due: float, fss: float) -> None:
        """FSS ``t`` (due at ``due``, arrived at ``fss``): judge frame ``t - lag``.

        For an inline source the FSM calls this synchronously, right after forwarding the
        FSS (no queue, no task wake-up): the frame is published before the next FSS is even
        read, so a source that was descheduled and reads FSS t and t+1 at once still sends
        frame t before forwarding FSS t+1 — its consumer never sees a run of FSS ahead of
        the data (which made it drop the held frame of a catch-up burst).
        """
        f = t - self.lag
        if not self.node.is_due(f):
            return
        if self.pending is not None:  # superseded by a newer due frame
            pf, _, pfss, why = self.pending
            self.pending = None
            self.prune(pf)
            self.drop(pf, why, pfss)
        self.consider(f, due, fss, burst=fss - due > self.catchup_s)

    def consider(self, f: int, due: float, fss: float, *, burst: bool) -> None:
        """Run both sync checks for frame f and start it, drop it, or hold it (behind a
        busy worker, or in a catch-up burst)."""
        if self.busy is not None and not self.busy.done():
            if self.is_source and not burst:
                # A source captures at its FSS: a capture held until the worker frees would
                # be late for every consumer (they expect it by their next FSS), so it is
                # dropped and the next FSS captures the newest frame.
                self.prune(f)
                self.drop(f, "late_processing", fss)
                return
            self.hold_behind(f, due, fss, burst=burst)
            return
        status, arrivals = self.transfer_check(f, minimum=True)
        if status == "missing" and burst:
            self.pending = (f, due, fss, "late_transfer")
            return
        if status != "ok":
            self.prune(f)
            self.drop(f, "late_transfer" if status == "missing" else "upstream", fss,
                      arrivals)
            return
        job = self.try_job(f, fss, due, arrivals)
        if job is None:
            return
        if self.node.inline:
            # A cheap task runs to the end (sent, or held for overlap) right here: it never
            # is "busy" at the next FSS, even when a descheduled node reads two at once.
            self.run_inline(job)
            self.prune(f)
            self.finish(job, overlap=self.node.me.overlap)
            return
        assert self.tg is not None
        self.busy = self.tg.create_task(self._process(job), name=f"user-{f}")
        self.prune(f)

    def hold_behind(self, f: int, due: float, fss: float, *, burst: bool) -> None:
        """The overload policy: frame f is due while the worker is busy. Hold it as the
        newest due frame (it starts when the worker frees, or is superseded by the next due
        frame and dropped as ``late_processing``, see :meth:`tick`); an on-time FSS whose
        data has not arrived is a late transfer as ever and dropped now."""
        if not burst:
            status, arrivals = self.transfer_check(f, minimum=True)
            if status != "ok":
                self.prune(f)
                self.drop(f, "late_transfer" if status == "missing" else "upstream", fss,
                          arrivals)
                return
        self.pending = (f, due, fss, "late_processing")

    def waits_for_arrivals(self) -> bool:
        # The checks run at the FSS; only a held frame (busy worker, catch-up burst) waits.
        return self.pending is not None

    def retry(self) -> None:
        """A held (burst) frame gets another look: the worker freed or a frame arrived."""
        if self.pending is not None:
            f, due, fss, _ = self.pending
            self.pending = None
            self.consider(f, due, fss, burst=True)

    async def _arrivals(self) -> None:
        node = self.node
        while True:
            await node.arrived.wait()
            node.arrived.clear()
            self.retry()

    async def _process(self, job: _Job) -> None:
        await self.run_user(job)
        self.finish(job, overlap=self.node.me.overlap)
        if not self.node.me.overlap:
            await job.sent.wait()  # without overlap the DSM's send is part of the frame time
        self.busy = None
        self.retry()


class _CompleteQueuing(_Processor):
    """Wait for data, let processing finish: every frame in order; backpressure upstream."""

    def is_stale(self, name: str, frame: int) -> bool:
        return frame <= self.decided - self.window[name]

    async def loop(self, tg: asyncio.TaskGroup) -> None:
        node = self.node
        error = node.spec.on_full == "error"
        while True:
            t, due, fss = await node.fss_queue.get()
            f = t - self.lag
            if not node.is_due(f):
                continue
            if self.is_source:
                slots = self.try_slots()
                if slots is None:
                    if error:
                        raise DeadlineError("send buffers full: consumers are behind "
                                            "(complete_queuing, on_full: error)",
                                            node=node.pc, frame=f)
                    self.prune(f)
                    self.drop(f, "not_captured", fss)
                    continue
                arrivals: dict[str, float] = {}
            else:
                while True:
                    status, arrivals = self.transfer_check(f, minimum=False)
                    if status != "missing":
                        break
                    node.arrived.clear()
                    await node.arrived.wait()
                if status == "upstream":
                    self.prune(f)
                    self.drop(f, "upstream", fss, arrivals)
                    continue
                if error:
                    maybe = self.try_slots()
                    if maybe is None:
                        raise DeadlineError("send buffers full: consumers are behind "
                                            "(complete_queuing, on_full: error)",
                                            node=node.pc, frame=f)
                    slots = maybe
                else:
                    slots = await self.wait_slots()
            job = self.make_job(f, fss, due, slots, arrivals)
            await self.run_user(job)
            self.finish(job, overlap=node.me.overlap)
            if not node.me.overlap:
                await job.sent.wait()
            self.prune(f)


class _IncompleteData(_Processor):
    """Output is never late: at the deadline a late frame is replaced by the fallback."""

    def __init__(self, node: Node) -> None:
        super().__init__(node)
        self.worker: asyncio.Task[None] | None = None
        self.fallback = node.spec.fallback
        self.value = node.spec.fallback_value

    def deadline(self, due: float) -> float:
        period = self.node.period
        margin = min(0.003, 0.1 * period)
        return due + self.node.me.deadline * period - margin

    async def _until(self, aw: Any, deadline: float) -> bool:
        """Await ``aw`` (a task/future) until ``deadline``; True if it finished in time."""
        timer = asyncio.ensure_future(self.node.clock.wait_until(deadline))
        try:
            done, _ = await asyncio.wait({aw, timer}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            timer.cancel()
        return aw in done

    async def loop(self, tg: asyncio.TaskGroup) -> None:
        node = self.node
        while True:
            t, due, fss = await node.fss_queue.get()
            f = t - self.lag
            if not node.is_due(f):
                continue
            await self.handle(tg, f, due, fss)

    async def handle(self, tg: asyncio.TaskGroup, f: int, due: float, fss: float) -> None:
        node = self.node
        deadline = self.deadline(due)
        status, arrivals = self.transfer_check(f, minimum=False)
        while status == "missing" and node.clock.now() < deadline:
            node.arrived.clear()
            waiter = asyncio.ensure_future(node.arrived.wait())
            if not await self._until(waiter, deadline):
                waiter.cancel()
            status, arrivals = self.transfer_check(f, minimum=False)
        if status != "ok":
            self.prune(f)
            self.send_fallback(f, fss, due, arrivals, None)
            return
        if self.worker is not None and not self.worker.done() and not await self._until(
                self.worker, deadline):
            self.prune(f)
            self.send_fallback(f, fss, due, arrivals, None)
            return
        job = self.try_job(f, fss, due, arrivals)
        if job is None:
            return
        self.worker = tg.create_task(self.run_user(job), name=f"user-{f}")
        in_time = await self._until(self.worker, deadline)
        self.prune(f)
        if in_time:
            self.worker.result()  # a TaskError fails the node
            if self.fallback is Fallback.PREVIOUS and not job.skipped:
                self.prev = {n: s.array.copy() for n, s in job.slots.items()}
            self.finish(job, overlap=node.me.overlap)
            return
        job.cancel.set()  # cooperative abort: the task may poll outputs.cancelled
        self.send_fallback(f, fss, due, arrivals, job)
        worker = self.worker

        def discard(_: Any, job: _Job = job) -> None:
            # The late result is never sent; its buffers go back to the pool.
            if not worker.cancelled() and worker.exception() is None:
                self.give_back(job.slots)

        worker.add_done_callback(discard)

    def send_fallback(self, f: int, fss: float, due: float, arrivals: dict[str, float],
                      job: _Job | None) -> None:
        slots = self.try_slots()
        if slots is None:
            self.drop(f, "no_buffer", fss, arrivals)
            return
        for name, slot in slots.items():
            if self.fallback is Fallback.PARTIAL and job is not None:
                slot.array[...] = job.slots[name].array
            elif self.fallback is Fallback.PREVIOUS and self.prev is not None:
                slot.array[...] = self.prev[name]
            elif self.fallback is Fallback.VALUE and self.value is not None:
                slot.array[...] = self.value
            else:
                slot.array[...] = 0
        if job is not None:
            capture, hops = job.capture_ts, job.hops
        else:
            capture, hops, _ = self.origin(f)  # not build_inputs: no user call reads them
            if self.is_source or not capture:
                capture = due
        fallback = _Job(f, fss, due, slots, Inputs(f, {}, {}, True), capture, hops,
                        wire.FLAG_INCOMPLETE, arrivals, outcome="incomplete")
        fallback.start = job.start if job is not None else None
        self.send_queue.put_nowait(fallback)

    async def drain(self) -> None:
        await super().drain()
        if self.worker is not None and not self.worker.done():
            with contextlib.suppress(Exception):
                await asyncio.wait_for(asyncio.shield(self.worker), 5.0)


def make_processor(node: Node) -> _Processor:
    """The DPM policy object for the node's error mode."""
    mode = node.mode
    if mode is ErrorMode.INCOMPLETE_DATA:
        return _IncompleteData(node)
    if mode is ErrorMode.COMPLETE_QUEUING:
        return _CompleteQueuing(node)
    return _DataMissing(node)
