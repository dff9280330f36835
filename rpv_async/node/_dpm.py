"""The DPM and DSM driver: carries out the frame policy's actions against the world.

The policy (:mod:`rpv_async.node._policy`) decides; :class:`DpmDriver` does. It owns what
has I/O or threads in it: the FSS queue and the DPM task that feeds the policy its turns,
the send buffers (a ``Start`` acquires them), the worker thread that runs ``user`` (or the
loop thread for an inline task), the DSM queue that publishes finished buffers in order,
the deadline timers, and the credits of input frames (pruning releases them; a frame a
running call reads is released when the call returns). Every event the driver sees goes to
the policy; every action the policy returns is carried out in order by one handler per
action type, and the follow-up events a handler causes (a ``user`` call returning on the
loop, a publish) append their actions to the same list.

``args.dsm_ms`` simulates a DSM that spends that many milliseconds sending each frame (the
paper's PM library split images into 8 KB packets), for overlap experiments.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from rpv_async import wire
from rpv_async._exceptions import DeadlineError
from rpv_async.clock import Clock
from rpv_async.config import Fallback, NodeSpec
from rpv_async.node import _actions as act
from rpv_async.node._actions import FULL_FAIL, FULL_WAIT, Action
from rpv_async.node._book import Filed, FrameBook
from rpv_async.node._linktypes import FrameMeta, WriteSlot
from rpv_async.node._policy import FramePolicy, IncompleteData
from rpv_async.node._task import Inputs, Outputs
from rpv_async.node._verdict import Verdict

__all__ = ["DpmDriver"]


class OutputPort(Protocol):
    """One sync output's send buffers (the links' ``_Port``)."""

    def try_acquire(self) -> WriteSlot | None: ...
    async def acquire(self) -> WriteSlot: ...
    def give_back(self, slot: WriteSlot) -> None: ...
    def publish(self, slot: WriteSlot, meta: FrameMeta) -> int: ...


@dataclass
class _Job:
    """One ``user`` call (or a fallback) and what it needs to be sent."""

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
    skipped: str | None = None  # the task's skip reason
    outcome: str = "processed"
    held: list[Filed] = field(default_factory=list)  # inputs user reads (in_use)


class DpmDriver:
    """Runs one node's frame policy (see the module docstring)."""

    def __init__(self, policy: FramePolicy, book: FrameBook, outputs: Mapping[str, OutputPort],
                 *, pc: int, spec: NodeSpec, period: float,
                 executor: concurrent.futures.Executor, clock: Clock,
                 verdict: Callable[[Verdict], None],
                 skip_downstream: Callable[[int, str], None],
                 call_user: Callable[[Inputs, Outputs], None],
                 send_async: Callable[[str, Any], None]) -> None:
        self.policy = policy
        self.book = book
        self.outputs = outputs
        # What the driver does to the rest of the node: judge a frame, tell consumers one
        # will not come, run user on one frame (any thread), send async data (any thread).
        self.verdict = verdict
        self.skip_downstream = skip_downstream
        self.call_user = call_user
        self.send_async = send_async
        self.pc = pc
        self.period = period
        self.executor = executor
        self.clock = clock
        self.windows = policy.windows
        self.is_source = policy.is_source
        self.dsm_s = float(spec.args.get("dsm_ms", 0)) / 1000.0
        self.fallback = spec.fallback
        self.fallback_value = spec.fallback_value
        self.inline = False
        self.stale = 0  # frames that arrived after their verdict (released at once)
        self.fss_queue: asyncio.Queue[tuple[int, float, float]] = asyncio.Queue()
        self.arrived = asyncio.Event()
        self.send_queue: asyncio.Queue[_Job] = asyncio.Queue()
        self.jobs: dict[int, _Job] = {}
        # Frames a running user call reads: pruning defers their release until it returns.
        self.in_use: dict[int, Filed] = {}
        self.deferred: dict[int, Filed] = {}
        self.prev: dict[str, np.ndarray[Any, Any]] | None = None
        self.tg: asyncio.TaskGroup | None = None
        self.worker: asyncio.Task[None] | None = None
        self._timer: asyncio.Task[None] | None = None
        # One handler per action type (the policy's vocabulary, :mod:`_actions`).
        self.handlers: dict[type, Callable[[Any], list[Action] | None]] = {
            act.Start: self._start, act.Prune: self._prune, act.Drop: self._drop,
            act.Publish: self._publish, act.Discard: self._discard,
            act.SendFallback: self._send_fallback, act.Cancel: self._cancel,
            act.Abandon: self._abandon, act.KeepPrevious: self._keep_previous,
            act.WakeAt: self._wake_at,
        }

    def set_inline(self, inline: bool) -> None:
        self.inline = self.policy.inline = inline

    @property
    def decided(self) -> int:
        return self.policy.decided

    # -- events in --------------------------------------------------------------------
    def apply(self, actions: list[Action]) -> None:
        """Carry out ``actions`` in order; follow-ups are appended and carried out too."""
        if not actions:
            return
        handlers = self.handlers
        todo = list(actions)
        i = 0
        while i < len(todo):
            more = handlers[type(todo[i])](todo[i])
            i += 1
            if more:
                todo.extend(more)

    def send_point(self, t: int) -> None:
        """A new FSS ``t`` (the FSM, before the DPM's turn): overlap sends now."""
        self.apply(self.policy.on_send_point(t))

    def turn(self, t: int, due: float, fss: float, *, started: bool) -> None:
        """FSS ``t`` is the DPM's turn: in the FSM's callback for an inline source (once the
        run has started and nothing is queued before it), else through the FSS queue."""
        if self.policy.ticks_on_fss and started and self.fss_queue.empty():
            self.apply(self.policy.on_fss(t, due, fss))
        else:
            self.fss_queue.put_nowait((t, due, fss))

    def on_frame(self, input_name: str, frame: Filed) -> None:
        """The DRM filed a complete frame."""
        if self.policy.is_stale(input_name, frame.meta.frame):
            # A frame that arrived after its verdict: counted, never a second verdict.
            self.stale += 1
            frame.release()
            return
        self.book.file(input_name, frame)
        if self.policy.waits_for_arrivals():  # else no task wakes for nothing, every frame
            self.arrived.set()

    def wake(self) -> None:
        """The book changed (a ``skip``, a lost peer): the policy gets another look."""
        self.arrived.set()

    async def run(self) -> None:
        async with asyncio.TaskGroup() as tg:
            self.tg = tg
            tg.create_task(self._dsm(), name=f"DSM-{self.pc}")
            tg.create_task(self._arrivals(), name=f"DPM-wait-{self.pc}")
            while True:
                t, due, fss = await self.fss_queue.get()
                self.apply(self.policy.on_fss(t, due, fss))

    async def _arrivals(self) -> None:
        while True:
            await self.arrived.wait()
            self.arrived.clear()
            self.apply(self.policy.on_arrival(self.clock.now()))

    async def drain(self) -> None:
        """Send what overlap still holds and wait until the DSM queue is empty."""
        self.apply(self.policy.flush())
        while not self.send_queue.empty():
            await asyncio.sleep(0.001)
        if isinstance(self.policy, IncompleteData) and self.worker is not None \
                and not self.worker.done():
            with contextlib.suppress(Exception):
                await asyncio.wait_for(asyncio.shield(self.worker), 5.0)

    # -- actions ----------------------------------------------------------------------
    def _start(self, a: act.Start) -> list[Action] | None:
        slots = self._try_slots()
        if slots is None:
            if a.if_full == FULL_FAIL:
                raise DeadlineError("send buffers full: consumers are behind "
                                    "(complete_queuing, on_full: error)", node=self.pc,
                                    frame=a.frame)
            if a.if_full != FULL_WAIT:
                return self.policy.on_no_buffer(a, self.clock.now())
            assert self.tg is not None
            self.tg.create_task(self._start_when_free(a), name=f"user-{a.frame}")
            return None
        return self._begin(a, slots)

    async def _start_when_free(self, a: act.Start) -> None:
        slots: dict[str, WriteSlot] = {}
        for name, port in self.outputs.items():
            slots[name] = await port.acquire()
        self.apply(self._begin(a, slots) or [])

    def _begin(self, a: act.Start, slots: dict[str, WriteSlot]) -> list[Action] | None:
        job = self._make_job(a, slots)
        if self.inline:  # no thread hand-off: the call runs to its end right here
            self._run_inline(job)
            return self.policy.on_user_done(job.frame, job.skipped, self.clock.now())
        assert self.tg is not None
        self.worker = self.tg.create_task(self._process(job), name=f"user-{a.frame}")
        return None

    def _make_job(self, a: act.Start, slots: dict[str, WriteSlot]) -> _Job:
        inputs, capture, hops, flags = self.book.inputs(a.frame)
        if self.is_source:
            capture = a.due  # the camera captured frame f at its vertical sync
        job = _Job(a.frame, a.fss, a.due, slots, inputs, capture, hops, flags, a.arrivals)
        # The frames this call reads are protected from pruning from now on, not from when
        # its task first runs: a credit returned then let the producer overwrite the input
        # while user read it.
        job.held = self.book.held_by(a.frame, self.windows)
        for rf in job.held:
            self.in_use[id(rf)] = rf
        self.jobs[a.frame] = job
        return job

    def _user(self, job: _Job) -> None:
        outputs = Outputs(job.frame, {n: s.array for n, s in job.slots.items()},
                          self.send_async, job.cancel)
        job.start = time.monotonic()
        try:
            self.call_user(job.inputs, outputs)
        finally:
            job.end = time.monotonic()
        job.skipped = outputs.skip_reason if outputs.skipped else None

    def _run_inline(self, job: _Job) -> None:
        try:
            self._user(job)
        finally:
            self._unhold(job)

    async def _process(self, job: _Job) -> None:
        try:
            await asyncio.get_running_loop().run_in_executor(self.executor, self._user, job)
        finally:
            self._unhold(job)
        self.apply(self.policy.on_user_done(job.frame, job.skipped, self.clock.now()))

    def _unhold(self, job: _Job) -> None:
        for rf in job.held:  # registered in in_use by _make_job
            self.in_use.pop(id(rf), None)
            if self.deferred.pop(id(rf), None) is not None:
                rf.release()

    def _prune(self, a: act.Prune) -> None:
        for name, k in self.windows.items():
            self.book.release_below(name, a.frame - k + 2, self.in_use, self.deferred)

    def _drop(self, a: act.Drop) -> None:
        self.verdict(Verdict(self.pc, a.frame, f"dropped:{a.reason}", a.fss,
                                  a.arrivals or {}))
        self.skip_downstream(a.frame, a.reason)

    def _publish(self, a: act.Publish) -> list[Action] | None:
        job = self.jobs[a.frame]
        if a.via_dsm or self.dsm_s or not self.send_queue.empty():
            self.send_queue.put_nowait(job)  # in order behind what the DSM holds
            return None
        # Nothing queued before it and no simulated DSM time: publish now rather than wake
        # the DSM task (one loop iteration less per frame).
        return self._send(job)

    def _discard(self, a: act.Discard) -> None:
        job = self.jobs.pop(a.frame)
        self._give_back(job.slots)
        self._drop(act.Drop(a.frame, a.reason, job.fss, job.arrivals))

    def _cancel(self, a: act.Cancel) -> None:
        self.jobs[a.frame].cancel.set()  # the task may poll outputs.cancelled

    def _abandon(self, a: act.Abandon) -> None:
        job = self.jobs.pop(a.frame, None)  # the late result is never sent
        if job is not None:
            self._give_back(job.slots)

    def _keep_previous(self, a: act.KeepPrevious) -> None:
        self.prev = {n: s.array.copy() for n, s in self.jobs[a.frame].slots.items()}

    def _wake_at(self, a: act.WakeAt) -> None:
        timer = self._timer
        if timer is not None and timer is not asyncio.current_task():
            timer.cancel()
        assert self.tg is not None
        self._timer = self.tg.create_task(self._deadline(a), name=f"deadline-{a.frame}")

    async def _deadline(self, a: act.WakeAt) -> None:
        await self.clock.wait_until(a.at)
        self.apply(self.policy.on_deadline(a.frame, self.clock.now()))

    def _send_fallback(self, a: act.SendFallback) -> None:
        slots = self._try_slots()
        if slots is None:
            self._drop(act.Drop(a.frame, "no_buffer", a.fss, a.arrivals))
            return
        job = self.jobs.get(a.frame) if a.aborted else None
        _fill(slots, self.fallback, job.slots if job is not None else None, self.prev,
              self.fallback_value)
        if job is not None:
            capture, hops = job.capture_ts, job.hops
        else:
            capture, hops, _ = self.book.origin(a.frame)  # no user call reads them
            if self.is_source or not capture:
                capture = a.due
        fallback = _Job(a.frame, a.fss, a.due, slots, Inputs(a.frame, {}, {}, True), capture,
                        hops, wire.FLAG_INCOMPLETE, a.arrivals, outcome="incomplete")
        fallback.start = job.start if job is not None else None
        self.send_queue.put_nowait(fallback)

    # -- DSM ----------------------------------------------------------------------------
    async def _dsm(self) -> None:
        while True:
            job = await self.send_queue.get()
            if self.dsm_s:
                await asyncio.sleep(self.dsm_s)
            self.apply(self._send(job) or [])

    def _send(self, job: _Job) -> list[Action] | None:
        send = time.monotonic()
        meta = FrameMeta(job.frame, job.capture_ts, job.hops, job.flags)
        for name, slot in job.slots.items():
            self.outputs[name].publish(slot, meta)
        queued = 0 if job.start is None else max(0, int((job.start - job.fss) / self.period))
        self.verdict(Verdict(
            self.pc, job.frame, job.outcome, job.fss, job.arrivals, job.start, job.end,
            send, send - job.capture_ts if job.capture_ts else None, queued, time.monotonic()))
        if self.jobs.get(job.frame) is not job:
            return None  # a fallback
        del self.jobs[job.frame]
        return self.policy.on_sent(job.frame, send)

    # -- send buffers -------------------------------------------------------------------
    def _try_slots(self) -> dict[str, WriteSlot] | None:
        slots: dict[str, WriteSlot] = {}
        for name, port in self.outputs.items():
            slot = port.try_acquire()
            if slot is None:
                self._give_back(slots)
                return None
            slots[name] = slot
        return slots

    def _give_back(self, slots: dict[str, WriteSlot]) -> None:
        for name, slot in slots.items():
            self.outputs[name].give_back(slot)


def _fill(slots: dict[str, WriteSlot], fallback: Fallback, partial: dict[str, WriteSlot] | None,
          prev: dict[str, np.ndarray[Any, Any]] | None, value: float | None) -> None:
    """Write the fallback output: the aborted call's partial output, the previous frame's
    result, the configured value, or zeros when the chosen one does not exist (yet)."""
    for name, slot in slots.items():
        if fallback is Fallback.PARTIAL and partial is not None:
            slot.array[...] = partial[name].array
        elif fallback is Fallback.PREVIOUS and prev is not None:
            slot.array[...] = prev[name]
        elif fallback is Fallback.VALUE and value is not None:
            slot.array[...] = value
        else:
            slot.array[...] = 0
