"""3-D position of each tracked point from the cameras that see it (paper 3.3.4, beyond it).

First the left/right labels of hands and feet are made consistent across the cameras
(:func:`mocap.fusion.fix_left_right`). Then per point, in order of preference:

1. **N-view**: every camera whose tracker reports the point visible (and not occluded) takes
   part in a linear least-squares (DLT) triangulation; a view whose reprojection error is far
   off is dropped and the point re-triangulated, as long as two views remain. Accepted when
   the worst remaining view reprojects within ``max_reprojection_px``.
2. **Pair**: the paper's method -- the selected frontal camera pair (:func:`select_pair`), the
   point on ray 1 nearest ray 2 (eq. 5). Accepted when both cameras of the pair see the point
   and the rays pass within ``max_ray_gap`` metres of each other.
3. **Doubtful views** (beyond the paper): a point still without a position whose good
   views plus the views the tracker found but doubted (``doubtful``: e.g. the farther of two
   feet one behind the other, which the 2-D tracker cannot tell from a lifted foot) number
   two or more is triangulated from all of them (N-view as in 1, the same threshold), so
   that a foot that every side view doubts is still measured rather than predicted.
4. **Predicted**: the filter's prediction for this frame, when given.
5. Otherwise NaN.

The per-point :class:`Method` flag records which was used. ``mode="pair"`` skips step 1,
which is the paper's system exactly.

For a learned keypoint detector (``mocap.keypoints``): ``confidence`` weights each view's
DLT rows by the detector's confidence (a half-sure wrist pulls half as hard; on the hard
studio session, true labels: left hand median / p95 33.6 / 99 -> 30.0 / 62 mm), and
``labels="body"`` makes the left/right labels consistent per view for hands and feet
together (:func:`mocap.fusion.fix_left_right_body`). Outlier views are rejected as for blobs
(the worst view dropped while over ``max_reprojection_px``), with a looser threshold for
the detector's larger errors. Rejecting views that are outliers *relative* to the others
(:func:`triangulate_views` ``robust``) was tried and dropped: with three views the two left
always agree, so good views went (left hand median 30 -> 51 mm).

Conventions: world metres, image pixels (OpenCV), NaN = not observed.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mocap.fusion._labels import LEFT_RIGHT_PAIRS, fix_left_right, fix_left_right_body
from mocap.fusion._learned import consensus_points
from mocap.geometry import CameraGroup
from mocap.geometry.triangulation import triangulate_pair, triangulate_views
from mocap.layout import N_POINTS

__all__ = ["FusedPoints", "Method", "fuse_points"]


class Method(enum.IntEnum):
    """How a point's 3-D position was obtained (stored per point as a small int)."""

    NONE = 0
    """Not seen and no prediction: the position is NaN."""
    PREDICTED = 1
    """Not triangulated this frame; the filter's prediction stands in."""
    PAIR = 2
    """Eq. 5 on the selected frontal camera pair."""
    NVIEW = 3
    """DLT over every camera that saw the point (two or more)."""


@dataclass(frozen=True, slots=True)
class FusedPoints:
    """One frame's 3-D points and how each was obtained.

    Attributes:
        points: ``(P, 3)`` world metres; NaN where ``method == NONE``.
        method: ``(P,)`` int8 :class:`Method` values.
        n_views: ``(P,)`` number of cameras whose 2-D position went into the point (0 for
            predicted points).
        used: ``(C, P)`` bool, which cameras' 2-D positions were used.
        error_px: ``(P,)`` worst reprojection error of the used views in pixels (NaN when
            not triangulated).
        ray_gap: ``(P,)`` distance between the two rays in metres for ``PAIR`` points, NaN
            otherwise.
        pair: the camera pair offered for the eq. 5 fallback.
        swapped: ``(C, 2)`` bool, cameras whose hand (column 0) or foot (column 1) labels
            were exchanged to make them consistent (:func:`fix_left_right`).
        uv: ``(C, P, 2)`` the observations as used, i.e. after relabelling (pixels).
    """

    points: NDArray[np.float64]
    method: NDArray[np.int8]
    n_views: NDArray[np.int64]
    used: NDArray[np.bool_]
    error_px: NDArray[np.float64]
    ray_gap: NDArray[np.float64]
    pair: tuple[int, int]
    swapped: NDArray[np.bool_]
    uv: NDArray[np.float64]


