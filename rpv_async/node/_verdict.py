"""Per-frame verdicts and the counters built from them.

Every frame a node is due gets exactly one :class:`Verdict` (paper 2.2.4: the two sync checks
decide it). Outcomes:

=========================  ==============================================================
``processed``              ``user`` ran and its outputs were sent (``queued`` > 0 when it
                           started that many frame times after its FSS: complete_queuing,
                           or data_missing behind a busy worker)
``incomplete``             the deadline passed; the fallback was sent marked INCOMPLETE
``dropped:late_transfer``  an input's due frame had not arrived at the FSS (data_missing)
``dropped:late_processing`` the previous ``user`` call was still running and a newer frame
                           became due before it ended (data_missing)
``dropped:upstream``       the producer never sent this frame (it dropped it itself)
``dropped:no_buffer``      no free send buffer (consumers still hold them all)
``dropped:not_captured``   a source could not capture: backpressure reached it
``dropped:skipped_by_task`` ``user`` called ``outputs.skip()`` (or ``skip(reason)``: that
                           reason, e.g. ``injected_drop``)
``dropped:cancelled``      the run stopped before this frame's turn
=========================  ==============================================================

The balance ``due == processed + incomplete + sum(dropped)`` holds per node by construction
(:meth:`NodeCounters.check_balance`).
"""

from __future__ import annotations

import asyncio
import logging
import math
import resource
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rpv_async.node._book import DueFrames

__all__ = ["CpuMeter", "Judge", "NodeCounters", "Verdict", "percentiles"]

log = logging.getLogger(__name__)

#: Verdict / skip reason of a frame that could not be processed because a peer stalled.
PEER_STALLED = "peer_stalled"


@dataclass
class Verdict:
    """What happened to one due frame on one node. Times are CLOCK_MONOTONIC seconds.

    ``fss``: when the FSS that made the frame due arrived; ``arrivals``: input name → when its
    due frame became readable (absent: never); ``start``/``end``: the ``user`` call;
    ``send``: when the DSM began publishing the outputs, ``sent``: when it had published
    them (``rpv-node --perfetto``'s send span); ``latency``: ``send`` minus the frame's capture
    timestamp (seconds).
    """

    pc: int
    frame: int
    outcome: str
    fss: float | None = None
    arrivals: dict[str, float] = field(default_factory=dict)
    start: float | None = None
    end: float | None = None
    send: float | None = None
    latency: float | None = None
    queued: int = 0
    sent: float | None = None

    def to_json(self) -> dict[str, Any]:
        return {k: v for k, v in asdict(self).items() if v is not None and v != {}}


def percentiles(values: list[float], scale: float = 1000.0) -> dict[str, float | None]:
    """p50 / p99 / max of ``values`` times ``scale`` (seconds → ms by default)."""
    if not values:
        return {"p50": None, "p99": None, "max": None}
    ordered = sorted(values)

    def pick(q: float) -> float:
        index = min(len(ordered) - 1, max(0, math.ceil(q * len(ordered)) - 1))
        return round(ordered[index] * scale, 3)

    return {"p50": pick(0.50), "p99": pick(0.99), "max": round(ordered[-1] * scale, 3)}


class NodeCounters:
    """Counters by outcome, latencies, and the balance check of one node."""

    def __init__(self, pc: int) -> None:
        self.pc = pc
        self.outcomes: Counter[str] = Counter()
        self.latencies: list[float] = []
        self.queued = 0
        self.last_frame: int | None = None
        self._due = 0  # sum(outcomes.values()), kept: read after every verdict

    def add(self, verdict: Verdict) -> None:
        self.outcomes[verdict.outcome] += 1
        self._due += 1
        if verdict.latency is not None and verdict.outcome in ("processed", "incomplete"):
            self.latencies.append(verdict.latency)
        if verdict.queued:
            self.queued += 1
        self.last_frame = verdict.frame

    @property
    def due(self) -> int:
        return self._due

    @property
    def processed(self) -> int:
        return self.outcomes["processed"]

    @property
    def incomplete(self) -> int:
        return self.outcomes["incomplete"]

    def dropped(self) -> dict[str, int]:
        """Reason → count for every ``dropped:*`` outcome."""
        return {k.split(":", 1)[1]: v for k, v in sorted(self.outcomes.items())
                if k.startswith("dropped:")}

    def check_balance(self) -> bool:
        return self.due == self.processed + self.incomplete + sum(self.dropped().values())

    def summary(self) -> dict[str, Any]:
        return {
            "due": self.due,
            "processed": self.processed,
            "incomplete": self.incomplete,
            "dropped": self.dropped(),
            "queued": self.queued,
            "balanced": self.check_balance(),
            "latency_ms": percentiles(self.latencies),
        }


