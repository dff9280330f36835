"""Head and hands of a subject whose skin is not just head and hands (issue 14 item 4).

With bare forearms, arms or torso, the skin blobs of eq. 4 are no longer the head and the
hands: one skin region spans face, chest and arms, and its centroid lies on the chest. For
such a subject (:func:`bare_share`: much of the silhouette is skin) the tracker measures

- the **head above the shoulders** (:func:`head_from_top`): the top of the silhouette in
  the head's columns, and the silhouette below it for one head length, in a band a head
  wide (the shoulders are wider and lie lower); its centroid is the head's centre (the
  head is symmetric about it);
- each **hand at the end of its arm** (:func:`hand_at_arm_end`): the skin (and silhouette)
  pixels near the predicted hand, the point of them farthest out along the arm's direction
  (from the neck to the predicted hand) is the fingertip, and the centroid of the pixels
  within one hand length of it is the hand's centre; a hand in front of bare skin (the
  chest, the other arm) is not separable there, which :func:`hand_at_arm_end` reports so
  the view is left out for it;
- :func:`arm_ends`: with no prediction, the two farthest skin points from the neck on
  either side of the body above the waist (the acquisition).

Lengths scale with the person's pixel height ``body_px``: head length 0.13, hand length
0.108, forearm and upper arm 0.146 and 0.186 of the body height (``mocap.body``'s
proportions). Pure numpy/OpenCV on the ROI arrays the tracker already has.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = ["HAND_LENGTH", "HEAD_LENGTH", "arm_ends", "bare_share", "hand_at_arm_end",
           "head_from_top", "thin_skin"]

HEAD_LENGTH = 0.13
HAND_LENGTH = 0.108
_PIXEL_VAR = np.eye(2) / 12.0
_ROI_MARGIN = 4  # the tracker's ROI: the silhouette's bounding box and this many pixels

Blob = tuple[NDArray[np.float64], NDArray[np.float64], float]


def bare_share(skin8: NDArray[np.uint8], sil: NDArray[np.uint8]) -> float:
    """Share of the silhouette's pixels that are skin (head and hands alone: ~0.05-0.10)."""
    body = cv2.countNonZero(sil)
    if body == 0:
        return 0.0
    return float(cv2.countNonZero(cv2.bitwise_and(skin8, sil)) / body)


def _moments(xs: NDArray[np.floating], ys: NDArray[np.floating]) -> Blob:
    pts = np.stack([xs, ys], axis=1)
    mean = pts.mean(axis=0)
    d = pts - mean
    return mean, d.T @ d / len(pts) + _PIXEL_VAR, float(len(pts))


def head_from_top(
    sil: NDArray[np.uint8], pred: NDArray[np.float64], body_px: float,
) -> Blob | None:
    """The head (ROI px): mean, covariance, pixels; ``pred`` the predicted head (NaN: the
    silhouette's median column of its top fifth). None when nothing is there."""
    h, w = sil.shape
    length = HEAD_LENGTH * body_px
    half = max(2.0, 0.45 * length)
    rows_any = np.flatnonzero(sil.any(axis=1))
    if rows_any.size == 0 or length < 3:
        return None
    lo, hi = 0.0, float(w)  # where the band's centre may go
    if np.isfinite(pred).all():
        cx, y_from = float(pred[0]), max(0.0, float(pred[1]) - 1.2 * length)
    else:
        # Acquisition: the head sits above the torso, the column of the silhouette's
        # thickest point (the bare torso's core; arms and legs are thinner), and the band
        # stays within half a head length of it. The median column of the top rows lay
        # between head and a hand raised beside it (`cross`) and the band went to the
        # hand, which the 3-D head then followed for the rest of the motion. (Not with a
        # prediction: a body bent forward has its head a head length or more beside the
        # core in a side view, `reach`.)
        dist = cv2.distanceTransform(sil, cv2.DIST_L2, 3)
        cx = float(np.unravel_index(int(np.argmax(dist)), dist.shape)[1])
        y_from = float(rows_any[0])
        lo, hi = cx - 0.5 * length, cx + 0.5 * length
    mean = None
    for _ in range(2):  # centre the column band on the head found
        x0, x1 = max(0, int(round(cx - half))), min(w, int(round(cx + half)) + 1)
        y0 = int(y_from)
        window = sil[y0:, x0:x1]
        counts = np.count_nonzero(window, axis=1)
        # The head's top: the first row the silhouette fills a third of the band in (a
        # thin arm raised through the band does not).
        full = np.flatnonzero(counts >= max(2.0, 0.33 * (x1 - x0)))
        if full.size == 0:
            return None
        top = y0 + int(full[0])
        ys, xs = np.nonzero(sil[top : min(h, int(top + length)), x0:x1])
        if ys.size < 4:
            return None
        mean, cov, area = _moments(xs + float(x0), ys + float(top))
        cx = float(np.clip(mean[0], lo, hi))
    assert mean is not None
    return mean, cov, area


