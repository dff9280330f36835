"""Integration-side node tasks: ``mocap.integrate`` (3-D, viewpoint selection, filter, IK,
occlusion prediction; and the run folder) and ``mocap.output`` (the run folder's point files
on a node of its own).

``mocap.integrate`` arguments: the input block of :mod:`mocap.nodes._camera` (``session`` or
``cameras``/``motion``/``seed``/``frames``: it needs the same calibration, and the ground
truth when there is one), plus ``mode`` (``nview`` | ``pair``), ``foot_model`` (default
true: :class:`mocap.pipeline.Integrator`'s silhouette foot correction, ~1.5 ms a frame),
``foot_model_shed`` (default 0.25: a frame that starts more than this many frame times
after it was due skips the foot model, so that a node that fell behind catches up rather
than drops frames; counted as ``foot_model_shed_frames``; null: never),
``detector`` (``blobs`` | ``keypoints``, as on the capture nodes: ``keypoints`` fuses with
:func:`mocap.detectors.fusion_options`, the learned detector's -- per-view left/right
labels, views weighted by the blobs layout's confidence, no foot model),
``drop_share`` (fault injection, default 0: drop this fraction of the
frames at random here, seeded by ``drop_seed`` (default 0), each counted as
``dropped:injected_drop``; for measuring recovery from drops), ``out`` (run folder; absent
= no files), ``mosaic`` (default true, needs the ``images`` input), ``mosaic_every``,
``mosaic_mode`` (``deferred``, the default: the mosaic frames' images are kept and the video
is composed and encoded after the last frame, so that the live run spends nothing on it --
on the 2-core machine the threaded writer cost the integration node ~4 ms a frame and
doubled its late frames; ``thread``: composed and encoded during the run on a worker
thread), ``figure`` (``lines``, the default here, or ``capsules``) and ``stream`` (live pose
out: a list of ``osc://HOST:PORT`` (VMC) / ``lsl://NAME`` targets, :mod:`mocap.stream`).

Per frame it takes the gathered ``blobs`` input (one ``(6, 6)`` array per camera, None for a
camera whose frame did not arrive: with ``min_sources`` the node goes on with those that
did), runs :meth:`mocap.pipeline.Integrator.integrate`, sends the prediction for the next
frame back to the cameras (async ``predicted`` (6, 3) and ``visibility`` (C, 6)), writes
``pose`` (6, 8) when it has that output, and records the frame for the run folder with its
capture-to-pose latency (from the frame's capture timestamp, CLOCK_MONOTONIC).

``mocap.output``: input ``pose`` from an integration node; arguments ``out`` and the input
block (for the camera names and ground truth); writes ``points3d.json``/``.csv`` and the
report (no mosaic: it has no images).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mocap.fusion import Method
from mocap.layout import (
    N_POINTS,
    decode_blob_rows,
    decode_blobs,
    decode_pose,
    encode_pose,
    encode_predicted,
    encode_views,
    encode_visibility,
)
from mocap.nodes._camera import open_run_input
from mocap.nodes._stats import StageClock, single_threaded
from mocap.offline import RunInput
from mocap.pipeline import FrameResult, Integrator, doubtful_observations
from rpv_async.node import AsyncInputs, Inputs, Outputs, TaskContext, task_context

__all__ = [
    "INJECTED_DROP",
    "IntegrateState",
    "integrate_post",
    "integrate_pre",
    "integrate_user",
    "output_post",
    "output_pre",
    "output_user",
]

#: The drop reason of the ``drop_share`` fault injection.
INJECTED_DROP = "injected_drop"


@dataclass
class IntegrateState:
    """The integration node's state between frames."""

    source: RunInput
    integrator: Integrator
    cameras: list[Any]
    run: Any = None
    mosaic: bool = False
    mosaic_every: int = 1
    expected: int = 0
    context: TaskContext | None = None  # None outside a node (a test calling pre)
    latencies: list[float] = field(default_factory=list)
    absent: list[int] = field(default_factory=list)
    results: list[FrameResult] = field(default_factory=list)
    started: float | None = None
    clock: StageClock = field(default_factory=StageClock)
    images_missing: int = 0
    drop_share: float = 0.0
    drops: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0))
    stream: Any = None  # mocap.stream.PoseStreams: the ``stream:`` arg's targets
    # Frames that start later than this (seconds) after their best-case start skip the
    # foot model (``foot_model_shed``), counted in ``feet_shed``. The best case is the
    # earliest this node has started any frame relative to its frame number, on this
    # node's own clock: a capture time comes from the source's host, whose monotonic
    # clock is not ours when the cluster spans machines.
    shed_after_s: float = float("inf")
    earliest_start_s: float = float("inf")  # min over frames of start - frame / fps
    feet_shed: int = 0
    now: Callable[[], float] = time.monotonic  # the clock the rule reads (a test's own)


