"""What a node reports: its live snapshot (about twice a second) and its end-of-run summary.

Read-only views of the node's counters, FSM, control room, links and loss records.
"""

from __future__ import annotations

import asyncio
import time
from typing import TYPE_CHECKING, Any

from rpv_async.node._verdict import percentiles

if TYPE_CHECKING:
    from rpv_async.node._service import Node

__all__ = ["NodeReport"]


class NodeReport:
    """Snapshots and the summary of one node."""

    PROGRESS_S = 0.5  # seconds between progress snapshots

    def __init__(self, node: Node) -> None:
        self.node = node
        self.fps_mark = (time.monotonic(), 0)

    def snapshot(self) -> dict[str, Any]:
        node = self.node
        now = time.monotonic()
        t0, n0 = self.fps_mark
        n = node.counters.processed + node.counters.incomplete
        fps = (n - n0) / (now - t0) if now > t0 else 0.0
        self.fps_mark = (now, n)
        recent = node.counters.latencies[-60:]
        snap = {"pc": node.pc, "keyword": node.spec.keyword, "due": node.counters.due,
                "processed": node.counters.processed, "incomplete": node.counters.incomplete,
                "dropped": node.counters.dropped(), "fps": round(fps, 2),
                "latency_ms": percentiles(recent)["p50"], "last_fss": node.fsm.last_fss}
        if node.fsm.vsync is not None:
            snap["fss_late_ms"] = percentiles(node.fsm.vsync.lateness[-200:])["p99"]
        return snap

    def summary(self) -> dict[str, Any]:
        node = self.node
        s: dict[str, Any] = {"pc": node.pc, "keyword": node.spec.keyword,
                             "error_mode": str(node.mode), "lag": node.me.lag,
                             **node.counters.summary(), "stale_frames": node.dpm.stale,
                             "links": node.links.statistics(),
                             "options": node.options.summary()}
        if node.me.is_sync and node.epoch is not None and node.finished_at is not None:
            s["run_s"] = round(node.finished_at - node.epoch, 4)
        if node.fsm.vsync is not None:
            s["fss_ticks"] = len(node.fsm.vsync.lateness)
            s["fss_lateness_ms"] = percentiles(node.fsm.vsync.lateness)
        if node.control.clock_offset is not None:
            s["clock_offset_ms"] = round(node.control.clock_offset * 1000, 4)
            if node.control.clock_rtt is not None:
                s["clock_rtt_ms"] = round(node.control.clock_rtt * 1000, 4)
        if node.fsm.late:
            s["fss_received"] = len(node.fsm.late)
            s["fss_arrival_late_ms"] = percentiles(node.fsm.late)
        if node.control.async_delays:
            s["async_received"] = len(node.control.async_delays)
            s["async_delay_ms"] = percentiles(node.control.async_delays)
        if node.post_result:
            s["post"] = node.post_result
        cpu = node.cpu.summary(max(node.counters.due, len(node.fsm.late), 1))
        if cpu is not None:
            s["cpu"] = {**cpu, "inline_user": node.inline}
        loss = node.peer_loss.summary()
        if loss is not None:
            s["peer_loss"] = loss
        stalls = node.liveness.summary()
        if stalls is not None:
            s["liveness"] = stalls
        return s

    def statistics(self) -> dict[str, Any]:
        """Counters by reason, queue depths and link statistics (see :meth:`summary`)."""
        node = self.node
        return {**self.summary(),
                "fss_queue": node.dpm.fss_queue.qsize() + node.dpm.policy.backlog()}

    async def progress_loop(self) -> None:
        node = self.node
        while True:
            await asyncio.sleep(self.PROGRESS_S)
            if node.on_progress is not None:
                await asyncio.sleep(self.quiet_delay())
                node.on_progress(self.snapshot())

    def quiet_delay(self) -> float:
        """Seconds until the middle of a frame period, measured from the latest FSS this
        node saw (the time furthest from any FSS), so a progress snapshot — and the launcher
        process it wakes to read it — does not compete with the FSS chain or with the frame
        work that starts at an FSS. 0 when the period is too short to have a quiet middle
        (asyncio timers are ~1 ms coarse), so long (below 10 fps) that a collision is
        unlikely and the wait would slow the reports, or before the first FSS."""
        node = self.node
        period = node.period
        seen = node.fsm.last_fss_at
        if seen is None or not 0.008 <= period <= 0.1:
            return 0.0
        delay = (0.5 * period - (time.monotonic() - seen)) % period
        if delay < 0.001:  # at (or just past) the middle already: take the next one
            delay += period
        return min(delay, period)
