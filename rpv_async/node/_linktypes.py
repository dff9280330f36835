"""Types the node runtime shares between its data plane
(:mod:`rpv_async.node._channel_links`) and its DPM (:mod:`rpv_async.node._modes`).

The node moves frames only through :mod:`rpv_async.channel` (memfd shared memory and a
descriptor over a Unix socket on one host, the payload received straight into the consumer's
pool over TCP). This module holds what the rest of the node needs to name from it:

* :class:`FrameMeta` and :class:`WriteSlot`, re-exported from the channel layer (one type
  each for the whole runtime);
* :class:`ReceivedFrame`, a received frame as the DPM files it (which source sent it, when it
  became readable, and the credit to return);
* :func:`control_peers`, the PCs a node keeps a control link with;
* :data:`CONNECT_TIMEOUT`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from numpy.typing import NDArray

from rpv_async.channel import FrameMeta, WriteSlot
from rpv_async.config import Connection, OutputRef, Plan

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


class ReceivedFrame:
    """A complete frame of one input, as the DRM files it for the DPM.

    ``meta`` is the channel's :class:`FrameMeta` (not copied: the channel makes a new one per
    frame and nobody mutates it); ``array`` is read-only (a view into the producer's
    shared-memory buffer, or our own receive buffer over TCP); ``source`` is the producer
    output it came from; ``arrival`` when it became readable here (``time.monotonic()`` s).
    ``release()`` returns the credit to the producer (idempotent; any thread).
    """

    __slots__ = ("_release", "arrival", "array", "meta", "source")

    def __init__(self, meta: FrameMeta, array: NDArray[Any], source: OutputRef, arrival: float,
                 release: Callable[[], None]) -> None:
        self.meta = meta
        self.array = array
        self.source = source
        self.arrival = arrival
        self._release: Callable[[], None] | None = release

    def release(self) -> None:
        rel, self._release = self._release, None
        if rel is not None:
            rel()
