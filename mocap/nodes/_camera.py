"""Camera-side node tasks: ``mocap.capture`` (capture, and by default 2-D tracking) and
``mocap.track2d`` (2-D tracking of frames from another node).

Arguments (``args:`` in the connection file; the same block on every node of a cluster):

- ``session``: a session folder to replay; null/absent = the built-in synthetic studio with
  ``cameras`` (default 6), ``motion`` (default ``turn``), ``seed`` (default 0) and
  ``frames`` (studio session length; default the cluster's ``frames``, else 300);
- ``camera``: this node's camera, 1-based (default: the node's PC number);
- ``skin``: a skin model TOML (default: see :func:`mocap.pipeline.session_pipeline`);
- ``track`` (``mocap.capture`` only, default true): also track and send ``blobs``;
- fault injection, for the benchmark's camera-loss runs: ``stop_at`` -- from this frame on
  the camera sends nothing (a camera gone dark; the node stays up and tells its consumers
  each frame is skipped); ``fail_at`` -- at this frame the node's process ends abruptly
  (``os._exit``), as a crashed camera PC would.

Per frame ``t`` (paced by the FSS): read frame ``t`` of this camera (a session shorter than
the run wraps round), put it on output ``image`` (YUV422) when the node has one, and -- with
tracking -- run the camera's :class:`mocap.track2d.Tracker` with the prediction from the
integration node (async ``predicted`` (6, 3) world points and ``visibility`` (C, 6)) and
write ``blobs`` (see :mod:`mocap.nodes._layout`). Without a prediction yet, the tracker
predicts from its own history.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mocap.nodes._layout import encode_blobs
from mocap.pipeline import RunInput, open_input

__all__ = ["CameraState", "capture_post", "capture_pre", "capture_user", "track2d_user"]


@dataclass
class CameraState:
    """One camera node's state between frames."""

    source: RunInput
    cam: int
    camera: Any
    tracker: Any
    track: bool
    fail_at: int | None = None
    stop_at: int | None = None
    frames_read: int = 0
    predictions_used: int = 0
    tracked: int = 0


def open_run_input(args: dict[str, Any]) -> RunInput:
    """The :class:`RunInput` the node arguments describe (module docstring)."""
    frames = args.get("frames") or args.get("_frames") or 300
    return open_input(
        session=args.get("session"),
        cameras=int(args.get("cameras", 6)),
        motion=str(args.get("motion", "turn")),
        seed=int(args.get("seed", 0)),
        frames=int(frames),
        skin=args.get("skin"),
    )


def capture_pre(args: dict[str, Any]) -> CameraState:
    """Open the input and this camera's tracker."""
    source = open_run_input(args)
    n_cams = len(source.pipeline.cameras)
    camera = int(args.get("camera", args.get("_pc", 1)))
    if not 1 <= camera <= n_cams:
        raise ValueError(
            f"camera: expected 1-{n_cams} (this node is PC {args.get('_pc')}), got {camera}; "
            "set args.camera"
        )
    cam = camera - 1
    tracker = source.pipeline.trackers[cam]
    # Warm up before the first FSS: the first render builds the room and noise tables, the
    # first track builds lookup tables (~0.5 s), which would drop the run's first frames.
    tracker.update(source.read(cam, 0))
    tracker.reset()
    return CameraState(
        source=source,
        cam=cam,
        camera=source.pipeline.cameras[cam],
        tracker=tracker,
        track=bool(args.get("track", True)),
        fail_at=None if args.get("fail_at") is None else int(args["fail_at"]),
        stop_at=None if args.get("stop_at") is None else int(args["stop_at"]),
    )


def _prediction(
    state: CameraState, async_inputs: Any
) -> tuple[NDArray[np.float64] | None, NDArray[np.bool_] | None]:
    """Predicted 2-D positions (6, 2) and visibility (6,) for this camera, or Nones."""
    predicted = async_inputs.get("predicted") if async_inputs is not None else None
    if predicted is None:
        return None, None
    points = np.asarray(predicted.value, dtype=np.float64).reshape(6, 3)
    uv = np.asarray(state.camera.project(points), dtype=np.float64)
    unknown = ~np.isfinite(uv).all(axis=1)
    visible = np.ones(6, dtype=bool)
    vis = async_inputs.get("visibility")
    if vis is not None:
        table = np.asarray(vis.value).reshape(-1, 6)
        if state.cam < len(table):
            visible = table[state.cam].astype(bool)
    # The tracker reads False as "predicted occluded": say nothing where nothing is predicted.
    return uv, visible | unknown


def _track(state: CameraState, image: NDArray[np.uint8], outputs: Any, async_inputs: Any) -> None:
    uv, visible = _prediction(state, async_inputs)
    if uv is not None:
        state.predictions_used += 1
    observation = state.tracker.update(image, uv, visible)
    encode_blobs(observation, outputs["blobs"])
    state.tracked += 1


def capture_user(inputs: Any, outputs: Any, async_inputs: Any, state: CameraState) -> None:
    """One frame: capture (and track) camera ``state.cam``."""
    frame = int(outputs.frame)
    if state.fail_at is not None and frame >= state.fail_at:
        os._exit(3)  # a crash, not a clean exit: no post, no goodbye to the cluster
    if state.stop_at is not None and frame >= state.stop_at:
        outputs.skip()
        return
    image = state.source.read(state.cam, frame % state.source.frames)
    state.frames_read += 1
    if "image" in outputs:
        outputs["image"][...] = image
    if state.track and "blobs" in outputs:
        _track(state, image, outputs, async_inputs)


def track2d_user(inputs: Any, outputs: Any, async_inputs: Any, state: CameraState) -> None:
    """One frame: track the image on input ``image`` (from a ``mocap.capture`` node)."""
    image = inputs["image"]
    if image is None:
        outputs.skip()
        return
    _track(state, np.asarray(image), outputs, async_inputs)


def capture_post(state: CameraState) -> dict[str, Any]:
    """Close the input; report what this node did."""
    stats: dict[str, Any] = {}
    if state.cam < len(state.source.sources):
        stats = dict(state.source.sources[state.cam].statistics())
    state.source.close()
    return {
        "camera": getattr(state.camera, "name", state.cam + 1),
        "source": stats,
        "frames_read": state.frames_read,
        "frames_tracked": state.tracked,
        "frames_with_prediction": state.predictions_used,
    }
