"""Viewpoint selection: the camera pair that sees the subject most frontally (paper 3.5.2).

The paper measures the subject's orientation from the feet alone: seen from a virtual camera
straight above (drop the world Z coordinate), take the 2-D vector from the left foot to the
right foot, and for every camera the 2-D vector from the world origin to the camera centre.
A camera looks at the subject's front (or back) when the two vectors are at a right angle, so
of the *adjacent* pairs on the camera ring (6 cameras, 60 degrees apart, Fig. 16) it picks the
pair whose angles are closest to 90 degrees.

Beyond the paper: front and back both give a right angle; the left/right labels of the feet
tell them apart (the subject faces ``up x (right_foot - left_foot)``), and by default a pair
in front wins over the mirrored pair behind. Pass ``prefer_front=False`` for the paper's
criterion exactly.

Conventions: world frame Z up, metres (docs/ARCHITECTURE.md). Angles in radians.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["PairChoice", "camera_ring", "feet_camera_angles", "select_pair"]

# Below this top-view length (metres) the feet vector has no usable direction.
_MIN_FEET_SPAN = 1e-3


@dataclass(frozen=True, slots=True)
class PairChoice:
    """The chosen camera pair and the figures it was chosen from.

    Attributes:
        pair: indices (into the camera list) of the two adjacent cameras, in ring order.
        angles: ``(C,)`` angle in radians, in ``[0, pi]``, between the top-view feet vector
            and each camera's origin-to-centre vector; NaN for every camera when the feet
            were not usable.
        score: the pair's cost, ``|cos a_i| + |cos a_j|`` (0 = both exactly side-on to the
            feet, i.e. seeing the subject face-on); NaN when the feet were not usable.
        frontal: ``(C,)`` cosine between the subject's facing direction and each camera's
            direction (1 = the camera sees the subject's front square on; -1 = its back).
        from_feet: False when the feet were missing or on top of each other, in which case
            ``pair`` is the previous choice (or the first adjacent pair).
    """

    pair: tuple[int, int]
    angles: NDArray[np.float64]
    score: float
    frontal: NDArray[np.float64]
    from_feet: bool


def camera_ring(centers: ArrayLike, origin: ArrayLike = (0.0, 0.0, 0.0)) -> list[int]:
    """Order cameras around the subject by azimuth seen from above.

    Args:
        centers: ``(C, 3)`` camera centres, world metres.
        origin: the ring's centre (the world origin in the paper).

    Returns:
        Camera indices sorted by counter-clockwise azimuth about ``origin``; consecutive
        entries (and the last with the first) are the ring's adjacent pairs.
    """
    c = _as_points(centers, "centers")
    o = np.asarray(origin, dtype=np.float64).reshape(3)
    azimuth = np.arctan2(c[:, 1] - o[1], c[:, 0] - o[0])
    return [int(i) for i in np.argsort(azimuth, kind="stable")]


def feet_camera_angles(
    centers: ArrayLike,
    left_foot: ArrayLike,
    right_foot: ArrayLike,
    origin: ArrayLike = (0.0, 0.0, 0.0),
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Top-view angles between the feet vector and each camera direction (paper 3.5.2).

    Args:
        centers: ``(C, 3)`` camera centres (world metres).
        left_foot, right_foot: ``(3,)`` world positions; NaN if not known.
        origin: the world point the camera vectors start from (``p_w`` in the paper).

    Returns:
        ``(angles, frontal)``: ``angles`` ``(C,)`` in ``[0, pi]`` between ``p_r - p_l`` and
        ``p_c - p_w`` projected on the floor, and ``frontal`` ``(C,)`` the cosine between
        the subject's facing direction ``z x (p_r - p_l)`` and ``p_c - p_w``. Both are all
        NaN when a foot is unknown or the feet are less than 1 mm apart from above.
    """
    c = _as_points(centers, "centers")
    o = np.asarray(origin, dtype=np.float64).reshape(3)
    lf = np.asarray(left_foot, dtype=np.float64).reshape(3)
    rf = np.asarray(right_foot, dtype=np.float64).reshape(3)
    nan = np.full(len(c), np.nan)
    feet = (rf - lf)[:2]
    span = float(np.hypot(feet[0], feet[1]))
    if not np.isfinite(span) or span < _MIN_FEET_SPAN:
        return nan, nan.copy()
    feet /= span
    to_cam = c[:, :2] - o[:2]
    norms = np.hypot(to_cam[:, 0], to_cam[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        to_cam = to_cam / norms[:, None]
    cos = np.clip(to_cam @ feet, -1.0, 1.0)
    angles = np.arccos(cos)
    # The subject faces up x right, where right = the left-to-right foot direction.
    facing = np.array([-feet[1], feet[0]])
    frontal = np.clip(to_cam @ facing, -1.0, 1.0)
    return angles, frontal


def select_pair(
    centers: ArrayLike,
    left_foot: ArrayLike,
    right_foot: ArrayLike,
    *,
    origin: ArrayLike = (0.0, 0.0, 0.0),
    prefer_front: bool = True,
    previous: tuple[int, int] | None = None,
    ring: Sequence[int] | None = None,
    available: ArrayLike | None = None,
) -> PairChoice:
    """Choose the adjacent camera pair seen most frontally (paper 3.5.2, Fig. 16).

    Args:
        centers: ``(C, 3)`` camera centres, world metres, ``C >= 2``.
        left_foot, right_foot: ``(3,)`` world positions (typically the *predicted* ones, which
            the paper notes makes the switch between pairs smooth); NaN if unknown.
        origin: the ring centre ``p_w``.
        prefer_front: break the front/back symmetry of the paper's criterion in favour of
            pairs that see the subject's front (both cameras' ``frontal`` summed > 0).
        previous: the pair chosen last frame, kept when the feet give no direction.
        ring: camera indices in ring order; default :func:`camera_ring`. With two cameras
            the only pair is returned.
        available: ``(C,)`` bool, the cameras that delivered this frame; a pair with a
            missing camera is chosen only when no adjacent pair is complete.

    Returns:
        A :class:`PairChoice`.
    """
    c = _as_points(centers, "centers")
    if len(c) < 2:
        raise ValueError(f"select_pair: need at least 2 cameras, got centers of shape {c.shape}")
    order = list(ring) if ring is not None else camera_ring(c, origin)
    if sorted(order) != list(range(len(c))):
        raise ValueError(f"select_pair: ring {order} is not a permutation of 0..{len(c) - 1}")
    pairs = [(order[k], order[(k + 1) % len(order)]) for k in range(len(order))]
    if len(order) == 2:
        pairs = pairs[:1]
    angles, frontal = feet_camera_angles(c, left_foot, right_foot, origin)
    if not np.isfinite(angles).all():
        fallback = previous if previous is not None else pairs[0]
        return PairChoice(fallback, angles, float("nan"), frontal, from_feet=False)
    side = np.abs(np.cos(angles))
    costs = np.array([side[i] + side[j] for i, j in pairs])
    if available is not None:
        here = np.asarray(available, dtype=bool).reshape(len(c))
        incomplete = np.array([not (here[i] and here[j]) for i, j in pairs])
        costs = costs + np.where(incomplete, 16.0, 0.0)
    if prefer_front:
        # A pair behind the subject is only chosen when no pair is in front.
        behind = np.array([frontal[i] + frontal[j] <= 0.0 for i, j in pairs])
        costs = costs + np.where(behind, 4.0, 0.0)
    best = int(np.argmin(costs))
    i, j = pairs[best]
    return PairChoice((i, j), angles, float(side[i] + side[j]), frontal, from_feet=True)


def _as_points(values: ArrayLike, name: str) -> NDArray[np.float64]:
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name}: expected shape (C, 3), got {arr.shape}")
    return arr
