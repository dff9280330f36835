"""The motion capture pipeline in one process, frame by frame, without asyncio.

    camera images --> per-camera Tracker (2-D blobs) --> fusion (3-D points, viewpoint pair)
                  --> filter (smoothing, next-frame prediction) --> IK (body pose) --> results
                        ^                                                |
                        +---- predicted 2-D positions and visibility ----+   (paper 3.3.3, 3.3.5)

Two classes split the work the way the cluster does (paper Fig. 15), so that the node tasks
in :mod:`mocap.nodes` are thin wrappers:

- :class:`Integrator` is the integration node: it takes each camera's 2-D observations of a
  frame (or nothing, for a camera that did not arrive), reconstructs the six points
  (:func:`mocap.fusion.fuse_points` with the frontal pair from :func:`mocap.fusion.select_pair`),
  filters them, fits the body model, and predicts what every camera will see next frame
  (:func:`mocap.fusion.predict_views`, with the predicted figure as occluders).
- :class:`Pipeline` adds one :class:`mocap.track2d.Tracker` per camera in front of it; this is
  what ``mocap run`` and the accuracy benchmark drive.

Building a pipeline for the studio or a session folder, and running it offline over a
whole session, is :mod:`mocap.offline`. What the integrator does beyond the paper, and
what each step measured, is ``docs/fusion.md``.

Units: world metres, Z up; image pixels (OpenCV); time in seconds; NaN = not observed.
Points are in ``mocap.body.POINT_NAMES`` order.
"""

from __future__ import annotations

import dataclasses
import math
import time as _time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mocap._cpu import StageTimes
from mocap.fusion import (
    DEFAULT_BLOB_RADII,
    Method,
    PredictedViews,
    body_occluders,
    feet_moved,
    foot_offsets,
    foot_pan,
    fuse_points,
    head_to_torso,
    limit_drift,
    predict_views,
    rigid_torso,
    select_pair,
)
from mocap.geometry import CameraGroup
from mocap.layout import LEFT_FOOT as _LEFT_FOOT
from mocap.layout import N_POINTS
from mocap.layout import RIGHT_FOOT as _RIGHT_FOOT

__all__ = [
    "LEARNED_DETECTOR",
    "MAX_PREDICTION_AGE",
    "FrameResult",
    "Integrator",
    "Pipeline",
    "aged_prediction",
    "doubtful_observations",
    "observation_arrays",
]

_FEET_HISTORY = 8  # predicted_views() feet kept for the foot model (Integrator._feet_used)

#: :class:`Integrator` options for a learned 2-D stage (``detector: keypoints``): views
#: weighted by confidence, a looser outlier-view threshold (the
#: model's 2-D error is a few pixels, a blob centroid's under one), one left/right swap per
#: view for hands and feet together (the model mirrors whole views), and no foot model (it
#: corrects for where the *silhouette* rule puts a foot, which a landmark model does not
#: use). docs/fusion.md.
LEARNED_DETECTOR: dict[str, Any] = {
    "weight_by_confidence": True,
    "labels": "body",
    "max_reprojection_px": 8.0,
    "foot_model": False,
}


@dataclass(frozen=True, slots=True)
class FrameResult:
    """Everything the pipeline knows about one frame after integration.

    Attributes:
        frame: frame number (matches the cameras' frame numbers).
        time: capture time of the frame in seconds (offline: ``frame / fps``).
        points: ``(6, 3)`` reconstructed world positions (metres); predicted where
            ``method == PREDICTED``; NaN where ``NONE``.
        method: ``(6,)`` :class:`mocap.fusion.Method` per point.
        n_views: ``(6,)`` cameras that contributed to each point.
        smoothed: ``(6, 3)`` the filter's estimate for this frame (drives the body model).
        predicted_next: ``(6, 3)`` the filter's prediction for the next frame.
        pair: the frontal camera pair selected for this frame.
        uv_used: ``(C, 6, 2)`` per camera the 2-D positions that went into the points
            (NaN where not used).
        uv_tracked: ``(C, 6, 2)`` per camera every tracked 2-D position (NaN = none), with
            left/right labels as fusion corrected them.
        present: ``(C,)`` which cameras delivered observations for this frame.
        pose: the fitted body pose (``mocap.body`` IK result's pose), or None without a model.
        joints: the fitted figure's joint positions (``mocap.body.Joints``), or None.
        compute_s: seconds spent integrating this frame (tracking excluded).
    """

    frame: int
    time: float
    points: NDArray[np.float64]
    method: NDArray[np.int8]
    n_views: NDArray[np.int64]
    smoothed: NDArray[np.float64]
    predicted_next: NDArray[np.float64]
    pair: tuple[int, int]
    uv_used: NDArray[np.float64]
    uv_tracked: NDArray[np.float64]
    present: NDArray[np.bool_]
    pose: Any = None
    joints: Any = None
    compute_s: float = 0.0

    @property
    def n_cameras(self) -> int:
        """How many cameras delivered observations for this frame."""
        return int(self.present.sum())

    @property
    def contributing(self) -> int:
        """How many cameras contributed at least one point to this frame."""
        finite = np.asarray(np.isfinite(self.uv_used).all(axis=2), dtype=bool)
        return int(finite.any(axis=1).sum())


