"""Setting up a motion-capture pipeline, and running it offline.

Where a run's frames, cameras and models come from -- the built-in synthetic studio
(:func:`make_studio`, :func:`studio_pipeline`) or a recorded session folder
(:func:`session_pipeline`) -- and :func:`open_input`, which opens either as the configs'
``args`` describe it (the live ``mocap.capture`` / ``mocap.integrate`` nodes use it too).
:func:`run_offline` drives a :class:`mocap.pipeline.Pipeline` over the frames in one
process and writes a run folder (:class:`mocap.report.RunFolder`): what ``mocap run`` and
the accuracy benchmark do.

Units: world metres, Z up; time in seconds.
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mocap.pipeline import FrameResult, Pipeline

__all__ = [
    "OfflineRun",
    "RunInput",
    "make_studio",
    "open_input",
    "run_offline",
    "session_pipeline",
    "session_skin",
    "skin_file_quality",
    "skin_from_footage",
    "studio_pipeline",
    "train_skin",
]


def make_studio(cameras: int = 6, motion: str = "turn", seed: int = 0, frames: int = 300,
                **studio: Any) -> Any:
    """A ``mocap.studio.Studio`` for a run.

    Six (or 3-8) cameras: the studio's evenly spaced rig (paper Fig. 16). Two cameras: the
    studio's two-camera set-up (:func:`mocap.studio.frontal_pair`), the *adjacent* pair of
    the six-camera rig (60 degrees apart) that sees the subject most frontally at frame 0 --
    the paper's two-camera set-up, and what ``mocap synth --cameras 2`` writes.
    """
    from mocap.studio import Studio

    return Studio(cameras=cameras, motion=motion, seed=seed, frames=frames, **studio)


def train_skin(studio: Any, frames: Sequence[int] | None = None) -> Any:
    """Fit the eq. 1-2 skin model from studio renders and their ground-truth skin masks.

    Args:
        studio: a ``mocap.studio.Studio``.
        frames: the training frames (default: three spread over the session), every camera.
    """
    from mocap.track2d import SkinModel

    if frames is None:
        frames = [0, studio.frames // 3, (2 * studio.frames) // 3]
    views = [studio.render(c, f) for c in range(len(studio.cameras)) for f in frames]
    return SkinModel.fit([v.bgr for v in views], [v.skin_mask for v in views])


def studio_pipeline(studio: Any, *, skin: Any = None, detector: str = "blobs",
                    **integrator: Any) -> Pipeline:
    """A :class:`Pipeline` for a ``mocap.studio.Studio``: its cameras, one tracker per
    camera with the empty room as background, the skin model trained on the studio
    (:func:`train_skin`) unless given, and the studio subject's body model.

    Args:
        studio: the studio.
        skin: a ``mocap.track2d.SkinModel`` (default: :func:`train_skin`).
        detector: the 2-D stage, ``blobs`` or ``keypoints`` (:mod:`mocap.detectors`).
        **integrator: :class:`Integrator` keywords (``mode``, ``filter``, ...); ``fps`` and
            ``model`` default to the studio's.
    """
    from mocap.detectors import fusion_options, make_detector
    from mocap.track2d import BackgroundModel

    cameras = list(studio.cameras)
    trained: list[Any] = [skin]

    def studio_skin() -> Any:  # trained once, and only for the blob detector
        if trained[0] is None:
            trained[0] = train_skin(studio)
        return trained[0]

    def background(c: int) -> Callable[[], Any]:
        return lambda: BackgroundModel(studio.background(c))

    trackers = [make_detector(detector, skin=studio_skin, background=background(c),
                              fps=studio.fps) for c in range(len(cameras))]
    for key, value in fusion_options(detector).items():
        integrator.setdefault(key, value)
    integrator.setdefault("fps", studio.fps)
    integrator.setdefault("model", studio.model)
    return Pipeline(cameras, trackers, **integrator)


def session_pipeline(
    path: str | Path, *, skin: Any = None, detector: str = "blobs",
    models: dict[str, Any] | None = None, **integrator: Any,
) -> tuple[Pipeline, Any]:
    """A :class:`Pipeline` for a recorded session folder (``mocap.studio.load_session``).

    What the trackers need beyond the calibration, in order of preference:

    - skin model: ``skin`` (a ``SkinModel`` or a path to ``mocap train-color``'s TOML), else
      ``DIR/skin.toml``, else -- for a session the studio synthesised with its empty room
      (``session.toml`` names its motion and seed) -- trained on that studio's true skin
      masks, else trained from the footage itself (``mocap.track2d.fit_auto``: a generic
      skin prior inside the silhouettes, eqs. 1-2 fitted and iterated);
    - background per camera: ``DIR/background/<camera>.png`` (a frame of the empty room,
      or what ``mocap background`` chose or estimated), else the synthesising studio's
      empty room, else estimated from the footage with the person excluded
      (``mocap.track2d.estimate_background``, 40 frames spread over the video);
    - body model: ``subject_height`` from ``session.toml`` (default 1.7 m).

    ``models``, when given, is filled with what was used and its quality figures
    (``{"background": {camera: {...}}, "skin": {...}}``, with ``warnings``), for the
    report. Returns ``(pipeline, session)``.
    """
    from mocap.body import BodyModel
    from mocap.studio import Studio, load_session
    from mocap.track2d import BackgroundModel

    session = load_session(path)
    names = list(session.cameras.names)
    meta = session.meta
    studio = None
    # A session written without its empty room (``mocap synth --hard``) is replayed like a
    # user's footage: no help from the studio that made it (background, skin masks).
    if "motion" in meta and "seed" in meta and meta.get("empty_room", True):
        try:
            studio = Studio(cameras=session.cameras, motion=str(meta["motion"]),
                            seed=int(meta["seed"]), frames=int(meta.get("frames") or 300),
                            fps=session.fps, height=meta.get("subject_height"),
                            **_appearance_options(meta))
        except ValueError:
            studio = None  # not a studio motion (e.g. a user's label): no synthetic help
    from mocap.detectors import fusion_options, make_detector

    info: dict[str, Any] = models if models is not None else {}
    images: dict[int, Any] = {}

    def background_image(c: int) -> Any:  # found once per camera, and only when needed
        if c not in images:
            images[c] = _session_background(session, c, studio, info)
        return images[c]

    skins: list[Any] = []

    def skin_once() -> Any:  # found once, and only for the blob detector
        if not skins:
            model, info["skin"] = session_skin_info(
                session, skin, studio,
                lambda: [background_image(c) for c in range(len(names))])
            skins.append(model)
        return skins[0]

    def background(c: int) -> Callable[[], Any]:
        return lambda: BackgroundModel(background_image(c))

    trackers = [make_detector(detector, skin=skin_once, background=background(c),
                              fps=session.fps) for c in range(len(names))]
    for key, value in fusion_options(detector).items():
        integrator.setdefault(key, value)
    integrator.setdefault("fps", session.fps)
    integrator.setdefault("model", BodyModel.from_height(float(meta.get("subject_height", 1.7))))
    return Pipeline(list(session.cameras), trackers, **integrator), session


def session_skin(session: Any, skin: Any = None, studio: Any = None) -> Any:
    """The skin model for a session's trackers (:func:`session_skin_info` without the
    figures)."""
    return session_skin_info(session, skin, studio)[0]


def session_skin_info(
    session: Any, skin: Any = None, studio: Any = None,
    backgrounds: Callable[[], Sequence[Any]] | None = None,
) -> tuple[Any, dict[str, Any]]:
    """The skin model for a session's trackers, and what it is (for the report).

    In order: ``skin`` (a ``SkinModel`` or a path to ``mocap train-color``'s TOML); the
    session's ``skin.toml``; for a session the studio synthesised with its empty room,
    trained on that ``studio``'s true skin masks; else trained from the footage itself
    (:func:`mocap.track2d.fit_auto`, what ``mocap train-color --auto`` does) on 8 frames of
    every camera, the silhouettes against ``backgrounds()`` (default: each camera's
    background estimated with the person excluded).
    """
    from mocap.track2d import SkinModel

    if isinstance(skin, str | Path):
        return SkinModel.load(skin), {"method": f"given: {skin}",
                                      **skin_file_quality(Path(skin))}
    if skin is not None:
        return skin, {"method": "given (SkinModel)", "warnings": []}
    root = Path(session.path)
    if (root / "skin.toml").is_file():
        return SkinModel.load(root / "skin.toml"), {
            "method": f"session file: {root / 'skin.toml'}",
            **skin_file_quality(root / "skin.toml")}
    if studio is not None:
        return train_skin(studio), {"method": "fitted on the synthesising studio's true skin "
                                              "masks", "warnings": []}
    if backgrounds is None:
        images = [_session_background(session, c, None, {})
                  for c in range(len(session.cameras))]
    else:
        images = list(backgrounds())
    return _auto_skin(session, images)


def skin_file_quality(path: Path) -> dict[str, Any]:
    """The ``[auto]`` quality table ``mocap train-color --auto`` writes into a skin TOML."""
    import tomllib

    try:
        table = tomllib.loads(path.read_text()).get("auto")
    except (OSError, tomllib.TOMLDecodeError):
        return {"warnings": []}
    if not isinstance(table, dict):
        return {"warnings": []}
    return {"quality": {k: v for k, v in table.items() if k != "warnings"},
            "warnings": list(table.get("warnings", []))}


def _session_background(session: Any, c: int, studio: Any, info: dict[str, Any]) -> Any:
    """Camera ``c``'s background image (see :func:`session_pipeline`), noting in
    ``info["background"][camera]`` where it came from and how good it is."""
    import json

    import cv2

    from mocap.track2d import estimate_background

    root = Path(session.path)
    name = session.cameras.names[c]
    used = info.setdefault("background", {})
    png = root / "background" / f"{name}.png"
    if png.is_file():
        image = cv2.imread(str(png), cv2.IMREAD_COLOR)
        if image is None:
            raise ValueError(f"{png}: not a readable image")
        notes = root / "background" / "background.json"
        recorded = json.loads(notes.read_text()).get("cameras", {}) if notes.is_file() else {}
        used[name] = recorded.get(name, {"method": f"empty-room frame: {png}", "warnings": []})
        return np.asarray(image, dtype=np.uint8)
    if studio is not None:
        used[name] = {"method": "the synthesising studio's empty room (exact)", "warnings": []}
        return studio.background(c)
    est = estimate_background(_spread_frames(session, c, 40))
    used[name] = est.quality()
    return est.image


def _auto_skin(session: Any, backgrounds: Sequence[Any]) -> tuple[Any, dict[str, Any]]:
    """The skin model trained from the session's own footage on 8 frames of every camera,
    silhouettes against ``backgrounds`` (:func:`skin_from_footage`)."""
    return skin_from_footage([_spread_frames(session, c, 8) for c in range(len(backgrounds))],
                             backgrounds)


def skin_from_footage(
    frames: Sequence[Sequence[Any]], backgrounds: Sequence[Any]
) -> tuple[Any, dict[str, Any]]:
    """The skin model trained from footage (:func:`mocap.track2d.fit_auto`, what ``mocap
    train-color --auto`` does): ``frames[c]`` of camera ``c`` (YUYV or BGR, the person in
    view), their silhouettes against ``backgrounds[c]``; and its quality figures."""
    from mocap.track2d import BackgroundModel, fit_auto

    images, silhouettes = [], []
    for camera_frames, bg in zip(frames, backgrounds, strict=True):
        model = BackgroundModel(bg)
        for image in camera_frames:
            images.append(image)
            silhouettes.append(model.subtract(image).mask)
    return fit_auto(images, silhouettes, backgrounds=list(backgrounds))


def _appearance_options(meta: dict[str, Any]) -> dict[str, Any]:
    """The studio options of a synthesised session's ``session.toml`` that change what the
    cameras see (absent in older sessions: the defaults)."""
    keys = ("barefoot", "sleeves", "bare_torso", "shorts", "bystander", "light_drift")
    return {k: meta[k] for k in keys if k in meta}


def _spread_frames(session: Any, cam: int, count: int) -> list[Any]:
    with session.source(cam) as source:
        try:
            total = session.frames or len(source)
        except TypeError:  # a stream: its next frames
            return [source.read(i).copy() for i in range(count)]
        picks = sorted({int(i) for i in np.linspace(0, max(total - 1, 0), count)})
        return [source.read(i).copy() for i in picks]


@dataclass
class RunInput:
    """Everything a run needs, from the built-in studio or a session folder
    (:func:`open_input`).

    Attributes:
        pipeline: the :class:`Pipeline` (trackers and integrator).
        read: ``read(camera_index, frame)`` -> YUYV image ``(H, W, 2)`` uint8.
        fps: capture frame rate.
        frames: frames available (the session's length, or the studio session's).
        ground_truth: ``frame -> (6, 3)`` true points (metres), None without ground truth.
        label: what is being replayed, for reports ("studio turn seed 0, 6 cameras").
        close: release the video files (a no-op for the studio).
        sources: the per-camera ``mocap.studio.FrameSource`` objects behind ``read`` (their
            ``statistics()`` count dropped and repeated source frames).
        models: which background and skin model the trackers use and their quality
            (:func:`session_pipeline`; for the studio, its exact room and true masks).
    """

    pipeline: Pipeline
    read: Callable[[int, int], Any]
    fps: float
    frames: int
    ground_truth: Callable[[int], NDArray[np.float64]] | None
    label: str
    close: Callable[[], None]
    sources: list[Any] = field(default_factory=list)
    models: dict[str, Any] = field(default_factory=dict)


def open_input(
    *,
    session: str | Path | None = None,
    cameras: int = 6,
    motion: str = "turn",
    seed: int = 0,
    frames: int = 300,
    skin: Any = None,
    detector: str = "blobs",
    size: tuple[int, int] | None = None,
    fps: float | None = None,
    **integrator: Any,
) -> RunInput:
    """Open the built-in studio (:func:`make_studio`) or, with ``session``, a session folder
    (:func:`session_pipeline`) as a :class:`RunInput`. ``frames`` is the studio session's
    length, ``size`` its cameras' ``(width, height)`` (default 320x240) and ``fps`` its
    frame rate (default 30; a 60 fps cluster renders the same motion at 60 fps); all three
    ignored for a session folder, which has its own."""
    if session is None:
        extra: dict[str, Any] = {} if size is None else {"size": size}
        if fps is not None:
            extra["fps"] = float(fps)
        studio = make_studio(cameras, motion, seed, frames, **extra)
        pipe = studio_pipeline(studio, skin=skin, detector=detector, **integrator)
        # The studio's frame sources (live render, YUV422), like a camera's.
        live = [studio.source(c) for c in range(len(studio.cameras))]
        return RunInput(
            pipeline=pipe,
            read=lambda c, f: live[c].read(f),
            fps=studio.fps,
            frames=studio.frames,
            ground_truth=lambda f: studio.ground_truth(f).points,
            label=f"studio {motion} seed {seed}, {len(studio.cameras)} cameras",
            close=lambda: None,
            sources=live,
            models={"background": "the studio's empty room (exact)",
                    "skin": {"method": "fitted on the studio's true skin masks",
                             "warnings": []}},
        )
    models: dict[str, Any] = {}
    pipe, sess = session_pipeline(session, skin=skin, detector=detector, models=models,
                                  **integrator)
    sources = [sess.source(c) for c in range(len(sess.cameras))]
    truth = sess.truth_arrays()["points"] if sess.has_ground_truth else None

    def close() -> None:
        for src in sources:
            src.close()

    n = sess.frames if sess.frames is not None else _common_length(sources, frames)
    return RunInput(
        pipeline=pipe,
        read=lambda c, f: sources[c].read(f),
        fps=sess.fps,
        frames=int(n),
        ground_truth=None if truth is None else (lambda f: truth[f]),
        label=f"session {sess.path}, {len(sess.cameras)} cameras, {sess.fps:g} fps "
              f"({sess.fps_from})",
        close=close,
        sources=sources,
        models=models,
    )


def _common_length(sources: Sequence[Any], fallback: int) -> int:
    """Frames every camera has (the shortest source); a stream has no end, so the shortest
    finite one decides, or ``fallback`` when every source is a stream."""
    lengths = []
    for src in sources:
        try:
            lengths.append(len(src))
        except TypeError:
            continue
    return min(lengths) if lengths else int(fallback)


@dataclass
class OfflineRun:
    """What :func:`run_offline` produced: per-frame results, the report summary, and the
    run folder (None when none was written)."""

    results: list[FrameResult]
    summary: dict[str, Any]
    folder: Path | None


def run_offline(
    pipeline: Pipeline,
    frames: Iterable[int],
    read: Callable[[int, int], Any | None],
    *,
    fps: float,
    folder: str | Path | None = None,
    ground_truth: Callable[[int], ArrayLike] | None = None,
    mosaic: bool = True,
    mosaic_every: int = 1,
    extra: dict[str, Any] | None = None,
    bvh_units: str = "cm",
) -> OfflineRun:
    """Drive ``pipeline`` over ``frames`` in one process and (optionally) write a run folder.

    Args:
        pipeline: the :class:`Pipeline`.
        frames: frame numbers, in order.
        read: ``read(camera_index, frame) -> image`` (YUYV or BGR), or None for a camera
            that has no frame (it is counted as a drop of that camera's node).
        fps: capture frame rate (frame ``t`` is captured at ``t / fps``).
        folder: write the run folder here (``mocap.report.RunFolder``); None = no files.
        ground_truth: ``frame -> (6, 3)`` true points (metres), for the error figures.
        mosaic, mosaic_every: the mosaic video, and which frames go in it.
        extra: more entries for ``report.json``.
        bvh_units: ``motion.bvh`` in ``"cm"`` (default) or ``"m"``.

    Latency here is capture-to-pose inside one process: from the start of reading the
    frame's images to the fitted pose. Returns an :class:`OfflineRun`.
    """
    from mocap.report import RunFolder, RunStats, summarize

    names = [str(getattr(c, "name", f"cam{i + 1:02d}")) for i, c in enumerate(pipeline.cameras)]
    run = None
    if folder is not None:
        run = RunFolder(folder, pipeline.cameras, fps=fps, model=pipeline.integrator.model,
                        mosaic=mosaic, mosaic_every=mosaic_every, bvh_units=bvh_units)
    results: list[FrameResult] = []
    latencies: list[float] = []
    drops: dict[str, dict[str, int]] = {}
    truth: dict[int, NDArray[np.float64]] = {}
    n_frames = 0
    wall0 = _time.perf_counter()
    for frame in frames:
        n_frames += 1
        start = _time.perf_counter()
        images = [read(c, frame) for c in range(len(pipeline.cameras))]
        for c, image in enumerate(images):
            if image is None:
                node = drops.setdefault(names[c], {})
                node["missing_frame"] = node.get("missing_frame", 0) + 1
        result = pipeline.step(frame, frame / fps, images)
        latencies.append(_time.perf_counter() - start)
        results.append(result)
        if ground_truth is not None:
            truth[frame] = np.asarray(ground_truth(frame), dtype=np.float64)
        if run is not None:
            run.add(result, images, pipeline.last_observations,
                    None if pipeline.last_views is None else pipeline.last_views.visible)
    wall = _time.perf_counter() - wall0
    extra = dict(extra or {})
    # The keypoint detector's own figures per camera (frames without a pose, pose score).
    figures = {names[c]: t.statistics() for c, t in enumerate(pipeline.trackers)
               if callable(getattr(t, "statistics", None))}
    if figures:
        extra.setdefault("detector_figures", figures)
    stats = RunStats(frames_expected=n_frames, wall_s=wall, drops=drops, latencies_s=latencies,
                     extra=extra)
    gt = truth if ground_truth is not None else None
    if run is not None:
        summary = run.finish(stats, gt)
        return OfflineRun(results, summary, run.folder)
    summary = summarize(results, fps=fps, camera_names=names, stats=stats, ground_truth=gt)
    return OfflineRun(results, summary, None)
