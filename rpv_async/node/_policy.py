"""The DPM's frame policy (paper 2.2.4-2.2.5) as a sans-I/O state machine, like :mod:`wire`.

A :class:`FramePolicy` is told what happened and answers with what to do. Events are method
calls: ``on_fss`` (FSS t is the DPM's turn), ``on_send_point`` (a new FSS: overlap sends
now), ``on_arrival`` (a frame or a ``skip`` was filed), ``on_no_buffer`` (a started frame
found no free send buffer), ``on_user_done``, ``on_sent``, ``on_deadline``. Each returns a
list of actions, small frozen dataclasses (:class:`Start`, :class:`Prune`, :class:`Drop`,
:class:`Publish`, :class:`Discard`, :class:`SendFallback`, :class:`Cancel`,
:class:`Abandon`, :class:`KeepPrevious`, :class:`WakeAt`), which the driver
(:mod:`rpv_async.node._dpm`) carries out against the links, the clock and the worker thread,
in list order. The policy reads the :class:`~rpv_async.node._book.FrameBook` (what has
arrived) and keeps frame numbers and times only: no sockets, no clock, no threads, so every
rule is testable with a fake clock (``tests/rpv/test_policy*.py``).

At FSS t a node is due frame ``f = t - lag``. Two checks decide what happens:

* *data-transfer sync*: has every sync input's frame ``f`` arrived?
* *data-processing sync*: has the previous ``user`` call returned?

=================  =============================  ======================================
mode               late transfer                  late processing
=================  =============================  ======================================
data_missing       drop f (``late_transfer``)     hold f behind the busy worker; a newer
                                                  due frame supersedes it
                                                  (``late_processing``)
incomplete_data    wait, up to the deadline       at the deadline: cancel, send the
                                                  fallback marked INCOMPLETE
complete_queuing   wait                           wait; every frame in order
=================  =============================  ======================================

The deadline of frame f is ``due(t) + deadline_frames / rate`` less a small margin, so the
output is on the wire before the consumer's next FSS. Every due frame gets exactly one
verdict. Without overlap a frame's ``user`` call is not finished (for the processing check)
until its send is; with ``overlap`` the frame is published at the next FSS.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

from rpv_async.config import ErrorMode, Fallback, NodePlan, NodeSpec
from rpv_async.node._actions import (
    FULL_FAIL,
    FULL_WAIT,
    NO_ACTIONS,
    Abandon,
    Action,
    Cancel,
    Discard,
    Drop,
    KeepPrevious,
    Prune,
    Publish,
    SendFallback,
    Start,
    WakeAt,
)
from rpv_async.node._book import FrameBook

__all__ = ["CompleteQueuing", "DataMissing", "FramePolicy", "IncompleteData", "PolicySettings",
           "make_policy"]



@dataclass(frozen=True)
class PolicySettings:
    """What the policy needs from the plan and the node's spec."""

    lag: int
    windows: dict[str, int]  # input name -> frames user sees (i_num)
    is_source: bool
    overlap: bool
    period: float
    deadline_frames: int = 1
    fail_when_full: bool = False  # complete_queuing ``on_full: error``
    keep_previous: bool = False  # incomplete_data ``fallback: previous``

    @classmethod
    def of(cls, me: NodePlan, spec: NodeSpec, period: float) -> PolicySettings:
        return cls(me.lag, {n: s.frames for n, s in spec.inputs.items()}, not spec.inputs,
                   me.overlap, period, me.deadline, spec.on_full == "error",
                   spec.fallback is Fallback.PREVIOUS)