def thin_skin(skin8: NDArray[np.uint8], body_px: float) -> NDArray[np.uint8]:
    """The arms' and hands' skin: ``skin8`` without the broad regions (bare torso, face),
    i.e. without its opening by a disc 0.09 body heights across (twice an arm's width),
    grown by 0.03 body heights so the arm keeps clear of the torso's rim."""
    size = max(3, int(round(0.09 * body_px)) | 1)
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
    # Closed first: speckles of missed skin (noise, codec) would break the broad regions.
    solid = cv2.morphologyEx(skin8, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    rim = max(3, int(round(0.03 * body_px)) | 1)
    broad = cv2.dilate(cv2.morphologyEx(solid, cv2.MORPH_OPEN, disc), np.ones((rim, rim), np.uint8))
    thin = np.asarray(cv2.bitwise_and(skin8, cv2.bitwise_not(broad)), np.uint8)
    # Bare lower legs are as thin as arms: the skin that stands on the floor (reaches the
    # silhouette's lowest rows, here the ROI's) and starts below the waist is a leg, not
    # an arm (a hand predicted low beside the thigh slid onto the knee and stayed there).
    h = thin.shape[0]
    n, labels, stats, _ = cv2.connectedComponentsWithStats(thin, connectivity=8)
    top, height = stats[1:, cv2.CC_STAT_TOP], stats[1:, cv2.CC_STAT_HEIGHT]
    legs = 1 + np.flatnonzero((top + height >= h - _ROI_MARGIN - 0.05 * body_px)
                              & (top >= 0.45 * h))
    if legs.size:
        thin[np.isin(labels, legs)] = 0
    return thin


def hand_at_arm_end(
    thin: NDArray[np.uint8], pred: NDArray[np.float64], neck: NDArray[np.float64],
    body_px: float, *, min_share: float = 0.35, gate: float = 0.8,
) -> tuple[Blob, bool] | None:
    """The hand (ROI px) at the end of its arm near ``pred``: ``((mean, cov, area),
    separable)``; None when there is no arm skin near the prediction.

    ``thin`` is :func:`thin_skin`. The arm's pixels within 1.4 hand lengths of ``pred``
    lie along the forearm; of the two ends of their principal axis the fingertip is the
    one inside the search disc (the other runs on towards the elbow and out of it; a tie
    goes to the end farther from ``neck``), and the hand is the pixels within one hand
    length of it. ``separable`` is False when fewer arm pixels are there than
    ``min_share`` of a hand's (a hand in front of bare skin, merged into the broad region:
    this view cannot place it), or when the hand found is more than ``gate`` hand lengths
    from ``pred`` (the end of another limb passing by).
    """
    hand = HAND_LENGTH * body_px
    radius = 1.4 * hand
    h, w = thin.shape
    x0, x1 = max(0, int(pred[0] - radius)), min(w, int(pred[0] + radius) + 1)
    y0, y1 = max(0, int(pred[1] - radius)), min(h, int(pred[1] + radius) + 1)
    if x1 <= x0 or y1 <= y0:
        return None
    ys, xs = np.nonzero(thin[y0:y1, x0:x1])
    if ys.size < 4:
        return None
    pts = np.stack([xs + float(x0), ys + float(y0)], axis=1)
    dist = np.hypot(*(pts - pred).T)
    inside = dist <= radius
    pts, dist = pts[inside], dist[inside]
    if len(pts) < 4:
        return None
    centre = pts.mean(axis=0)
    d = pts - centre
    evals, evecs = np.linalg.eigh(d.T @ d)
    unit = evecs[:, 1]
    along = d @ unit
    lo, hi = np.percentile(along, [2, 98])
    rim = dist > 0.85 * radius
    at_lo = int(np.count_nonzero(rim & (along <= lo + 0.3 * hand)))
    at_hi = int(np.count_nonzero(rim & (along >= hi - 0.3 * hand)))
    if at_lo == at_hi:
        outward = float((centre - neck) @ unit)
        tip_hi = outward >= 0
    else:
        tip_hi = at_hi < at_lo
    mine = pts[along >= hi - hand] if tip_hi else pts[along <= lo + hand]
    if len(mine) < 4:
        return None
    blob = _moments(mine[:, 0], mine[:, 1])
    hand_px = HAND_LENGTH * 0.038 * body_px * body_px  # a hand's area, 0.108 x 0.038 H^2
    # An end far from the prediction is another limb's (the other forearm passing by).
    near = float(np.hypot(*(blob[0] - pred))) <= gate * hand
    return blob, bool(near and len(mine) >= min_share * hand_px)


def arm_ends(
    skin8: NDArray[np.uint8], neck: NDArray[np.float64], body_px: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Rough hand positions (ROI px) with no prediction: on each side of the neck's column,
    the skin pixel above the waist (0.45 body heights below the neck) farthest from the
    neck, moved half a hand back toward it. Returns (image-left, image-right), NaN where a
    side has no skin beyond a head length from the neck."""
    ys, xs = np.nonzero(skin8)
    out = [np.full(2, np.nan), np.full(2, np.nan)]
    if ys.size == 0:
        return out[0], out[1]
    pts = np.stack([xs, ys], axis=1).astype(np.float64)
    pts = pts[pts[:, 1] <= neck[1] + 0.45 * body_px]
    d = pts - neck
    dist = np.hypot(d[:, 0], d[:, 1])
    for k, side in enumerate((d[:, 0] < 0, d[:, 0] >= 0)):
        far = side & (dist > HEAD_LENGTH * body_px)
        if not far.any():
            continue
        j = int(np.flatnonzero(far)[np.argmax(dist[far])])
        out[k] = pts[j] - 0.5 * HAND_LENGTH * body_px * d[j] / dist[j]
    return out[0], out[1]


def hand_on_skin(
    gray: NDArray[np.uint8], skin8: NDArray[np.uint8], pred: NDArray[np.float64],
    body_px: float, *, gate: float = 0.8,
) -> Blob | None:
    """A hand in front of bare skin (chest, face, the other arm), near ``pred`` (ROI px):
    the skin there cut along intensity edges (Canny on ``gray``: the occluding contour of
    the hand is a shading step even where its colour matches), and the hand-sized piece
    (0.4-2 hands' area) nearest the prediction, within ``gate`` hand lengths. None when no
    such piece is there."""
    hand = HAND_LENGTH * body_px
    radius = int(round(1.6 * hand))
    h, w = skin8.shape
    x0, x1 = max(0, int(pred[0]) - radius), min(w, int(pred[0]) + radius + 1)
    y0, y1 = max(0, int(pred[1]) - radius), min(h, int(pred[1]) + radius + 1)
    if x1 - x0 < 4 or y1 - y0 < 4:
        return None
    edges = cv2.Canny(np.ascontiguousarray(gray[y0:y1, x0:x1]), 20, 45)
    pieces = cv2.bitwise_and(skin8[y0:y1, x0:x1], cv2.bitwise_not(edges))
    n, labels, stats, cents = cv2.connectedComponentsWithStats(pieces, connectivity=4)
    hand_px = HAND_LENGTH * 0.038 * body_px * body_px
    best, best_d = 0, gate * hand
    local = pred - (x0, y0)
    for i in range(1, n):
        if not 0.4 * hand_px <= stats[i, cv2.CC_STAT_AREA] <= 2.0 * hand_px:
            continue
        d = float(np.hypot(*(cents[i] - local)))
        if d < best_d:
            best, best_d = i, d
    if best == 0:
        return None
    ys, xs = np.nonzero(labels == best)
    return _moments(xs + float(x0), ys + float(y0))
