"""The learned 2-D stage: BlazePose landmarks as the six tracked points, per camera.

:class:`KeypointTracker` has the blob :class:`mocap.track2d.Tracker`'s interface
(``update(image, predicted_uv, predicted_visible) -> Observation2D``, ``reset()``), so the
pipelines, the capture node and the blob layout (``mocap.layout``) take either.

Per frame: the ROI from the last frame's landmarks (ROI tracking) -- else from the
integration node's prediction of this camera's six points when there is one -- else the
detector on the whole frame; then the landmark model on the ROI. A pose whose presence score
falls under 0.5, or whose points' spread no longer fits its ROI, drops the track and the next
frame starts again from the prediction or the detector.

The six points from the 33 landmarks (the studio's point definitions, ``mocap.body``):

- torso centroid: on the hip-centre-to-shoulder-centre line, 59 % of the way up (the
  centroid sits midway between hip-joint and chin level, 0.70 of the height, with the hips
  at 0.53 and the shoulders at 0.818);
- head: the midpoint of the ears (the skull's centre seen from any side);
- hands: wrist-to-knuckles (the mean of the index and pinky landmarks), extended to the
  hand's midpoint;
- feet: the midpoint of ankle and foot index (toe), as the foot point is ankle-to-toe.

``confidence`` is the mean visibility of the landmarks a point is made from times the pose
score; ``visible`` = confidence >= 0.5 and inside the image; low-visibility points are
found but not visible (the integration node's doubtful views); ``occluded`` is never set
(the model says nothing of predicted occlusion); ``area`` is the point's region in pixels
(the torso's shoulder-hip quadrilateral; a disk for head, hands and feet sized by the
landmarks' spread).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mocap.keypoints._blazepose import (
    Landmarks,
    Roi,
    crop,
    decode_detections,
    decode_landmarks,
    detector_anchors,
    detector_input,
    roi_from_points,
)
from mocap.keypoints._models import TFLiteModel, model_path
from mocap.layout import N_POINTS

__all__ = ["KeypointTracker", "six_points"]

# BlazePose landmark indices.
_NOSE, _L_EAR, _R_EAR = 0, 7, 8
_L_SHOULDER, _R_SHOULDER, _L_HIP, _R_HIP = 11, 12, 23, 24
_L_WRIST, _R_WRIST, _L_PINKY, _R_PINKY, _L_INDEX, _R_INDEX = 15, 16, 17, 18, 19, 20
_L_ANKLE, _R_ANKLE, _L_HEEL, _R_HEEL, _L_TOE, _R_TOE = 27, 28, 29, 30, 31, 32
_BODY_CENTRE, _BODY_SCALE = 33, 34

# Torso centroid between the hip centre (0) and shoulder centre (1): (0.70 - 0.53) / (0.818
# - 0.53) of the studio body model's heights (mocap.body.BodyModel.from_height).
TORSO_UP = 0.59
# Hand point beyond the knuckles' mean, as a multiple of wrist -> knuckles: the hand point
# is the wrist-to-fingertip midpoint (measured on the studio, docs/tracking.md).
HAND_REACH = 1.0
MIN_POSE_SCORE = 0.5
# Landmarks moved to their heatmap's local centroid (the authors' refinement): the ankles
# and toes, which the foot points are made of. Hard studio, 5 motions x 2 seeds: feet
# median 33 / 37 -> 28 / 35 mm; default studio (walk, 4 cameras): 34 / 34 -> 28 / 30 mm.
# Not the knuckles (hard studio right hand 64 -> 55 mm, but the default studio's left hand
# 32 -> 71 mm) nor the torso's and head's landmarks (worse): docs/tracking.md.
REFINED = (_L_ANKLE, _R_ANKLE, _L_TOE, _R_TOE)
MIN_VISIBILITY = 0.5
# Detector candidates kept for the landmark model to confirm (its pose score >= 0.5).
MIN_DETECTION = 0.3
# One-euro smoothing of the six points: cut-off (Hz) at rest, its rise per ROI side per
# second of speed, and the cut-off of the speed estimate itself.
_MIN_CUTOFF_HZ = 2.0
_BETA = 20.0
_SPEED_CUTOFF_HZ = 1.0


def _alpha(cutoff: ArrayLike, dt: float) -> NDArray[np.float64]:
    tau = 1.0 / (2.0 * np.pi * np.asarray(cutoff, dtype=np.float64))
    return 1.0 / (1.0 + tau / dt)


def six_points(lm: Landmarks) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                       NDArray[np.float64]]:
    """The six points ``(6, 2)`` px, their confidence ``(6,)`` and area ``(6,)`` px from one
    pose's landmarks (module docstring)."""
    uv, vis = lm.uv, lm.visibility
    hips = 0.5 * (uv[_L_HIP] + uv[_R_HIP])
    shoulders = 0.5 * (uv[_L_SHOULDER] + uv[_R_SHOULDER])
    points = np.empty((N_POINTS, 2))
    conf = np.empty(N_POINTS)
    area = np.empty(N_POINTS)
    points[0] = hips + TORSO_UP * (shoulders - hips)
    conf[0] = vis[[_L_SHOULDER, _R_SHOULDER, _L_HIP, _R_HIP]].mean()
    quad = uv[[_L_SHOULDER, _R_SHOULDER, _R_HIP, _L_HIP]]
    area[0] = _polygon_area(quad)
    ears = uv[[_L_EAR, _R_EAR]]
    points[1] = ears.mean(axis=0)
    conf[1] = vis[[_L_EAR, _R_EAR, _NOSE]].mean()
    head_r = max(float(np.linalg.norm(ears[0] - ears[1])), 0.6 * float(
        np.linalg.norm(points[1] - shoulders)))
    area[1] = np.pi * (0.5 * head_r) ** 2 * 4.0
    for k, (wrist, pinky, index) in ((2, (_L_WRIST, _L_PINKY, _L_INDEX)),
                                      (3, (_R_WRIST, _R_PINKY, _R_INDEX))):
        knuckles = 0.5 * (uv[pinky] + uv[index])
        points[k] = uv[wrist] + HAND_REACH * (knuckles - uv[wrist])
        conf[k] = vis[[wrist, pinky, index]].mean()
        r = float(np.linalg.norm(knuckles - uv[wrist]))
        area[k] = np.pi * max(r, 1.0) ** 2
    for k, (ankle, heel, toe) in ((4, (_L_ANKLE, _L_HEEL, _L_TOE)),
                                  (5, (_R_ANKLE, _R_HEEL, _R_TOE))):
        points[k] = 0.5 * (uv[ankle] + uv[toe])
        conf[k] = vis[[ankle, heel, toe]].mean()
        r = 0.5 * float(np.linalg.norm(uv[toe] - uv[heel]))
        area[k] = np.pi * max(r, 1.0) ** 2
    return points, conf * lm.score, area