def fuse_points(
    cameras: Sequence[Any] | CameraGroup,
    uv: ArrayLike,
    seen: ArrayLike | None = None,
    *,
    pair: tuple[int, int] = (0, 1),
    predicted: ArrayLike | None = None,
    mode: Literal["nview", "pair"] = "nview",
    max_reprojection_px: float = 4.0,
    max_ray_gap: float = 0.05,
    fix_labels: bool = True,
    doubtful: ArrayLike | None = None,
    relabel: tuple[int, ...] = (0, 1),
    confidence: ArrayLike | None = None,
    labels: Literal["pairs", "body"] = "pairs",
    consensus: bool | None = None,
) -> FusedPoints:
    """Reconstruct each point from the cameras that see it, with fallbacks (module docstring).

    Args:
        cameras: the C calibrated cameras (``mocap.geometry.Camera``) or a ``CameraGroup``
            (not rebuilt each call: the integrator passes its own).
        uv: ``(C, P, 2)`` tracked 2-D positions in pixels; NaN where not observed.
        seen: ``(C, P)`` bool, which observations may be used (e.g. tracker says visible and
            not occluded); default: every finite ``uv``. A camera that sent nothing this frame
            is simply all False / all NaN.
        pair: the selected camera pair for the eq. 5 fallback (indices into ``cameras``).
        predicted: ``(P, 3)`` prediction for this frame, used where nothing better exists.
        mode: ``"nview"`` (default) or ``"pair"`` (the paper: the selected pair only).
        max_reprojection_px: N-view acceptance threshold on the worst used view.
        max_ray_gap: eq. 5 acceptance threshold on the distance between the two rays (m).
        fix_labels: first make the left/right labels of hands and feet consistent across
            cameras (:func:`mocap.fusion.fix_left_right`; needs 6 points).
        doubtful: ``(C, P)`` bool, observations the tracker found but flagged unreliable
            (not in ``seen``), tried only for points that nothing better reconstructs
            (module docstring, step 3). They follow the left/right relabelling of ``uv``.
        relabel: the left/right pairs ``fix_labels`` checks (indices into
            :data:`mocap.fusion.LEFT_RIGHT_PAIRS`: 0 hands, 1 feet).
        confidence: ``(C, P)`` in [0, 1], the 2-D stage's confidence per observation:
            N-view DLT rows weighted by it (module docstring); None = all alike (blobs).
            It follows the left/right relabelling of ``uv``.
        labels: ``"pairs"`` (:func:`mocap.fusion.fix_left_right`, hands and feet apart: a
            blob tracker's) or ``"body"`` (:func:`mocap.fusion.fix_left_right_body`, one
            swap per view: a learned detector's). Only with ``fix_labels``.
        consensus: N-view points by :func:`mocap.fusion._learned.consensus_points` (the
            subset of views, found and doubtful alike, that the views as a whole agree
            with best, weighted by ``confidence``, the prediction as a prior) instead of
            dropping the worst view. None: on with ``labels="body"`` (a learned
            detector), off otherwise (blobs).

    Returns:
        :class:`FusedPoints`.
    """
    obs = np.asarray(uv, dtype=np.float64)
    c = len(cameras)
    if obs.ndim != 3 or obs.shape[0] != c or obs.shape[2] != 2:
        raise ValueError(f"uv: expected shape ({c}, P, 2) for {c} cameras, got {obs.shape}")
    p = obs.shape[1]
    finite = np.asarray(np.isfinite(obs).all(axis=2), dtype=bool)
    ok: NDArray[np.bool_]
    if seen is None:
        ok = finite
    else:
        s = np.asarray(seen, dtype=bool)
        if s.shape != (c, p):
            raise ValueError(f"seen: expected shape ({c}, {p}), got {s.shape}")
        ok = np.logical_and(s, finite)
    pred: NDArray[np.float64] | None = None
    if predicted is not None:
        pred = np.asarray(predicted, dtype=np.float64)
        if pred.shape != (p, 3):
            raise ValueError(f"predicted: expected shape ({p}, 3), got {pred.shape}")
    i, j = pair
    if not (0 <= i < c and 0 <= j < c and i != j):
        raise ValueError(f"pair: expected two different camera indices below {c}, got {pair}")
    if mode not in ("nview", "pair"):
        raise ValueError(f"mode: expected 'nview' or 'pair', got {mode!r}")

    points = np.full((p, 3), np.nan)
    method = np.zeros(p, dtype=np.int8)
    n_views = np.zeros(p, dtype=np.int64)
    used = np.zeros((c, p), dtype=bool)
    error_px = np.full(p, np.nan)
    ray_gap = np.full(p, np.nan)
    todo = np.ones(p, dtype=bool)
    group = cameras if isinstance(cameras, CameraGroup) else CameraGroup(cameras)
    swapped = np.zeros((c, len(LEFT_RIGHT_PAIRS)), dtype=bool)
    doubt: NDArray[np.bool_] | None = None
    if doubtful is not None:
        doubt = np.asarray(doubtful, dtype=bool)
        if doubt.shape != (c, p):
            raise ValueError(f"doubtful: expected shape ({c}, {p}), got {doubt.shape}")
        doubt = doubt & finite & ~ok
    weights: NDArray[np.float64] | None = None
    if confidence is not None:
        weights = np.asarray(confidence, dtype=np.float64)
        if weights.shape != (c, p):
            raise ValueError(f"confidence: expected shape ({c}, {p}), got {weights.shape}")
        # A view in use always counts a little: a zero row would leave a 2-view point
        # undetermined. NaN (nothing found) is no weight.
        weights = np.clip(np.nan_to_num(weights, nan=0.0), 0.05, 1.0)
    use_consensus = (labels == "body") if consensus is None else bool(consensus)
    # Undistorted once for the labelling and every N-view round (None: not needed).
    xy: NDArray[np.float64] | None = None
    # The N-view's first round on the labels as given goes into the labelling's own
    # triangulation (one call for both, mocap.fusion._labels); kept unless it relabels.
    first: Any = None
    first_cols: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
    if mode == "nview" and weights is None and labels == "pairs":
        xy = group.undistort_points(obs)
        keep = ok[:, :, None]
        first_cols = (np.where(keep, obs, np.nan), np.where(keep, xy, np.nan))
    if fix_labels and p == N_POINTS:
        if labels == "body" and 1 in relabel:
            # Every point found takes part in the labelling, the doubtful ones too (with
            # their low confidence as weight): a view with one hand under the visibility
            # threshold must still get its labels right. The swaps are whole-slot swaps.
            found = ok if doubt is None else ok | doubt
            fixed = fix_left_right_body(group, obs, found, predicted=pred, weights=weights)
            obs, swapped = fixed.uv, fixed.swapped
            ok = _relabelled(ok.astype(np.float64), swapped) > 0.5
        elif labels in ("pairs", "body"):
            fixed = fix_left_right(group, obs, ok, predicted=pred, pairs=relabel,
                                   undistorted=group.undistort_points(obs) if xy is None
                                   else xy, extra=first_cols)
            obs, ok, swapped, xy = fixed.uv, fixed.ok, fixed.swapped, fixed.xy
            first = None if swapped.any() else fixed.extra
        else:
            raise ValueError(f"labels: expected 'pairs' or 'body', got {labels!r}")
        if weights is not None:
            weights = _relabelled(weights, swapped)
        if doubt is not None:
            for q, (a, b) in enumerate(LEFT_RIGHT_PAIRS):
                cams = np.flatnonzero(swapped[:, q])
                doubt[cams, a], doubt[cams, b] = doubt[cams, b].copy(), doubt[cams, a].copy()
            # A one-sided relabel moves one observation and empties the other slot.
            doubt &= ~ok & np.isfinite(obs).all(axis=2)
    if mode == "nview":
        if xy is None:
            xy = group.undistort_points(obs)
        if use_consensus:
            pool = ok if doubt is None else ok | doubt
            X, views, worst = consensus_points(group, obs, pool, weights, pred, xy=xy)
        else:
            X, views, worst = _nview(group, obs, ok, max_reprojection_px, weights, xy, first)
        accepted = np.isfinite(X).all(axis=1)
        points[accepted] = X[accepted]
        used[:, accepted] = views[:, accepted]
        n_views[accepted] = views[:, accepted].sum(axis=0)
        error_px[accepted] = worst[accepted]
        method[accepted] = Method.NVIEW
        todo &= ~accepted
    both = todo & ok[i] & ok[j]
    if both.any():
        k = np.flatnonzero(both)
        rp = triangulate_pair(cameras[i], cameras[j], obs[i, k], obs[j, k])
        good = rp.ok & (rp.distance <= max_ray_gap)
        k = k[good]
        points[k], ray_gap[k] = rp.points[good], rp.distance[good]
        used[i, k] = used[j, k] = True
        n_views[k] = 2
        e_i = np.linalg.norm(cameras[i].project(points[k]) - obs[i, k], axis=1)
        e_j = np.linalg.norm(cameras[j].project(points[k]) - obs[j, k], axis=1)
        error_px[k] = np.maximum(e_i, e_j)
        method[k] = Method.PAIR
        todo[k] = False
    if doubt is not None and mode == "nview":
        extra = todo & doubt.any(axis=0) & ((ok | doubt).sum(axis=0) >= 2)
        if extra.any():
            X, views, worst = _nview(group, obs, (ok | doubt) & extra[None, :],
                                     max_reprojection_px, weights, xy)
            accepted = extra & np.isfinite(X).all(axis=1)
            points[accepted] = X[accepted]
            used[:, accepted] = views[:, accepted]
            n_views[accepted] = views[:, accepted].sum(axis=0)
            error_px[accepted] = worst[accepted]
            method[accepted] = Method.NVIEW
            todo &= ~accepted
    if pred is not None:
        fill = todo & np.isfinite(pred).all(axis=1)
        points[fill] = pred[fill]
        method[fill] = Method.PREDICTED
    return FusedPoints(points, method, n_views, used, error_px, ray_gap, (i, j), swapped, obs)


