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

import math
import resource
import time
from collections import Counter
from dataclasses import asdict, dataclass, field
from typing import Any

__all__ = ["PEER_STALLED", "CpuMeter", "NodeCounters", "Verdict", "percentiles"]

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