@dataclass
class _State:
    predicted: NDArray[np.float64] = field(default_factory=lambda: np.full((N_POINTS, 3), np.nan))
    pair: tuple[int, int] | None = None
    pose: Any = None
    last_measured: NDArray[np.float64] = field(
        default_factory=lambda: np.full((N_POINTS, 3), np.nan))
    # (C, 2, 2) px: the feet predictions the trackers were given (last predicted_views()).
    feet_uv: NDArray[np.float64] | None = None
    # The body pan of the predicted figure (radians; last predicted_views()), or None.
    body_pan: float | None = None
    # The last frame integrated (None: none yet); predictions are by frame number from it.
    frame: int | None = None
    # Per point its last measured position where it was not measured in the last frame
    # (the limit_drift anchor), NaN elsewhere.
    anchor: NDArray[np.float64] = field(default_factory=lambda: np.full((N_POINTS, 3), np.nan))
    # (C, 6, 2) px per frame: the image motion of the last predicted_views() prediction.
    motion: NDArray[np.float64] | None = None
    # The frame the last predicted_views() was for.
    views_frame: int | None = None
    # The recent predicted_views() feet: (made after frame, for frame, (C, 2, 2) px,
    # (C, 2, 2) px per frame), newest last, for the feet predictions the trackers had.
    feet_history: list[tuple[int | None, int | None, NDArray[np.float64],
                             NDArray[np.float64] | None]] = field(default_factory=list)