def integrate_pre(args: dict[str, Any]) -> IntegrateState:
    """Open the calibration (and ground truth) and the integrator; prepare the run folder."""
    from mocap.report import RunFolder

    single_threaded()
    source = open_run_input(args)
    pipe = source.pipeline
    mode = str(args.get("mode", "nview"))
    if mode not in ("nview", "pair"):
        raise ValueError(f"mode: expected 'nview' or 'pair', got {mode!r}")
    fps = float(args.get("_frame_rate") or source.fps)
    from mocap.detectors import fusion_options

    # The 2-D stage's fusion options (learned keypoints: docs/fusion.md); foot_model as set.
    options: dict[str, Any] = {"foot_model": True,
                               **fusion_options(str(args.get("detector") or "blobs"))}
    if "foot_model" in args:
        options["foot_model"] = bool(args["foot_model"])
    # The cameras track frame f with the prediction made after frame f - 1 - lag (this
    # node runs lag frames behind them): the foot model must compare with that one.
    context = task_context(args)
    integrator = Integrator(pipe.cameras, fps=fps, model=pipe.integrator.model,
                            mode=mode,  # type: ignore[arg-type]
                            views_lag=1 if context is None else context.lag, **options)
    share = float(args.get("drop_share", 0.0))
    if not 0.0 <= share < 1.0:
        raise ValueError(f"drop_share: expected a fraction in [0, 1), got {share!r}")
    state = IntegrateState(source=source, integrator=integrator, cameras=list(pipe.cameras),
                           clock=StageClock(args.get("_pc"), profile_dir=(
                               None if context is None else context.profile_dir)),
                           drop_share=share,
                           drops=np.random.default_rng(int(args.get("drop_seed", 0))))
    # Overload shedding: a frame that starts more than `foot_model_shed` frame times after
    # it was due (held behind a busy worker, or the node descheduled) is fused without the
    # foot model (~40 % of the node's CPU), so the node catches up instead of dropping the
    # next frames (docs/fusion.md, "Live").
    shed = args.get("foot_model_shed", 0.25)
    if shed is not None:
        if float(shed) < 0:
            raise ValueError(f"foot_model_shed: expected frame times >= 0 or null, got {shed!r}")
        state.shed_after_s = float(shed) / fps
    _warm_up(state)
    state.absent = [0] * len(state.cameras)
    state.expected = int(args.get("_frames") or 0)
    state.context = context
    if args.get("stream"):
        from mocap.stream import PoseStreams

        state.stream = PoseStreams(args["stream"], fps=fps)
    out = args.get("out")
    mosaic_mode = str(args.get("mosaic_mode", "deferred"))
    if mosaic_mode not in ("deferred", "thread"):
        raise ValueError(f"mosaic_mode: expected 'deferred' or 'thread', got {mosaic_mode!r}")
    if out:
        state.mosaic = bool(args.get("mosaic", True))
        state.mosaic_every = max(1, int(args.get("mosaic_every", 1)))
        state.run = RunFolder(Path(out), state.cameras, fps=fps, model=integrator.model,
                              mosaic=state.mosaic, mosaic_every=state.mosaic_every,
                              figure=str(args.get("figure", "lines")),
                              threaded_mosaic=mosaic_mode == "thread",
                              deferred_mosaic=mosaic_mode == "deferred",
                              bvh_units=str(args.get("bvh_units", "cm")),
                              frames=state.expected)  # checks space and writability now
    return state


