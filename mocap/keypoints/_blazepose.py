"""BlazePose pre- and post-processing, as pure functions on arrays (pixels, OpenCV axes).

The two-stage pipeline of the models' authors (Bazarevsky et al. 2020, "BlazePose"):

1. **Detector** (224x224, input in [-1, 1], the image letterboxed): an SSD over 2254 fixed
   anchors (strides 8, 16, 32: 2, 2 and 6 anchors a cell); each gives a score logit, a box
   and four key points (hip centre, a point on the circle round the whole body, shoulder
   centre, a point on the circle round the upper body). Boxes over 0.5 are merged by
   weighted non-maximum suppression (IoU 0.3).
2. **Region of interest**: centred on the hip centre, side twice the distance to the body
   circle's point, times 1.25, turned so that the body axis points up in the crop.
3. **Landmark model** (256x256 crop, input in [0, 1]): 39 landmarks (the 33 of the
   BlazePose topology and two auxiliary ones, 33 = body centre and 34 = body-scale point,
   from which the next frame's ROI is made: ROI tracking, no detector while the pose holds)
   with x, y (crop pixels), z, visibility and presence logits, and a pose-presence score.
   The model's 64x64 heatmaps refine the landmarks the caller names
   (:func:`refine_from_heatmap`, a 5x5 window, as the authors' graph does with 7x7): on the
   hard studio the ankles and toes gain, the torso's and head's landmarks lose
   (torso / head median 1.4 / 1.7 -> 2.2 / 2.1 px with every landmark refined).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "DETECTOR_SIZE",
    "LANDMARK_SIZE",
    "Roi",
    "crop",
    "decode_detections",
    "decode_landmarks",
    "detector_input",
    "detector_anchors",
    "roi_from_points",
]

DETECTOR_SIZE = 224
LANDMARK_SIZE = 256
N_LANDMARKS = 39
_STRIDES = (8, 16, 32)
_ANCHORS_PER_CELL = (2, 2, 6)  # layers of one stride merged: 1, 1 and 3 layers of 2 anchors
_ROI_SCALE = 1.25
_MIN_SCORE = 0.5
_NMS_IOU = 0.3

F64 = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class Roi:
    """A square, rotated region of the image: centre (px), side (px), rotation (rad; 0 =
    the body axis points up)."""

    cx: float
    cy: float
    size: float
    rotation: float

    def crop_to_image(self, side: int) -> F64:
        """``(2, 3)`` affine map from crop pixels (``side`` square) to image pixels."""
        c, s = np.cos(self.rotation), np.sin(self.rotation)
        rot = np.array([[c, -s], [s, c]]) * (self.size / side)
        centre = np.array([self.cx, self.cy])
        offset = centre - rot @ np.array([side / 2.0, side / 2.0])
        return np.hstack([rot, offset[:, None]])


def detector_anchors() -> F64:
    """``(2254, 2)`` anchor centres in [0, 1] (fixed anchor size 1)."""
    rows = []
    for stride, per_cell in zip(_STRIDES, _ANCHORS_PER_CELL, strict=True):
        n = DETECTOR_SIZE // stride
        ys, xs = np.mgrid[0:n, 0:n]
        centres = np.stack([(xs.ravel() + 0.5) / n, (ys.ravel() + 0.5) / n], axis=1)
        rows.append(np.repeat(centres, per_cell, axis=0))
    return np.concatenate(rows)


def detector_input(rgb: NDArray[np.uint8]) -> tuple[NDArray[np.float32], float, F64]:
    """The letterboxed ``(1, 224, 224, 3)`` input in [-1, 1], the scale (input px per
    image px) and the padding ``(x, y)`` in input pixels."""
    h, w = rgb.shape[:2]
    scale = DETECTOR_SIZE / max(h, w)
    nw, nh = max(1, round(w * scale)), max(1, round(h * scale))
    pad = np.array([(DETECTOR_SIZE - nw) / 2.0, (DETECTOR_SIZE - nh) / 2.0])
    out = np.zeros((DETECTOR_SIZE, DETECTOR_SIZE, 3), np.float32)
    px, py = int(pad[0]), int(pad[1])
    small = cv2.resize(rgb, (nw, nh), interpolation=cv2.INTER_AREA)
    out[py:py + nh, px:px + nw] = small.astype(np.float32) * (2.0 / 255.0) - 1.0
    return out[None], scale, np.array([px, py], dtype=np.float64)


def decode_detections(
    boxes: NDArray[np.float32],
    scores: NDArray[np.float32],
    anchors: F64,
    scale: float,
    pad: F64,
    min_score: float = _MIN_SCORE,
) -> list[tuple[float, F64]]:
    """Detections as ``(score, keypoints (4, 2) image px)``, best first, after weighted NMS.

    ``boxes`` ``(1, 2254, 12)``: x, y, w, h and four key points (input pixels, relative to
    the anchor); ``scores`` ``(1, 2254, 1)`` logits."""
    raw = boxes.reshape(-1, 12).astype(np.float64)
    logit = np.clip(scores.reshape(-1).astype(np.float64), -100.0, 100.0)
    score = 1.0 / (1.0 + np.exp(-logit))
    keep = np.flatnonzero(score >= min_score)
    if keep.size == 0:
        return []
    raw, score, anc = raw[keep], score[keep], anchors[keep]
    centre = raw[:, 0:2] / DETECTOR_SIZE + anc
    half = 0.5 * raw[:, 2:4] / DETECTOR_SIZE
    box = np.hstack([centre - half, centre + half])  # (N, 4) x0 y0 x1 y1, normalised
    kps = raw[:, 4:12].reshape(-1, 4, 2) / DETECTOR_SIZE + anc[:, None, :]
    order = np.argsort(-score)
    out: list[tuple[float, F64]] = []
    remaining = order
    while remaining.size:
        best = remaining[0]
        iou = _iou(box[best], box[remaining])
        group = remaining[iou > _NMS_IOU]
        group = group if group.size else remaining[:1]
        w = score[group]
        merged = (kps[group] * w[:, None, None]).sum(axis=0) / w.sum()
        pixels = (merged * DETECTOR_SIZE - pad) / scale
        out.append((float(score[best]), pixels))
        remaining = remaining[iou <= _NMS_IOU]
        remaining = remaining[remaining != best]
    return out


def _iou(a: F64, b: F64) -> F64:
    x0, y0 = np.maximum(a[0], b[:, 0]), np.maximum(a[1], b[:, 1])
    x1, y1 = np.minimum(a[2], b[:, 2]), np.minimum(a[3], b[:, 3])
    inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1]) - inter
    return np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)


def roi_from_points(centre: F64, scale_point: F64) -> Roi:
    """The ROI round a body: centre (hip centre / body centre), side 2 x 1.25 x the
    distance to the body-scale point, turned so the centre-to-scale-point axis is up."""
    d = np.asarray(scale_point, dtype=np.float64) - np.asarray(centre, dtype=np.float64)
    angle = np.pi / 2.0 - np.arctan2(-d[1], d[0])
    angle = (angle + np.pi) % (2.0 * np.pi) - np.pi
    size = 2.0 * float(np.hypot(d[0], d[1])) * _ROI_SCALE
    return Roi(float(centre[0]), float(centre[1]), size, float(angle))


def crop(rgb: NDArray[np.uint8], roi: Roi) -> NDArray[np.float32]:
    """The ``(1, 256, 256, 3)`` landmark-model input in [0, 1] (outside the image: 0)."""
    m = roi.crop_to_image(LANDMARK_SIZE)
    patch = cv2.warpAffine(rgb, m, (LANDMARK_SIZE, LANDMARK_SIZE),
                           flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                           borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0))
    return (patch.astype(np.float32) * (1.0 / 255.0))[None]


@dataclass(frozen=True, slots=True)
class Landmarks:
    """One pose's landmarks in image pixels: ``uv`` (39, 2), ``visibility`` and
    ``presence`` (39,) in [0, 1], and the pose-presence ``score``."""

    uv: F64
    visibility: F64
    presence: F64
    score: float


def decode_landmarks(outputs: list[NDArray[np.float32]], roi: Roi,
                     refine: tuple[int, ...] = ()) -> Landmarks:
    """The landmark model's outputs (Identity = landmarks, Identity_1 = pose flag,
    Identity_3 = heatmaps) as :class:`Landmarks` in image pixels; the landmarks in
    ``refine`` moved to their heatmap's local centroid (:func:`refine_from_heatmap`)."""
    raw = outputs[0].reshape(N_LANDMARKS, 5).astype(np.float64)
    flag = float(np.ravel(outputs[1])[0])
    xy = raw[:, 0:2]
    if refine and len(outputs) > 3:
        xy = refine_from_heatmap(xy, outputs[3].reshape(outputs[3].shape[-3:]), refine)
    m = roi.crop_to_image(LANDMARK_SIZE)
    uv = xy @ m[:, :2].T + m[:, 2]
    visibility = _sigmoid(raw[:, 3])
    presence = _sigmoid(raw[:, 4])
    return Landmarks(uv, visibility, presence, flag)