class Integrator:
    """The integration node's per-frame work: fuse, filter, fit, predict (module docstring).

    Args:
        cameras: the C calibrated cameras (``mocap.geometry.Camera``), ``C >= 2``.
        fps: frame rate (Hz), for the filter's time step.
        model: a ``mocap.body.BodyModel`` to fit each frame, or None for points only.
        mode: ``"nview"`` (every camera that sees a point) or ``"pair"`` (the paper: the
            selected frontal pair only).
        radii: blob sphere radii (metres) for occlusion prediction.
        filter: the point filter (default: ``mocap.body``'s, see :func:`_default_filter`):
            ``step(points[, steps])`` -> ``(smoothed, predicted_next)``, ``steps`` the frames
            since the last step when frames were skipped; with ``predict(steps)`` too, the
            prediction for a frame further ahead (else the next frame's is used).
        max_reprojection_px, max_ray_gap: acceptance thresholds of
            :func:`mocap.fusion.fuse_points`.
        ik_config: ``mocap.body.IKConfig`` (default: pan estimated from hands and feet).
        body_occlusion: let the predicted figure hide blobs in :meth:`predicted_views`
            (needs ``model``); False: only the blob spheres hide each other.
        torso_from_head: report the triangulated torso at the model's rigid distance from
            the triangulated head, along the measured axis (needs ``model``;
            :func:`mocap.fusion._anatomy.rigid_torso`, beyond the paper). Applied to
            ``FrameResult.points`` only, not fed to the filter (see the comment there).
        max_drift: keep the prediction of a point that was not measured this frame within
            this many metres of its last measurement, and above the floor (None: off;
            :func:`mocap.fusion._anatomy.limit_drift`).
        foot_model: correct the trackers' feet for where a silhouette foot point lies off
            the foot point in each view (:func:`mocap.fusion.foot_offsets`, needs
            ``model``): fuse, fit the figure, move the feet, fuse again (beyond the paper).
        views_lag: integrated frames between a :meth:`predicted_views` and the trackers'
            use of it, for the foot model (0: the next frame's trackers use it, as
            :class:`Pipeline` does; the cluster's integration node: its lag behind the
            cameras, 1 in the configs).
        max_pan_rate: the fitted body turns at most this fast (rad/s; None: no limit): a
            pan estimate that jumps (hands or feet swapped for a frame) does not flip the
            figure. The studio's fastest turn is 0.63 rad/s, but the pan estimated from
            hands and feet swings when the arms cross (`cross`: steps up to 2 rad a frame);
            3 rad/s held 68 of its 150 fits and cost 6 mm of torso median, so the default
            30 rad/s (1 rad a frame at 30 fps) only stops flips (2 fits, figures unchanged).
        doubtful_views: let a point that the good views cannot reconstruct use the views
            its tracker found but doubted (``integrate(doubtful=...)``, e.g. a lifted foot
            the side views take for the farther foot).
        weight_by_confidence: weight each view's triangulation by the 2-D stage's
            confidence (``integrate(confidence=...)``, :func:`mocap.fusion.fuse_points`
            ``confidence``): for a learned detector (:data:`LEARNED_DETECTOR`).
        labels: how left/right labels are made consistent (:func:`mocap.fusion.fuse_points`
            ``labels``): ``"pairs"`` for blobs, ``"body"`` (one swap per view) for a
            learned detector.
    """

    def __init__(
        self,
        cameras: Sequence[Any],
        *,
        fps: float = 30.0,
        model: Any = None,
        mode: Literal["nview", "pair"] = "nview",
        radii: ArrayLike = DEFAULT_BLOB_RADII,
        filter: Any = None,
        max_reprojection_px: float = 4.0,
        max_ray_gap: float = 0.05,
        ik_config: Any = None,
        body_occlusion: bool = True,
        torso_from_head: bool = True,
        max_drift: float | None = 0.15,
        foot_model: bool = True,
        doubtful_views: bool = True,
        max_pan_rate: float | None = 30.0,
        views_lag: int = 0,
        weight_by_confidence: bool = False,
        labels: Literal["pairs", "body"] = "pairs",
    ) -> None:
        if len(cameras) < 2:
            raise ValueError(f"Integrator: need at least 2 cameras, got {len(cameras)}")
        if fps <= 0:
            raise ValueError(f"Integrator: fps must be > 0, got {fps}")
        self.cameras = list(cameras)
        self.fps = float(fps)
        self.model = model
        self.mode: Literal["nview", "pair"] = mode
        self.radii = np.asarray(radii, dtype=np.float64)
        self.filter = filter if filter is not None else _default_filter(self.fps)
        self.max_reprojection_px = max_reprojection_px
        self.max_ray_gap = max_ray_gap
        if ik_config is None and model is not None:
            from mocap import body

            # Beyond the paper: estimate the body pan from hands and feet (a turning subject).
            ik_config = body.IKConfig(estimate_pan=True)
        self.ik_config = ik_config
        self.body_occlusion = body_occlusion
        self._head_torso = head_to_torso(model) if (model is not None and torso_from_head) \
            else None
        self.max_drift = max_drift
        self.foot_model = foot_model and model is not None
        self.doubtful_views = doubtful_views
        self.max_pan_rate = max_pan_rate
        self.views_lag = int(views_lag)
        self.pan_capped = 0  # fits whose pan was held to max_pan_rate
        self.weight_by_confidence = weight_by_confidence
        self.labels: Literal["pairs", "body"] = labels
        self._group = CameraGroup(self.cameras)
        self._centers = np.array([np.asarray(c.center, dtype=np.float64) for c in self.cameras])
        self._state = _State()
        #: CPU per stage of :meth:`integrate` (fuse, foot_model, filter_ik) and
        #: :meth:`predicted_views` (predict_views), summed; ``calls`` counts integrate().
        self.stage_cpu = StageTimes()

    @property
    def predicted(self) -> NDArray[np.float64]:
        """``(6, 3)`` the prediction for the next frame to integrate (NaN before any)."""
        return self._state.predicted.copy()

    @property
    def last_frame(self) -> int | None:
        """The frame number integrated last (None before the first)."""
        return self._state.frame

    def _steps_to(self, frame: int | None) -> int:
        """Frames from the last integrated one to ``frame`` (1 for the next; at least 1)."""
        last = self._state.frame
        if frame is None or last is None:
            return 1
        return max(1, int(frame) - last)

    def predicted_at(self, frame: int | None = None) -> NDArray[np.float64]:
        """``(6, 3)`` the prediction for frame number ``frame`` (default: the next one),
        extrapolated by the frame numbers since the last integrated frame -- a frame skipped
        or never delivered in between does not make it "the last frame plus one"."""
        steps = self._steps_to(frame)
        if steps == 1 or not hasattr(self.filter, "predict"):
            return self._state.predicted.copy()
        ahead = np.asarray(self.filter.predict(steps), dtype=np.float64)
        return self._limit(ahead)

    def _limit(self, predicted: NDArray[np.float64]) -> NDArray[np.float64]:
        if self.max_drift is None:
            return predicted
        return limit_drift(predicted, self._state.anchor, self.max_drift)

    def predicted_motion(self) -> NDArray[np.float64] | None:
        """``(C, 6, 2)`` px per frame: how the last :meth:`predicted_views` positions move
        over the following frame (NaN where unknown; None before any), so that a camera that
        uses the prediction some frames later extrapolates it to its own frame."""
        return None if self._state.motion is None else self._state.motion.copy()

    @property
    def views_frame(self) -> int | None:
        """The frame number the last :meth:`predicted_views` was for."""
        return self._state.views_frame

    def predicted_views(self, frame: int | None = None) -> PredictedViews:
        """What each camera should see at frame ``frame`` (default: the next frame):
        2-D positions and visibility. Also sets :meth:`predicted_motion`.

        The depth test (:func:`mocap.fusion.predict_views`) has the six predicted blobs and,
        with a body model, the predicted figure (the model fitted to the predicted points,
        :func:`mocap.fusion.body_occluders`) as occluders, so that a hand behind the trunk
        or a foot behind the other leg is predicted hidden (analysis by synthesis, 3.3.5).
        """
        self.stage_cpu.start(count=False)
        occluders = None
        state = self._state
        steps = self._steps_to(frame)
        predicted = self.predicted_at(frame) if steps > 1 else state.predicted
        state.views_frame = (state.frame + steps) if state.frame is not None else frame
        if self.model is not None and self.body_occlusion and np.isfinite(predicted).all():
            from mocap import body

            fit = body.solve_ik(self.model, predicted, self.ik_config, previous=self._state.pose)
            occluders = body_occluders(self.model, fit.joints)
            self._state.body_pan = float(fit.pose.pan)
        views = predict_views(self._group, predicted, self.radii, occluders=occluders)
        # What the trackers get as their feet predictions, for the foot model.
        self._state.feet_uv = views.uv[:, _LEFT_FOOT:_RIGHT_FOOT + 1].copy()
        state.motion = self._image_motion(predicted, steps)
        feet = views.uv[:, _LEFT_FOOT:_RIGHT_FOOT + 1].copy()
        state.feet_history = (state.feet_history + [(
            state.frame, state.views_frame, feet,
            state.motion[:, _LEFT_FOOT:_RIGHT_FOOT + 1].copy())])[-_FEET_HISTORY:]
        self.stage_cpu.lap("predict_views")
        return views

    def _image_motion(self, predicted: NDArray[np.float64], steps: int) -> NDArray[np.float64]:
        """(C, 6, 2) px: the projected prediction one frame after ``predicted`` minus it."""
        if hasattr(self.filter, "predict"):
            after = self._limit(np.asarray(self.filter.predict(steps + 1), dtype=np.float64))
        else:
            after = predicted
        both = self._group.project(np.concatenate([after, predicted]))  # one call
        n = len(predicted)
        return np.asarray(both[:, :n] - both[:, n:], dtype=np.float64)

    def integrate(
        self,
        frame: int,
        time: float,
        uv: ArrayLike,
        seen: ArrayLike | None = None,
        present: ArrayLike | None = None,
        doubtful: ArrayLike | None = None,
        confidence: ArrayLike | None = None,
        foot_model: bool = True,
    ) -> FrameResult:
        """Integrate one frame's 2-D observations.

        Args:
            frame: frame number.
            time: capture time (seconds).
            uv: ``(C, 6, 2)`` tracked positions (pixels), NaN = not observed; a camera that
                did not deliver this frame is all NaN.
            seen: ``(C, 6)`` which observations may be used (tracker: visible and not
                occluded); default every finite ``uv``.
            present: ``(C,)`` which cameras delivered; default those with any finite ``uv``.
            doubtful: ``(C, 6)`` observations the tracker found but flagged unreliable
                (found, not visible, not predicted occluded; see
                :func:`observation_arrays`), used only for a point the other views cannot
                reconstruct (:func:`mocap.fusion.fuse_points`); default none.
            confidence: ``(C, 6)`` the 2-D stage's confidence in [0, 1]; used only with
                ``weight_by_confidence``.
            foot_model: False skips the foot model for this frame (a live node that is
                behind sheds it to catch up); it runs only where the integrator has it.

        Returns:
            The :class:`FrameResult`; the prediction for the next frame is updated.
        """
        start = _time.perf_counter()
        clock = self.stage_cpu
        clock.start()
        obs = np.asarray(uv, dtype=np.float64)
        c = len(self.cameras)
        if obs.shape != (c, N_POINTS, 2):
            raise ValueError(f"uv: expected shape ({c}, {N_POINTS}, 2), got {obs.shape}")
        finite = np.asarray(np.isfinite(obs).all(axis=2), dtype=bool)
        ok = finite if seen is None else np.logical_and(np.asarray(seen, dtype=bool), finite)
        here: NDArray[np.bool_]
        if present is None:
            here = np.asarray(finite.any(axis=1), dtype=bool)
        else:
            here = np.asarray(present, dtype=bool).reshape(c)
        ok = np.logical_and(ok, here[:, None])
        steps = self._steps_to(frame)
        prior = self.predicted_at(frame)
        pair = self._choose_pair(prior, here)
        doubt = None if (doubtful is None or not self.doubtful_views) \
            else np.logical_and(doubtful, here[:, None])
        weights = None
        if self.weight_by_confidence and confidence is not None:
            weights = np.asarray(confidence, dtype=np.float64).reshape(c, N_POINTS)

        def fuse(points: NDArray[np.float64], usable: NDArray[np.bool_],
                 doubtful_views: NDArray[np.bool_] | None, **extra: Any) -> Any:
            return fuse_points(
                self._group, points, usable, pair=pair,
                predicted=prior if np.isfinite(prior).any() else None, mode=self.mode,
                max_reprojection_px=self.max_reprojection_px, max_ray_gap=self.max_ray_gap,
                doubtful=doubtful_views, confidence=weights,
                labels=self.labels, **extra)

        fused = fuse(obs, ok, doubt)
        clock.lap("fuse")
        if self.foot_model and foot_model:
            offsets = self._foot_offsets(fused, prior, int(frame))
            if offsets is not None:
                # Fused again with the feet moved: the corrected feet may settle their
                # labels and outlier views differently (re-fitting only the feet with the
                # first pass's labels and views: feet p95 41 / 33 -> 49 / 63 mm; keeping
                # only the feet's labels: wave and reach feet swapped, ~190 mm). The hands
                # keep the first pass's labels (half the cost of relabelling).
                hands = fused.swapped[:, 0]
                moved, ok2, doubt2 = feet_moved(obs, ok, doubt, offsets, hands)
                again = fuse(moved, ok2, doubt2, relabel=(1,))
                swapped = again.swapped.copy()
                swapped[:, 0] = hands
                fused = dataclasses.replace(again, swapped=swapped)
            clock.lap("foot_model")
        is_measured = np.asarray(fused.method >= Method.PAIR, dtype=bool)
        measured = np.where(is_measured[:, None], fused.points, np.nan)
        # By frame number: the frames skipped since the last one advance the filter too.
        smoothed, predicted_next = (self.filter.step(measured) if steps == 1
                                    else self.filter.step(measured, steps))
        smoothed = np.where(np.isfinite(smoothed), smoothed, fused.points)
        pose, joints = self._fit(smoothed, steps)
        points = fused.points
        if self._head_torso is not None:
            # Output only: the filter, the IK and so the trackers' predictions keep the
            # triangulated torso. Fed back, the corrected torso moved the predicted figure's
            # legs (occluders) enough to change the feet's 2-D labelling in the turn: seed 0
            # lost sectors 5-6 (0.74 / 0.84 good), seed 1 unchanged; as output it cannot.
            # The fitted figure's right-to-left shoulder vector says which way is sideways:
            # a standing torso is on the head-feet line sideways (docs/fusion.md, step 5).
            side = None if joints is None else joints["left_shoulder"] - joints["right_shoulder"]
            points = rigid_torso(points, is_measured, self._head_torso, side=side)
        state = self._state
        state.last_measured = np.where(is_measured[:, None], fused.points,
                                       state.last_measured)
        predicted_next = np.asarray(predicted_next, dtype=np.float64)
        state.anchor = np.where(is_measured[:, None], np.nan, state.last_measured)
        predicted_next = self._limit(predicted_next)
        state.frame = int(frame)
        self._state.predicted = predicted_next
        self._state.pair = fused.pair
        uv_used = np.where(fused.used[:, :, None], fused.uv, np.nan)
        clock.lap("filter_ik")
        return FrameResult(
            frame=int(frame),
            time=float(time),
            points=points,
            method=fused.method,
            n_views=fused.n_views,
            smoothed=smoothed,
            predicted_next=self._state.predicted.copy(),
            pair=fused.pair,
            uv_used=uv_used,
            uv_tracked=np.where(here[:, None, None], fused.uv, np.nan),
            present=here,
            pose=pose,
            joints=joints,
            compute_s=_time.perf_counter() - start,
        )

    def _foot_offsets(self, fused: Any, prior: NDArray[np.float64], frame: int) -> Any:
        """Where each camera's silhouette foot points lie off the foot points, ``(C, 2, 2)``
        px (:func:`mocap.fusion.foot_offsets`), or None: the figure fitted to this frame's
        points as the trackers' raw feet give them (so that the correction does not feed on
        itself; points not measured are predicted), its pan the predicted figure's moved
        towards the feet's facing (:func:`mocap.fusion.foot_pan`), the feet predictions
        those the trackers had."""
        from mocap import body

        state = self._state
        feet_uv = self._feet_used(frame)
        if feet_uv is None:
            return None
        measured = np.asarray(fused.method >= Method.PAIR, dtype=bool)
        points = np.where(measured[:, None], fused.points, prior)
        if not np.isfinite(points).all():
            return None
        body_pan = state.body_pan
        if body_pan is None:  # no predicted figure (first frame, or body_occlusion off)
            fit = body.solve_ik(self.model, points, self.ik_config, previous=state.pose)
            body_pan = float(fit.pose.pan)
        pan = foot_pan(points[_LEFT_FOOT], points[_RIGHT_FOOT], body_pan)
        config = dataclasses.replace(self.ik_config, estimate_pan=False, pan=pan)
        fit = body.solve_ik(self.model, points, config, previous=state.pose)
        return foot_offsets(self._group, self.model, fit.joints, feet_uv)

    def _feet_used(self, frame: int) -> NDArray[np.float64] | None:
        """(C, 2, 2) px: the feet predictions the trackers had for ``frame`` -- those of
        the newest :meth:`predicted_views` made at least ``views_lag`` integrated frames
        before it, aged to ``frame`` as the cameras age them (:func:`aged_prediction`).
        Live, a camera tracks frame f with the prediction made after frame f - 1 - lag (the
        integration node runs ``lag`` frames behind the cameras); comparing its feet with
        the newest prediction instead (one frame off) put the live feet ~100 mm off."""
        newest = frame - 1 - self.views_lag
        for made_after, made_for, feet, motion in reversed(self._state.feet_history):
            if made_after is not None and made_after > newest:
                continue
            uv, _ = aged_prediction(feet, np.ones(feet.shape[:2], dtype=bool), motion,
                                    frame if made_for is None else made_for, frame)
            return uv
        return None

    def _choose_pair(self, prior: NDArray[np.float64], here: NDArray[np.bool_]) -> tuple[int, int]:
        """The frontal pair from the predicted feet (paper 3.5.2) among the cameras that
        delivered; the last pair if the feet give no direction."""
        if len(self.cameras) == 2:
            return (0, 1)
        choice = select_pair(
            self._centers, prior[_LEFT_FOOT], prior[_RIGHT_FOOT], previous=self._state.pair,
            available=here,
        )
        return choice.pair

    def _fit(self, points: NDArray[np.float64], steps: int = 1) -> tuple[Any, Any]:
        """Analytic IK of the body model on the filtered points (NaN rows are held). The
        body never turns faster than ``max_pan_rate`` (over the ``steps`` frames since the
        last fit): a pan estimated from hands or feet that swapped labels for a frame
        would flip the figure; it is refitted with the pan moved that far instead."""
        if self.model is None or not np.isfinite(points).any():
            return None, None
        from mocap import body

        previous = self._state.pose
        result = body.solve_ik(self.model, points, self.ik_config, previous=previous)
        if previous is not None and self.max_pan_rate is not None and self.ik_config.estimate_pan:
            limit = self.max_pan_rate * steps / self.fps
            turn = math.remainder(float(result.pose.pan) - float(previous.pan), 2 * math.pi)
            if abs(turn) > limit:
                pan = float(previous.pan) + math.copysign(limit, turn)
                config = dataclasses.replace(self.ik_config, estimate_pan=False, pan=pan)
                result = body.solve_ik(self.model, points, config, previous=previous)
                self.pan_capped += 1
        self._state.pose = result.pose
        return result.pose, result.joints