def _warm_up(state: IntegrateState) -> None:
    """One throwaway frame through a spare integrator (IK, Z-buffer, first-call costs), so
    the run's first frames are not late."""
    spare = Integrator(state.cameras, fps=state.integrator.fps, model=state.integrator.model)
    gt = state.source.ground_truth
    if gt is None:
        return
    from mocap.geometry import CameraGroup

    uv = CameraGroup(state.cameras).project(np.asarray(gt(0), dtype=np.float64))
    for _ in range(2):
        spare.integrate(0, 0.0, uv)
        spare.predicted_views()


def _gathered(value: Any, n: int) -> list[Any]:
    """A gather input as one entry per camera (a single source arrives as a bare array)."""
    if isinstance(value, tuple):
        return list(value)
    return [value] + [None] * (n - 1)


def integrate_user(inputs: Inputs, outputs: Outputs, async_inputs: AsyncInputs,
                   state: IntegrateState) -> None:
    """One frame: fuse the cameras that arrived, fit, predict, send the prediction back."""
    if state.started is None:
        state.started = time.monotonic()
    if state.drop_share and state.drops.random() < state.drop_share:
        # Fault injection: this frame is dropped here as if the node had skipped it (the
        # cameras hear nothing new; the next frame is predicted by frame number).
        outputs.skip(INJECTED_DROP)
        return
    state.clock.frame()
    with state.clock.stage("integrate"):
        _integrate(inputs, outputs, state)
    if state.stream is not None:  # live pose out, as soon as the pose is fitted
        state.stream.send(state.results[-1])
    if state.run is not None:
        with state.clock.stage("record"):
            images = None
            if state.mosaic and "images" in inputs:
                images = _gathered(inputs["images"], len(state.cameras))
                present = state.results[-1].present
                # The two gathers arrive separately: a camera's blobs may be in time when its
                # image is not (its mosaic tile then says "no frame").
                state.images_missing += sum(
                    1 for k, im in enumerate(images[: len(present)]) if im is None and present[k])
            state.run.add(state.results[-1], images)


def _integrate(inputs: Inputs, outputs: Outputs, state: IntegrateState) -> None:
    c = len(state.cameras)
    blobs = _gathered(inputs["blobs"], c)
    uv = np.full((c, N_POINTS, 2), np.nan)
    seen = np.zeros((c, N_POINTS), dtype=bool)
    present = np.zeros(c, dtype=bool)
    learned = state.integrator.weight_by_confidence
    confidence = np.zeros((c, N_POINTS))
    doubtful = np.zeros((c, N_POINTS), dtype=bool) if learned else None
    for k, arr in enumerate(blobs[:c]):
        uv[k], seen[k], present[k] = decode_blobs(arr)
        if not present[k]:
            state.absent[k] += 1
        elif learned and doubtful is not None:
            # A learned detector's low-confidence points: found, not visible, not occluded
            # (mocap.pipeline.doubtful_observations), and its confidence as view weight.
            rows = decode_blob_rows(arr)
            confidence[k] = rows.confidence
            doubtful[k] = doubtful_observations(rows)
    frame = int(inputs.frame)
    meta = inputs.meta.get("blobs")
    # Capture-to-pose latency: the source's clock, so one host's (as rpv-sim runs it).
    capture = float(meta.capture_ts) if meta is not None and meta.capture_ts else 0.0
    on_time = True
    if state.integrator.foot_model and state.shed_after_s != float("inf"):
        start = state.now() - frame / state.integrator.fps
        state.earliest_start_s = min(state.earliest_start_s, start)
        on_time = start - state.earliest_start_s <= state.shed_after_s
        state.feet_shed += int(not on_time)
    result = state.integrator.integrate(frame, frame / state.integrator.fps, uv, seen, present,
                                        doubtful, confidence, foot_model=on_time)
    views = state.integrator.predicted_views()
    wired = _async_outputs(state)
    if "views" in wired:
        made_for = state.integrator.views_frame
        outputs.send_async("views", encode_views(
            views, frame + 1 if made_for is None else made_for,
            state.integrator.predicted_motion()))
    if "predicted" in wired:
        outputs.send_async("predicted", encode_predicted(result.predicted_next))
    if "visibility" in wired:
        outputs.send_async("visibility", encode_visibility(views.visible))
    if "pose" in outputs:
        encode_pose(result, outputs["pose"])
    if capture:
        state.latencies.append(time.monotonic() - capture)
    state.results.append(result)


