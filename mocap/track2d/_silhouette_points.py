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
taken to face the camera, so the left foot is the one on the image's right. With the colour
image, two feet in one blob one behind the other are told apart by the shoes
(:func:`_shoe_split`), so the farther one is measured instead of flagged.

Coordinates are ROI-local OpenCV pixels ``(x, y)``.
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from ._cv import column_medians, compare, components, median, nonzero_xy, u8

__all__ = ["feet_detail", "feet_points", "feet_with_doubt", "torso_point"]

_PIXEL_VAR = np.eye(2) / 12  # variance of a unit square pixel


def torso_point(
    silhouette: NDArray[np.uint8],
    head: NDArray[np.floating] | None = None,
    *,
    core_fraction: float | None = None,
    hip_cut: float = 4.2,
    neck_cut: float = 0.7,
    radius: float | None = None,
    median_x: bool = False,
    lower_from: float = 0.0,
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
    half-width. ``median_x``: the point's x is the region's median column instead of its
    mean (robust to an arm raised on one side), taken over the region's pixels at least
    ``lower_from`` radii from the head (below the shoulders, when that leaves 10 pixels).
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
    # Only around the core: a pixel m px outside its box is at least 0.955 m away (the
    # 3x3 mask's axial step; OpenCV sums the steps in fixed point, so the distances inside
    # the window are the whole image's).
    reach = frac * peak
    cx0, cy0, cw, ch = cv2.boundingRect(core)
    m = int(math.ceil(reach / 0.95)) + 2
    h_img, w_img = silhouette.shape
    x0, y0 = max(cx0 - m, 0), max(cy0 - m, 0)
    x1, y1 = min(cx0 + cw + m, w_img), min(cy0 + ch + m, h_img)
    grow = cv2.distanceTransform(cv2.bitwise_not(core[y0:y1, x0:x1]), cv2.DIST_L2, 3)
    region = u8(cv2.bitwise_and(compare(grow, reach, cv2.CMP_LE), silhouette[y0:y1, x0:x1]))
    pix = nonzero_xy(region)
    if len(pix) == 0:
        return None
    pix += (x0, y0)
    # 1-D coordinate arrays and plain sums: a few thousand pixels, so the cost is in the
    # number of numpy temporaries, not the arithmetic.
    fx = pix[:, 0].astype(np.float64)
    fy = pix[:, 1].astype(np.float64)
    keep: NDArray[np.bool_] | None = None
    lower: NDArray[np.bool_] | None = None
    if head is not None and np.isfinite(head).all():
        hx, hy = float(head[0]), float(head[1])
        cx, cy = float(fx.sum()) / len(fx), float(fy.sum()) / len(fy)  # = .mean()
        dx, dy = fx - hx, fy - hy
        for _ in range(2):
            ax, ay = cx - hx, cy - hy
            norm = math.hypot(ax, ay)
            if norm < 1e-6:
                break
            along = dx * (ax / norm) + dy * (ay / norm)
            sel = (along <= hip_cut * peak) & (along >= neck_cut * peak)
            n_sel = int(np.count_nonzero(sel))
            if n_sel < 10:
                break
            keep = sel
            cx, cy = float(fx[sel].sum()) / n_sel, float(fy[sel].sum()) / n_sel
            lower = sel & (along >= lower_from * peak)
    sx, sy = (fx, fy) if keep is None else (fx[keep], fy[keep])
    n = len(sx)
    mean = np.array([sx.sum() / n, sy.sum() / n])
    if median_x:
        # An arm raised beside the shoulder widens the region on one side only; the median
        # column of the part below the shoulders is not pulled by it (the torso itself is
        # left-right symmetric).
        low_x = fx[lower] if lower is not None and np.count_nonzero(lower) >= 10 else sx
        mean[0] = median(low_x)
    ex, ey = sx - mean[0], sy - mean[1]
    cov = np.array([[ex @ ex, ex @ ey], [ex @ ey, ey @ ey]]) / n
    return mean, cov + np.eye(2) / 12.0, float(n), frame_peak


def _foot_in(
    fx: NDArray[np.float64], fy: NDArray[np.float64], fh: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """Centroid, covariance and count of the pixels ``(fx, fy)`` within ``fh`` of their
    lowest row (the foot is the lowest part of its leg)."""
    foot = fy >= fy.max() - fh
    px, py = fx[foot], fy[foot]
    n = len(px)
    mx, my = px.sum() / n, py.sum() / n  # what .mean() computes, without its wrappers
    dx, dy = px - mx, py - my
    sxy = dx @ dy
    cov = np.array([[dx @ dx, sxy], [sxy, dy @ dy]]) / n + _PIXEL_VAR
    return np.array([mx, my]), cov, float(n)


def _window_feet(
    fx: NDArray[np.float64],
    fy: NDArray[np.float64],
    pred: NDArray[np.float64],
    hw: float,
    fh: float,
    wanted: tuple[int, ...] = (0, 1),
) -> list[tuple[NDArray[np.float64], NDArray[np.float64], float] | None]:
    """The window method inside one blob: per predicted foot, the pixels within ``hw``
    (x) and ``1.5 hw`` (y) of its prediction, shared by the nearer prediction where the
    windows overlap, and the foot from their lowest rows."""
    near = [
        (np.abs(fx - p[0]) <= hw) & (np.abs(fy - p[1]) <= 1.5 * hw)
        if np.isfinite(p).all() and i in wanted
        else np.zeros(len(fx), bool)
        for i, p in enumerate(pred)
    ]
    both = near[0] & near[1]
    if both.any():
        closer_left = np.hypot(fx - pred[0, 0], fy - pred[0, 1]) <= np.hypot(
            fx - pred[1, 0], fy - pred[1, 1]
        )
        near[0] = near[0] & (~both | closer_left)
        near[1] = near[1] & (~both | ~closer_left)
    return [_foot_in(fx[sel], fy[sel], fh) if sel.any() else None for sel in near]


#: Levels (share of the way from the trousers' colour to the shoes' most shoe-like) at
#: which the shoe pixels are cut into cores, lowest first, until two of them separate
#: (0.85 and 0.9 added 2026-12-12 late: seed 1's brown shoes touch along a rim that
#: stays shoe-coloured up to 0.8; seed 1 96.2 -> 97.1 % detected).
_CORE_LEVELS = (0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.85, 0.9)


def _shoe_split(
    blob: NDArray[np.bool_],
    bgr: NDArray[np.uint8],
    y_top: int,
    pred: NDArray[np.float64],
    fh: float,
    gate: float,
    *,
    min_contrast: float = 20.0,
    min_share: float = 0.15,
) -> tuple[str, list[tuple[NDArray[np.float64], NDArray[np.float64], float]]] | None:
    """Two feet in one silhouette blob, one behind the other, told apart by the shoes.

    ``blob`` ``(h, W)`` is the blob's mask in the feet band (its first row is ROI row
    ``y_top``), ``bgr`` the band's colours. The blob's lowest two rows are sole (shoe),
    its top two rows trouser leg; each pixel's colour is placed on the line from the
    trousers' median colour (0) to the sole's (1), and it is *shoe* above 0.5. Where the
    two shoes overlap in the image, the shaded rims between them lie lower on that line
    than their middles: cutting the shoe pixels at rising levels (:data:`_CORE_LEVELS`
    times the 95th percentile) until the two largest cores separate (the
    smaller at least ``min_share`` of the larger), and giving every shoe pixel to its
    nearest core, splits the pixels between the feet without the prediction. The cores
    are paired with ``pred`` ``(2, 2)`` (the smaller summed distance; each within
    ``gate`` px).

    Returns ``("overlap", feet)`` with per foot (prediction order) ``(mean, cov,
    count)``: for the farther foot (the higher prediction) the centroid of its shoe
    pixels (its lower part is hidden by the nearer foot, which the sole-band rule would
    need; on the studio the visible shoe's centroid is within 0.5 px of the projected
    foot centre), for the nearer the sole-band rule (:func:`_foot_in`) on the silhouette
    pixels nearest its core (shank included, as for a foot seen alone).
    ``("overlap-specks", feet)`` is the same where the shoe colour also shows in specks
    apart from the one shoe region (each under ``min_share`` of it: a shaded fold, the
    sole's rim seen through a gap), which are dropped first (before 2026-12-12 late they
    made the call give up, flagging the farther foot).
    ``("apart", [])`` when the shoes do not touch in the image (two shoe regions, the
    smaller at least ``min_share`` of the larger, one near each prediction): the
    farther foot is not behind the nearer's shoe, and the caller's window estimate
    stands unflagged (the shoe's own centroid would not do: the nearer leg's shank
    often hides its heel, 3.6 px median on the studio's `walk`, against 1.9 px for the
    window). ``None`` when the sole's and the trousers' colours are less than
    ``min_contrast`` apart (BGR, Euclidean) or nothing separates the feet.
    """
    ys, xs = np.nonzero(blob)
    if len(ys) < 20:
        return None
    col = bgr[ys, xs].astype(np.float32)
    trousers = column_medians(col[ys <= ys.min() + 1])
    axis = column_medians(col[ys >= ys.max() - 1]) - trousers
    contrast = float(np.sqrt(axis @ axis))
    if contrast < min_contrast:
        return None
    # Each colour's place on the line from the trousers' (0) to the sole's (1): for light
    # shoes and dark trousers, the brightness.
    t = (col - trousers) @ (axis / (contrast * contrast))
    peak = float(np.percentile(t, 95))
    if peak < 0.5:
        return None
    is_shoe = t > 0.5
    shoe = np.zeros(blob.shape, np.uint8)
    shoe[ys[is_shoe], xs[is_shoe]] = 1
    n_shoe, shoe_labels, shoe_stats, shoe_cents = components(shoe, 8)
    if n_shoe < 2:
        return None
    specks = False
    if n_shoe > 2:
        areas = shoe_stats[1:, cv2.CC_STAT_AREA]
        big = np.flatnonzero(areas >= min_share * areas.max()) + 1
        if len(big) == 1:
            # One shoe region and specks of shoe colour (a shaded fold, the sole's rim
            # seen through the gap): not two shoes apart but one region to split below.
            shoe = (shoe_labels == big[0]).astype(np.uint8)
            n_shoe = 2
            specks = True
    if n_shoe > 2:
        # The shoes do not touch: two feet for sure, the farther one not behind the
        # nearer's shoe (though its heel may be behind the nearer leg's shank).
        a, b = (np.argsort(-shoe_stats[1:, cv2.CC_STAT_AREA]) + 1)[:2]
        if shoe_stats[b, cv2.CC_STAT_AREA] < min_share * shoe_stats[a, cv2.CC_STAT_AREA]:
            return None
        two = shoe_cents[[a, b]] + (0.0, float(y_top))
        d = [[float(np.hypot(*(two[j] - pred[i]))) for j in range(2)] for i in range(2)]
        best = min(d[0][0] + d[1][1], d[0][1] + d[1][0])
        worst = max(min(d[0][0], d[0][1]), min(d[1][0], d[1][1]))
        if worst > gate or best > 2 * gate:
            return None
        return "apart", []
    level = np.zeros(blob.shape, np.float32)
    level[ys, xs] = t
    for lev in _CORE_LEVELS:
        core = cv2.bitwise_and(compare(level, lev * peak, cv2.CMP_GT), shoe)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(core, connectivity=4)
        if n < 3:
            continue
        a, b = (np.argsort(-stats[1:, cv2.CC_STAT_AREA]) + 1)[:2]
        if stats[b, cv2.CC_STAT_AREA] < min_share * stats[a, cv2.CC_STAT_AREA]:
            continue
        # Every pixel to its nearest core (a Voronoi split by distance labels).
        seeds = np.where((labels == a) | (labels == b), 0, 255).astype(np.uint8)
        _, near_any = cv2.distanceTransformWithLabels(
            seeds, cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL
        )
        near = np.asarray(near_any, np.int32)  # labels are int32 already: no copy
        sy, sx = np.nonzero(seeds == 0)
        lut = np.zeros(int(near.max()) + 1, np.int32)
        lut[near[sy, sx]] = labels[sy, sx]
        owner = lut[near]
        sides = []
        for comp in (a, b):
            mine = owner == comp
            sy, sx = np.nonzero(mine & (shoe > 0))
            if len(sx) < 3:
                return None
            shoe_px = (sx.astype(np.float64), (sy + y_top).astype(np.float64))
            by_, bx_ = np.nonzero(mine & blob)
            sides.append((shoe_px, (bx_.astype(np.float64), (by_ + y_top).astype(np.float64))))
        cents = [np.array([sp[0].mean(), sp[1].mean()]) for sp, _ in sides]
        d = [[float(np.hypot(*(cents[j] - pred[i]))) for j in range(2)] for i in range(2)]
        if d[0][1] + d[1][0] < d[0][0] + d[1][1]:
            sides.reverse()
            d = [d[0][::-1], d[1][::-1]]
        if d[0][0] > gate or d[1][1] > gate:
            return None
        far = int(np.argmin(pred[:, 1]))
        out = []
        for i, (shoe_px, sil_px) in enumerate(sides):
            if i == far:
                px, py = shoe_px
                mean = np.array([px.mean(), py.mean()])
                dx, dy = px - mean[0], py - mean[1]
                cov = np.array([[dx @ dx, dx @ dy], [dx @ dy, dy @ dy]]) / len(px)
                out.append((mean, cov + np.eye(2) / 12, float(len(px))))
            else:
                out.append(_foot_in(sil_px[0], sil_px[1], fh))
        return ("overlap-specks" if specks else "overlap"), out
    return None


def feet_points(
    silhouette: NDArray[np.uint8],
    predicted: NDArray[np.floating] | None,
    body_height: float,
    **options: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Left and right foot from ``silhouette`` ``(H, W)`` uint8; see :func:`feet_with_doubt`
    (a foot it marks ambiguous is returned here as not found: NaN, area 0).

    Returns ``(positions (2, 2) NaN = not found, covariances (2, 2, 2), areas (2,))``.
    """
    pos, covs, areas, ambiguous = feet_with_doubt(silhouette, predicted, body_height, **options)
    pos[ambiguous] = np.nan
    covs[ambiguous] = np.nan
    areas[ambiguous] = 0.0
    return pos, covs, areas


def feet_with_doubt(
    silhouette: NDArray[np.uint8],
    predicted: NDArray[np.floating] | None,
    body_height: float,
    **options: Any,
) -> tuple[
    NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]
]:
    """Left and right foot from ``silhouette`` ``(H, W)`` uint8, with a doubt flag; see
    :func:`feet_detail` (this is it without the last value).

    Returns ``(positions (2, 2) NaN = not found, covariances (2, 2, 2), areas (2,),
    ambiguous (2,) bool)``.
    """
    return feet_detail(silhouette, predicted, body_height, **options)[:4]


def feet_detail(
    silhouette: NDArray[np.uint8],
    predicted: NDArray[np.floating] | None,
    body_height: float,
    *,
    window: float = 0.045,
    foot_height: float = 0.085,
    band: float = 0.16,
    overlap: float = 0.035,
    side_by_side: float = 2.0,
    bgr: NDArray[np.uint8] | None = None,
    far_share: float = 0.45,
) -> tuple[
    NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_],
    NDArray[np.bool_],
]:
    """Left and right foot from ``silhouette`` ``(H, W)`` uint8.

    The silhouette's lowest ``band`` (times ``body_height``) rows are split into connected
    components (the *foot blobs*; the legs apart, each foot and shank is one). A foot is
    the centroid of its blob's pixels within ``foot_height`` of the blob's lowest row.

    * Two (or more) blobs: the two largest, matched to the predictions (the pairing with
      the smaller summed distance; without predictions, facing the camera, the left foot
      is the one on the image's right). The two labels never share a blob here.
    * One blob (feet together, or one behind the other in a side view): when the two
      predictions are within ``overlap`` (times ``body_height``) of each other both feet
      get the one foot point of the window (below) around their mean. When they lie side by side in the
      image (``|dx| >= side_by_side * |dy|``) the blob is split between them by the window
      method. Otherwise one is above the other (a side or diagonal view: the higher one is
      the farther foot, whose lower part the nearer foot hides, and a window around it
      catches the nearer foot's sole): the nearer (lower) foot is measured, the farther
      gets the window method's estimate but is marked *ambiguous*, so that the tracker
      reports it not visible and the integration node drops this view for it instead of
      getting both labels on one foot.

    The window method: pixels within ``window * body_height`` (x) and 1.5 times that (y)
    of a prediction, shared by the nearer prediction where windows overlap, the foot from
    their lowest rows. Without predictions the bottom rows are split at their median
    column.

    Args:
        predicted: ``(2, 2)`` predicted (left, right) foot positions, NaN rows unknown.
        body_height: the person's height in pixels (the bounding-box height).
        bgr: ``(H, W, 3)`` uint8 colour image of the same ROI, or ``None``. With it, a
            foot behind the other is told from the nearer by the shoes
            (:func:`_shoe_split`) where they differ from the trousers, and not marked
            ambiguous: shoes touching in the image, both measured on their own pixels
            (the farther still ambiguous when its shoe shows fewer pixels than
            ``far_share`` times the nearer's sole band); shoes apart, the window
            estimates stand.

    Returns ``(positions (2, 2) NaN = not found, covariances (2, 2, 2), areas (2,),
    ambiguous (2,) bool, apart (2,) bool)``; *apart*: the foot was measured on pixels of
    its own (two blobs in the band, one blob split side by side, or its own shoe pixels
    where the shoes split one blob without specks dropped), so the tracker overrules a
    predicted occlusion.
    """
    pos = np.full((2, 2), np.nan)
    apart = np.zeros(2, bool)
    ambiguous = np.zeros(2, bool)
    covs = np.full((2, 2, 2), np.nan)
    areas = np.zeros(2)
    # The lowest silhouette row: the bounding box's last (one OpenCV call, no copies).
    _, box_y, _, box_h = cv2.boundingRect(silhouette) if silhouette.size else (0, 0, 0, 0)
    if box_h == 0:
        return pos, covs, areas, ambiguous, apart
    hw = max(3.0, window * body_height)
    fh = max(2.0, foot_height * body_height)
    y_low = box_y + box_h - 1
    y_top = max(0, y_low - int(round(max(2 * fh, band * body_height))) + 1)
    strip = np.ascontiguousarray(silhouette[y_top : y_low + 1])
    n, labels, stats, _ = components(strip, 8)
    blob_areas = stats[:, cv2.CC_STAT_AREA].tolist()
    order = (np.argsort(-stats[1:, cv2.CC_STAT_AREA]) + 1).tolist()
    biggest = float(blob_areas[order[0]]) if n > 1 else 0.0
    # A blob is a foot only if it is not a speck next to the other (noise, a shoelace gap).
    blobs = [k for k in order[:2] if blob_areas[k] >= max(6.0, 0.12 * biggest)]
    pixels = []
    for k in blobs:
        pix = nonzero_xy(compare(labels, k, cv2.CMP_EQ))
        pixels.append((pix[:, 0].astype(np.float64), (pix[:, 1] + y_top).astype(np.float64)))
    pred = np.full((2, 2), np.nan) if predicted is None else np.asarray(predicted, np.float64)
    known = np.isfinite(pred).all(axis=1)
    result: list[tuple[NDArray[np.float64], NDArray[np.float64], float] | None] = [None, None]
    if len(pixels) >= 2:
        feet = [_foot_in(fx, fy, fh) for fx, fy in pixels]
        if known.all():
            d = [[float(np.hypot(*(feet[j][0] - pred[i]))) for j in range(2)] for i in range(2)]
            swap = d[0][1] + d[1][0] < d[0][0] + d[1][1]
        elif known.any():
            i = int(np.flatnonzero(known)[0])
            d_i = [float(np.hypot(*(f[0] - pred[i]))) for f in feet]
            swap = (d_i[1] < d_i[0]) == (i == 0)
        else:
            swap = feet[0][0][0] < feet[1][0][0]  # left foot on the image's right
        result = [feet[1], feet[0]] if swap else [feet[0], feet[1]]
        apart[:] = True
    elif len(pixels) == 1:
        fx, fy = pixels[0]
        if not known.any():
            # No predictions: split the bottom rows at their median column.
            low = fy >= fy.max() - 2 * fh
            split = median(fx[low])
            guess = np.full((2, 2), np.nan)
            for i, side in enumerate((fx >= split, fx < split)):
                if (side & low).any():
                    guess[i] = (fx[side & low].mean(), fy[side & low].mean())
            pred = guess
            result = _window_feet(fx, fy, pred, hw, fh)
        elif not known.all():
            result = _window_feet(fx, fy, pred, hw, fh)
        else:
            dx, dy = np.abs(pred[0] - pred[1])
            if np.hypot(dx, dy) <= overlap * body_height:
                # Predicted on top of each other: one foot point for both.
                mid = np.repeat(pred.mean(axis=0, keepdims=True), 2, axis=0)
                one = _window_feet(fx, fy, mid, hw, fh, wanted=(0,))[0]
                result = [one, one]
                # Not flagged: flagging both (this view cannot tell which foot it is) fixed
                # the end of the studio's turn but let the feet swap for good in `walk`,
                # where they pass each other in the side views.
            elif dx >= side_by_side * dy:
                result = _window_feet(fx, fy, pred, hw, fh)
                # Side by side in the image neither foot covers the other: a predicted
                # occlusion (the Z-buffer's centre pixel behind the other shank) is
                # overruled as for two blobs (seed 1: 97.1 -> 97.5 % detected; the
                # revealed feet 1.5 px median off the truth).
                apart[:] = True
            else:
                # One foot behind the other. Where the shoes show it, each foot is
                # measured on its own pixels; else both windows, so the pixels nearer the
                # farther foot's prediction stay out of the nearer foot, and the farther
                # is flagged.
                result = _window_feet(fx, fy, pred, hw, fh)
                shoes = None
                if bgr is not None:
                    shoes = _shoe_split(labels == blobs[0], bgr[y_top : y_low + 1], y_top,
                                        pred, fh, 2.0 * hw)
                if shoes is None:
                    ambiguous[int(np.argmin(pred[:, 1]))] = True
                elif shoes[0].startswith("overlap"):
                    # The shoes tell the feet apart: both measured on their own pixels.
                    far = int(np.argmin(pred[:, 1]))
                    own = shoes[1]
                    near_window = result[1 - far]
                    result = list(own)
                    if shoes[0] == "overlap-specks" and near_window is not None:
                        # Split after dropping specks, the cores are less sure: the
                        # nearer foot keeps its window estimate (its Voronoi share was
                        # 5 px off in a third of `cross` camera 3's frames).
                        result[1 - far] = near_window
                    # Less shoe showing than 0.45 of the nearer foot's sole band: most of
                    # the farther shoe is hidden (the nearer leg's shank across its heel
                    # when walking; shares 0.1-0.43 on the studio), and its centroid slides
                    # 3-6 px toward the toe (0.1-1.2 px at shares 0.53-0.73 standing).
                    ambiguous[far] = own[far][2] < far_share * own[1 - far][2]
                    # Each foot measured on shoe pixels of its own: a predicted occlusion
                    # is overruled as for two blobs (seed 0's `cross`: 51 feet the
                    # Z-buffer called hidden; the farther one, if mostly hidden, is
                    # flagged ambiguous just above). Not after dropping specks: there
                    # the revealed feet were the truth's hidden ones, p95 5 px.
                    apart[:] = shoes[0] == "overlap"
    for i, r in enumerate(result):
        if r is not None:
            pos[i], covs[i], areas[i] = r
    return pos, covs, areas, ambiguous, apart
