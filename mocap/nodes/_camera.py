"""Camera-side node tasks: ``mocap.capture`` (capture, and by default 2-D tracking) and
``mocap.track2d`` (2-D tracking of frames from another node).

Arguments (``args:`` in the connection file; the same block on every node of a cluster):

- ``session``: a session folder to replay; null/absent = the built-in synthetic studio with
  ``cameras`` (default 6), ``motion`` (default ``turn``), ``seed`` (default 0) and
  ``frames`` (studio session length; default the cluster's ``frames``, else 300);
- ``camera``: this node's camera, 1-based (default: the node's PC number);
- ``source`` and ``calibration``: a live camera instead of the studio or a session -- a
  device index, ``rtsp://`` / ``http://`` URL, video file, image folder or printf pattern,
  and the rig's calibration file (see :mod:`mocap.nodes._live`); ``fps`` is an image
  folder's frame rate (default the cluster's); frames must have the calibration's size;
- ``detector``: the 2-D stage, ``blobs`` (default) or ``keypoints`` (:mod:`mocap.detectors`);
- ``size``: the built-in studio's image size, ``[width, height]`` or ``"WxH"`` (default
  320x240; e.g. ``[240, 426]`` for portrait cameras);
- ``studio_fps``: the built-in studio's frame rate (default 30: a cluster at another rate
  replays it faster or slower; the 60 fps configs set 60, the same motion over the same
  seconds, as a 60 fps camera would see it);
- ``skin``: a skin model TOML (default: see :func:`mocap.offline.session_pipeline`);
- ``track`` (``mocap.capture`` only, default true): also track and send ``blobs``;
- ``prerender`` (default false): read every frame of the run before the first FSS (the
  studio renders ~1.3 ms/frame of CPU, which a real camera does not spend: on a 2-core box
  running eight nodes that is ~8 ms a frame); the recording is held in memory (320x240
  YUV422: 154 KB a frame, 138 MB for 900 frames; at most 1 GiB) and costs ~1.8 s of
  start-up per 1000 frames;
- fault injection, for the benchmark's camera-loss runs: ``stop_at`` -- from this frame on
  the camera sends nothing (a camera gone dark; the node stays up and tells its consumers
  each frame is skipped); ``fail_at`` -- at this frame the node's process ends abruptly
  (``os._exit``), as a crashed camera PC would; a process restarted after that (the
  configs' ``optional: true, restart: true``) joins later and stays up.

Per frame ``t`` (paced by the FSS): read frame ``t`` of this camera (a session shorter than
the run wraps round), put it on output ``image`` (YUV422) when the node has one, and -- with
tracking -- run the camera's :class:`mocap.track2d.Tracker` with the prediction from the
integration node and write ``blobs`` (see :mod:`mocap.layout`): async ``views``
(C, 6, 6), the prediction already projected into every camera with its visibility, image
motion and the frame it is for (extrapolated here to frame ``t``), when the config wires
it; else ``predicted`` (6, 3) world points, projected here, and
``visibility`` (C, 6). Without a prediction yet, the tracker predicts from its own history.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mocap._cpu import StageTimes
from mocap.layout import N_POINTS, decode_predicted, decode_views, decode_visibility, encode_blobs
from mocap.nodes._stats import StageClock, at_low_priority, single_threaded
from mocap.offline import RunInput, open_input
from mocap.pipeline import aged_prediction
from rpv_async.node import AsyncInputs, Inputs, Outputs, task_context

__all__ = ["CameraState", "capture_post", "capture_pre", "capture_user", "track2d_user"]

MAX_PRERENDER_BYTES = 1 << 30  # per camera node: 900 frames of 320x240 YUV422 are 138 MB


@dataclass
class CameraState:
    """One camera node's state between frames."""

    source: RunInput
    cam: int
    camera: Any
    tracker: Any
    track: bool
    fail_at: int | None = None
    first_frame: int | None = None
    stop_at: int | None = None
    frames_read: int = 0
    predictions_used: int = 0
    predictions_stale: int = 0  # async predictions too old to use (left to the tracker)
    tracked: int = 0
    clock: StageClock = field(default_factory=StageClock)
    recording: NDArray[np.uint8] | None = None
    models: dict[str, Any] = field(default_factory=dict)  # a live camera's warm-up models


