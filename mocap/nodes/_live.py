"""Live inputs of the camera and integration nodes: ``source:`` + ``calibration:`` args.

A cluster can run on real cameras without a session folder: each ``mocap.capture`` node
names its camera's ``source`` (a device index, an ``rtsp://`` / ``http://`` URL, a video
file, an image folder or a printf pattern; see :func:`mocap.studio.open_source`) and every
node names the ``calibration`` file of the rig. The frame size comes from the calibration;
a source or an ``image`` output of another size is an error naming both sizes.

The blob detector's models come from a warm-up window read in ``pre``: ``warmup_frames``
(default 60) frames spread over a finite source, or the first ones of a stream (2 s at
30 fps). The background is estimated from them with the person excluded
(:func:`mocap.track2d.estimate_background`, as the offline session path does); the skin
model is ``skin:`` (a ``mocap train-color`` TOML), else ``skin.toml`` beside the
calibration file, else self-trained from 8 of the warm-up frames against that background
(:func:`mocap.offline.skin_from_footage`). What was used and its quality figures go into
the run input's ``models`` (the camera node's ``post`` summary); their warnings are logged.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from mocap.offline import RunInput
from mocap.pipeline import Pipeline
from rpv_async.node import task_context

__all__ = ["check_image_output", "open_calibrated", "open_live_camera"]

log = logging.getLogger(__name__)

STREAM_FRAMES = 1 << 40  # "frames available" of a stream: it has no end to wrap round at
WARMUP_FRAMES = 60  # the offline path estimates from 40; a stream's 60 are 2 s at 30 fps
SKIN_FRAMES = 8  # of the warm-up frames, for a self-trained skin model (as offline)


def _load_group(calibration: str | Path) -> Any:
    from mocap.geometry import load_calibration

    path = Path(calibration)
    if not path.is_file():
        raise FileNotFoundError(f"calibration: file not found: {path}")
    return load_calibration(path)


def _body_model(args: dict[str, Any]) -> Any:
    from mocap.body import BodyModel

    return BodyModel.from_height(float(args.get("subject_height") or 1.7))


def open_calibrated(args: dict[str, Any]) -> RunInput:
    """The integration node's input on live cameras: the rig of ``args['calibration']``,
    no frames (they arrive from the camera nodes) and no ground truth."""
    group = _load_group(args["calibration"])
    fps = float(args.get("_frame_rate") or 30.0)
    pipe = Pipeline(list(group), [None] * len(group), fps=fps, model=_body_model(args))
    return RunInput(pipeline=pipe, read=_no_frames, fps=fps, frames=STREAM_FRAMES,
                    ground_truth=None, label=f"live cameras, {args['calibration']}",
                    close=lambda: None)


def _no_frames(camera: int, frame: int) -> Any:
    raise RuntimeError("the integration node reads no frames; they come from the cameras")


def _source_kwargs(location: Any, args: dict[str, Any], fps: float) -> dict[str, Any]:
    """Constructor keywords per kind of source: the node's rate for a video file (one FSS
    shows the file's frame due at that time), the sequence's and the node's rates for
    images (``fps`` arg, default the node's)."""
    from mocap.studio._sources import _IMAGE_SUFFIXES

    text = str(location)
    kwargs: dict[str, Any] = {"fit": "stretch"}  # the exact size is required below
    if isinstance(location, int) or "://" in text or text.isdigit() or text.startswith("device:"):
        return kwargs
    path = Path(text)
    if path.is_dir() or "%" in text or any(ch in text for ch in "*?[") or (
            path.suffix.lower() in _IMAGE_SUFFIXES):
        kwargs.update(fps=float(args.get("fps") or fps), node_fps=fps)
    else:
        kwargs["fps"] = fps
    return kwargs


def _warmup(source: Any, count: int) -> list[Any]:
    """``count`` frames spread over a finite source, or a stream's next ``count``."""
    import numpy as np

    try:
        total = len(source)
        picks = sorted({int(i) for i in np.linspace(0, max(total - 1, 0), count)})
    except TypeError:  # a stream
        picks = list(range(count))
    return [source.read(i).copy() for i in picks]


def _skin(args: dict[str, Any], calibration: Path, frames: list[Any],
          background: Any) -> tuple[Any, dict[str, Any]]:
    """The skin model (module docstring) and what it is, with its quality figures."""
    import numpy as np

    from mocap.offline import skin_file_quality, skin_from_footage
    from mocap.track2d import SkinModel

    given = Path(args["skin"]) if args.get("skin") else None
    beside = calibration.parent / "skin.toml"
    if given is None and beside.is_file():
        given = beside
    if given is not None:
        if not given.is_file():
            raise FileNotFoundError(f"skin: file not found: {given}")
        return SkinModel.load(given), {"method": f"given: {given}", **skin_file_quality(given)}
    picks = sorted({int(i) for i in np.linspace(0, len(frames) - 1, SKIN_FRAMES)})
    try:
        model, quality = skin_from_footage([[frames[i] for i in picks]], [background])
    except ValueError as exc:
        raise ValueError(
            f"skin: no skin model given and none could be trained from the warm-up frames "
            f"({exc}); set args.skin to a mocap train-color TOML, put skin.toml beside "
            f"{calibration.name}, or use detector: keypoints") from exc
    quality["method"] = (f"self-trained from {len(picks)} of the {len(frames)} warm-up "
                         f"frames; {quality['method']}")
    return model, quality


def _blob_models(args: dict[str, Any], source: Any, calibration: Path,
                 name: str) -> tuple[Any, Any, dict[str, Any]]:
    """The blob tracker's skin and background models from the warm-up window, and
    ``models`` as the offline path records them (``{"background": {name: ...}, "skin":
    ...}``); each warning is logged."""
    from mocap.report._summary import model_warnings
    from mocap.track2d import BackgroundModel, estimate_background

    count = int(args.get("warmup_frames") or WARMUP_FRAMES)
    frames = _warmup(source, count)
    if len(frames) < 3:
        raise ValueError(f"source: {len(frames)} frames are too few to estimate camera "
                         f"{name!r}'s background (at least 3)")
    est = estimate_background(frames)
    skin, skin_info = _skin(args, calibration, frames, est.image)
    models = {"background": {name: est.quality()}, "skin": skin_info}
    for warning in model_warnings(models):
        log.warning("camera %s: %s", name, warning)
    return skin, BackgroundModel(est.image), models


def open_live_camera(args: dict[str, Any], camera: int) -> tuple[RunInput, Any]:
    """Camera ``camera`` (1-based) of the rig in ``args['calibration']``, read from
    ``args['source']``: its :class:`RunInput` (``read(c, t)`` serves this camera only) and
    its tracker (:func:`mocap.detectors.make_detector` with ``args['detector']``)."""
    from mocap.detectors import make_detector
    from mocap.studio import FrameSpec, open_source

    calibration = Path(args["calibration"])
    group = _load_group(calibration)
    n = len(group)
    if not 1 <= camera <= n:
        raise ValueError(f"camera: {calibration} has cameras 1-{n}, got {camera}; set "
                         "args.camera")
    cam = camera - 1
    info = group[cam]
    fps = float(args.get("_frame_rate") or 30.0)
    location = args["source"]
    if isinstance(location, str) and not ("://" in location or location.isdigit()
                                          or location.startswith("device:")):
        path = Path(location).expanduser()
        location = str(path if path.is_absolute() else Path.cwd() / path)
    source = open_source(location, FrameSpec(*info.size), **_source_kwargs(location, args, fps))
    try:
        source.require_size(info.size, f"camera {info.name!r} in {calibration.name}")
        tracker = None
        models: dict[str, Any] = {}
        detector = str(args.get("detector") or "blobs")
        if args.get("track", True):
            if detector == "blobs":
                skin, background, models = _blob_models(args, source, calibration, info.name)
            else:
                skin = background = None  # the keypoint tracker needs neither
            tracker = make_detector(detector, skin=lambda: skin,
                                    background=lambda: background, fps=fps)
    except BaseException:
        source.close()
        raise
    try:
        frames = len(source)  # type: ignore[arg-type]  # finite sources only
    except TypeError:
        frames = STREAM_FRAMES
    trackers: list[Any] = [None] * n
    trackers[cam] = tracker
    sources: list[Any] = [None] * n
    sources[cam] = source
    pipe = Pipeline(list(group), trackers, fps=fps, model=_body_model(args))
    return RunInput(pipeline=pipe, read=lambda c, t: source.read(t), fps=fps, frames=frames,
                    ground_truth=None, label=f"camera {info.name} from {args['source']}",
                    close=source.close, sources=sources, models=models), tracker


def check_image_output(args: dict[str, Any], frame_shape: tuple[int, ...], what: str) -> None:
    """Fail in ``pre`` when the node's ``image`` output cannot hold this camera's frames
    (it would otherwise fail every frame), naming both sizes and the fix."""
    context = task_context(args)
    spec = None if context is None else context.outputs.get("image")
    if spec is None:
        return
    shape = tuple(int(v) for v in spec.shape)
    if shape != tuple(frame_shape):
        h, w = frame_shape[:2]
        raise ValueError(
            f"outputs.image: the connection file says shape {list(shape)} but {what} "
            f"delivers {w}x{h} YUV422 frames; set it to {list(frame_shape)}"
        )
