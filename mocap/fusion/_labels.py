"""Left/right label consistency across cameras, before triangulation.

A 2-D tracker cannot always tell a left hand (or foot) from the right one: without a
prediction it has to assume the subject faces the camera, which is wrong for every camera
behind the subject, and a prediction that drifted can swap them too. Triangulating a
swapped view drags both points of the pair towards the middle. So, for each left/right pair
of points, before triangulation:

1. Cameras that see **both** points: every combination of "swap or keep" per camera (the
   first such camera is the reference, so 2^(n-1) combinations, at most 128 for 8 cameras)
   is triangulated by DLT, and the combination with the smallest total reprojection error
   wins if it clearly beats the labels as given (half the squared error, and 16 px^2 per
   camera less). This makes the labels consistent *with each other*.
2. The labelling as a whole may still be mirrored (left for right in every camera), and
   the trackers' rule for unpredicted blobs ("facing the camera, the left one is on the
   image's right") cannot say which: mirroring the labels *and* turning the subject round
   explains the same images. With a prediction, the orientation closer to the predicted
   points wins. Without one, a body cue: the feet (the centres of the feet) lie ahead of
   the torso, so the facing direction ``up x (right_foot - left_foot)`` must point from the
   torso towards them; the left hand is on the left foot's side. Where a cue is too weak
   (under 3 cm; hands within 0.01 m^2), the cameras' majority decides. Cameras that all
   agree are not overruled. The feet's cue beyond 5 cm (feet at least 0.1 m apart)
   overrules even the prediction (``overrule_feet``, default on; beyond the paper): a swap
   that every camera and the filter carry is otherwise never undone. Optionally
   (``overrule_hands``), hands clearly on the wrong
   sides (the hands' left-right vector against the feet's, product beyond 0.04 m^2, e.g.
   0.4 m by 0.1 m) are relabelled even against the prediction, which undoes a swap picked
   up while the hands crossed in front of the body once they are apart again. Always, hands
   more than 0.5 m apart across the feet's left-right axis on the wrong sides are
   relabelled (crossed arms put them at most 0.44 m apart that way round on the studio):
   a swap picked up at acquisition, carried by the prediction for good otherwise.
3. Cameras that see only **one** of the two points: the observation is relabelled when it
   reprojects much closer to the other point of the pair.

For a learned keypoint detector, :func:`fix_left_right_body` instead chooses one swap per
*view* for hands and feet together (such a model mirrors a whole view it sees from behind).

All vectorised through :func:`mocap.geometry.triangulation.triangulate_views`.
Conventions: pixels (OpenCV), metres, NaN = not observed.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mocap.geometry import CameraGroup
from mocap.geometry.triangulation import triangulate_views
from mocap.layout import FEET, HANDS

__all__ = ["LEFT_RIGHT_PAIRS", "LabelFix", "fix_left_right", "fix_left_right_body"]

# (left, right) point indices in POINT_NAMES order: hands, feet.
LEFT_RIGHT_PAIRS: tuple[tuple[int, int], ...] = (HANDS, FEET)

# Extra points for the label check's triangulation (uv, undistorted), each (C, M, 2); their
# solution (points (M, 3), errors (C, M), used (C, M)); per pair its flips and two points.
_Extra = tuple[NDArray[np.float64], NDArray[np.float64]]
_Solved = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]
_Answers = dict[int, tuple[NDArray[np.bool_], NDArray[np.float64]]]

# Most cameras whose swap combinations are enumerated; more are left as labelled.
_MAX_CAMERAS = 8
# Least gain in summed squared reprojection error (px^2 per camera) that justifies a relabel.
_MIN_GAIN_PX2 = 16.0


@dataclass(frozen=True, slots=True)
class LabelFix:
    """Observations with consistent left/right labels.

    Attributes:
        uv: ``(C, P, 2)`` the observations, relabelled.
        ok: ``(C, P)`` the usable-observation mask, relabelled along with ``uv``.
        swapped: ``(C, len(pairs))`` bool, which cameras had a pair's labels exchanged.
        xy: ``(C, P, 2)`` the undistorted normalised coordinates of ``uv`` (relabelled
            too), or None.
        extra: ``fix_left_right(extra=...)``'s columns triangulated: ``(points (M, 3),
            errors (C, M), used (C, M))``, or None.
    """

    uv: NDArray[np.float64]
    ok: NDArray[np.bool_]
    swapped: NDArray[np.bool_]
    xy: NDArray[np.float64] | None = None
    extra: _Solved | None = None


def fix_left_right(
    group: CameraGroup,
    uv: NDArray[np.float64],
    ok: NDArray[np.bool_],
    *,
    predicted: NDArray[np.float64] | None = None,
    relabel_px: float = 10.0,
    overrule_hands: bool = False,
    overrule_feet: bool = True,
    pairs: tuple[int, ...] = (0, 1),
    undistorted: NDArray[np.float64] | None = None,
    extra: _Extra | None = None,
) -> LabelFix:
    """Make the left/right labels of hands and feet consistent across cameras (module
    docstring). Points are in ``POINT_NAMES`` order (P = 6).

    Args:
        group: the C cameras.
        uv: ``(C, 6, 2)`` observations in pixels, NaN = not observed.
        ok: ``(C, 6)`` which observations are usable.
        predicted: ``(6, 3)`` predicted points (metres) to orient the labelling; NaN rows
            unknown.
        relabel_px: a one-sided observation is relabelled only when it lies at least this
            much closer (pixels) to the other point's reprojection.
        overrule_hands: let the hands' body cue overrule the prediction (module docstring,
            step 2). Off by default. Measured on the studio (6 cameras, all motions): it
            helped the ``cross`` motion only while occlusion prediction ignored the body
            (hands median 113 -> 22 mm); with the figure as occluders (the pipeline's
            default) ``cross`` is 12-14 mm without it and 24-27 mm with it, and because it
            leans on the feet's labels, which the 2-D trackers get wrong at times, pooled
            hands p95 goes from 23-35 mm to ~640 mm.
        pairs: which of :data:`LEFT_RIGHT_PAIRS` to check (0 hands, 1 feet); the others
            are left as labelled (e.g. hands already made consistent in an earlier pass).
        undistorted: ``(C, 6, 2)`` ``group.undistort_points(uv)`` when the caller has them
            (:func:`mocap.fusion.fuse_points` undistorts once per call for everything).
        extra: ``(uv (C, M, 2), undistorted (C, M, 2))`` more points for the label check's
            triangulation to solve in the same call (``fuse_points``: its first N-view
            round on the labels as given); returned as ``LabelFix.extra``.

    Returns:
        :class:`LabelFix` (copies; the inputs are not modified).
    """
    out_uv = np.array(uv, dtype=np.float64, copy=True)
    out_ok = np.array(ok, dtype=bool, copy=True)
    out_xy = (group.undistort_points(out_uv) if undistorted is None
              else np.array(undistorted, dtype=np.float64, copy=True))
    c = out_uv.shape[0]
    swapped = np.zeros((c, len(LEFT_RIGHT_PAIRS)), dtype=bool)
    torso = _torso(group, out_uv, out_ok, predicted)
    feet: NDArray[np.float64] | None = None
    # The swap-or-keep searches of both pairs in one triangulation: a pair's cameras that see
    # both of its points do not change with the other pair's relabelling.
    jobs = {q: np.flatnonzero(out_ok[:, a] & out_ok[:, b])[:_MAX_CAMERAS]
            for q, (a, b) in enumerate(LEFT_RIGHT_PAIRS) if q in pairs}
    jobs = {q: cams for q, cams in jobs.items() if len(cams) >= 2}
    searched, solved = _best_combinations(group, out_uv, out_xy, jobs, extra)
    # Feet first: their orientation cue needs only the torso; the hands' needs the feet.
    for q in (1, 0):
        if q not in pairs:
            continue
        a, b = LEFT_RIGHT_PAIRS[q]
        prior = None
        if predicted is not None and np.isfinite(predicted[[a, b]]).all():
            prior = np.asarray(predicted[[a, b]], dtype=np.float64)
        if q == 1:
            evidence = _feet_evidence(torso)
        else:
            evidence = _hands_evidence(feet)
        points: NDArray[np.float64] | None = prior
        if q in searched:
            flips, found = searched[q]
            weak = _FEET_FORWARD_MIN if q == 1 else _HANDS_AGREE_MIN
            if q == 1:
                strong = _FEET_OVERRULE if overrule_feet else None
            else:
                strong = _HANDS_OVERRULE if overrule_hands else None
            flips, mirrored = _orient(flips, found, prior, evidence, weak, strong)
            if q == 0 and not overrule_hands and _hands_far_wrong(
                    feet, found[::-1] if mirrored else found):
                flips, mirrored = ~flips, not mirrored
            points = found[::-1].copy() if mirrored else found
            for cam in jobs[q][flips].tolist():
                _swap(out_uv, out_ok, cam, a, b, out_xy)
                swapped[cam, q] = True
        if points is None or not np.isfinite(points).all():
            continue
        if q == 1:
            feet = points
        one = np.flatnonzero(out_ok[:, a] ^ out_ok[:, b])
        if not len(one):
            continue
        proj = group.project(points)  # (C, 2, 2): every camera at once
        for cam in one.tolist():
            k = a if out_ok[cam, a] else b
            other = b if k == a else a
            mine = float(np.linalg.norm(proj[cam, 0 if k == a else 1] - out_uv[cam, k]))
            theirs = float(np.linalg.norm(proj[cam, 1 if k == a else 0] - out_uv[cam, k]))
            if theirs + relabel_px < mine:
                for arr in (out_uv, out_xy):
                    arr[cam, other] = arr[cam, k]
                    arr[cam, k] = np.nan
                out_ok[cam, other], out_ok[cam, k] = True, False
                swapped[cam, q] = True
    return LabelFix(out_uv, out_ok, swapped, out_xy, solved)


# Evidence of a (left, right) labelling: positive = as labelled, negative = mirrored; None
# when the cue is not available. Under the weak threshold it does not decide; beyond the
# strong one (hands only) it overrules even the prediction.
_Evidence = Callable[[NDArray[np.float64]], float] | None
_FEET_FORWARD_MIN = 0.03  # metres
_HANDS_AGREE_MIN = 0.01  # square metres
# Hands >= ~0.3 m apart on the opposite sides to the feet: after hands crossed in front of
# the body the trackers (and so the prediction) can carry swapped labels; this recovers.
_HANDS_OVERRULE = 0.04  # square metres
# The foot points sit ~0.1 m ahead of the torso's vertical axis (the foot point is the
# ankle-to-toe midpoint); beyond 5 cm either way the labelling is known even against the
# prediction. Feet closer than _FEET_MIN_APART give no reliable facing direction.
_FEET_OVERRULE = 0.05  # metres
_FEET_MIN_APART = 0.10  # metres


def _torso(
    group: CameraGroup,
    uv: NDArray[np.float64],
    ok: NDArray[np.bool_],
    predicted: NDArray[np.float64] | None,
) -> NDArray[np.float64] | None:
    if predicted is not None and np.isfinite(predicted[0]).all():
        return np.asarray(predicted[0], dtype=np.float64)
    if ok[:, 0].sum() < 2:
        return None
    tri = triangulate_views(group, np.where(ok[:, :1, None], uv[:, :1], np.nan))
    point = tri.points[0]
    return point if np.isfinite(point).all() else None


def _feet_evidence(torso: NDArray[np.float64] | None) -> _Evidence:
    """The foot points (centres of the feet) lie ahead of the torso's vertical axis: the
    facing direction ``up x (right - left)`` should point from the torso to the feet."""
    if torso is None:
        return None

    def evidence(points: NDArray[np.float64]) -> float:
        lateral = (points[1] - points[0])[:2]
        norm = float(np.linalg.norm(lateral))
        if norm < _FEET_MIN_APART:
            return 0.0
        facing = np.array([-lateral[1], lateral[0]]) / norm
        ahead = 0.5 * (points[0] + points[1])[:2] - torso[:2]
        return float(facing @ ahead)

    return evidence


def _hands_evidence(feet: NDArray[np.float64] | None) -> _Evidence:
    """The left hand is on the same side of the body as the left foot (true unless the
    arms are crossed)."""
    if feet is None:
        return None
    feet_lateral = (feet[1] - feet[0])[:2]

    def evidence(points: NDArray[np.float64]) -> float:
        return float((points[1] - points[0])[:2] @ feet_lateral)

    return evidence


# Hands this far apart (metres, across the feet's left-right axis) on the wrong sides are
# mislabelled even against the prediction: a swap picked up at acquisition (a view seen from
# behind) that the prediction would otherwise carry for good. Arms crossed in front of the
# body put the hands at most 0.44 m apart the other way round (studio `cross`, two seeds);
# every other motion keeps them 0.40-0.62 m apart on their own sides.
_HANDS_FAR_WRONG = 0.5


def _hands_far_wrong(feet: NDArray[np.float64] | None, hands: NDArray[np.float64]) -> bool:
    """Whether the (left, right) ``hands`` are beyond :data:`_HANDS_FAR_WRONG` apart on the
    wrong sides of the body as the ``feet`` (left, right) say (feet 0.1 m apart or more)."""
    if feet is None or not (np.isfinite(feet).all() and np.isfinite(hands).all()):
        return False
    lateral = (feet[1] - feet[0])[:2]
    norm = float(np.linalg.norm(lateral))
    if norm < _FEET_MIN_APART:
        return False
    return float((hands[1] - hands[0])[:2] @ lateral) / norm <= -_HANDS_FAR_WRONG


def _swap(uv: NDArray[np.float64], ok: NDArray[np.bool_], cam: int, a: int, b: int,
          xy: NDArray[np.float64] | None = None) -> None:
    uv[cam, [a, b]] = uv[cam, [b, a]]
    ok[cam, [a, b]] = ok[cam, [b, a]]
    if xy is not None:
        xy[cam, [a, b]] = xy[cam, [b, a]]


@functools.cache
def _combinations(n: int) -> NDArray[np.bool_]:
    """``(2^(n-1), n)`` every swap-or-keep combination of ``n`` cameras, the first fixed
    (row 0: keep every label)."""
    combos = np.array(list(itertools.product((False, True), repeat=n - 1)), dtype=bool)
    combos = np.hstack([np.zeros((len(combos), 1), dtype=bool), combos])
    combos.setflags(write=False)
    return combos


def _best_combinations(
    group: CameraGroup, uv: NDArray[np.float64], xy: NDArray[np.float64],
    jobs: dict[int, NDArray[np.int64]], extra: _Extra | None = None,
) -> tuple[_Answers, _Solved | None]:
    """Per pair ``q`` of ``jobs`` (its cameras that see both points): the swap-or-keep
    combination over those cameras (first fixed) with the least total reprojection error,
    and its two points ``(2, 3)`` (a, b). Every pair's candidates are triangulated in one
    call; ``xy`` are ``uv`` undistorted (the candidates only rearrange them). ``extra``
    (``(uv, undistorted)`` of M more points) are solved with the labels as given, and
    returned second as ``(points, errors, used)`` (None without them)."""
    if not jobs and extra is None:
        return {}, None
    out, solved = _labels_as_given(group, uv, xy, jobs, extra)
    jobs = {q: cams for q, cams in jobs.items() if q not in out}
    if not jobs:
        return out, solved
    c = uv.shape[0]
    blocks_uv: list[NDArray[np.float64]] = []
    blocks_xy: list[NDArray[np.float64]] = []
    spans: list[tuple[int, NDArray[np.int64], NDArray[np.bool_], int, int]] = []
    start = 0
    for q, cams in jobs.items():
        a, b = LEFT_RIGHT_PAIRS[q]
        combos = _combinations(len(cams))
        h = len(combos)
        flip = combos.T[:, :, None]  # (n, H, 1)
        for src, blocks in ((uv, blocks_uv), (xy, blocks_xy)):
            block = np.full((c, 2 * h, 2), np.nan)
            sa, sb = src[cams, a][:, None], src[cams, b][:, None]  # (n, 1, 2)
            block[cams, :h] = np.where(flip, sb, sa)
            block[cams, h:] = np.where(flip, sa, sb)
            blocks.append(block)
        spans.append((q, cams, combos, start, h))
        start += 2 * h
    tri = triangulate_views(group, np.concatenate(blocks_uv, axis=1),
                            undistorted=np.concatenate(blocks_xy, axis=1))
    err_all = np.where(tri.used, tri.errors, 0.0) ** 2
    finite_all: NDArray[np.bool_] = np.asarray(np.isfinite(tri.points).all(axis=1))
    for q, cams, combos, s0, h in spans:
        err = err_all[:, s0:s0 + 2 * h]
        fin = finite_all[s0:s0 + 2 * h]
        cost = err[:, :h].sum(axis=0) + err[:, h:].sum(axis=0)
        cost = np.where(fin[:h] & fin[h:], cost, np.inf)
        best = int(np.argmin(cost))
        # Row 0 is "keep every label". Relabel only for a clear gain: two views always
        # explain either labelling nearly as well (only the epipolar constraint tells them
        # apart), and noise must not flip labels that were right.
        if not (cost[best] < 0.5 * cost[0] and cost[0] - cost[best] > _MIN_GAIN_PX2 * len(cams)):
            best = 0
        pts = tri.points[s0:s0 + 2 * h]
        out[q] = (combos[best].copy(), np.stack([pts[best], pts[h + best]]))
    return out, solved


def _labels_as_given(
    group: CameraGroup, uv: NDArray[np.float64], xy: NDArray[np.float64],
    jobs: dict[int, NDArray[np.int64]], extra: _Extra | None = None,
) -> tuple[_Answers, _Solved | None]:
    """The jobs of :func:`_best_combinations` whose search cannot relabel, answered
    without it: a relabel needs a gain of more than ``_MIN_GAIN_PX2`` per camera over the
    labels as given (row 0), so when row 0's own cost is no more than that, no combination
    can win and row 0 (keep every label) is the answer. Row 0 of every job is one small
    triangulation; on the studio that settles nearly every frame, so the 2^(n-1)
    candidates are triangulated only for a view that really is off. ``extra`` points
    (``(uv, undistorted)``, M of them) are solved in the same call, first, and returned
    as ``(points, errors, used)``."""
    c = uv.shape[0]
    order = list(jobs)
    m = 0 if extra is None else extra[0].shape[1]
    cand_uv = np.full((c, m + 2 * len(order), 2), np.nan)
    cand_xy = np.full((c, m + 2 * len(order), 2), np.nan)
    if extra is not None:
        cand_uv[:, :m], cand_xy[:, :m] = extra
    for k, q in enumerate(order):
        cams, pair = jobs[q], list(LEFT_RIGHT_PAIRS[q])
        cand_uv[cams, m + 2 * k:m + 2 * k + 2] = uv[cams][:, pair]
        cand_xy[cams, m + 2 * k:m + 2 * k + 2] = xy[cams][:, pair]
    tri = triangulate_views(group, cand_uv, undistorted=cand_xy)
    solved = None if extra is None else (tri.points[:m], tri.errors[:, :m], tri.used[:, :m])
    err = (np.where(tri.used, tri.errors, 0.0) ** 2).sum(axis=0)  # (M + 2 * jobs,)
    finite: NDArray[np.bool_] = np.asarray(np.isfinite(tri.points).all(axis=1), dtype=bool)
    out: dict[int, tuple[NDArray[np.bool_], NDArray[np.float64]]] = {}
    for k, q in enumerate(order):
        i = m + 2 * k
        cost = float(err[i] + err[i + 1])
        if finite[i] and finite[i + 1] and cost <= _MIN_GAIN_PX2 * len(jobs[q]):
            out[q] = (np.zeros(len(jobs[q]), dtype=bool), tri.points[i:i + 2].copy())
    return out, solved


def _orient(
    flips: NDArray[np.bool_],
    points: NDArray[np.float64],
    prior: NDArray[np.float64] | None,
    evidence: _Evidence,
    weak: float,
    strong: float | None,
) -> tuple[NDArray[np.bool_], bool]:
    """Choose between ``flips`` and its mirror (every camera swapped the other way).

    ``points`` (2, 3) are (left, right) under ``flips``. In order: the body cue when it is
    beyond ``strong``; closeness to ``prior`` (the predicted pair); if the cameras all
    agree, keep; the body cue when beyond ``weak``; the cameras' majority (ties: keep).
    Returns ``(flips per camera, mirrored)``; ``mirrored`` means the labelling's points are
    ``points`` exchanged."""
    mirror = ~flips
    value = evidence(points) if evidence is not None else 0.0
    if strong is not None and abs(value) >= strong:
        use_mirror = value < 0.0
    elif prior is not None:
        keep = np.linalg.norm(points - prior, axis=1).sum()
        swap = np.linalg.norm(points[::-1] - prior, axis=1).sum()
        use_mirror = bool(swap < keep)
    elif not flips.any():
        use_mirror = False  # the cameras agree: nothing to decide
    elif abs(value) >= weak:
        use_mirror = value < 0.0
    else:
        use_mirror = int(mirror.sum()) < int(flips.sum())
    return (mirror, True) if use_mirror else (flips, False)


# A learned detector labels a whole view at once: seen from behind, it takes the subject to
# face the camera and mostly swaps hands *and* feet together (on the studio, 4 cameras:
# whole-view swaps in most mislabelled views, a lone pair swapped in side views). Per-view
# squared reprojection error is capped (px^2) so one wrong landmark cannot outvote the rest.
_BODY_CAP_PX2 = 30.0 ** 2


def fix_left_right_body(
    group: CameraGroup,
    uv: NDArray[np.float64],
    ok: NDArray[np.bool_],
    *,
    predicted: NDArray[np.float64] | None = None,
    weights: NDArray[np.float64] | None = None,
) -> LabelFix:
    """Left/right labels for a learned 2-D detector, per view, minimising the multi-view
    reprojection error; views that mirror the whole body are the expected case.

    1. For hands and for feet apart: every "swap or keep" combination over the cameras
       that see both points of the pair (the first fixed; at most :data:`_MAX_CAMERAS`) is
       triangulated (DLT, vectorised); the cost is the squared reprojection error summed
       over views, capped per view at :data:`_BODY_CAP_PX2` and weighted by ``weights``
       (C, 6). The least cost wins.
    2. Each pair's winner is known up to a mirror (all its views the other way). The hands'
       mirror is the one under which most views swap hands and feet alike (the model's
       whole-view mirroring) when two or more views say so; else the hands' body cue (the
       left hand on the left foot's side, beyond 0.01 m^2); else the views (ties keep).
    3. The labelling as a whole (all four points) is then oriented as in
       :func:`fix_left_right`: the feet's body cue beyond 5 cm, else closeness to the
       predicted hands and feet, else the cue beyond 3 cm, else the views' majority.
    4. A view that sees only one point of a pair takes the label its pair partner's
       choice gave it in that view if the view saw the other pair, else the nearer
       reprojection (as :func:`fix_left_right`).
    """
    out_uv = np.array(uv, dtype=np.float64, copy=True)
    out_ok = np.array(ok, dtype=bool, copy=True)
    c = out_uv.shape[0]
    w = np.ones(out_ok.shape) if weights is None else np.asarray(weights, np.float64)
    flips = np.zeros((c, 2), dtype=bool)
    decided = np.zeros((c, 2), dtype=bool)
    points = np.full((2, 2, 3), np.nan)  # per pair, (left, right) under the flips
    for q, (a, b) in enumerate(LEFT_RIGHT_PAIRS):
        both = np.flatnonzero(out_ok[:, a] & out_ok[:, b])[:_MAX_CAMERAS]
        if len(both) < 2:
            continue
        f, pts = _capped_combination(group, out_uv, w, both, a, b)
        flips[both, q] = f
        decided[both, q] = True
        points[q] = pts
    # 2. The hands' mirror: agree with the feet in most views that decided both, when
    #    that is clear (two views or more); else the hands' body cue (the left hand on the
    #    left foot's side), when the feet are known; else the views, ties keeping.
    common = decided[:, 0] & decided[:, 1]
    agree = int((flips[common, 0] == flips[common, 1]).sum())
    margin = agree - (int(common.sum()) - agree)
    hands_cue = _hands_evidence(points[1] if np.isfinite(points[1]).all() else None)
    value = hands_cue(points[0]) if (hands_cue is not None
                                     and np.isfinite(points[0]).all()) else 0.0
    if abs(margin) >= 2:
        mirror_hands = margin < 0
    elif abs(value) >= _HANDS_AGREE_MIN:
        mirror_hands = value < 0.0
    else:
        mirror_hands = margin < 0
    if mirror_hands:
        flips[decided[:, 0], 0] = ~flips[decided[:, 0], 0]
        points[0] = points[0][::-1]
    # 3. Orientation of the whole labelling.
    torso = _torso(group, out_uv, out_ok, predicted)
    cue = _feet_evidence(torso)
    value = cue(points[1]) if (cue is not None and np.isfinite(points[1]).all()) else 0.0
    sides = [2, 3, 4, 5]
    prior = None
    if predicted is not None and np.isfinite(predicted[sides]).all():
        prior = np.asarray(predicted[sides], dtype=np.float64)
    found = points.reshape(4, 3)
    have = np.isfinite(found).all(axis=1)
    if abs(value) >= _FEET_OVERRULE:
        mirrored = value < 0.0
    elif prior is not None and have.any():
        keep = np.linalg.norm(found - prior, axis=1)[have].sum()
        swap = np.linalg.norm(found[[1, 0, 3, 2]] - prior, axis=1)[have].sum()
        mirrored = bool(swap < keep)
    elif abs(value) >= _FEET_FORWARD_MIN:
        mirrored = value < 0.0
    else:
        votes = flips[decided]
        mirrored = int((~votes).sum()) < int(votes.sum())
    if mirrored:
        flips[decided] = ~flips[decided]
        points = points[:, ::-1]
    # 4. One-sided views.
    for q, (a, b) in enumerate(LEFT_RIGHT_PAIRS):
        other = 1 - q
        for cam in np.flatnonzero(out_ok[:, a] ^ out_ok[:, b]):
            if decided[cam, other]:
                flips[cam, q] = flips[cam, other]
                decided[cam, q] = True
            elif np.isfinite(points[q]).all():
                k = a if out_ok[cam, a] else b
                proj = group[int(cam)].project(points[q])
                mine = float(np.linalg.norm(proj[0 if k == a else 1] - out_uv[cam, k]))
                theirs = float(np.linalg.norm(proj[1 if k == a else 0] - out_uv[cam, k]))
                flips[cam, q] = theirs + 10.0 < mine
                decided[cam, q] = True
    swapped = flips & decided
    for cam, q in zip(*np.nonzero(swapped), strict=True):
        a, b = LEFT_RIGHT_PAIRS[int(q)]
        _swap(out_uv, out_ok, int(cam), a, b)
    return LabelFix(out_uv, out_ok, swapped)


def _capped_combination(
    group: CameraGroup, uv: NDArray[np.float64], w: NDArray[np.float64],
    cams: NDArray[np.int64], a: int, b: int,
) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """The swap-or-keep combination over ``cams`` (first fixed) with the least capped,
    weighted squared reprojection error (no "clear gain" rule: a learned detector's swaps
    are whole-point mistakes, not noise), and its two points ``(2, 3)``."""
    n = len(cams)
    combos = np.array(list(itertools.product((False, True), repeat=n - 1)), dtype=bool)
    combos = np.hstack([np.zeros((len(combos), 1), dtype=bool), combos])  # (H, n)
    h = len(combos)
    c = uv.shape[0]
    obs = np.full((c, 2 * h, 2), np.nan)
    wts = np.zeros((c, 2 * h))
    for j, cam in enumerate(cams):
        flip = combos[:, j]
        obs[cam, :h] = np.where(flip[:, None], uv[cam, b], uv[cam, a])
        obs[cam, h:] = np.where(flip[:, None], uv[cam, a], uv[cam, b])
        wts[cam, :h] = np.where(flip, w[cam, b], w[cam, a])
        wts[cam, h:] = np.where(flip, w[cam, a], w[cam, b])
    tri = triangulate_views(group, obs)
    err = np.minimum(np.where(tri.used, tri.errors, 0.0) ** 2, _BODY_CAP_PX2) * wts
    cost = err[:, :h].sum(axis=0) + err[:, h:].sum(axis=0)
    cost = np.where(np.isfinite(tri.points[:h]).all(axis=1)
                    & np.isfinite(tri.points[h:]).all(axis=1), cost, np.inf)
    best = int(np.argmin(cost))
    return combos[best], np.stack([tri.points[best], tri.points[h + best]])