def open_run_input(args: dict[str, Any]) -> RunInput:
    """The :class:`RunInput` the node arguments describe (module docstring); on live
    cameras (``calibration`` without ``session``) the rig only, without frames."""
    if args.get("calibration") and not args.get("session"):
        from mocap.nodes._live import open_calibrated

        return open_calibrated(args)
    frames = args.get("frames") or args.get("_frames") or 300
    return open_input(
        session=args.get("session"),
        cameras=int(args.get("cameras", 6)),
        motion=str(args.get("motion", "turn")),
        seed=int(args.get("seed", 0)),
        frames=int(frames),
        skin=args.get("skin"),
        detector=str(args.get("detector") or "blobs"),
        size=studio_size(args.get("size")),
        fps=args.get("studio_fps"),
    )


def studio_size(value: Any) -> tuple[int, int] | None:
    """The ``size`` arg as ``(width, height)``: ``[w, h]`` or ``"WxH"``; None when absent."""
    if value is None:
        return None
    try:
        parts = value.lower().split("x") if isinstance(value, str) else list(value)
        w, h = (int(v) for v in parts)
    except (TypeError, ValueError, AttributeError):
        raise ValueError(f"size: expected [width, height] or 'WxH', got {value!r}") from None
    if w <= 0 or h <= 0 or w % 2:
        raise ValueError(f"size: width and height must be positive and the width even, "
                         f"got {value!r}")
    return w, h


def capture_pre(args: dict[str, Any]) -> CameraState:
    """Open the input and this camera's tracker (and prerender), at a low CPU priority:
    a camera restarted mid-run (``restart: true``) must not take the running nodes' time for
    its ~2 s of set-up."""
    single_threaded()
    return at_low_priority(_open_camera, args)


def _open_camera(args: dict[str, Any]) -> CameraState:
    from mocap.nodes._live import check_image_output, open_live_camera

    camera = int(args.get("camera") or args.get("_pc") or 1)
    if args.get("source") is not None:
        if not args.get("calibration"):
            raise ValueError("source: a live camera needs calibration: (the rig's "
                             "calibration file) to know its size and where it looks")
        source, tracker = open_live_camera(args, camera)
        cam = camera - 1
    else:
        source = open_run_input(args)
        n_cams = len(source.pipeline.cameras)
        if not 1 <= camera <= n_cams:
            raise ValueError(
                f"camera: expected 1-{n_cams} (this node is PC {args.get('_pc')}), got "
                f"{camera}; set args.camera"
            )
        cam = camera - 1
        tracker = source.pipeline.trackers[cam]
    first = source.read(cam, 0)
    check_image_output(args, np.shape(first),
                       f"camera {getattr(source.pipeline.cameras[cam], 'name', camera)}")
    # Warm up before the first FSS: the first render builds the room and noise tables, the
    # first track builds lookup tables (~0.5 s), which would drop the run's first frames.
    if tracker is not None:
        tracker.update(first)
        tracker.reset()
    if hasattr(tracker, "stage_cpu"):
        tracker.stage_cpu = StageTimes()  # the live frames only, not the warm-up
    recording = _prerender(source, cam, args) if args.get("prerender") else None
    return CameraState(
        source=source,
        cam=cam,
        camera=source.pipeline.cameras[cam],
        tracker=tracker,
        track=bool(args.get("track", True)) and tracker is not None,
        fail_at=None if args.get("fail_at") is None else int(args["fail_at"]),
        stop_at=None if args.get("stop_at") is None else int(args["stop_at"]),
        clock=StageClock(args.get("_pc"), profile_dir=_profile_dir(args)),
        recording=recording,
        models=source.models if args.get("source") is not None else {},
    )


def _prerender(source: RunInput, cam: int, args: dict[str, Any]) -> NDArray[np.uint8]:
    """Every frame the run will read, read now (``prerender``, module docstring): a
    ``(T, H, W, 2)`` read-only array, T = the session's frames, at most the run's."""
    run_frames = int(args.get("_frames") or source.frames)
    count = max(1, min(source.frames, run_frames))
    first = np.asarray(source.read(cam, 0))
    if count * first.nbytes > MAX_PRERENDER_BYTES:
        raise ValueError(
            f"prerender: {count} frames of {first.nbytes} bytes exceed "
            f"{MAX_PRERENDER_BYTES >> 20} MiB; use fewer frames or prerender: false"
        )
    recording = np.empty((count, *first.shape), dtype=np.uint8)
    recording[0] = first
    for f in range(1, count):
        recording[f] = source.read(cam, f)
    recording.flags.writeable = False
    return recording


