"""Types the node runtime shares between its data plane
(:mod:`rpv_async.node._channel_links`) and its DPM driver (:mod:`rpv_async.node._dpm`).

The node moves frames only through :mod:`rpv_async.channel` (memfd shared memory and a
descriptor over a Unix socket on one host, the payload received straight into the consumer's
pool over TCP). This module holds what the rest of the node needs to name from it:

* :class:`FrameMeta`, :class:`WriteSlot` and :class:`ReceivedFrame`, re-exported from the
  channel layer (one type each for the whole runtime: the DRM files the channel's received
  frame as it is, tagged with its source by the edge's :class:`~rpv_async.channel.InputChannel`);
* :func:`control_peers`, the PCs a node keeps a control link with;
* :data:`CONNECT_TIMEOUT`.
"""

from __future__ import annotations

from rpv_async.channel import FrameMeta, ReceivedFrame, WriteSlot
from rpv_async.config import Connection, Plan

__all__ = ["CONNECT_TIMEOUT", "FrameMeta", "ReceivedFrame", "WriteSlot", "control_peers"]

#: Seconds a node waits for its peers at start-up (connect, and be connected to).
CONNECT_TIMEOUT = 15.0


def control_peers(conn: Connection, plan: Plan, pc: int) -> set[int]:
    """The PCs node ``pc`` keeps a control link with (FSS, async data, start-up, completion):
    the sync PC, FSS and async neighbours, frame neighbours; the sync PC talks to everyone."""
    me = plan.node(pc)
    peers = {conn.cluster.sync} | set(me.fss_from) | set(me.fss_to)
    peers |= set(me.async_predecessors) | set(me.async_successors)
    peers |= set(me.predecessors) | set(me.successors)
    if me.is_sync:
        peers |= set(conn.nodes)
    peers.discard(pc)
    return peers