#: The heatmap window (cells of the 64x64 map, 4 crop pixels each) of the refinement.
HEATMAP_KERNEL = 5


def refine_from_heatmap(xy: F64, heatmap: NDArray[np.float32], which: tuple[int, ...],
                        kernel: int = HEATMAP_KERNEL) -> F64:
    """``xy`` (39, 2) crop pixels with the landmarks ``which`` moved to the centroid of
    their heatmap (sigmoid of the logits) over a ``kernel`` x ``kernel`` window round
    them, as the authors' graph refines them; the others as they are."""
    out = xy.copy()
    side = heatmap.shape[0]
    cell = LANDMARK_SIZE / side
    half = kernel // 2
    for j in which:
        # floor, not int(): a landmark just left of or above the crop is off it, not cell 0
        cx, cy = math.floor(xy[j, 0] / cell), math.floor(xy[j, 1] / cell)
        x0, x1 = max(0, cx - half), min(side, cx + half + 1)
        y0, y1 = max(0, cy - half), min(side, cy + half + 1)
        if x0 >= x1 or y0 >= y1:
            continue  # the landmark is off the crop: nothing to refine with
        w = _sigmoid(heatmap[y0:y1, x0:x1, j].astype(np.float64))
        total = float(w.sum())
        if total <= 0.0:
            continue
        ys, xs = np.mgrid[y0:y1, x0:x1]
        out[j, 0] = float((w * (xs + 0.5)).sum()) / total * cell
        out[j, 1] = float((w * (ys + 0.5)).sum()) / total * cell
    return out


def _sigmoid(x: F64) -> F64:
    return 1.0 / (1.0 + np.exp(-np.clip(x, -60.0, 60.0)))