class FramePolicy:
    """What the three error modes share: pruning, the stale test, finishing a frame."""

    def __init__(self, settings: PolicySettings, book: FrameBook) -> None:
        self.settings = settings
        self.book = book
        self.lag = settings.lag
        self.windows = settings.windows
        self.is_source = settings.is_source
        self.overlap = settings.overlap
        self.no_buffer = "not_captured" if settings.is_source else "no_buffer"
        self.inline = False  # user runs on the loop thread (set by the driver at start-up)
        self.decided = -1  # the newest frame that has a verdict (or is being processed)
        self.last_fss = -1
        self.overlap_pending: list[int] = []

    # -- questions the driver asks --------------------------------------------------------
    def is_stale(self, name: str, frame: int) -> bool:
        """A frame arriving now that no future ``user`` call can use."""
        return frame < self.decided - self.windows[name] + 2

    def waits_for_arrivals(self) -> bool:
        """Whether a frame arriving now may unblock the policy (then call on_arrival)."""
        return False

    @property
    def ticks_on_fss(self) -> bool:
        """Whether the FSM may call :meth:`on_fss` in its own callback (no queue)."""
        return False

    def backlog(self) -> int:
        """FSS waiting for their turn inside the policy."""
        return 0

    # -- events -------------------------------------------------------------------------
    def on_send_point(self, t: int) -> list[Action]:
        """A new FSS ``t``, before the DPM's turn: overlap sends what it held."""
        self.last_fss = t
        if not self.overlap_pending:
            return NO_ACTIONS
        return self.flush()

    def flush(self) -> list[Action]:
        """Publish everything overlap still holds (at a send point, or at the end)."""
        pending, self.overlap_pending = self.overlap_pending, []
        return [Publish(f, via_dsm=True) for f in pending]

    def on_fss(self, t: int, due: float, fss: float) -> list[Action]:
        raise NotImplementedError

    def on_arrival(self, now: float) -> list[Action]:
        return NO_ACTIONS

    def on_no_buffer(self, start: Start, now: float) -> list[Action]:
        return [Drop(start.frame, start.if_full, start.fss, start.arrivals)]

    def on_user_done(self, frame: int, skipped: str | None, now: float) -> list[Action]:
        """``user`` returned for ``frame`` (``skipped``: the task's skip reason)."""
        raise NotImplementedError

    def on_sent(self, frame: int, now: float) -> list[Action]:
        return NO_ACTIONS

    def on_deadline(self, frame: int, now: float) -> list[Action]:
        return NO_ACTIONS

    # -- helpers ------------------------------------------------------------------------
    def prune(self, f: int) -> Prune:
        self.decided = max(self.decided, f)
        return Prune(f)

    def finish(self, f: int, skipped: str | None) -> list[Action]:
        """A finished frame: discarded (skipped), held for overlap, or published."""
        if skipped is not None:
            return [Discard(f, skipped)]
        if self.overlap and self.last_fss <= f + self.lag:
            self.overlap_pending.append(f)  # sent when the next FSS arrives
            return NO_ACTIONS
        return [Publish(f)]  # no overlap, or the next FSS has come already (a late frame)