def _prediction(
    state: CameraState, async_inputs: Any, frame: int
) -> tuple[NDArray[np.float64] | None, NDArray[np.bool_] | None]:
    """Predicted 2-D positions (6, 2) and visibility (6,) for this camera, or Nones.

    From async ``views`` (C, 6, 6, see :mod:`mocap.layout`) when the config wires
    it -- the integration node has projected the prediction into every camera already, for
    a frame it names -- extrapolated to this camera's frame ``frame`` by its image motion
    (none when it is more than :data:`mocap.pipeline.MAX_PREDICTION_AGE` frames off); else
    from ``predicted`` (6, 3) world points projected here and ``visibility`` (C, 6), taken
    to be for this frame.
    """
    if async_inputs is None:
        return None, None
    views = async_inputs.get("views")
    if views is not None:
        uv, visible, motion, made_for = decode_views(views.value, state.cam)
        aged_uv, aged_visible = aged_prediction(uv, visible, motion, made_for, frame)
        if aged_uv is None or aged_visible is None:
            state.predictions_stale += 1
            return None, None
        unknown = ~np.isfinite(aged_uv).all(axis=1)
        return aged_uv, aged_visible | unknown
    predicted = async_inputs.get("predicted")
    if predicted is None:
        return None, None
    points = decode_predicted(predicted.value)
    uv = np.asarray(state.camera.project(points), dtype=np.float64)
    unknown = ~np.isfinite(uv).all(axis=1)
    visible = np.ones(N_POINTS, dtype=bool)
    vis = async_inputs.get("visibility")
    if vis is not None:
        row = decode_visibility(vis.value, state.cam)
        if row is not None:
            visible = row
    # The tracker reads False as "predicted occluded": say nothing where nothing is predicted.
    return uv, visible | unknown


def _track(state: CameraState, image: NDArray[np.uint8], outputs: Outputs,
           async_inputs: AsyncInputs, frame: int) -> None:
    with state.clock.stage("track"):
        uv, visible = _prediction(state, async_inputs, frame)
        if uv is not None:
            state.predictions_used += 1
        observation = state.tracker.update(image, uv, visible)
        encode_blobs(observation, outputs["blobs"])
    state.tracked += 1


def capture_user(inputs: Inputs, outputs: Outputs, async_inputs: AsyncInputs,
                 state: CameraState) -> None:
    """One frame: capture (and track) camera ``state.cam``."""
    frame = int(outputs.frame)
    state.clock.frame()
    if state.first_frame is None:
        state.first_frame = frame
    # Only a process that ran before fail_at crashes: one restarted after the crash (optional:
    # true, restart: true) joins at a later frame and stays up, so the camera is re-admitted.
    if state.fail_at is not None and state.first_frame < state.fail_at <= frame:
        os._exit(3)  # a crash, not a clean exit: no post, no goodbye to the cluster
    if state.stop_at is not None and frame >= state.stop_at:
        outputs.skip()
        return
    with state.clock.stage("capture"):
        if state.recording is not None:
            image = state.recording[frame % len(state.recording)]
        else:
            image = state.source.read(state.cam, frame % state.source.frames)
        if "image" in outputs:
            outputs["image"][...] = image
    state.frames_read += 1
    if state.track and "blobs" in outputs:
        _track(state, image, outputs, async_inputs, frame)


def track2d_user(inputs: Inputs, outputs: Outputs, async_inputs: AsyncInputs,
                 state: CameraState) -> None:
    """One frame: track the image on input ``image`` (from a ``mocap.capture`` node)."""
    image = inputs["image"]
    state.clock.frame()
    if image is None:
        outputs.skip()
        return
    _track(state, np.asarray(image), outputs, async_inputs, int(inputs.frame))


def _parts(state: CameraState) -> dict[str, Any] | None:
    """The tracker's own per-stage CPU, as parts of the node's ``track`` stage."""
    times = getattr(state.tracker, "stage_cpu", None)
    return None if times is None else {"track": times}


def capture_post(state: CameraState) -> dict[str, Any]:
    """Close the input; report what this node did."""
    stats: dict[str, Any] = {}
    if state.cam < len(state.source.sources):
        stats = dict(state.source.sources[state.cam].statistics())
    state.source.close()
    summary: dict[str, Any] = {
        "camera": getattr(state.camera, "name", state.cam + 1),
        "source": stats,
        "frames_read": state.frames_read,
        "frames_tracked": state.tracked,
        "frames_with_prediction": state.predictions_used,
        "stale_predictions": state.predictions_stale,
        "cpu": state.clock.summary(_parts(state)),
    }
    if state.models:  # what a live blob camera's warm-up gave, with its quality figures
        summary["models"] = state.models
    figures = getattr(state.tracker, "statistics", None)
    if callable(figures):  # the keypoint detector's own figures (pose score, lost frames)
        summary["detector"] = figures()
    return summary


def _profile_dir(args: Mapping[str, Any]) -> str | None:
    """The node's ``--profile-dir`` (TaskContext), for the stage profile; None outside a node."""
    context = task_context(args)
    return None if context is None else context.profile_dir
