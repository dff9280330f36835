"""The FSM (frame sync): receives FSS t, forwards it downstream at once, tells the DPM.

The FSS comes from the node's sync predecessors (the same tick from several of them counts
once) or, on the sync PC, from the :class:`~rpv_async.clock.VsyncClock`. Forwarding comes
before anything else of the tick; then lost peers' parts of the due frame are filed
(:mod:`rpv_async.node._peer_loss`), overlap sends what it held, and the DPM gets its turn.
"""

from __future__ import annotations

import logging
import os
import time
from typing import TYPE_CHECKING

from rpv_async.clock import MonotonicClock, VsyncClock, monotonic_clock

if TYPE_CHECKING:
    from rpv_async.node._service import Node

__all__ = ["FrameSync"]

log = logging.getLogger(__name__)


class FrameSync:
    """One node's FSM (see the module docstring)."""

    #: Sync PC: seconds before each FSS deadline that the clock stops sleeping and spins on
    #: the loop (bounded to 3 % of a period; see :meth:`clock_loop`).
    EMIT_SPIN_S = 0.001

    def __init__(self, node: Node) -> None:
        self.node = node
        self.pc = node.pc
        self.fss_from = node.me.fss_from
        self.fss_to = node.me.fss_to
        self.period = node.period
        self.last_fss = -1
        self.last_fss_at: float | None = None  # when FSS ``last_fss`` arrived (monotonic s)
        self.late: list[float] = []  # per FSS tick seen: arrival (emission) minus due, s
        self.vsync: VsyncClock | None = None

    def on_fss(self, pc: int, t: int, due: float) -> None:
        """FSS ``t`` from PC ``pc``, called as it is decoded."""
        if pc in self.fss_from or self.node.peer_loss.accepts_fss_from(pc):
            self.fss(t, due)

    def fss(self, t: int, due: float) -> None:
        node = self.node
        if t <= self.last_fss:
            return  # the same FSS from another predecessor
        if 0 <= self.last_fss < t - 1 and node.peer_loss.current:
            # Ticks lost while the FSS was re-routed around lost forwarders: judge their
            # frames too (each due frame needs its verdict, or the run never completes).
            log.warning("fss.gap pc=%d ticks=%d..%d", self.pc, self.last_fss + 1, t - 1)
            for g in range(self.last_fss + 1, t):
                self.fss(g, due - (t - g) * self.period)
        self.last_fss = t
        now = time.monotonic()
        links = node.links
        for pc in self.fss_to:
            links.send_fss(pc, t, due)
        for pc in node.peer_loss.extra_fss_to:  # sync PC: nodes whose forwarders are lost
            links.send_fss(pc, t, due)
        if self.fss_to:
            # Unix-socket sends wake the reader with the "sync" hint: the kernel may queue
            # it on our CPU, behind the work of this tick that we are about to do. Yielding
            # once lets a successor queued here forward the FSS first; ~1 us when nothing
            # else is runnable (measured: docs/runtime.md, "FSS hops").
            os.sched_yield()
        node.peer_loss.on_fss(t)
        self.last_fss_at = now
        self.late.append(now - due)
        node.dpm.send_point(t)
        if node.due.idle:  # a pure sync PC is due no frame: no DPM wake-up per FSS
            return
        # (An inline source's turn runs here, but not before the epoch: a restarted node
        # learns its join frame from it.)
        try:  # this runs in a link callback, which would only log the exception
            node.dpm.turn(t, due, now, started=node.control.started)
        except Exception as exc:
            node.fail_with(exc)

    async def clock_loop(self) -> None:
        """Sync PC only: emit FSS 0.. on the vertical-sync clock from the epoch."""
        node = self.node
        assert node.control.epoch is not None
        epoch = await node.control.epoch
        clock = node.clock
        spin = min(self.EMIT_SPIN_S, 0.03 * self.period)
        if clock is monotonic_clock and clock.spin_s < spin:
            # Be awake and on a CPU before each deadline: on a loaded machine the wake-up of
            # the timer thread and the loop is the p99 of emission lateness. Spin at most 3 %
            # of a frame period (30 fps: the default 1 ms; high rates keep the shared 0.2 ms).
            clock = MonotonicClock(spin_s=spin)
        self.vsync = VsyncClock(node.rate, epoch, clock)
        count = None if not node.frames else node.frames + node.max_lag
        async for t, due in self.vsync.ticks(0, count):
            self.fss(t, due)
        log.info("fss.ended pc=%d ticks=%s", self.pc, count)
