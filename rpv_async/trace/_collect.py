"""What ``rpv-node --perfetto`` keeps while a node runs, and the document made of it after."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from rpv_async.node._verdict import Verdict
from rpv_async.trace._chrome import node_document

if TYPE_CHECKING:
    from rpv_async.node._service import Node

__all__ = ["TraceCollector"]


class TraceCollector:
    """Keeps every verdict (one list append per frame) for :meth:`document`."""

    def __init__(self) -> None:
        self.verdicts: list[Verdict] = []
        self.add = self.verdicts.append  # the on_verdict hook: no call layer of our own

    def document(self, node: Node) -> dict[str, Any]:
        """The node's Chrome trace (after its run; works after a failure too)."""
        s = node.summary()
        sync_host = node.plan.node(node.conn.cluster.sync).host
        # One host has one CLOCK_MONOTONIC: the offset is 0 exactly. The start-up handshake's
        # estimate errs by up to half its round trip, which start-up work stretches (18 ms
        # of "offset" measured between two processes of one host, RTT 37 ms).
        offset = 0.0 if node.me.host == sync_host else (node.control.clock_offset or 0.0)
        info = {
            "pc": node.pc, "keyword": node.spec.keyword, "lag": node.me.lag,
            "sync": node.me.is_sync,
            "period_s": node.period, "epoch": node.epoch,
            "clock_offset": offset, "clock_measured_ms": s.get("clock_offset_ms"),
            "clock_rtt_ms": s.get("clock_rtt_ms"), "host": node.me.host,
            "inputs": {name: sorted({ref.pc for ref in spec.sources})
                       for name, spec in node.spec.inputs.items()},
            "summary": {k: s.get(k) for k in ("due", "processed", "incomplete", "dropped",
                                               "queued", "stale_frames")},
        }
        return node_document(info, self.verdicts, node.fsm.late)
