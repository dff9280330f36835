"""Surviving the loss of an optional peer (``optional: true`` in the connection file).

A node normally fails when any link to a peer breaks. A peer marked ``optional`` may go away
(killed, crashed, its task failed) without stopping the cluster; :class:`PeerLoss` is the
node's record of such losses and of what follows from them:

* **Consumers** stop waiting for the lost producer's frames: from the frame the loss was
  noticed on, every due frame of an input that can no longer be complete is marked as
  skipped upstream (reason ``lost``), exactly as if the producer had sent a ``skip``. Under
  ``data_missing`` with ``min_sources`` an input whose remaining sources still meet the
  minimum is *not* marked: the DPM proceeds with the sources that arrived, and ``user`` sees
  the absent ones in ``inputs.missing`` (their tuple items are ``None``). No mode waits on a
  dead producer, so nothing hangs; its buffers' credits die with the link.
* **FSS forwarding**: a node whose every FSS predecessor is lost takes the FSS straight from
  the sync PC, and the sync PC sends it there (it has a control link to every node).
* **The sync PC** no longer waits for the lost node's ``done``, and a ``failed`` report from
  an optional node is a loss, not a reason to abort the cluster -- unless a node with
  ``min_sources`` is left with fewer live sources than that (and the lost one will not
  restart): then, :data:`QUORUM_GRACE_S` later, the run fails, its reason listing each lost
  source's own error.
* **Re-admission** (``restart: true``): peers re-open the links the restarted node expects
  (:meth:`rpv_async.node._channel_links.ChannelLinks.reconnect`); the sync PC gives it the
  running epoch and a join frame, broadcasts ``rejoined``, and consumers expect its frames
  again from that frame.

Counters (in the node summary under ``peer_loss``): ``lost`` (pc → reason, frame noticed,
frame back from), ``frames_without`` (pc → due frames judged while it was gone),
``degraded`` (frames ``user`` ran with at least one source missing, lost or late) and
``missing_by_source`` (``"PC.output"`` → frames it was missing from).
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import time
from collections import Counter
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from rpv_async.config import ErrorMode
from rpv_async.node._task import TaskDef
from rpv_async.wire import ControlKind

if TYPE_CHECKING:
    from rpv_async.node._service import Node

__all__ = ["LostPeer", "PeerLoss"]

log = logging.getLogger(__name__)

#: The ``skipped`` reason filed for frames a lost producer will never send.
LOST = "lost"
#: A rejoining node's first FSS is this many ticks after the sync PC's latest: time for the
#: ``epoch``/``rejoined`` messages to reach it and its consumers before its first frame.
JOIN_AHEAD = 3
#: Sync PC: seconds between a loss that leaves a node short of its ``min_sources`` and the
#: run's failure, so that sources failing together are all named.
QUORUM_GRACE_S = 2.0


@dataclass
class LostPeer:
    """One loss of one peer. ``since``: first frame that may lack it; ``back_from``: first
    frame it sends again after rejoining (``None`` while gone)."""

    pc: int
    reason: str
    since: int
    at: float
    back_from: int | None = None
    skip: str = "lost"  # the reason its frames are filed under (LOST or peer_stalled)

    def gone_at(self, frame: int) -> bool:
        return frame >= self.since and (self.back_from is None or frame < self.back_from)


class PeerLoss:
    """The losses one node has seen (see the module docstring). Event-loop thread only,
    except :meth:`wrap`'s counter, which runs in the worker thread."""

    def __init__(self, node: Node) -> None:
        self.node = node
        conn = node.conn
        self.sync = conn.cluster.sync
        self.optional = frozenset(pc for pc, spec in conn.nodes.items()
                                  if spec.optional and pc != self.sync)
        self.history: list[LostPeer] = []
        self.current: dict[int, LostPeer] = {}  # the latest loss of each pc
        self.frames_without: Counter[int] = Counter()
        self.degraded = 0
        self.missing_by_source: Counter[str] = Counter()
        self.extra_fss_to: tuple[int, ...] = ()
        # input name -> (sources, need when all are expected is computed per frame)
        self._inputs = {name: ispec.sources for name, ispec in node.spec.inputs.items()}
        self._uses_minimum = (node.mode is ErrorMode.DATA_MISSING
                              and node.spec.min_sources is not None)
        self._quorum_timer: asyncio.TimerHandle | None = None  # sync PC: min_sources lost

    # -- queries ------------------------------------------------------------------------
    def restartable(self, pc: int) -> bool:
        """Whether a lost ``pc`` will be started again (``restart: true``, or the
        launcher's ``--restart-lost``): its peers then re-open their links to it."""
        return pc in self.optional and (self.node.conn.node(pc).restart
                                        or self.node.options.restart_lost)

    def gone(self, pc: int) -> bool:
        """Whether ``pc`` is lost now (and not rejoined)."""
        lp = self.current.get(pc)
        return lp is not None and lp.back_from is None

    def gone_at(self, pc: int, frame: int) -> bool:
        """Whether ``pc``'s frame ``frame`` will never come because ``pc`` was lost."""
        lp = self.current.get(pc)
        return lp is not None and lp.gone_at(frame)

    def gone_now(self) -> set[int]:
        return {pc for pc in self.current if self.gone(pc)}

    def accepts_fss_from(self, pc: int) -> bool:
        """FSS from ``pc`` counts: a planned predecessor, or the sync PC once every planned
        predecessor is lost."""
        fss_from = self.node.me.fss_from
        if pc in fss_from:
            return True
        return pc == self.sync and bool(fss_from) and all(self.gone(p) for p in fss_from)

    # -- events -------------------------------------------------------------------------
    def on_lost(self, pc: int, why: str, *, skip: str = LOST) -> bool:
        """A link to ``pc`` broke (or ``pc`` reported a failure). True when ``pc`` is
        optional and the node carries on; False when the node must fail."""
        if pc not in self.optional:
            return False
        if self.gone(pc):
            return True  # its other links closing
        node = self.node
        decided = node.dpm.decided
        since = max(decided + 1, 0)
        lp = LostPeer(pc, why, since, time.monotonic(), skip=skip)
        self.current[pc] = lp
        self.history.append(lp)
        log.warning("node.peer_lost pc=%d peer=%d frame=%d reason=%s", node.pc, pc, since, why)
        # Frames already due but not yet decided: stop waiting for pc's part now.
        for f in range(since, node.last_fss - node.me.lag + 1):
            self.mark(f)
        node.dpm.wake()
        if node.me.is_sync:
            self._update_fss_routes()
        if self.restartable(pc):
            node.links.reconnect(pc)  # the restarted node waits for our links before it says ready
        if (node.me.is_sync and not self.restartable(pc) and self._quorum_timer is None
                and self.quorum_broken() is not None):
            # Fail, but not at once: sources failing together (a bad shared arg, every
            # camera's pre) each get to report their own error first.
            self._quorum_timer = asyncio.get_running_loop().call_later(
                QUORUM_GRACE_S, self._fail_quorum)
        return True

    def _fail_quorum(self) -> None:
        node = self.node
        reason = self.quorum_broken()
        if reason is None:
            return
        log.error("node.quorum_lost pc=%d reason=%s", node.pc, reason)
        for other in node.conn.nodes:
            if other != node.pc and not self.gone(other):
                node.links.send_control(other, ControlKind.ABORT, {"pc": node.pc, "reason": reason})
        node.fail(reason)

    def quorum_broken(self) -> str | None:
        """Sync PC: why the run cannot go on -- a node with ``min_sources`` whose sources
        still alive are fewer (each lost source's own reason listed) -- or None. A source
        that may restart counts as alive."""
        conn = self.node.conn
        for pc in sorted(conn.nodes):
            spec = conn.node(pc)
            if spec.min_sources is None or self.gone(pc):
                continue
            sources = sorted({ref.pc for i in spec.inputs.values() for ref in i.sources})
            lost = [s for s in sources if self.gone(s) and not self.restartable(s)]
            alive = len(sources) - len(lost)
            if alive < spec.min_sources:
                errors = "; ".join(f"PC {s}: {self.current[s].reason}" for s in lost)
                return (f"{alive} of {len(sources)} sources alive, min_sources "
                        f"{spec.min_sources} (PC {pc}); {errors}")
        return None

    def sync_rejoin(self, pc: int) -> bool:
        """Sync PC, on ``ready`` from ``pc``: if it is a lost node that restarted, give it
        the running epoch and a join FSS, and tell every node from which frame it sends
        again. True when ``pc`` rejoined."""
        node = self.node
        if not node.me.is_sync or node.epoch is None or not self.gone(pc):
            return False
        join_fss = node.last_fss + JOIN_AHEAD
        frame = join_fss - node.plan.node(pc).lag
        node.links.send_control(pc, ControlKind.EPOCH, {"epoch": node.epoch, "join_fss": join_fss})
        for other in node.conn.nodes:
            if other not in (node.pc, pc):
                node.links.send_control(other, ControlKind.REJOINED, {"pc": pc, "frame": frame})
        self.on_rejoined(pc, frame)
        return True

    def on_rejoined(self, pc: int, frame: int) -> None:
        """``pc`` sends again from ``frame`` on (the sync PC's ``rejoined`` broadcast)."""
        lp = self.current.get(pc)
        if lp is None or lp.back_from is not None:
            return
        lp.back_from = max(frame, lp.since)
        log.warning("node.peer_rejoined pc=%d peer=%d frame=%d", self.node.pc, pc, frame)
        # Frames from its return on that were marked already: judge them afresh.
        node = self.node
        for name in self._inputs:
            skipped = node.book.skipped[name]
            marked = [f for f, why in skipped.items() if why == lp.skip and f >= lp.back_from]
            for f in marked:
                del skipped[f]
            for f in marked:
                self.mark(f)
        if node.me.is_sync:
            self._update_fss_routes()

    def on_fss(self, t: int) -> None:
        """Called for each new FSS before the DPM sees it: file its due frame's lost parts."""
        if self.current:
            self.mark(t - self.node.me.lag)

    def mark(self, frame: int) -> None:
        """Mark ``frame`` as skipped upstream on every input that cannot be complete
        enough without its lost sources."""
        node = self.node
        if frame < 0:
            return
        without: set[int] = set()
        for name, sources in self._inputs.items():
            expected = [s for s in sources if node.due.produces(s.pc, frame)]
            gone = [s for s in expected if self.gone_at(s.pc, frame)]
            if not gone:
                continue
            have = {rf.source for rf in node.book.store[name].get(frame, [])}
            without.update(s.pc for s in gone if s not in have)  # (sent before it died?)
            need = len(expected)
            if self._uses_minimum:
                need = min(need, int(node.spec.min_sources or need))
            if len(expected) - len(gone) < need:
                skip = self.current[gone[0].pc].skip
                node.book.skipped[name].setdefault(frame, skip)
                if skip != LOST:  # a stalled peer's: the verdict says peer_stalled
                    node.liveness.stall_frames.add(frame)
        for pc in without:  # once per frame, however many of our inputs it feeds
            self.frames_without[pc] += 1

    def _update_fss_routes(self) -> None:
        """Sync PC: nodes whose every FSS predecessor is gone get the FSS from us."""
        plan = self.node.plan
        extra = []
        for pc in sorted(self.node.conn.nodes):
            if pc == self.sync or self.gone(pc):
                continue
            fss_from = plan.node(pc).fss_from
            if fss_from and self.sync not in fss_from and all(self.gone(p) for p in fss_from):
                extra.append(pc)
        if extra != list(self.extra_fss_to):
            log.warning("node.fss_rerouted pc=%d direct=%s", self.node.pc, extra)
        self.extra_fss_to = tuple(extra)

    # -- counting -----------------------------------------------------------------------
    def wrap(self, task: TaskDef) -> TaskDef:
        """``task`` with a ``user`` that counts frames run with sources missing (only for
        nodes with a gathering input; others get ``task`` back)."""
        user = task.user
        if user is None or not any(len(s) > 1 for s in self._inputs.values()):
            return task

        def counted(inputs: Any, outputs: Any, async_inputs: Any, state: Any) -> None:
            missing = getattr(inputs, "missing", None)
            if missing:
                self.degraded += 1
                for sources in missing.values():
                    for s in sources:
                        self.missing_by_source[str(s)] += 1
            user(inputs, outputs, async_inputs, state)

        return dataclasses.replace(task, user=counted)

    def summary(self) -> dict[str, Any] | None:
        """The ``peer_loss`` part of the node summary (``None`` when there is nothing)."""
        if not self.history and not self.degraded:
            return None
        return {
            "lost": [{"pc": lp.pc, "reason": lp.reason, "since": lp.since,
                      "back_from": lp.back_from} for lp in self.history],
            "frames_without": {str(pc): n for pc, n in sorted(self.frames_without.items())},
            "degraded": self.degraded,
            "missing_by_source": dict(sorted(self.missing_by_source.items())),
        }
