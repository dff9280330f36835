"""The judge: every frame a node is due gets exactly one verdict (:mod:`._verdict`).

It counts each verdict, hands it to the trace hook, notices when the last due frame has one
(the run's end for this node), and, when the node fails, judges what is left.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable

from rpv_async.node._book import DueFrames
from rpv_async.node._verdict import PEER_STALLED, NodeCounters, Verdict

__all__ = ["Judge"]

log = logging.getLogger(__name__)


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