def _relabelled(weights: NDArray[np.float64], swapped: NDArray[np.bool_]
                ) -> NDArray[np.float64]:
    """``weights`` (C, P) following :func:`fix_left_right`'s swaps (a one-sided relabel moves
    the observation into the other slot, so its weight goes with it as well)."""
    out = weights.copy()
    for q, (a, b) in enumerate(LEFT_RIGHT_PAIRS):
        cams = np.flatnonzero(swapped[:, q])
        out[cams, a], out[cams, b] = weights[cams, b], weights[cams, a]
    return out


def _nview(
    group: CameraGroup,
    obs: NDArray[np.float64],
    ok: NDArray[np.bool_],
    max_error: float,
    weights: NDArray[np.float64] | None = None,
    xy: NDArray[np.float64] | None = None,
    first: Any = None,
) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.float64]]:
    """N-view DLT per point over the views in ``ok`` (C, P), dropping each point's worst view
    while its error is over ``max_error`` and more than two views remain. ``weights`` (C, P)
    weight the views' DLT rows; ``xy`` is ``obs`` undistorted when the caller has it;
    ``first``: ``(points (P, 3), errors (C, P), used (C, P))``, the first round's
    triangulation of every point over ``ok``, when the caller has made it.

    Returns ``(points (P, 3), views used (C, P), worst error (P,))``; a point never accepted
    is NaN with no views.
    """
    c, p = ok.shape
    use = ok.copy()
    points = np.full((p, 3), np.nan)
    worst = np.full(p, np.nan)
    pending = use.sum(axis=0) >= 2
    if xy is None:
        xy = group.undistort_points(obs) if pending.any() else obs  # once, not per round
    for round_ in range(c - 1):
        if not pending.any():
            break
        cols = np.flatnonzero(pending)
        if round_ == 0 and first is not None:
            tri_points, tri_errors, tri_used = first[0][cols], first[1][:, cols], \
                first[2][:, cols]
        else:
            keep = use[:, cols, None]
            masked = np.where(keep, obs[:, cols], np.nan)
            tri = triangulate_views(group, masked,
                                    undistorted=np.where(keep, xy[:, cols], np.nan),
                                    weights=None if weights is None else weights[:, cols])
            tri_points, tri_errors, tri_used = tri.points, tri.errors, tri.used
        err = np.where(tri_used, tri_errors, -np.inf)
        worst_view = np.argmax(err, axis=0)
        worst_err = err[worst_view, np.arange(len(cols))]
        finite = np.isfinite(tri_points).all(axis=1)
        accept = finite & (worst_err <= max_error)
        points[cols[accept]] = tri_points[accept]
        worst[cols[accept]] = worst_err[accept]
        # Drop the worst view of the rejected points that still have three or more views.
        retry = ~accept & (use[:, cols].sum(axis=0) > 2)
        use[worst_view[retry], cols[retry]] = False
        pending[cols[~retry]] = False
    use[:, ~np.isfinite(points).all(axis=1)] = False
    return points, use, worst
