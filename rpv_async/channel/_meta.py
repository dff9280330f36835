"""What travels with a frame (:class:`FrameMeta`) and what a consumer gets (:class:`ReceivedFrame`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rpv_async.wire import FLAG_INCOMPLETE

__all__ = ["FLAG_INCOMPLETE", "FrameMeta", "ReceivedFrame"]


@dataclass(slots=True)
class FrameMeta:
    """Per-frame facts carried on the wire.

    Attributes:
        frame: frame number ``t`` (the FSS number the sources captured it on).
        capture_ts: capture time, ``time.monotonic()`` seconds on the source's clock
            (CLOCK_MONOTONIC is shared by all processes of one host).
        hops: ``(pc, timestamp)`` per node the frame passed, oldest first; the node layer
            appends its own hop (the channel transmits the list unchanged).
        flags: bit set, e.g. :data:`FLAG_INCOMPLETE` for a partial/fallback result.
    """

    frame: int
    capture_ts: float = 0.0
    hops: list[tuple[int, float]] = field(default_factory=list)
    flags: int = 0


class ReceivedFrame:
    """One frame as a consumer sees it.

    ``array`` is read-only: on the same host it is a view straight into the producer's
    shared-memory send buffer, across hosts a view of our own receive buffer. It stays valid
    until :meth:`release`, which returns the buffer (sends the CREDIT); after that the producer
    may overwrite it. ``release`` is idempotent and may be called from any thread (e.g. a
    worker running the user task); everything else belongs to the event-loop thread.
    ``sent_ts`` is when the producer published it and ``arrival`` when it became readable
    here (``time.monotonic()`` seconds; a consumer that delays a frame on purpose may move
    it). ``source`` is the tag the consumer put on its :class:`InputChannel` (the node: the
    producer output the edge comes from), so the node files this object as it is.
    """

    __slots__ = ("_release", "arrival", "array", "edge", "index", "meta", "released",
                 "sent_ts", "source")

    def __init__(self, meta: FrameMeta, array: NDArray[Any], index: int, sent_ts: float,
                 arrival: float, edge: str, release: Callable[[ReceivedFrame], None],
                 source: Any = None) -> None:
        self.meta = meta
        self.array = array
        self.index = index
        self.sent_ts = sent_ts
        self.arrival = arrival
        self.edge = edge
        self.source = source
        self.released = False
        self._release = release

    @property
    def frame(self) -> int:
        return self.meta.frame

    def release(self) -> None:
        """Give the buffer back to the producer (idempotent; never blocks)."""
        if not self.released:
            self.released = True
            self._release(self)

    def __enter__(self) -> ReceivedFrame:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    def __repr__(self) -> str:
        return (f"ReceivedFrame(edge={self.edge!r}, frame={self.meta.frame}, index={self.index}, "
                f"shape={self.array.shape}, dtype={np.dtype(self.array.dtype).name})")