class DataMissing(FramePolicy):
    """Late transfer: drop the frame. Late processing: let it finish, then take the newest.

    Both checks are made when the FSS arrives. A node with inputs *holds* a frame whose data
    is there while the worker is still busy with an earlier one (:meth:`hold_behind`; a
    source drops it: its next FSS captures the newest frame). When the worker frees, the
    held frame starts at once, unless a newer due frame superseded it first -- then the held
    one is dropped as ``late_processing`` and the newer one waits instead. So a node slower
    than the frame period stays current (docs/runtime.md, "Overload policy"). An FSS that
    arrives more than :attr:`CATCHUP` frame times after its due time belongs to a *catch-up
    burst* (the clock, or a forwarder, was descheduled): its frame waits for a busy worker
    or data in flight until a newer FSS supersedes it. On-time FSS keep the paper's rules.
    """

    CATCHUP = 0.25  # frame times of FSS lateness that mark a catch-up burst

    def __init__(self, settings: PolicySettings, book: FrameBook) -> None:
        super().__init__(settings, book)
        self.catchup_s = self.CATCHUP * settings.period
        self.busy: int | None = None  # the frame the worker runs (not for inline tasks)
        self.pending: tuple[int, float, float, str] | None = None  # held: f, due, fss, why

    @property
    def ticks_on_fss(self) -> bool:
        """A source's inline frame runs in the FSS callback itself: it is published before
        the next FSS is even read. A node with inputs keeps the queue: its turn then comes
        after every socket of the poll batch was read, so a frame read with the FSS counts."""
        return self.inline and self.is_source

    def waits_for_arrivals(self) -> bool:
        return self.pending is not None  # only a held frame waits for data

    def on_fss(self, t: int, due: float, fss: float) -> list[Action]:
        f = t - self.lag
        if not self.book.due.is_due(f):
            return NO_ACTIONS
        acts: list[Action] = []
        if self.pending is not None:  # superseded by a newer due frame
            pf, _, pfss, why = self.pending
            self.pending = None
            acts += (self.prune(pf), Drop(pf, why, pfss))
        self.consider(f, due, fss, fss - due > self.catchup_s, acts)
        return acts

    def consider(self, f: int, due: float, fss: float, burst: bool, acts: list[Action]) -> None:
        """Both sync checks for frame f: start it, drop it, or hold it."""
        if self.busy is not None:
            if self.is_source and not burst:
                # A capture held until the worker frees would be late for every consumer.
                acts += (self.prune(f), Drop(f, "late_processing", fss))
                return
            self.hold_behind(f, due, fss, burst, acts)
            return
        status, arrivals = self.book.transfer_check(f, minimum=True)
        if status == "missing" and burst:
            self.pending = (f, due, fss, "late_transfer")
            return
        if status != "ok":
            reason = "late_transfer" if status == "missing" else "upstream"
            acts += (self.prune(f), Drop(f, reason, fss, arrivals))
            return
        if not self.inline:  # an inline call runs to the end inside the Start action
            self.busy = f
        acts += (Start(f, fss, due, arrivals, self.no_buffer), self.prune(f))

    def hold_behind(self, f: int, due: float, fss: float, burst: bool, acts: list[Action]
                    ) -> None:
        """The overload rule: frame f is due while the worker is busy. Hold it as the newest
        due frame; an on-time FSS whose data has not arrived is a late transfer as ever."""
        if not burst:
            status, arrivals = self.book.transfer_check(f, minimum=True)
            if status != "ok":
                reason = "late_transfer" if status == "missing" else "upstream"
                acts += (self.prune(f), Drop(f, reason, fss, arrivals))
                return
        self.pending = (f, due, fss, "late_processing")

    def retry(self) -> list[Action]:
        """A held frame gets another look: the worker freed or a frame arrived."""
        if self.pending is None:
            return NO_ACTIONS
        f, due, fss, _ = self.pending
        self.pending = None
        acts: list[Action] = []
        self.consider(f, due, fss, True, acts)
        return acts

    def on_arrival(self, now: float) -> list[Action]:
        return self.retry()

    def on_no_buffer(self, start: Start, now: float) -> list[Action]:
        if self.busy == start.frame:
            self.busy = None
        return super().on_no_buffer(start, now)

    def on_user_done(self, frame: int, skipped: str | None, now: float) -> list[Action]:
        acts = self.finish(frame, skipped)
        if self.busy == frame and (self.overlap or skipped is not None):
            self.busy = None  # without overlap the frame ends when its send has (on_sent)
            return acts + self.retry() if self.pending is not None else acts
        return acts

    def on_sent(self, frame: int, now: float) -> list[Action]:
        if self.busy != frame:
            return NO_ACTIONS
        self.busy = None
        return self.retry()