def _async_outputs(state: IntegrateState) -> frozenset[str]:
    if state.context is None:
        return frozenset({"predicted", "visibility"})
    return state.context.async_outputs


def _stats(state: IntegrateState) -> Any:
    from mocap.report import RunStats

    names = [str(getattr(cam, "name", i + 1)) for i, cam in enumerate(state.cameras)]
    drops: dict[str, dict[str, int]] = {}
    # A camera's frames that did not arrive are not drops of this node (it went on with the
    # others): they are reported per camera, as frames missing at integration.
    missing = {name: n for name, n in zip(names, state.absent, strict=True)}
    if state.context is not None:
        own = state.context.dropped()
        if own:
            drops[f"pc{state.context.pc}"] = own
    expected = state.expected or len(state.results)
    wall = None if state.started is None else time.monotonic() - state.started
    return RunStats(frames_expected=expected, wall_s=wall,
                    drops=drops, latencies_s=list(state.latencies),
                    extra={"input": state.source.label, "mode": state.integrator.mode,
                           "runner": "rpv cluster (mocap.integrate)",
                           "camera_frames_missing_at_integration": missing,
                           "camera_absences": _absences(state, names),
                           "images_missing_with_blobs": state.images_missing,
                           "foot_model_shed_frames": state.feet_shed})


def _absences(state: IntegrateState, names: list[str], limit: int = 20) -> dict[str, Any]:
    """Per camera the runs of integrated frames it was absent from, as ``[first, last]``
    frame numbers (at most ``limit``, then a count): a camera lost and re-admitted shows one
    run from its loss to its return."""
    out: dict[str, Any] = {}
    results = sorted(state.results, key=lambda r: r.frame)
    for k, name in enumerate(names):
        runs: list[list[int]] = []
        was_absent = False  # in the previous integrated frame
        for r in results:
            absent = k < len(r.present) and not bool(r.present[k])
            if absent and was_absent:
                runs[-1][1] = r.frame
            elif absent:
                runs.append([r.frame, r.frame])
            was_absent = absent
        if runs:
            more = [f"... {len(runs) - limit} more"] if len(runs) > limit else []
            out[name] = runs[:limit] + more
    return out


def integrate_post(state: IntegrateState) -> dict[str, Any]:
    """Write the run folder (when ``out`` was given); report the main figures."""
    cpu = state.clock.summary({"integrate": state.integrator.stage_cpu})  # before the run folder's files: only the live frames
    state.source.close()
    truth = _truth(state)
    summary: dict[str, Any]
    if state.run is not None:
        summary = state.run.finish(_stats(state), truth)
        print(f"mocap: run folder {state.run.folder}: {' '.join(summary.get('files', []))}",
              file=sys.stderr, flush=True)
    else:
        from mocap.report import summarize

        names = [str(getattr(cam, "name", i + 1)) for i, cam in enumerate(state.cameras)]
        summary = summarize(state.results, fps=state.integrator.fps, camera_names=names,
                            stats=_stats(state), ground_truth=truth)
    brief = _brief(summary, state)
    brief["cpu"] = cpu
    if state.stream is not None:
        state.stream.close()
        brief["stream"] = state.stream.summary()
    return brief


