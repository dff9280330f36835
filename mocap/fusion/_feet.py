"""Where a camera's silhouette foot point lies relative to the 3-D foot point (beyond the paper).

The 2-D trackers do not see a foot's centre: they take the centroid of the silhouette
pixels within ``foot_height`` (0.085 of the person's image height) of the lowest row of each
foot's blob, splitting a blob that holds both feet between the predictions
(``mocap.track2d.feet_with_doubt``). That centroid is a fixed function of the legs as the
camera sees them -- the foot's length shows from the side and not from the front, the
shank's bottom fills the band above the ankle, the other foot takes its share of a common
blob -- so it lies off the projection of the foot point (the ankle-to-toe midpoint,
``mocap.body``) by a view-dependent offset of 1-3 px on the studio, which three or four
views turn into 20-30 mm of 3-D error that does not average out (a standing subject's feet
keep the same offsets frame after frame).

:func:`foot_offsets` predicts that offset by synthesis (the paper's "analysis by
synthesis", 3.3.5, applied to the feet): the figure's lower legs and feet (the body
model's capsules) are drawn per camera into a small mask -- a capsule's outline is the
2-D capsule of its projected axis, radius ``f r / depth`` at the mean depth of its ends --
and the trackers' own foot rule is run on it with the predictions the trackers had. With
the true figure it reproduces the tracker's foot point on the studio's noise-free
silhouette to within 1 px (median under 0.5 px; tests/mocap/test_fusion_feet.py), and it
takes ~40 % off the real trackers' 2-D foot error in the used views (median 1.2-1.5 ->
0.6-1.1 px per motion; true figure, the predictions the trackers had). :func:`foot_pan` gives the figure's pan: a foot's offsets
depend on where its toes point.

The integration node (:class:`mocap.pipeline.Integrator`, ``foot_model``) fits the figure
to the frame's points as the trackers' raw feet give them (not to corrected ones: fed its
own correction the figure locked onto wrong feet -- a standing subject's feet 40-60 mm off
for 80 frames), moves each camera's feet by ``-offset`` and fuses again.

Cost (6 cameras, shared 2-core box): ~1 ms a frame, most of it the trackers' foot rule
(``feet_with_doubt``, ~0.12 ms a camera).

Conventions: world metres, Z up; OpenCV pixels (pixel centres at integer coordinates);
points in ``mocap.body.POINT_NAMES`` order.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import cv2
import numpy as np
from numpy.typing import NDArray

from mocap.geometry import CameraGroup

__all__ = ["feet_moved", "foot_offsets", "foot_pan"]

# The parts a foot blob is made of, left then right (POINT_NAMES' foot order); each foot
# part runs ankle -> toe, and the foot point is its midpoint.
_SEGS = (("left_lower_leg", "left_foot"), ("right_lower_leg", "right_foot"))
# The tracker's feet band is the lowest 0.16 of the person's image height.
_BAND = 0.2
# cv2 drawing at 1/16 px, like any sub-pixel capsule rasteriser; windows beyond this many
# pixels (a camera very close to the feet) are not modelled.
_SHIFT = 4
_ONE = 1 << _SHIFT
_MAX_WINDOW = 400


def foot_offsets(
    cameras: Sequence[Any] | CameraGroup,
    model: Any,
    joints: Any,
    predicted_uv: NDArray[np.float64] | None = None,
    wanted: NDArray[np.bool_] | None = None,
) -> NDArray[np.float64]:
    """Per camera and foot, the tracker's foot point minus the projected foot point (px).

    Args:
        cameras: the C cameras (``mocap.geometry.Camera`` objects or a ``CameraGroup``).
        model: the ``mocap.body.BodyModel`` (its ``segments`` give the radii).
        joints: the figure's ``mocap.body.Joints`` or ``(J, 3)`` positions (metres), e.g.
            the model fitted to the predicted points.
        predicted_uv: ``(C, 2, 2)`` the (left, right) foot predictions the trackers get
            (pixels; they pick a blob's pixels when both feet share one; NaN = none);
            default the figure's projected foot points.
        wanted: ``(C,)`` bool, the cameras to model (default all); the others are NaN.

    Returns:
        ``(C, 2, 2)`` offsets ``(du, dv)`` in pixels for (left, right) foot *label*: the
        synthetic tracker's foot point for that label minus the projection of the figure's
        foot of that side. Where the predictions make a tracker hand a label the other
        foot, the offset is that large, and subtracting it from the real tracker's point
        puts the label back on its foot. NaN where the figure is unknown or behind a
        camera, or the synthetic tracker found no foot.
    """
    from mocap.track2d import feet_with_doubt

    pos = np.asarray(getattr(joints, "positions", joints), dtype=np.float64)
    group = cameras if isinstance(cameras, CameraGroup) else CameraGroup(cameras)
    c = len(group)
    out = np.full((c, 2, 2), np.nan)
    if not np.isfinite(pos).all():
        return out
    table = _tables(model)
    feet = 0.5 * (pos[table.ankles] + pos[table.toes])  # (2, 3) the foot points
    world = np.concatenate([pos, feet])
    uv = group.project(world)  # (C, J + 2, 2)
    depth = group.depth(world)  # (C, J + 2)
    j = len(pos)
    focal = _focal(group)
    # Pixel radius of each part at the mean depth of its ends, as a camera images a limb.
    seg_depth = depth[:, table.seg_ends].sum(axis=2)  # (C, S)
    with np.errstate(divide="ignore", invalid="ignore"):
        seg_r = 2.0 * focal[:, None] * table.seg_radius[None, :] / seg_depth
    seg_y = uv[:, table.seg_ends, 1]  # (C, S, 2)
    reach = np.where(table.seg_capsule[None, :], seg_r, 0.0)  # ellipsoids end at their joints
    person = np.max(seg_y.max(axis=2) + reach, axis=1) - np.min(seg_y.min(axis=2) - reach, axis=1)
    usable = np.isfinite(uv).all(axis=(1, 2)) & (depth > 0.05).all(axis=1) & np.isfinite(person)
    if wanted is not None:
        usable &= np.asarray(wanted, dtype=bool)
    leg_r = seg_r[:, table.leg_segments]  # (C, 4) shank, foot, shank, foot
    # Per camera, all at once: the window over the legs across, and from the lowest leg
    # pixel up as far as the tracker's feet band reaches (its 0.16 of the person's height,
    # with a margin); the legs' ends in window pixels (fixed point) and their widths.
    all_ends = uv[:, table.leg_ends]  # (C, 4, 2, 2)
    flat = all_ends.reshape(c, -1, 2)
    r_max = leg_r.max(axis=1)[:, None]
    with np.errstate(invalid="ignore"):
        los = np.floor(flat.min(axis=1) - r_max) - 2
        his = np.ceil(flat.max(axis=1) + r_max) + 2
        los[:, 1] = np.maximum(los[:, 1], his[:, 1] - np.ceil(_BAND * person) - 4)
    windows = (his - los).tolist()
    cams = [ci for ci in np.flatnonzero(usable).tolist()
            if 0 < int(windows[ci][0]) + 1 <= _MAX_WINDOW
            and 0 < int(windows[ci][1]) + 1 <= _MAX_WINDOW]
    if not cams:
        return out
    # Every camera's leg ends in window pixels (fixed point) and widths in one pass each.
    fixed_all = np.rint((all_ends[cams] - los[cams][:, None, None, :]) * _ONE).astype(
        np.int64).tolist()
    thick_all = np.maximum(1, np.rint(2.0 * leg_r[cams])).astype(np.int64).tolist()
    foot_uv = uv[:, j:]
    # NaN predictions stay NaN: a tracker without one falls back on its own rule (at the
    # start: facing the camera, the left foot on the image's right), and so does
    # feet_with_doubt here.
    pred_all = foot_uv if predicted_uv is None else np.asarray(predicted_uv, np.float64)
    shifted = pred_all - los[:, None, :]
    for ci, fixed, thick in zip(cams, fixed_all, thick_all, strict=True):
        width, height = int(windows[ci][0]) + 1, int(windows[ci][1]) + 1
        legs = np.zeros((2, height, width), np.uint8)
        for k, ((pa, pb), t) in enumerate(zip(fixed, thick, strict=True)):
            cv2.line(legs[k // 2], tuple(pa), tuple(pb), 255, t, cv2.LINE_8, _SHIFT)
        found, _, _, _ = feet_with_doubt(legs[0] | legs[1], shifted[ci], float(person[ci]))
        out[ci] = found + los[ci] - foot_uv[ci]
    return out


_FOCAL: dict[int, tuple[CameraGroup, NDArray[np.float64]]] = {}


def _focal(group: CameraGroup) -> NDArray[np.float64]:
    """``(C,)`` each camera's mean focal length (px), gathered once per group object."""
    cached = _FOCAL.get(id(group))
    if cached is not None and cached[0] is group:
        return cached[1]
    focal = np.array([0.5 * (float(cam.K[0, 0]) + float(cam.K[1, 1])) for cam in group])
    if len(_FOCAL) > 8:
        _FOCAL.clear()
    _FOCAL[id(group)] = (group, focal)
    return focal


class _Tables(NamedTuple):
    """A body model's part geometry as index arrays (see :func:`_tables`)."""

    seg_ends: NDArray[np.int64]  # (S, 2) joint indices of every part
    seg_radius: NDArray[np.float64]  # (S,) metres
    seg_capsule: NDArray[np.bool_]  # (S,) capsule (True) or ellipsoid
    leg_segments: NDArray[np.int64]  # (4,) part indices: left shank, foot, right shank, foot
    leg_ends: NDArray[np.int64]  # (4, 2) their joint indices
    ankles: NDArray[np.int64]  # (2,) left, right
    toes: NDArray[np.int64]  # (2,)


_TABLES: dict[int, tuple[Any, _Tables]] = {}


def _tables(model: Any) -> _Tables:
    """The part tables of ``model``, built once per model object."""
    cached = _TABLES.get(id(model))
    if cached is not None and cached[0] is model:
        return cached[1]
    segments = list(model.segments)
    names = [seg.name for seg in segments]
    legs = [names.index(n) for pair in _SEGS for n in pair]
    ends = np.array([[seg.ia, seg.ib] for seg in segments], dtype=np.int64)
    tables = _Tables(
        seg_ends=ends,
        seg_radius=np.array([float(seg.radius) for seg in segments]),
        seg_capsule=np.array([seg.shape == "capsule" for seg in segments]),
        leg_segments=np.array(legs, dtype=np.int64),
        leg_ends=ends[legs],
        ankles=ends[[legs[1], legs[3]], 0],
        toes=ends[[legs[1], legs[3]], 1],
    )
    if len(_TABLES) > 8:
        _TABLES.clear()
    _TABLES[id(model)] = (model, tables)
    return tables


def foot_pan(
    left: NDArray[np.float64],
    right: NDArray[np.float64],
    body_pan: float,
    *,
    weight: float = 0.3,
    gate: float = 0.8,
    min_apart: float = 0.1,
) -> float:
    """The body pan to fit the foot figure of :func:`foot_offsets` with (radians about +Z,
    0 = facing +X, as ``mocap.body``).

    A foot's offsets depend on where its toes point, i.e. on the body pan (the model's feet
    point along it). ``body_pan`` is the IK's estimate, from the hands' and the feet's
    left-right vectors (``mocap.body.IKConfig(estimate_pan=True)``); a raised arm tilts it
    by 5-10 degrees. The feet alone face ``up x (right - left)``, exact for a standing
    subject but noisy (a 15 mm error per foot on feet 0.2 m apart is ~5 degrees). The pan
    returned is ``body_pan`` moved ``weight`` of the way towards the feet's facing, unless
    the two differ by more than ``gate`` radians (crossed arms turn the hands' cue round,
    a mislabelled foot the feet's) or the feet are less than ``min_apart`` metres apart
    (NaN feet: not measured), in which case it is ``body_pan``.

    Measured on the studio (seed 0, 6 cameras, all motions, with the 2-D tracking before
    its shoe split; feet median / p95 mm): the IK's pan alone 15.2 / 44.4 and 14.5 / 41.3,
    nudged as here 14.1 / 41.1 and 13.3 / 33.3; the feet's facing alone (smoothed) left
    the standing subjects' feet 30-50 mm off in ``wave`` and ``reach`` (the corrected feet
    lock onto a wrong figure), and the true pan gave ~10 / 27.
    """
    lateral = (np.asarray(left, dtype=np.float64) - np.asarray(right, dtype=np.float64))[:2]
    span = float(np.hypot(lateral[0], lateral[1]))
    if not (np.isfinite(span) and span >= min_apart):
        return body_pan
    # Left minus right points to the subject's left; the facing is that turned -90 deg.
    facing = math.atan2(float(lateral[1]), float(lateral[0])) - 0.5 * math.pi
    step = math.remainder(facing - body_pan, 2.0 * math.pi)
    if abs(step) > gate:
        return body_pan
    return body_pan + weight * step


def feet_moved(
    uv: NDArray[np.float64],
    ok: NDArray[np.bool_],
    doubtful: NDArray[np.bool_] | None,
    offsets: NDArray[np.float64],
    hands_swapped: NDArray[np.bool_],
) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_] | None]:
    """The inputs of a second fusion pass: the trackers' observations with the feet moved.

    Args:
        uv: ``(C, 6, 2)`` the trackers' observations as they came (px).
        ok, doubtful: ``(C, 6)`` their usable and doubtful masks (``doubtful`` may be None).
        offsets: ``(C, 2, 2)`` :func:`foot_offsets` per (left, right) foot *label*; NaN
            leaves a foot as observed. Per label, not per true foot: the synthetic tracker
            had the real one's predictions and hands a blob to the same label (exchanging
            them for the cameras whose labels the first pass swapped: left foot p95 41 ->
            47 mm on the studio, feet median / p95).
        hands_swapped: ``(C,)`` the cameras whose hand labels the first pass exchanged;
            exchanged here too, so the second pass need only relabel the feet.

    Returns:
        ``(uv, ok, doubtful)``, copies.
    """
    out = np.array(uv, dtype=np.float64, copy=True)
    feet = out[:, 4:6]
    out[:, 4:6] = np.where(np.isfinite(offsets), feet - offsets, feet)
    ok2 = np.array(ok, dtype=bool, copy=True)
    doubt2 = None if doubtful is None else np.array(doubtful, dtype=bool, copy=True)
    cams = np.asarray(hands_swapped, dtype=bool)
    for arr in (out, ok2, doubt2):
        if arr is not None:
            arr[cams, 2:4] = arr[cams][:, [3, 2]]
    return out, ok2, doubt2