class _InOrder(FramePolicy):
    """The modes that take their FSS one at a time, in order (a frame waits for its data:
    ``stage`` "data"; the FSS behind it queue here)."""

    def __init__(self, settings: PolicySettings, book: FrameBook) -> None:
        super().__init__(settings, book)
        self.queue: deque[tuple[int, float, float]] = deque()  # FSS waiting for their turn
        self.current: Any = None  # the frame being decided (a tuple starting with f)
        self.stage = ""

    def waits_for_arrivals(self) -> bool:
        return self.stage == "data"

    def backlog(self) -> int:
        return len(self.queue)

    def on_fss(self, t: int, due: float, fss: float) -> list[Action]:
        self.queue.append((t, due, fss))
        if self.current is not None:
            return NO_ACTIONS
        acts: list[Action] = []
        self.next(fss, acts)
        return acts

    def next(self, now: float, acts: list[Action]) -> None:
        """Take queued FSS in order until one needs to wait."""
        raise NotImplementedError

    def take(self) -> tuple[int, float, float] | None:
        """The next queued FSS whose frame is due, as ``(f, due, fss)`` (None: none)."""
        while self.queue:
            t, due, fss = self.queue.popleft()
            if self.book.due.is_due(t - self.lag):
                return t - self.lag, due, fss
        return None


class CompleteQueuing(_InOrder):
    """Wait for data, let processing finish: every frame in order; backpressure upstream."""

    def __init__(self, settings: PolicySettings, book: FrameBook) -> None:
        super().__init__(settings, book)
        self.current: tuple[int, float, float] | None = None  # f, due, fss
        # stage of current: "data" (waiting), "run" (user), "send" (DSM)
        self.if_full = FULL_FAIL if settings.fail_when_full else FULL_WAIT

    def is_stale(self, name: str, frame: int) -> bool:
        return frame <= self.decided - self.windows[name]

    def next(self, now: float, acts: list[Action]) -> None:
        while self.current is None and (turn := self.take()) is not None:
            f, due, fss = self.current = turn
            if self.is_source:
                self.stage = "run"
                full = FULL_FAIL if self.settings.fail_when_full else self.no_buffer
                acts.append(Start(f, fss, due, {}, full))
                return
            self.check(acts)

    def check(self, acts: list[Action]) -> None:
        assert self.current is not None
        f, due, fss = self.current
        status, arrivals = self.book.transfer_check(f, minimum=False)
        if status == "missing":
            self.stage = "data"
            return
        if status == "upstream":
            self.current, self.stage = None, ""
            acts += (self.prune(f), Drop(f, "upstream", fss, arrivals))
            return
        self.stage = "run"
        acts.append(Start(f, fss, due, arrivals, self.if_full))

    def on_arrival(self, now: float) -> list[Action]:
        if self.stage != "data":
            return NO_ACTIONS
        acts: list[Action] = []
        self.check(acts)
        self.next(now, acts)
        return acts

    def on_no_buffer(self, start: Start, now: float) -> list[Action]:
        self.current, self.stage = None, ""
        acts: list[Action] = [self.prune(start.frame), *super().on_no_buffer(start, now)]
        self.next(now, acts)
        return acts

    def on_user_done(self, frame: int, skipped: str | None, now: float) -> list[Action]:
        acts = list(self.finish(frame, skipped))
        if self.overlap or skipped is not None:
            self.done(frame, now, acts)
        else:
            self.stage = "send"
        return acts

    def on_sent(self, frame: int, now: float) -> list[Action]:
        if self.stage != "send" or self.current is None or self.current[0] != frame:
            return NO_ACTIONS
        acts: list[Action] = []
        self.done(frame, now, acts)
        return acts

    def done(self, frame: int, now: float, acts: list[Action]) -> None:
        self.current, self.stage = None, ""
        acts.append(self.prune(frame))
        self.next(now, acts)


