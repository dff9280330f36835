"""The node's control room: CONTROL and ASYNC messages, one handler per message kind.

Start-up (``ready`` with an NTP-style clock probe, ``clock``, ``epoch``), completion
(``done``, ``finish``), failure (``failed``, ``abort``) and the news about optional peers
(``rejoined``, ``skip``, ``stalled``, ``resumed``) arrive here as they are decoded, keyed by
:class:`rpv_async.wire.ControlKind` (a kind without a handler, e.g. the liveness ``hb``, only
counts as traffic). Async values are filed by input for ``user``'s next call. The room
keeps the cluster-protocol state: who is ready, who is done (the sync PC), the epoch and
finish futures, and the estimated clock offset to the sync PC.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from rpv_async.config import OutputSpec
from rpv_async.node._task import (
    AsyncInputs,
    AsyncValue,
    check_async_value,
    decode_value,
    encode_value,
)
from rpv_async.wire import ControlKind as K

if TYPE_CHECKING:
    from rpv_async.node._service import Node

__all__ = ["ControlRoom"]

log = logging.getLogger(__name__)

Handler = Callable[[int, dict[str, Any]], None]


class ControlRoom:
    """CONTROL and ASYNC messages of one node (see the module docstring)."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self.pc = node.pc
        self.is_sync = node.me.is_sync
        self.nodes = tuple(node.conn.nodes)
        self.ready: set[int] = set()
        self.done: dict[int, dict[str, Any]] = {}
        self.all_ready = asyncio.Event()
        self.epoch: asyncio.Future[float] | None = None
        self.finish: asyncio.Future[None] | None = None
        # Estimated (sync PC's clock - ours) and the round trip it was measured over, s.
        self.clock_offset: float | None = 0.0 if self.is_sync else None
        self.clock_rtt: float | None = None
        self.async_values: dict[str, deque[AsyncValue]] = {
            n: deque(maxlen=a.num) for n, a in node.spec.async_inputs.items()}
        self.async_delays: list[float] = []
        self.async_refused: dict[str, int] = {}  # "pc.output" -> values refused
        # (source PC, its async output) -> (its declaration, our async inputs it feeds)
        self.async_routes: dict[tuple[int, str], tuple[OutputSpec, list[str]]] = {}
        for iname, aspec in node.spec.async_inputs.items():
            for ref in aspec.sources:
                out = node.conn.node(ref.pc).outputs.get(ref.output)
                if out is not None and out.is_async:
                    route = self.async_routes.setdefault((ref.pc, ref.output), (out, []))
                    route[1].append(iname)
        self.loop: asyncio.AbstractEventLoop | None = None
        self.handlers: dict[str, Handler] = {
            K.READY: self._ready, K.CLOCK: self._clock, K.EPOCH: self._epoch,
            K.REJOINED: self._rejoined, K.SKIP: self._skip, K.DONE: self._done,
            K.FINISH: self._finish, K.FAILED: self._failed, K.ABORT: self._abort,
        }
        if self.is_sync:  # the news about optional peers that went silent
            self.handlers[K.STALLED] = self._stalled
            self.handlers[K.RESUMED] = self._resumed

    def begin(self, loop: asyncio.AbstractEventLoop) -> None:
        self.loop = loop
        self.epoch = loop.create_future()
        self.finish = loop.create_future()

    @property
    def started(self) -> bool:
        """Whether the epoch is known (the run has begun)."""
        return self.epoch is not None and self.epoch.done()

    @property
    def finished(self) -> bool:
        """Whether the cluster's ``finish`` has come."""
        return self.finish is not None and self.finish.done()

    # -- messages in --------------------------------------------------------------------
    def on_control(self, pc: int, kind: str, data: dict[str, Any]) -> None:
        handler = self.handlers.get(kind)
        if handler is not None:
            handler(pc, data)

    def on_async(self, pc: int, name: str, value: Any, ts: float) -> None:
        # A value the source's declaration does not allow is refused and counted, not
        # handed to the task (a broken or hostile peer; the sender checks its own too).
        route = self.async_routes.get((pc, name))
        try:
            if route is None:
                raise ValueError(f"PC {pc} sends no async output {name!r} to this node")
            decoded = decode_value(value)
            check_async_value(decoded, route[0], f"async {name!r} from PC {pc}")
        except ValueError as exc:
            self.async_refused[f"{pc}.{name}"] = self.async_refused.get(f"{pc}.{name}", 0) + 1
            log.warning("node.async_refused pc=%d peer=%d output=%s reason=%s",
                        self.pc, pc, name, exc)
            return
        item = AsyncValue(decoded, ts, pc)
        self.async_delays.append(time.monotonic() - ts)
        for iname in route[1]:
            self.async_values[iname].appendleft(item)

    def async_snapshot(self) -> AsyncInputs:
        values: dict[str, Any] = {}
        for name, aspec in self.node.spec.async_inputs.items():
            q = self.async_values[name]
            values[name] = (q[0] if q else None) if aspec.num == 1 else tuple(q)
        return AsyncInputs(values)

    def _ready(self, pc: int, data: dict[str, Any]) -> None:
        self.ready.add(pc)
        if "t0" in data:  # NTP-style: answer with our clock at receipt
            self.send(pc, K.CLOCK, {"t0": data["t0"], "t1": time.monotonic()})
        if self.is_sync and self.ready >= set(self.nodes):
            self.all_ready.set()
        self.node.peer_loss.sync_rejoin(pc)  # a lost node that restarted: it joins now

    def _clock(self, pc: int, data: dict[str, Any]) -> None:
        # offset = sync clock - ours, assuming a symmetric path (NTP's estimate).
        t2 = time.monotonic()
        t0, t1 = float(data["t0"]), float(data["t1"])
        self.clock_offset = t1 - (t0 + t2) / 2
        self.clock_rtt = t2 - t0

    def _epoch(self, pc: int, data: dict[str, Any]) -> None:
        if self.epoch is None or self.epoch.done():
            return
        if "join_fss" in data:  # we restarted: due from the join FSS's frame on
            self.node.rejoin_at(int(data["join_fss"]))
        self.epoch.set_result(float(data["epoch"]))

    def _rejoined(self, pc: int, data: dict[str, Any]) -> None:
        self.node.peer_loss.on_rejoined(int(data["pc"]), int(data["frame"]))

    def _skip(self, pc: int, data: dict[str, Any]) -> None:
        node = self.node
        for name, ispec in node.spec.inputs.items():
            if any(s.pc == pc and s.output == data["output"] for s in ispec.sources):
                node.book.skip(name, int(data["frame"]), str(data.get("reason", "upstream")))
                node.dpm.wake()

    def _done(self, pc: int, data: dict[str, Any]) -> None:
        self.done[pc] = data
        self.check_done()

    def _finish(self, pc: int, data: dict[str, Any]) -> None:
        if self.finish is not None and not self.finish.done():
            self.finish.set_result(None)

    def _failed(self, pc: int, data: dict[str, Any]) -> None:
        node = self.node
        reason = f"node {data.get('pc', pc)} failed: {data.get('reason')}"
        if self.is_sync and node.peer_loss.on_lost(int(data.get("pc", pc)), reason):
            self.check_done()  # an optional node: the others carry on
            return
        if self.is_sync:
            for other in self.nodes:
                if other not in (self.pc, pc):
                    self.send(other, K.ABORT, data)
        node.fail(reason)

    def _abort(self, pc: int, data: dict[str, Any]) -> None:
        self.node.fail(f"node {data.get('pc')} failed: {data.get('reason')}")

    def _stalled(self, pc: int, data: dict[str, Any]) -> None:
        self.node.liveness.report(int(data["pc"]), K.STALLED, str(data.get("reason", "")))

    def _resumed(self, pc: int, data: dict[str, Any]) -> None:
        self.node.liveness.report(int(data["pc"]), K.RESUMED, "")

    # -- messages out -------------------------------------------------------------------
    def send_async(self, name: str, value: Any) -> None:
        """Thread-safe: queue ``value`` on async output ``name`` (never blocks)."""
        node = self.node
        out = node.spec.outputs.get(name)
        if out is None or not out.is_async:
            raise KeyError(f"node {self.pc} has no async output {name!r}")
        check_async_value(value, out, f"node {self.pc} async output {name!r}")
        assert self.loop is not None
        self.loop.call_soon_threadsafe(self._send_async_now, name, encode_value(value),
                                       time.monotonic())

    def _send_async_now(self, name: str, payload: Any, ts: float) -> None:
        node = self.node
        for c in node.me.outputs[name].consumers:
            node.links.send_async(c.pc, name, payload, ts)

    def skip_downstream(self, frame: int, reason: str) -> None:
        """Tell consumers that ``frame`` will never come from us (they stop waiting)."""
        for name, oplan in self.node.me.outputs.items():
            if oplan.is_async:
                continue
            for c in oplan.consumers:
                if c.gets(frame):
                    self.send(c.pc, K.SKIP, {"output": name, "frame": frame, "reason": reason})

    def send(self, pc: int, kind: K, data: dict[str, Any] | None = None) -> None:
        self.node.links.send_control(pc, kind, data)

    def broadcast(self, kind: K, data: dict[str, Any]) -> None:
        """To every other node (the sync PC has a control link to each)."""
        for pc in self.nodes:
            if pc != self.pc:
                self.send(pc, kind, data)

    def report_to_sync(self, kind: K, data: dict[str, Any]) -> None:
        if self.is_sync:
            self.on_control(self.pc, kind, data)
        else:
            self.send(self.node.conn.cluster.sync, kind, data)

    def check_done(self) -> None:
        """Sync PC: when every node still alive is done, the run finishes."""
        expected = set(self.nodes) - self.node.peer_loss.gone_now()
        if self.is_sync and set(self.done) >= expected:
            self.broadcast(K.FINISH, {})
            self._finish(self.pc, {})