class Pipeline:
    """Trackers plus :class:`Integrator`: camera images in, :class:`FrameResult` out.

    Args:
        cameras: the C calibrated cameras.
        trackers: one ``mocap.track2d.Tracker`` per camera, in camera order.
        **integrator: keyword arguments for :class:`Integrator` (``fps``, ``model``, ...).
    """

    def __init__(self, cameras: Sequence[Any], trackers: Sequence[Any], **integrator: Any) -> None:
        if len(trackers) != len(cameras):
            raise ValueError(
                f"Pipeline: {len(cameras)} cameras but {len(trackers)} trackers"
            )
        self.cameras = list(cameras)
        self.trackers = list(trackers)
        self.integrator = Integrator(cameras, **integrator)
        self.last_observations: list[Any] = [None] * len(cameras)
        self.last_views: PredictedViews | None = None
        self._views: PredictedViews | None = None
        self._views_after: int | None = None  # the last integrated frame when made
        self._views_frame: int | None = None  # the frame they are for
        self._motion: NDArray[np.float64] | None = None

    def step(self, frame: int, time: float, images: Sequence[Any | None]) -> FrameResult:
        """Track every camera's image of frame ``frame`` and integrate.

        Args:
            frame: frame number.
            time: capture time in seconds.
            images: per camera a YUYV ``(H, W, 2)`` or BGR ``(H, W, 3)`` uint8 image, or
                None for a camera that delivered nothing this frame.

        Returns:
            The frame's :class:`FrameResult`. ``last_observations`` holds the trackers'
            ``Observation2D`` objects (None for missing cameras) and ``last_views`` the
            predicted views they were given, e.g. for the mosaic.
        """
        uv, seen, present, doubtful, confidence = self._track(frame, images)
        return self.integrator.integrate(frame, time, uv, seen, present, doubtful, confidence)

    def skip(self, frame: int, images: Sequence[Any | None]) -> None:
        """Frame ``frame`` as the cluster has it when the integration node drops it: the
        cameras track it (with the prediction they have, aged to this frame), nothing is
        integrated, and the next frames' predictions are extrapolated by frame number."""
        self._track(frame, images)

    def _views_for(self, frame: int) -> PredictedViews:
        """The prediction the trackers use at ``frame``: made once after each integrated
        frame, for the frame after it (as the integration node sends it), and aged to
        ``frame`` by :func:`aged_prediction` when frames were skipped since."""
        integ = self.integrator
        made_after = integ.last_frame
        if self._views is None or made_after != self._views_after:
            self._views = integ.predicted_views(None if made_after is None else made_after + 1)
            self._views_after = made_after
            self._motion = integ.predicted_motion()
            self._views_frame = integ.views_frame
        views = self._views
        made_for = frame if self._views_frame is None else self._views_frame
        uv, visible = aged_prediction(views.uv, views.visible, self._motion, made_for, frame)
        if uv is None or visible is None:
            nan = np.full_like(views.uv, np.nan)
            return dataclasses.replace(views, uv=nan, visible=np.ones_like(views.visible))
        if made_for == frame:
            return views
        return dataclasses.replace(views, uv=uv, visible=visible)

    def _track(self, frame: int, images: Sequence[Any | None]) -> tuple[
            NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_], NDArray[np.bool_],
            NDArray[np.float64]]:
        if len(images) != len(self.cameras):
            raise ValueError(f"images: expected {len(self.cameras)} entries, got {len(images)}")
        views = self._views_for(frame)
        # The trackers read False as "predicted occluded"; where there is no prediction at all
        # (first frames, a point never seen) say nothing rather than "occluded".
        unknown = ~np.isfinite(views.uv).all(axis=2)
        tracker_visibility = views.visible | unknown
        self.last_views = views
        c = len(self.cameras)
        uv = np.full((c, N_POINTS, 2), np.nan)
        seen = np.zeros((c, N_POINTS), dtype=bool)
        doubtful = np.zeros((c, N_POINTS), dtype=bool)
        confidence = np.zeros((c, N_POINTS))
        present = np.zeros(c, dtype=bool)
        for ci, image in enumerate(images):
            if image is None:
                self.last_observations[ci] = None
                continue
            obs = self.trackers[ci].update(image, views.uv[ci], tracker_visibility[ci])
            self.last_observations[ci] = obs
            uv[ci], seen[ci] = observation_arrays(obs)
            doubtful[ci] = doubtful_observations(obs)
            confidence[ci] = np.asarray(obs.confidence, dtype=np.float64)
            present[ci] = True
        return uv, seen, present, doubtful, confidence