def _polygon_area(p: NDArray[np.float64]) -> float:
    x, y = p[:, 0], p[:, 1]
    return 0.5 * abs(float(x @ np.roll(y, -1) - y @ np.roll(x, -1)))


class KeypointTracker:
    """One camera's learned 2-D stage (module docstring).

    Args:
        fps: the camera's frame rate, for the points' smoothing (None: no smoothing).
        threads: interpreter threads (1: a camera node is one process per camera on a
            shared machine).
        detect_every: run the detector at least every this many frames even while
            tracking (None: only to acquire).
        landmark_every: while a track holds, run the landmark model on one frame in this
            many and give the last observation again on the others (``held`` counts
            them): CPU / ``landmark_every`` for a few millimetres (docs/tracking.md;
            hard studio, 5 motions x 2 seeds, 2: hands median 52.8 / 65.8 -> 57.6 /
            64.3 mm, feet within 0.4 mm). 1: every frame.
    """

    def __init__(self, *, fps: float | None = None, threads: int = 1,
                 detect_every: int | None = None, landmark_every: int = 1) -> None:
        if int(landmark_every) < 1:
            raise ValueError(f"landmark_every: expected an integer >= 1, got {landmark_every!r}")
        self._detector = TFLiteModel(model_path("detector"), threads)
        self._landmarks = TFLiteModel(model_path("landmarks"), threads)
        self._anchors = detector_anchors()
        self.detect_every = detect_every
        self.landmark_every = int(landmark_every)
        self.fps = fps
        self.reset()
        self.detections = 0
        self.frames = 0
        self.landmark_runs = 0
        self.held = 0
        self.frames_without_pose = 0
        self._score_sum = 0.0

    def reset(self) -> None:
        """Forget the track (the next frame starts from a prediction or the detector)."""
        self._roi: Roi | None = None
        self._since_detect = 0
        self.last_landmarks: Landmarks | None = None
        self._smooth: NDArray[np.float64] | None = None
        self._speed = np.zeros(N_POINTS)
        self._last: Any = None  # the last observation with a pose (landmark_every)
        self._since_landmarks = 0

    def update(
        self,
        image: ArrayLike,
        predicted_uv: ArrayLike | None = None,
        predicted_visible: ArrayLike | None = None,
    ) -> Any:
        """Track one frame (YUYV ``(H, W, 2)`` or BGR ``(H, W, 3)`` uint8) and return an
        ``Observation2D``. ``predicted_uv`` ``(6, 2)`` (NaN = unknown) seeds the ROI when
        there is no track; ``predicted_visible`` is accepted for the blob tracker's
        interface and not used (the model sees occlusion for itself)."""
        from mocap.track2d import Observation2D, to_bgr

        frame = np.asarray(image)
        if frame.ndim != 3 or frame.shape[2] not in (2, 3) or frame.dtype != np.uint8:
            raise ValueError(
                f"image: expected a YUYV (H, W, 2) or BGR (H, W, 3) uint8 frame, got "
                f"{frame.shape} {frame.dtype}")
        self.frames += 1
        if self._last is not None and self._since_landmarks < self.landmark_every:
            self._since_landmarks += 1
            self.held += 1
            return self._last
        rgb = to_bgr(frame)[:, :, ::-1]
        h, w = rgb.shape[:2]
        lm = None
        if self._roi is not None and (self.detect_every is None
                                      or self._since_detect < self.detect_every):
            lm = self._landmark(rgb, self._roi)
        if lm is None and predicted_uv is not None:
            roi = _roi_from_prediction(np.asarray(predicted_uv, dtype=np.float64))
            if roi is not None:
                lm = self._landmark(rgb, roi)
        if lm is None:
            roi = self._detect(rgb)
            if roi is not None:
                self._since_detect = 0
                lm = self._landmark(rgb, roi)
        self._since_detect += 1
        if lm is None:
            self._roi = None
            self.last_landmarks = None
            self._smooth = None
            self._last = None
            self.frames_without_pose += 1
            return Observation2D.empty()
        self.last_landmarks = lm
        self._score_sum += lm.score
        self._roi = roi_from_points(lm.uv[_BODY_CENTRE], lm.uv[_BODY_SCALE])
        points, conf, area = six_points(lm)
        points = self._smoothed(points, self._roi.size)
        inside = (points[:, 0] >= 0) & (points[:, 0] <= w - 1) & (points[:, 1] >= 0) \
            & (points[:, 1] <= h - 1)
        visible = inside & (conf >= MIN_VISIBILITY)
        points = np.where(inside[:, None], points, np.nan)
        conf = np.where(inside, conf, 0.0)
        area = np.where(inside, area, 0.0)
        # Spread: ~1 % of the ROI's side, the landmark model's typical error (px^2).
        sigma2 = (0.01 * self._roi.size) ** 2
        cov = np.where(inside[:, None, None], np.eye(2)[None] * sigma2, np.nan)
        lo = np.nanmin(lm.uv[:33], axis=0)
        hi = np.nanmax(lm.uv[:33], axis=0)
        x0, y0 = max(0, int(lo[0])), max(0, int(lo[1]))
        bbox = (x0, y0, max(0, min(w, int(hi[0]) + 1) - x0), max(0, min(h, int(hi[1]) + 1) - y0))
        obs = Observation2D(points, cov, area, conf, visible, np.zeros(N_POINTS, bool),
                            bbox=bbox)
        if self.landmark_every > 1:
            self._last, self._since_landmarks = obs, 1
        return obs

    def statistics(self) -> dict[str, Any]:
        """The detector's figures so far, for a camera's summary and the report: frames,
        frames without a pose, landmark-model runs, frames held (``landmark_every``),
        detector runs (acquisitions, tiles included), mean pose score of the poses found
        (the model's own quality figure, 0-1)."""
        with_pose = self.frames - self.frames_without_pose - self.held
        return {
            "model": "BlazePose full (pose_landmark_full.tflite + pose_detection.tflite)",
            "frames": self.frames,
            "frames_without_pose": self.frames_without_pose,
            "landmark_runs": self.landmark_runs,
            "frames_held": self.held,
            "detector_runs": self.detections,
            "mean_pose_score": round(self._score_sum / with_pose, 3) if with_pose else None,
        }

    def _smoothed(self, points: NDArray[np.float64], body: float) -> NDArray[np.float64]:
        """A one-euro filter per point (Casiez et al. 2012), as the models' authors smooth
        landmarks between frames: a low cut-off for a still point (jitter of 1-5 px on the
        studio's hands), rising with its speed so a moving hand does not lag. Speeds are in
        ROI sides per second, so the filter is the same for a near and a far subject."""
        if self.fps is None or self._smooth is None or body <= 0:
            self._smooth = points.copy()
            self._speed[:] = 0.0
            return points
        dt = self.landmark_every / self.fps  # the time between two landmark runs
        speed = np.linalg.norm(points - self._smooth, axis=1) / (body * dt)
        self._speed += _alpha(_SPEED_CUTOFF_HZ, dt) * (speed - self._speed)
        cutoff = _MIN_CUTOFF_HZ + _BETA * self._speed
        a = _alpha(cutoff, dt)[:, None]
        self._smooth = self._smooth + a * (points - self._smooth)
        return self._smooth.copy()

    def _detect(self, rgb: NDArray[np.uint8]) -> Roi | None:
        """The best detection's ROI: on the whole (letterboxed) frame, else on square tiles
        along its long side (a subject a quarter of a portrait frame's height is ~60 px in
        the detector's 224 input, where its scores hover round 0.5; a tile doubles that).
        Candidates down to :data:`MIN_DETECTION` are kept: the landmark model's pose score
        decides."""
        best: tuple[float, NDArray[np.float64]] | None = None
        for x0, y0, tile in _tiles(rgb):
            x, scale, pad = detector_input(tile)
            boxes, scores = self._detector.run(x)
            self.detections += 1
            found = decode_detections(boxes, scores, self._anchors, scale, pad,
                                      min_score=MIN_DETECTION)
            if found and (best is None or found[0][0] > best[0]):
                best = (found[0][0], found[0][1] + np.array([x0, y0], dtype=np.float64))
            if best is not None and best[0] >= 0.5:
                break
        if best is None:
            return None
        kps = best[1]
        return roi_from_points(kps[0], kps[1])

    def _landmark(self, rgb: NDArray[np.uint8], roi: Roi) -> Landmarks | None:
        if not (roi.size > 8.0 and np.isfinite([roi.cx, roi.cy, roi.rotation]).all()):
            return None
        self.landmark_runs += 1
        lm = decode_landmarks(self._landmarks.run(crop(rgb, roi)), roi, refine=REFINED)
        if lm.score < MIN_POSE_SCORE or not np.isfinite(lm.uv).all():
            return None
        return lm