def _truth(state: IntegrateState) -> dict[int, Any] | None:
    gt = state.source.ground_truth
    if gt is None:
        return None
    n = state.source.frames
    return {r.frame: gt(r.frame % n) for r in state.results}


def _brief(summary: dict[str, Any], state: IntegrateState) -> dict[str, Any]:
    brief: dict[str, Any] = {
        "frames": summary["frames"],
        "foot_model_shed_frames": state.feet_shed,
        "latency_ms": summary["latency_ms"],
        "frames_by_contributing_cameras": summary["frames_by_contributing_cameras"],
    }
    if state.run is not None:
        brief["run_folder"] = str(state.run.folder)
        brief["files"] = " ".join(summary.get("files", []))  # one line in rpv-sim's summary
    err = summary.get("error_3d")
    if err:
        brief["error_median_mm"] = {k: v["median_mm"] for k, v in err["reconstructed"].items()}
    return brief


# -- mocap.output ------------------------------------------------------------------------
@dataclass
class OutputState:
    """The output node's state: the frames received so far."""

    source: RunInput
    folder: Path
    cameras: list[Any]
    fps: float
    results: list[FrameResult] = field(default_factory=list)
    latencies: list[float] = field(default_factory=list)
    expected: int = 0


def output_pre(args: dict[str, Any]) -> OutputState:
    """Open the input description (camera names, ground truth) and the run folder path."""
    source = open_run_input(args)
    out = args.get("out") or "runs/mocap_output"
    return OutputState(source=source, folder=Path(out), cameras=list(source.pipeline.cameras),
                       fps=float(args.get("_frame_rate") or source.fps),
                       expected=int(args.get("_frames") or 0))


def output_user(inputs: Inputs, outputs: Outputs, async_inputs: AsyncInputs,
                state: OutputState) -> None:
    """One frame: keep the integration node's pose."""
    pose = inputs["pose"]
    if pose is None:
        return
    rows = decode_pose(pose)
    c = len(state.cameras)
    frame = int(inputs.frame)
    nan_uv = np.full((c, N_POINTS, 2), np.nan)
    state.results.append(FrameResult(
        frame=frame, time=frame / state.fps, points=rows.points, method=rows.method,
        n_views=rows.n_views, smoothed=rows.smoothed,
        predicted_next=np.full((N_POINTS, 3), np.nan), pair=(0, 1), uv_used=nan_uv,
        uv_tracked=nan_uv.copy(), present=np.zeros(c, dtype=bool),
    ))
    meta = inputs.meta.get("pose")
    if meta is not None and meta.capture_ts:
        state.latencies.append(time.monotonic() - float(meta.capture_ts))


def output_post(state: OutputState) -> dict[str, Any]:
    """Write the points and the report."""
    from mocap.report import RunFolder, RunStats

    state.source.close()
    run = RunFolder(state.folder, state.cameras, fps=state.fps, mosaic=False)
    for r in state.results:
        run.add(r)
    gt = state.source.ground_truth
    truth = None if gt is None else {
        r.frame: gt(r.frame % state.source.frames) for r in state.results
    }
    stats = RunStats(frames_expected=state.expected or len(state.results),
                     latencies_s=state.latencies,
                     extra={"runner": "rpv cluster (mocap.output)"})
    summary = run.finish(stats, truth)
    print(f"mocap: run folder {state.folder}", file=sys.stderr, flush=True)
    return {"frames": summary["frames"], "run_folder": str(state.folder),
            "reconstructed": int(sum(bool((r.method >= Method.PAIR).any()) for r in state.results))}