#: Frames after which a prediction is too old to use (the tracker predicts on its own).
MAX_PREDICTION_AGE = 6


def aged_prediction(
    uv: NDArray[np.floating],
    visible: NDArray[np.bool_],
    motion: NDArray[np.floating] | None,
    made_for: int,
    frame: int,
    max_age: int = MAX_PREDICTION_AGE,
) -> tuple[NDArray[np.float64] | None, NDArray[np.bool_] | None]:
    """A 2-D prediction made for frame ``made_for``, extrapolated to frame ``frame``.

    ``uv`` (..., 2) px and ``visible`` (...) as predicted for ``made_for``; ``motion``
    (..., 2) px per frame (NaN or None: held where it is). The positions move by
    ``(frame - made_for) * motion``; visibility is kept. A prediction more than ``max_age``
    frames off (a camera that has heard nothing for a while) gives ``(None, None)``: better
    no prediction than a stale one.
    """
    age = int(frame) - int(made_for)
    if abs(age) > max_age:
        return None, None
    out = np.array(uv, dtype=np.float64, copy=True)
    if age and motion is not None:
        step = np.asarray(motion, dtype=np.float64)
        out += age * np.where(np.isfinite(step), step, 0.0)
    return out, np.asarray(visible, dtype=bool)


def observation_arrays(obs: Any) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """A tracker's ``Observation2D`` as ``(uv (6, 2), usable (6,))``: usable = visible, not
    occluded (an occluded blob keeps its initial ellipse, too rough to triangulate), finite."""
    uv = np.asarray(obs.positions, dtype=np.float64).reshape(N_POINTS, 2)
    usable = np.asarray(obs.visible, dtype=bool) & ~np.asarray(obs.occluded, dtype=bool)
    usable &= np.isfinite(uv).all(axis=1)
    return uv, usable