class IncompleteData(_InOrder):
    """Output is never late: at the deadline a late frame is replaced by the fallback.

    Frames are taken in FSS order. A frame waits for its data, and for a worker still
    running an aborted earlier call, up to its deadline; its own ``user`` call is cancelled
    at the deadline and the fallback is sent instead (the late result is abandoned)."""

    def __init__(self, settings: PolicySettings, book: FrameBook) -> None:
        super().__init__(settings, book)
        # current: f, due, fss, deadline, arrivals; stage "data" | "worker" | "run"
        self.current: tuple[int, float, float, float, dict[str, float]] | None = None
        self.worker: int | None = None  # frame the worker runs (maybe aborted)
        self.aborted: set[int] = set()
        period = settings.period
        self.after_due = settings.deadline_frames * period - min(0.003, 0.1 * period)

    def deadline(self, due: float) -> float:
        return due + self.after_due

    def next(self, now: float, acts: list[Action]) -> None:
        while self.current is None and (turn := self.take()) is not None:
            f, due, fss = turn
            deadline = self.deadline(due)
            status, arrivals = self.book.transfer_check(f, minimum=False)
            self.current = (f, due, fss, deadline, arrivals)
            if status == "missing" and now < deadline:
                self.stage = "data"
                acts.append(WakeAt(f, deadline))
                return
            self.proceed(status, arrivals, acts)

    def proceed(self, status: str, arrivals: dict[str, float], acts: list[Action]) -> None:
        """The data check is decided: fall back, wait for the worker, or start."""
        assert self.current is not None
        f, due, fss, deadline, _ = self.current
        if status != "ok":
            self.current, self.stage = None, ""
            acts += (self.prune(f), SendFallback(f, fss, due, arrivals, False))
            return
        self.current = (f, due, fss, deadline, arrivals)
        if self.worker is not None:  # an aborted call still runs: wait up to the deadline
            self.stage = "worker"
            acts.append(WakeAt(f, deadline))
            return
        self.stage = "run"
        self.worker = f
        acts += (Start(f, fss, due, arrivals, self.no_buffer), WakeAt(f, deadline))

    def on_arrival(self, now: float) -> list[Action]:
        if self.stage != "data" or self.current is None:
            return NO_ACTIONS
        status, arrivals = self.book.transfer_check(self.current[0], minimum=False)
        if status == "missing":
            return NO_ACTIONS
        acts: list[Action] = []
        self.proceed(status, arrivals, acts)
        self.next(now, acts)
        return acts

    def on_deadline(self, frame: int, now: float) -> list[Action]:
        if self.current is None or self.current[0] != frame:
            return NO_ACTIONS  # a wake-up for a frame decided meanwhile
        f, due, fss, _, arrivals = self.current
        acts: list[Action] = []
        if self.stage == "data":
            status, arrivals = self.book.transfer_check(f, minimum=False)
            self.proceed(status, arrivals, acts)  # a late start is aborted at once
        elif self.stage == "worker":
            self.current, self.stage = None, ""
            acts += (self.prune(f), SendFallback(f, fss, due, arrivals, False))
        else:  # "run": cancel, send the fallback, abandon the late result
            self.current, self.stage = None, ""
            self.aborted.add(f)
            acts += (self.prune(f), Cancel(f), SendFallback(f, fss, due, arrivals, True))
        self.next(now, acts)
        return acts

    def on_no_buffer(self, start: Start, now: float) -> list[Action]:
        self.worker = None
        self.current, self.stage = None, ""
        acts: list[Action] = [self.prune(start.frame), *super().on_no_buffer(start, now)]
        self.next(now, acts)
        return acts

    def on_user_done(self, frame: int, skipped: str | None, now: float) -> list[Action]:
        if self.worker == frame:
            self.worker = None
        acts: list[Action] = []
        if frame in self.aborted:  # the late result is never sent
            self.aborted.discard(frame)
            acts.append(Abandon(frame))
            if self.stage == "worker" and self.current is not None:
                self.proceed("ok", self.current[4], acts)
            return acts
        if self.current is None or self.current[0] != frame or self.stage != "run":
            return acts
        self.current, self.stage = None, ""
        acts.append(self.prune(frame))
        if self.settings.keep_previous and skipped is None:
            acts.append(KeepPrevious(frame))
        acts += self.finish(frame, skipped)
        self.next(now, acts)
        return acts


def make_policy(mode: ErrorMode, settings: PolicySettings, book: FrameBook) -> FramePolicy:
    """The frame policy of an error mode."""
    if mode is ErrorMode.INCOMPLETE_DATA:
        return IncompleteData(settings, book)
    if mode is ErrorMode.COMPLETE_QUEUING:
        return CompleteQueuing(settings, book)
    return DataMissing(settings, book)
