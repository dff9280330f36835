"""Robust N-view points for a learned 2-D detector (``mocap.keypoints``).

A keypoint model's error in one view is not a blob centroid's small, even noise: most
views are a few pixels off, and now and then one is off by tens of pixels (a hand hidden
behind the body guessed where it is not, the two hands' landmarks on one hand). So
instead of :func:`mocap.fusion.fuse_points`'s worst-view rejection, :func:`consensus_points`: per
point, every subset of two or more of the views that found it is triangulated, and the
subset whose point the *found views as a whole* agree with best wins (a truncated squared
reprojection error per view, weighted by confidence: the MSAC score of RANSAC's
relatives) -- plus, where the filter predicts the point, its squared distance from that
prediction in units of the motion one frame allows. The winner is refitted on its
inliers. Dropping the worst view while it is over a threshold drops the one view the bad
ones pulled the least; the consensus keeps the views that agree. Hard studio, 5 motions x 2 seeds (docs/fusion.md): feet p95 95 / 106 -> 83 /
77 mm, the medians unchanged or better.

Tried and left out (same figures): orienting each left/right pair by the filter's
prediction (continuity instead of body cues) locks a wrong start in for good (reach, seed
1: hands 0.65 m off for the whole motion); relabelling each view by the two hypotheses
its detections agree with best did not beat :func:`mocap.fusion.fix_left_right_body`.
"""

from __future__ import annotations

import functools
import itertools

import numpy as np
from numpy.typing import NDArray

from mocap.geometry import CameraGroup
from mocap.geometry.triangulation import triangulate_views

__all__ = ["consensus_points"]

F64 = NDArray[np.float64]

#: A view's reprojection error counted in the consensus up to this (px): beyond, a view
#: is an outlier whatever its error. The detector's hand error is ~3.5 px median, ~10 px
#: at p90 on the hard studio (subject ~105 px tall).
INLIER_PX = 8.0
#: The prediction's pull: its squared distance in units of this (m) costs as much as one
#: outlier view. ~One frame's motion of a hand at 60 fps plus the filter's lag.
PRIOR_M = 0.08


#: Up to this many cameras every subset is tried (2^C); beyond, pairs, triples and all.
MAX_EXHAUSTIVE = 8


@functools.cache
def _subsets(c: int) -> NDArray[np.bool_]:
    """``(S, C)`` every subset of two or more of ``c`` views (beyond
    :data:`MAX_EXHAUSTIVE` cameras: the pairs, the triples and all of them). Built once per
    camera count (it was rebuilt every frame) and read-only, as it is shared."""
    sizes = range(2, c + 1) if c <= MAX_EXHAUSTIVE else (2, 3, c)
    rows = [m for k in sizes for m in itertools.combinations(range(c), k)]
    out = np.zeros((len(rows), c), dtype=bool)
    for i, m in enumerate(rows):
        out[i, list(m)] = True
    out.flags.writeable = False
    return out


def consensus_points(
    group: CameraGroup,
    uv: F64,
    found: NDArray[np.bool_],
    weights: F64 | None = None,
    predicted: F64 | None = None,
    *,
    inlier_px: float = INLIER_PX,
    prior_m: float = PRIOR_M,
    xy: F64 | None = None,
) -> tuple[F64, NDArray[np.bool_], F64]:
    """Per point the consensus triangulation over its found views (module docstring).

    Args:
        group: the C cameras.
        uv: ``(C, P, 2)`` px, labels already consistent.
        found: ``(C, P)`` views that may take part.
        weights: ``(C, P)`` confidence (> 0 where found), or None: alike.
        predicted: ``(P, 3)`` the filter's prediction (NaN: none), or None.
        xy: ``uv`` undistorted, when the caller has it.

    Returns:
        ``(points (P, 3), views used (C, P), worst error of the used views (P,))``; a point
        with fewer than two found views is NaN with no views.
    """
    c, p = found.shape
    w = np.ones((c, p)) if weights is None else np.where(found, weights, 0.0)
    if xy is None:
        xy = group.undistort_points(uv)
    subsets = _subsets(c)  # (S, C)
    s = len(subsets)
    # Candidates: (S * P) columns, subset-major.
    use = subsets[:, :, None] & found[None]  # (S, C, P)
    valid = use.sum(axis=1) >= 2  # (S, P)
    # A subset that is not exactly its own views (a view not found) repeats a smaller one.
    valid &= (subsets[:, :, None] <= found[None]).all(axis=1)
    keep = np.transpose(use, (1, 0, 2)).reshape(c, s * p)  # (C, S*P)
    obs = np.broadcast_to(uv[:, None], (c, s, p, 2)).reshape(c, s * p, 2)
    und = np.broadcast_to(xy[:, None], (c, s, p, 2)).reshape(c, s * p, 2)
    wt = np.broadcast_to(w[:, None], (c, s, p)).reshape(c, s * p)
    tri = triangulate_views(group, np.where(keep[..., None], obs, np.nan),
                            undistorted=np.where(keep[..., None], und, np.nan),
                            weights=np.where(keep, wt, 0.0))
    X = tri.points.reshape(s, p, 3)
    proj = group.project(tri.points)  # (C, S*P, 2)
    err = np.linalg.norm(proj - obs, axis=2).reshape(c, s, p)
    err = np.where(np.isfinite(err), err, np.inf)
    capped = np.minimum(err, inlier_px) ** 2  # (C, S, P)
    cost = (w[:, None, :] * np.where(found[:, None, :], capped, 0.0)).sum(axis=0)  # (S, P)
    if predicted is not None:
        pred = np.asarray(predicted, dtype=np.float64)
        has: NDArray[np.bool_] = np.asarray(np.isfinite(pred).all(axis=1), dtype=bool)
        d2 = ((X - pred[None]) ** 2).sum(axis=2) / prior_m ** 2  # (S, P)
        cost = cost + np.where(has[None], np.minimum(d2, 4.0) * inlier_px ** 2, 0.0)
    ok = valid & np.isfinite(X).all(axis=2)
    cost = np.where(ok, cost, np.inf)
    best = np.argmin(cost, axis=0)  # (P,)
    cols = np.arange(p)
    has_best = np.isfinite(cost[best, cols])
    # Refit on the inliers of the winner (its own views at least).
    inliers = (err[:, best, cols] < inlier_px) & found
    inliers |= subsets[best].T & found
    inliers &= has_best[None]
    enough = inliers.sum(axis=0) >= 2
    inliers &= enough[None]
    final = triangulate_views(group, np.where(inliers[..., None], uv, np.nan),
                              undistorted=np.where(inliers[..., None], xy, np.nan),
                              weights=np.where(inliers, w, 0.0))
    points = np.where(enough[:, None], final.points, np.nan)
    good: NDArray[np.bool_] = np.asarray(np.isfinite(points).all(axis=1), dtype=bool)
    inliers &= good[None]
    worst = np.where(good, np.nanmax(np.where(inliers, final.errors, np.nan), axis=0,
                                     initial=-np.inf), np.nan)
    return points, inliers, np.where(np.isfinite(worst), worst, np.nan)