def doubtful_observations(obs: Any) -> NDArray[np.bool_]:
    """``(6,)`` the points a tracker's ``Observation2D`` found but flagged unreliable in this
    view: found, not visible, not predicted occluded (a foot behind the other, a covered
    head). :meth:`Integrator.integrate` uses them only where nothing better exists."""
    found = np.isfinite(np.asarray(obs.positions, dtype=np.float64)).all(axis=1)
    return np.asarray(found & ~np.asarray(obs.visible, dtype=bool)
                      & ~np.asarray(obs.occluded, dtype=bool), dtype=bool)


class _BodyFilter:
    """``mocap.body``'s constant-velocity Kalman filter behind ``step(points) ->
    (smoothed, predicted_next)``, the one method :class:`Integrator` needs of a filter."""

    def __init__(self, fps: float, **options: Any) -> None:
        from mocap.body import PointFilter

        self.inner = PointFilter(fps, **options)

    def step(self, points: NDArray[np.float64], steps: int = 1
             ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        out = self.inner.update(points, steps)
        return out.smoothed, out.predicted

    def predict(self, steps: int) -> NDArray[np.float64]:
        return self.inner.predict(steps)


def _default_filter(fps: float) -> Any:
    """The body package's point filter, adapted to ``step(points) -> (smoothed, predicted)``."""
    return _BodyFilter(fps)
