"""The frame policy's actions: what :mod:`rpv_async.node._policy` asks the driver
(:mod:`rpv_async.node._dpm`) to do. Small frozen dataclasses, carried out in list order."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = [
    "FULL_FAIL", "FULL_WAIT", "NO_ACTIONS", "Abandon", "Action", "Cancel", "Discard", "Drop",
    "KeepPrevious", "Prune", "Publish", "SendFallback", "Start", "WakeAt", "describe",
]

#: ``Start.if_full``: wait for a free send buffer (complete_queuing backpressure) ...
FULL_WAIT = "wait"
#: ... or fail the node (complete_queuing with ``on_full: error``). Any other value is the
#: reason the frame is dropped with when no buffer is free.
FULL_FAIL = "fail"


@dataclass(frozen=True, slots=True)
class _OneFrame:
    frame: int


@dataclass(frozen=True, slots=True)
class _FrameTurn:
    """A frame due at ``due`` whose FSS arrived at ``fss``; ``arrivals``: input name -> when
    its due frame became readable."""

    frame: int
    fss: float
    due: float
    arrivals: dict[str, float]


@dataclass(frozen=True, slots=True)
class Start(_FrameTurn):
    """Run ``user`` for ``frame``."""

    if_full: str  # FULL_WAIT, FULL_FAIL or the drop reason


class Prune(_OneFrame):
    """Release the frames no ``user`` call needs once ``frame`` is decided."""

    __slots__ = ()


@dataclass(frozen=True, slots=True)
class Drop:
    """Judge ``frame`` ``dropped:<reason>`` and tell consumers it will not come."""

    frame: int
    reason: str
    fss: float
    arrivals: dict[str, float] | None = None


@dataclass(frozen=True, slots=True)
class Publish:
    """Send ``frame``'s outputs: now if the DSM is idle, else in order behind it
    (``via_dsm``: always through the DSM queue, the overlap send at the next FSS)."""

    frame: int
    via_dsm: bool = False


@dataclass(frozen=True, slots=True)
class Discard:
    """``user`` skipped ``frame``: give its buffers back, judge it ``dropped:<reason>``."""

    frame: int
    reason: str


@dataclass(frozen=True, slots=True)
class SendFallback(_FrameTurn):
    """Send the fallback of ``frame`` marked INCOMPLETE (``aborted``: its ``user`` call
    was cancelled at the deadline and its partial output exists)."""

    aborted: bool


class Cancel(_OneFrame):
    """Set ``frame``'s cancelled flag (cooperative abort; its result will be discarded)."""

    __slots__ = ()


class Abandon(_OneFrame):
    """The late result of an aborted ``frame``: its buffers go back, nothing is sent."""

    __slots__ = ()


class KeepPrevious(_OneFrame):
    """Keep ``frame``'s outputs as the ``previous`` fallback."""

    __slots__ = ()


@dataclass(frozen=True, slots=True)
class WakeAt:
    """Call :meth:`FramePolicy.on_deadline` for ``frame`` at time ``at`` (replaces the
    previous wake-up)."""

    frame: int
    at: float


Action = Start | Prune | Drop | Publish | Discard | SendFallback | Cancel | Abandon \
    | KeepPrevious | WakeAt
NO_ACTIONS: list[Action] = []  # returned (never mutated) when nothing is to be done


def describe(actions: list[Action]) -> list[tuple[Any, ...]]:
    """Actions as short tuples (``("Drop", 3, "late_transfer")``), for tests and traces."""
    out: list[tuple[Any, ...]] = []
    for a in actions:
        if isinstance(a, Drop | Discard):
            out.append((type(a).__name__, a.frame, a.reason))
        else:
            out.append((type(a).__name__, a.frame))
    return out
