"""Torso centroid and feet from the silhouette (no colour needed).

*Torso*: the torso is the thickest part of the body, hanging below the head. The distance
transform of the silhouette gives each pixel's distance to the background; the pixels with at least
``core_fraction`` of the largest distance form the torso core (the limbs, head and hands are
thinner and drop out). The core grown back by that distance (a morphological opening of the
silhouette) is the torso region, cut at the hips by its distance from the head blob (legs
held together are as thick as the torso and join it there); its centroid is the torso
point. When the head was seen whole, the tracker averages this with a point a fixed number
of head radii from the head centre along the direction to the region (body proportions; see
``Tracker(head_to_torso=...)``), which is steadier when arms fold over the chest or legs
close.

*Feet*: a foot is the lowest part of its leg. Around each predicted foot position (or, when
there is no prediction, around the two halves of the silhouette's bottom rows) the lowest
silhouette row ``y_b`` is found, and the foot is the centroid of the silhouette pixels from
``y_b - foot_height`` down to ``y_b`` in a column window around the prediction. Feet closer
than their windows share pixels by the nearer prediction (in 2-D: from a camera looking
down, the nearer foot of a pair one behind the other is the lower one). Without predictions the person is
taken to face the camera, so the left foot is the one on the image's right.

Coordinates are ROI-local OpenCV pixels ``(x, y)``.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from ._cv import compare

__all__ = ["feet_points", "torso_point"]


def torso_point(
    silhouette: NDArray[np.uint8],
    head: NDArray[np.floating] | None = None,
    *,
    core_fraction: float | None = None,
    hip_cut: float = 4.2,
    neck_cut: float = 0.7,
    radius: float | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], float, float] | None:
    """Torso centroid ``(2,)``, covariance ``(2, 2)`` and region area from ``silhouette``
    ``(H, W)`` uint8 (0/255); ``None`` for an empty mask.

    With ``head`` (ROI px, the head blob's centre) the torso region is cut at the hips:
    only pixels at most ``hip_cut`` times the largest silhouette half-width (the torso's
    radius, about) from the head, measured along the head-to-torso axis, count (a torso
    of standard proportions has its hips 4.6 radii below the head centre; 4.2 balances the
    hip-level pixels that the thighs add), and at least ``neck_cut`` radii (the neck sits
    0.74 radii below the head centre; above it, arms raised or crossed in front of the face
    join the head into one thick blob). ``core_fraction`` defaults to 0.6 with a head,
    0.75 without (a thinner core to resist legs held together).

    ``radius`` (px), if given, replaces this frame's largest half-width as the torso's
    radius (for example a median over recent frames; on the studio that did not help, so
    the tracker does not use it). The fourth returned value is this frame's largest
    half-width.
    """
    frac = (0.6 if head is not None else 0.75) if core_fraction is None else core_fraction
    dist = cv2.distanceTransform(silhouette, cv2.DIST_L2, 3)
    frame_peak = float(dist.max())
    if frame_peak <= 0:
        return None
    peak = frame_peak if radius is None else min(float(radius), frame_peak)
    core = compare(dist, frac * peak, cv2.CMP_GE)
    # Keep only the core around the thickest point: legs held together can form a second
    # thick block below the hips.
    n, labels = cv2.connectedComponents(core, connectivity=8)
    if n > 2:
        peak_y, peak_x = np.unravel_index(int(np.argmax(dist)), dist.shape)
        core = compare(labels, int(labels[peak_y, peak_x]), cv2.CMP_EQ)
    # Opening by a disc of that radius: grow the core back to the torso's outline, which
    # limbs thinner than the disc do not survive. Its centroid is far less sensitive to
    # the hips and shoulders than the core's own.
    # (Dilation done as a distance transform: five times faster than a large disc kernel.)
    grow = cv2.distanceTransform(cv2.bitwise_not(core), cv2.DIST_L2, 3)
    region = cv2.bitwise_and(compare(grow, frac * peak, cv2.CMP_LE), silhouette)
    ys, xs = np.nonzero(region)
    if len(xs) == 0:
        return None
    pts = np.stack([xs, ys], axis=1).astype(np.float64)
    keep = np.ones(len(pts), bool)
    if head is not None and np.isfinite(head).all():
        h = np.asarray(head, np.float64)
        centre = pts.mean(axis=0)
        for _ in range(2):
            axis = centre - h
            norm = float(np.hypot(*axis))
            if norm < 1e-6:
                break
            along = (pts - h) @ (axis / norm)
            sel = (along <= hip_cut * peak) & (along >= neck_cut * peak)
            if sel.sum() < 10:
                break
            keep = sel
            centre = pts[keep].mean(axis=0)
    sel_pts = pts[keep]
    mean = sel_pts.mean(axis=0)
    d = sel_pts - mean
    cov = d.T @ d / len(sel_pts)
    return mean, cov + np.eye(2) / 12.0, float(len(sel_pts)), frame_peak


def feet_points(
    silhouette: NDArray[np.uint8],
    predicted: NDArray[np.floating] | None,
    body_height: float,
    *,
    window: float = 0.045,
    foot_height: float = 0.085,
    iterations: int = 1,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Left and right foot from ``silhouette`` ``(H, W)`` uint8.

    Args:
        predicted: ``(2, 2)`` predicted (left, right) foot positions, NaN rows unknown.
        body_height: the person's height in pixels (the bounding-box height); window
            sizes are fractions of it.
        window: half-width/half-height of the search window around a prediction.
        foot_height: height of the foot region above the lowest row.
        iterations: passes; each later pass centres the windows on the feet just found
            (a mean shift). One by default: on the studio, with 3 px noise on the
            predictions, a second pass did not help (median 2.21 -> 2.16 px, p95 5.9 ->
            6.4 px).

    Returns ``(positions (2, 2) NaN = not found, covariances (2, 2, 2), areas (2,))``.
    """
    pos = np.full((2, 2), np.nan)
    covs = np.full((2, 2, 2), np.nan)
    areas = np.zeros(2)
    ys, xs = np.nonzero(silhouette)
    if len(ys) == 0:
        return pos, covs, areas
    hw = max(3.0, window * body_height)
    fh = max(2.0, foot_height * body_height)
    pred = np.full((2, 2), np.nan) if predicted is None else np.asarray(predicted, np.float64)
    if np.isnan(pred).any():
        # Split the bottom rows at their median column; facing the camera, left is right.
        low = ys >= ys.max() - 2 * fh
        bx, by = xs[low], ys[low]
        split = float(np.median(bx))
        right_side = bx >= split
        guess = np.full((2, 2), np.nan)
        for i, side in enumerate((right_side, ~right_side)):
            if side.any():
                guess[i] = (bx[side].mean(), by[side].mean())
        pred = np.where(np.isnan(pred), guess, pred)
    fx, fy = xs.astype(np.float64), ys.astype(np.float64)
    for _ in range(max(1, iterations)):
        near = [
            (np.abs(fx - p[0]) <= hw) & (np.abs(fy - p[1]) <= 1.5 * hw)
            if np.isfinite(p).all()
            else np.zeros(len(fx), bool)
            for p in pred
        ]
        both = near[0] & near[1]
        if both.any():
            closer_left = np.hypot(fx - pred[0, 0], fy - pred[0, 1]) <= np.hypot(
                fx - pred[1, 0], fy - pred[1, 1]
            )
            near[0] = near[0] & (~both | closer_left)
            near[1] = near[1] & (~both | ~closer_left)
        for i in range(2):
            sel = near[i]
            if not sel.any():
                continue
            px, py = fx[sel], fy[sel]
            foot = py >= py.max() - fh
            px, py = px[foot], py[foot]
            pos[i] = (px.mean(), py.mean())
            dx, dy = px - pos[i, 0], py - pos[i, 1]
            covs[i] = np.array([[dx @ dx, dx @ dy], [dx @ dy, dy @ dy]]) / len(px) + np.eye(2) / 12
            areas[i] = len(px)
        # Re-centre the windows on the feet found: less weight on the prediction.
        pred = np.where(np.isfinite(pos), pos, pred)
    return pos, covs, areas