class Judge:
    """Takes every verdict of one node: counts it, hands it to the trace hook, and notices
    when the last due frame has one (``all_judged``). ``outcome``: a last word on each
    outcome (liveness renames the drops a stalled peer caused)."""

    def __init__(self, pc: int, counters: NodeCounters, due: DueFrames, *, lag: int,
                 period: float, on_verdict: Callable[[Verdict], None] | None,
                 outcome: Callable[[int, str], str]) -> None:
        self.pc, self.counters, self.due = pc, counters, due
        self.lag, self.period = lag, period  # when frame f fell due: epoch + (f + lag) period
        self.on_verdict = on_verdict
        self.outcome = outcome
        self.due_frames = due.count()
        self.finished = False  # every due frame judged (or the run was stopped)
        self.all_judged = asyncio.Event()
        self.stall_since: float | None = None  # a required peer stalled then (monotonic s)
        self._judged: set[int] = set()  # frames with a verdict (recent ones)

    def rejoin_at(self, join_frame: int) -> None:
        self.due.join_frame = join_frame
        self.due_frames = self.due.count()

    def check_finished(self) -> None:
        """Before the run (or on rejoining late): finished if nothing is left to judge."""
        if self.due.frames and self.counters.due >= self.due_frames:
            self.finish()

    def finish(self) -> None:
        self.finished = True
        self.all_judged.set()

    def verdict(self, v: Verdict) -> None:
        v.outcome = self.outcome(v.frame, v.outcome)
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
        if self.due.frames and self.counters.due >= self.due_frames:
            self.finish()

    def judge_rest(self, epoch: float | None) -> None:
        """The node is failing: every due frame still without a verdict gets one —
        ``dropped:peer_stalled`` if it fell due while a required peer was stalled,
        ``dropped:cancelled`` otherwise (the run stopped before its turn)."""
        if epoch is None:
            return
        now = time.monotonic()
        lag, period, frames = self.lag, self.period, self.due.frames
        last = frames if frames else max(0, int((now - epoch) / period) - lag + 1)
        first = max(self.due.join_frame, min(self._judged, default=0))
        judged = self._judged
        since = self.stall_since
        for f in range(first, last):
            if f in judged or not self.due.is_due(f):
                continue
            due_at = epoch + (f + lag) * period
            stalled = since is not None and since <= due_at <= now
            self.verdict(Verdict(self.pc, f, f"dropped:{PEER_STALLED if stalled else 'cancelled'}"))


class CpuMeter:
    """CPU seconds of this process and of the calling (event-loop) thread between
    :meth:`start` and :meth:`stop` — the runtime's cost per frame in the node summary."""

    def __init__(self) -> None:
        self._start: tuple[float, float] | None = None
        self.spent: tuple[float, float] | None = None  # (process, loop thread) seconds

    @staticmethod
    def _now() -> tuple[float, float]:
        usage = resource.getrusage(resource.RUSAGE_SELF)
        return usage.ru_utime + usage.ru_stime, time.thread_time()

    def start(self) -> None:
        self._start = self._now()

    def stop(self) -> None:
        if self._start is not None:
            now = self._now()
            self.spent = (now[0] - self._start[0], now[1] - self._start[1])

    def summary(self, frames: int) -> dict[str, Any] | None:
        """Totals and ms per frame (``frames`` > 0), or None before :meth:`stop`."""
        if self.spent is None:
            return None
        process, loop = self.spent
        return {"process_s": round(process, 4), "loop_thread_s": round(loop, 4),
                "per_frame_ms": round(1000 * process / frames, 4),
                "loop_per_frame_ms": round(1000 * loop / frames, 4), "frames": frames}