def _tiles(rgb: NDArray[np.uint8]) -> list[tuple[int, int, NDArray[np.uint8]]]:
    """The whole frame, then square tiles of the short side along the long side
    (overlapping evenly), as ``(x0, y0, view)``."""
    h, w = rgb.shape[:2]
    out = [(0, 0, rgb)]
    side = min(h, w)
    n = int(np.ceil(max(h, w) / side))
    if n < 2 or max(h, w) < 1.3 * side:
        return out
    for start in np.linspace(0, max(h, w) - side, n).round().astype(int):
        if h > w:
            out.append((0, int(start), rgb[start:start + side]))
        else:
            out.append((int(start), 0, rgb[:, start:start + side]))
    return out


def _roi_from_prediction(uv: NDArray[np.float64]) -> Roi | None:
    """A body ROI from the predicted six points: centre between torso and feet's mean
    (about the hip centre) and the head, upright along torso->head."""
    if uv.shape != (N_POINTS, 2):
        return None
    ok: NDArray[np.bool_] = np.asarray(np.isfinite(uv).all(axis=1), dtype=bool)
    if not (ok[0] and ok[1]):
        return None
    torso, head = uv[0], uv[1]
    feet = uv[[4, 5]][ok[[4, 5]]]
    # Hip centre ~ 0.4 of the way from the torso to the feet; body scale point above the
    # head by a tenth of the body (the detector's circle point is above the head).
    hip = torso + (0.35 * (feet.mean(axis=0) - torso) if len(feet) else 0.3 * (torso - head))
    top = head + 0.25 * (head - hip)
    return roi_from_points(hip, top)
