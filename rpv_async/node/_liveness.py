"""Liveness: noticing that a peer has stopped sending (frozen, SIGSTOPped, hung in a loop)
while its connections stay open, and what the node does then.

A crashed peer closes its sockets and :mod:`rpv_async.node._peer_loss` takes over; a frozen
one keeps them open and says nothing, which used to hang the cluster: downstream nodes got
no FSS, judged no frame and never ended. Now:

* **Heartbeat**: twice per frame time every node sends ``hb`` (a CONTROL message, a few
  bytes) to each peer it feeds (FSS successors, frame consumers; a sink to the sync PC) to
  which nothing else went in the last half frame time. A live upstream peer is therefore
  never silent for long.
* **Watch**: on the same tick a node looks at how many bytes came in from each peer it
  depends on (FSS predecessors and frame producers; the sync PC also watches the sinks). A
  peer silent for ``stall_frames`` frame times (``cluster.stall_frames``, default 2) is **stalled**: found within ``stall_frames + 1/2`` frame times of
  its last message. Reading the counters costs no work per message; the
  check runs after the loop's I/O callbacks, so our own stall cannot blame a peer whose
  bytes are waiting in the socket.
* **A required peer** stalled is logged and recorded at once; if it stays silent for
  ``stall_fail_s`` (``cluster.stall_fail_s``, default 1 s, and at least ``stall_frames``
  frame times) the node fails with ``PC N stalled: ...``: the frames due from the stall on
  get ``dropped:peer_stalled``, the rest ``dropped:cancelled``, and the sync PC aborts the
  cluster, so the run ends by itself with the frozen PC named (``rpv-sim`` kills the frozen
  process). If it speaks again before that, it is simply resumed. The grace is there
  because a busy 2-core host can starve a healthy process for longer than two frame times
  (the 8-process mocap job at load 5 had its integration node silent for 83 ms): a frozen
  peer then costs one grace of frames, and a starved one costs nothing but counted drops.
* **An optional peer** stalled is handled like a lost one, with reason ``peer_stalled``: its
  frames are marked skipped, the sync PC is told (``stalled``) so it re-routes the FSS
  around it and stops waiting for its ``done``. When bytes come from it again it is
  re-admitted (``resumed`` → the sync PC's ``rejoined`` broadcast), from a frame a few
  ticks ahead, exactly like a restarted node.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from typing import TYPE_CHECKING, Any

from rpv_async.node._verdict import PEER_STALLED
from rpv_async.wire import ControlKind

if TYPE_CHECKING:
    from rpv_async.node._service import Node

__all__ = ["PEER_STALLED", "Liveness"]

log = logging.getLogger(__name__)

#: Heartbeat and watch ticks per frame time. Two: a live peer that only heartbeats is silent
#: at most half a frame time plus its scheduling delay (<= 30 ms measured here), well under
#: the 2 frame times that make a stall; a stall is found within stall_frames + 1/2.
TICKS_PER_FRAME = 2
#: Floors for fast clocks: at 1,000 fps two frame times are 2 ms, less than one scheduling
#: hiccup of a busy host, and ticking every 0.5 ms cost the nodes more CPU than the frames
#: (the 2-node 1,000 fps benchmark lost 53 % of its frames). So the watch ticks at most
#: every TICK_MIN_S and a peer is stalled after at least STALL_MIN_S of silence; at 30 fps
#: neither floor applies (ticks 16.7 ms, stall after 66.7 ms).
TICK_MIN_S = 0.010
STALL_MIN_S = 0.060


class Liveness:
    """Heartbeats out, silence watch in (see the module docstring). Event-loop thread."""

    def __init__(self, node: Node) -> None:
        self.node = node
        conn, plan, me = node.conn, node.plan, node.me
        self.frames = conn.cluster.stall_frames
        fail_s = conn.cluster.stall_fail_s
        self.tick_s = max(node.period / TICKS_PER_FRAME, TICK_MIN_S)
        self.stall_ticks = math.ceil(max(self.frames * node.period, STALL_MIN_S)
                                     / self.tick_s - 1e-9)
        self.fail_ticks = max(self.stall_ticks, math.ceil(fail_s / self.tick_s - 1e-9))
        feeds = set(me.fss_to) | {c.pc for o in me.outputs.values() if not o.is_async
                                  for c in o.consumers}
        sinks = {pc for pc in conn.nodes if not _feeds_anyone(plan, pc)}
        if not feeds and not me.is_sync:
            feeds = {conn.cluster.sync}  # nobody depends on a sink but the sync PC's done
        depends = set(me.fss_from) | {s.pc for ispec in node.spec.inputs.values()
                                      for s in ispec.sources}
        if me.is_sync:
            depends |= sinks
        self.feeds = tuple(sorted(feeds - {node.pc}))
        self.depends = tuple(sorted(depends - {node.pc}))
        self._rx: dict[int, int] = {}
        self._tx: dict[int, int] = {}
        self._silent: dict[int, int] = {}
        self._last_heard: dict[int, float] = {}  # the tick that saw its last bytes
        self._heard_after: dict[int, float] = {}  # the tick before: they came after it
        self._prev_tick: float | None = None
        self.stalled: dict[int, float] = {}  # pc -> when it was last heard from
        self._failing: dict[int, float] = {}  # required pc stalled -> since (for fail_stalled)
        #: Frames filed as skipped because a stalled peer could not send them.
        self.stall_frames: set[int] = set()
        self.events: list[dict[str, Any]] = []
        self._timer: asyncio.TimerHandle | None = None
        self.heartbeats = 0

    # -- lifetime -----------------------------------------------------------------------
    def start(self, at: float) -> None:
        """Begin at monotonic time ``at`` (the epoch: FSS 0's due time)."""
        if not self.feeds and not self.depends:
            return
        loop = self.node.loop
        self._timer = loop.call_at(loop.time() + max(0.0, at - time.monotonic()), self._tick)

    def stop(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None

    # -- the tick -----------------------------------------------------------------------
    def _tick(self) -> None:
        node = self.node
        if node.stopping or node.control.finished:
            self._timer = None
            return
        self._timer = node.loop.call_later(self.tick_s, self._tick)
        rx: dict[int, int] = {}
        tx: dict[int, int] = {}
        for link in node.links.ep.links:
            pc = link.peer_pc
            if pc is not None:
                rx[pc] = rx.get(pc, 0) + link.transport.bytes_received
                tx[pc] = tx.get(pc, 0) + link.transport.bytes_sent
        for pc in self.feeds:
            if pc in tx and tx[pc] == self._tx.get(pc, -1) or pc not in self._tx:
                node.links.send_control(pc, ControlKind.HB)
                self.heartbeats += 1
            self._tx[pc] = tx.get(pc, 0)
        now = time.monotonic()
        prev, self._prev_tick = self._prev_tick, now
        for pc in self.depends:
            if pc not in rx or node.peer_loss.gone(pc) and pc not in self.stalled:
                continue  # no link (lost: _peer_loss's business)
            if rx[pc] != self._rx.get(pc):
                self._rx[pc] = rx[pc]
                self._silent[pc] = 0
                self._last_heard[pc] = now
                self._heard_after[pc] = now if prev is None else prev
                if pc in self.stalled:
                    self._resumed(pc, now)
                continue
            self._silent[pc] = silent = self._silent.get(pc, 0) + 1
            if silent >= self.stall_ticks and pc not in self.stalled:
                self._stalled(pc, now)
            if pc in self._failing and silent >= self.fail_ticks:
                self._fail(pc, now)

    # -- outcomes -----------------------------------------------------------------------
    def _stalled(self, pc: int, now: float) -> None:
        node = self.node
        heard = self._last_heard.get(pc, now - self.stall_ticks * self.tick_s)
        self.stalled[pc] = heard
        silent_ms = (now - heard) * 1000
        # Its last bytes came after the tick before ``heard``: frames due from then on are
        # the ones it may have failed to send.
        since = self._heard_after.get(pc, heard)
        reason = (f"PC {pc} stalled: no FSS, data or heartbeat from it for {silent_ms:.0f} ms "
                  f"({self.frames} frame times at {node.rate:g} fps); is it frozen or hung?")
        log.warning("node.peer_stalled pc=%d peer=%d silent_ms=%.0f", node.pc, pc, silent_ms)
        self.events.append({"pc": pc, "event": "stalled", "silent_ms": round(silent_ms, 1),
                            "frame": node.last_fss - node.me.lag})
        if pc in node.peer_loss.optional:
            self.report(pc, ControlKind.STALLED, reason)
            if not node.me.is_sync:
                node.links.send_control(node.conn.cluster.sync, ControlKind.STALLED,
                                        {"pc": pc, "reason": reason})
            return
        self._failing[pc] = since  # fails after stall_fail_s unless it speaks again
        if self.fail_ticks <= self.stall_ticks:
            self._fail(pc, now)

    def _fail(self, pc: int, now: float) -> None:
        node = self.node
        since = self._failing.pop(pc)
        silent_ms = (now - self.stalled[pc]) * 1000
        reason = (f"PC {pc} stalled: no FSS, data or heartbeat from it for {silent_ms:.0f} ms "
                  f"(stalled after {self.frames} frame times at {node.rate:g} fps, given up "
                  f"after {self.fail_ticks * self.tick_s * node.rate:g}); is it frozen or "
                  "hung?")
        node.fail_stalled(reason, since=since)

    def _resumed(self, pc: int, now: float) -> None:
        node = self.node
        del self.stalled[pc]
        self._failing.pop(pc, None)
        log.warning("node.peer_resumed pc=%d peer=%d", node.pc, pc)
        self.events.append({"pc": pc, "event": "resumed", "frame": node.last_fss - node.me.lag})
        if pc in node.peer_loss.optional:
            if node.me.is_sync:
                self.report(pc, ControlKind.RESUMED, "")
            else:
                node.links.send_control(node.conn.cluster.sync, ControlKind.RESUMED, {"pc": pc})

    def report(self, pc: int, kind: str, reason: str) -> None:
        """An optional ``pc`` stalled or resumed (seen here, or reported to the sync PC)."""
        node = self.node
        loss = node.peer_loss
        if kind == ControlKind.STALLED:
            if loss.on_lost(pc, reason, skip=PEER_STALLED):
                node.control.check_done()
            return
        if not node.me.is_sync or not loss.gone(pc):
            return
        from rpv_async.node._peer_loss import JOIN_AHEAD

        frame = node.last_fss + JOIN_AHEAD - node.plan.node(pc).lag
        for other in node.conn.nodes:
            if other not in (node.pc, pc):
                node.links.send_control(other, ControlKind.REJOINED, {"pc": pc, "frame": frame})
        loss.on_rejoined(pc, frame)

    def outcome(self, frame: int, outcome: str) -> str:
        """The verdict outcome of ``frame``: ``dropped:upstream`` becomes
        ``dropped:peer_stalled`` when it is a stalled peer's frame that never came."""
        if outcome == "dropped:upstream" and frame in self.stall_frames:
            self.stall_frames.discard(frame)
            return f"dropped:{PEER_STALLED}"
        return outcome

    def summary(self) -> dict[str, Any] | None:
        if not self.events:
            return None
        return {"stall_frames": self.frames,
                "stall_fail_frames": round(self.fail_ticks * self.tick_s * self.node.rate, 3),
                "events": self.events,
                "stalled_now": sorted(self.stalled)}


def _feeds_anyone(plan: Any, pc: int) -> bool:
    me = plan.node(pc)
    return bool(me.fss_to) or any(o.consumers for o in me.outputs.values() if not o.is_async)
