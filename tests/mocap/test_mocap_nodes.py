"""The RPV task wrappers: array layouts, one frame through the tasks by hand, and the
two-camera cluster on a short studio session."""

from __future__ import annotations

import json
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import mocap.nodes as nodes
from mocap.nodes._camera import capture_post, capture_pre, capture_user
from mocap.nodes._integrate import integrate_post, integrate_pre, integrate_user
from rpv_async.channel import FrameMeta
from rpv_async.config import loads_connection
from rpv_async.node import AsyncInputs, AsyncValue, Inputs, Outputs, resolve_task

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
STUDIO = {"cameras": 2, "motion": "wave", "seed": 0, "frames": 30, "_frames": 30}


def test_keywords_are_registered_and_reachable_from_a_connection_file() -> None:
    for keyword in nodes.KEYWORDS:
        assert resolve_task(keyword).keyword == keyword
    assert resolve_task("mocap.nodes:capture") is nodes.capture
    assert resolve_task("mocap.nodes:integrate").keyword == "mocap.integrate"


def test_blob_layout_round_trip() -> None:
    class Obs:
        positions = np.array([[1.5, 2.5]] * 5 + [[np.nan, np.nan]])
        visible = np.array([1, 1, 0, 1, 1, 0], bool)
        occluded = np.array([0, 0, 0, 1, 0, 0], bool)
        confidence = np.linspace(0, 1, 6)
        areas = np.arange(6.0)

    buf = np.zeros((6, 6), np.float32)
    nodes.encode_blobs(Obs(), buf)
    uv, usable, present = nodes.decode_blobs(buf)
    assert present and usable.tolist() == [True, True, False, False, True, False]
    np.testing.assert_allclose(uv[:5], 1.5 + np.array([[0, 1]] * 5))
    assert np.isnan(uv[5]).all()
    uv, usable, present = nodes.decode_blobs(None)
    assert not present and not usable.any() and np.isnan(uv).all()


def test_the_cameras_use_the_integrators_projected_views_as_the_world_points() -> None:
    """``views`` (projected once by the integration node) and the older ``predicted`` +
    ``visibility`` pair give a camera the same 2-D prediction for the frame it is for."""
    from types import SimpleNamespace

    from mocap.nodes._camera import _prediction
    from mocap.offline import make_studio
    from mocap.pipeline import Integrator

    studio = make_studio(6, "wave", 0, 4)
    cams = list(studio.cameras)
    integ = Integrator(cams, fps=studio.fps, model=studio.model)
    for frame in range(2):
        integ.integrate(frame, frame / 30.0, studio.ground_truth(frame).uv)
    views = integ.predicted_views()
    assert integ.views_frame == 2
    encoded = nodes.encode_views(views, 2, integ.predicted_motion())
    assert encoded.shape == (6, 6, 6) and encoded.dtype == np.float64
    new = AsyncInputs({"views": AsyncValue(encoded, 0.0, 7)})
    old = AsyncInputs({"predicted": AsyncValue(integ.predicted.astype(np.float32), 0.0, 7),
                       "visibility": AsyncValue(views.visible.astype(np.uint8), 0.0, 7)})
    for cam in range(6):
        state = SimpleNamespace(cam=cam, camera=cams[cam], predictions_stale=0)
        uv_new, vis_new = _prediction(state, new, 2)  # type: ignore[arg-type]
        uv_old, vis_old = _prediction(state, old, 2)  # type: ignore[arg-type]
        assert uv_new is not None and uv_old is not None
        np.testing.assert_allclose(uv_new, uv_old, atol=1e-3)  # the float32 world points
        np.testing.assert_allclose(uv_new, views.uv[cam], atol=1e-9)
        assert vis_new is not None and vis_old is not None
        assert vis_new.tolist() == vis_old.tolist()
    state0 = SimpleNamespace(cam=0, camera=cams[0], predictions_stale=0)
    assert _prediction(state0, AsyncInputs({}), 2) == (None, None)  # type: ignore[arg-type]


def test_a_camera_extrapolates_the_prediction_to_its_own_frame_by_frame_number() -> None:
    """The integration node's prediction names the frame it is for; a camera at a later
    frame (frames the integration node skipped, or the one-frame pipeline lag) moves it by
    the predicted image motion, and drops it when it is too old."""
    from types import SimpleNamespace

    from mocap.geometry import CameraGroup
    from mocap.nodes._camera import _prediction
    from mocap.offline import make_studio
    from mocap.pipeline import MAX_PREDICTION_AGE, Integrator

    studio = make_studio(6, "walk", 0, 12)
    cams = list(studio.cameras)
    group = CameraGroup(cams)
    integ = Integrator(cams, fps=studio.fps, filter=None)
    # A subject moving at a steady 0.9 m/s along x: the filter learns the velocity.
    base = studio.ground_truth(0).points
    def at(f: int) -> np.ndarray:
        return base + np.array([0.03 * f, 0.0, 0.0])
    for frame in range(20):
        integ.integrate(frame, frame / 30.0, group.project(at(frame)))
    views = integ.predicted_views()
    encoded = nodes.encode_views(views, integ.views_frame or 0, integ.predicted_motion())
    value = AsyncInputs({"views": AsyncValue(encoded, 0.0, 7)})
    for cam in range(6):
        state = SimpleNamespace(cam=cam, camera=cams[cam], predictions_stale=0)
        for frame in (20, 21, 23):  # made for 20; used 0, 1 and 3 frames later
            uv, _ = _prediction(state, value, frame)  # type: ignore[arg-type]
            assert uv is not None
            truth = group.project(at(frame))[cam]
            # Within 1 px of where the points are at that frame (perspective: the image
            # motion is linearised over the 0.1 s; measured < 0.2 px); unextrapolated the
            # points move ~3 px a frame.
            np.testing.assert_allclose(uv, truth, atol=1.0)
        uv, vis = _prediction(state, value, 20 + MAX_PREDICTION_AGE + 1)  # type: ignore[arg-type]
        assert uv is None and vis is None and state.predictions_stale == 1
    # The integration node's own prior: after frames skipped (20 and 21 never integrated)
    # frame 22 is predicted by frame number, three frames on from 19, not as "the next".
    np.testing.assert_allclose(integ.predicted, at(20), atol=2e-3)
    np.testing.assert_allclose(integ.predicted_at(22), at(22), atol=2e-3)


class Sent:
    def __init__(self) -> None:
        self.values: dict[str, Any] = {}

    def __call__(self, name: str, value: Any) -> None:
        self.values[name] = value


def outputs(frame: int, arrays: dict[str, np.ndarray], sent: Sent) -> Outputs:
    return Outputs(frame, arrays, sent, threading.Event())


def test_one_frame_through_the_camera_and_integration_tasks_by_hand(tmp_path: Path) -> None:
    cams = [capture_pre({**STUDIO, "_pc": pc}) for pc in (1, 2)]
    integ = integrate_pre({**STUDIO, "out": str(tmp_path / "run"), "_frame_rate": 30.0})
    predicted: AsyncValue | None = None
    visibility: AsyncValue | None = None
    for frame in range(6):
        blobs, images = [], []
        for cam in cams:
            arrays = {"blobs": np.zeros((6, 6), np.float32),
                      "image": np.zeros((240, 320, 2), np.uint8)}
            capture_user({}, outputs(frame, arrays, Sent()),
                         AsyncInputs({"predicted": predicted, "visibility": visibility}), cam)
            blobs.append(arrays["blobs"])
            images.append(arrays["image"])
        meta = FrameMeta(frame, 0.0)
        inputs = Inputs(frame, {"blobs": tuple(blobs), "images": tuple(images)},
                        {"blobs": meta}, False)
        sent = Sent()
        integrate_user(inputs, outputs(frame, {}, sent), AsyncInputs({}), integ)
        assert sent.values["predicted"].shape == (6, 3)
        assert sent.values["visibility"].shape == (2, 6)
        predicted = AsyncValue(sent.values["predicted"], 0.0, 7)
        visibility = AsyncValue(sent.values["visibility"], 0.0, 7)
    assert cams[0].predictions_used == 5  # every frame after the first had a prediction
    reports = [capture_post(c) for c in cams]
    assert reports[0]["frames_tracked"] == 6
    brief = integrate_post(integ)
    assert brief["frames"]["delivered"] == 6
    assert brief["error_median_mm"]["head"] < 15.0
    assert (tmp_path / "run" / "mosaic.mp4").is_file()


def two_camera_cluster(out: Path, frames: int) -> Any:
    text = (CONFIGS / "mocap_2cam.yaml").read_text()
    text = text.replace("motion: turn", "motion: wave")
    text = text.replace("out: runs/mocap_2cam", f"out: {out}")
    # Every frame the cameras capture is processed, in order; 10 fps leaves room on a loaded
    # machine (a source that is still busy at its next FSS does not capture that frame).
    text = text.replace("error_mode: data_missing", "error_mode: complete_queuing")
    return loads_connection(text, file="mocap_2cam.yaml", frames=frames, frame_rate=10.0)


@pytest.mark.slow
@pytest.mark.timeout(90)
async def test_two_camera_cluster_on_a_short_studio_session(tmp_path: Path) -> None:
    from rpv_async.testing import run_cluster

    frames = 30
    conn = two_camera_cluster(tmp_path / "run", frames)
    results = await run_cluster(conn, frames=frames, timeout=80.0)
    assert results[7].summary is not None
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    delivered = report["frames"]["delivered"]
    captured = min(results[pc].summary["processed"] for pc in (1, 2))
    # Every frame both cameras captured reached a pose, with both cameras contributing.
    assert delivered >= captured >= 0.7 * frames, {pc: r.summary for pc, r in results.items()}
    assert report["frames_by_contributing_cameras"] == {"2": delivered}
    err = report["error_3d"]["reconstructed"]
    # Stated tolerances for 30 frames of waving seen by two adjacent cameras (measured
    # head ~4 mm, hands ~10-25 mm; the 2-D tracker's torso and feet are biased, see the
    # issue-10 note), with margin for the timing-dependent age of the async prediction.
    assert err["head"]["median_mm"] < 15.0
    assert err["left_hand"]["median_mm"] < 40.0
    assert err["right_hand"]["median_mm"] < 60.0
    assert err["head"]["n"] >= delivered - 3
    doc = json.loads((tmp_path / "run" / "points3d.json").read_text())
    numbers = [f["frame"] for f in doc["frames"]]
    assert numbers == sorted(numbers) and len(numbers) == delivered


def test_split_capture_and_track2d_and_a_camera_going_dark() -> None:
    from mocap.nodes._camera import track2d_user

    grab = capture_pre({**STUDIO, "_pc": 1, "track": False, "stop_at": 2})
    track = capture_pre({**STUDIO, "_pc": 1})
    for frame in range(3):
        image = np.zeros((240, 320, 2), np.uint8)
        out = outputs(frame, {"image": image}, Sent())
        capture_user({}, out, AsyncInputs({}), grab)
        if frame == 2:
            assert out.skipped  # dark from frame 2: nothing is sent
            break
        assert not out.skipped and image.any()
        blobs = np.zeros((6, 6), np.float32)
        track2d_user(Inputs(frame, {"image": image}, {}, False),
                     outputs(frame, {"blobs": blobs}, Sent()), AsyncInputs({}), track)
        uv, usable, present = nodes.decode_blobs(blobs)
        assert present and usable[1]  # the head is found in every frame
    assert capture_post(grab)["frames_tracked"] == 0
    assert capture_post(track)["frames_tracked"] == 2


def test_a_camera_absent_for_some_frames_is_counted_and_readmitted(tmp_path: Path) -> None:
    cams = [capture_pre({**STUDIO, "_pc": pc}) for pc in (1, 2)]
    integ = integrate_pre({**STUDIO, "out": str(tmp_path / "run"), "_frame_rate": 30.0,
                           "mosaic_every": 2})
    gone = {2, 3}  # camera 2's frames 2 and 3 do not arrive (min_sources lets 1 go on)
    for frame in range(6):
        blobs: list[Any] = []
        images: list[Any] = []
        for k, cam in enumerate(cams):
            arrays = {"blobs": np.zeros((6, 6), np.float32),
                      "image": np.zeros((240, 320, 2), np.uint8)}
            capture_user({}, outputs(frame, arrays, Sent()), AsyncInputs({}), cam)
            lost = k == 1 and frame in gone
            blobs.append(None if lost else arrays["blobs"])
            images.append(None if lost or (k == 0 and frame == 4) else arrays["image"])
        inputs = Inputs(frame, {"blobs": tuple(blobs), "images": tuple(images)},
                        {"blobs": FrameMeta(frame, 0.0)}, False)
        integrate_user(inputs, outputs(frame, {}, Sent()), AsyncInputs({}), integ)
    brief = integrate_post(integ)
    # One camera alone triangulates nothing: those two frames have predicted points only.
    assert brief["frames_by_contributing_cameras"] == {"0": 2, "2": 4}
    assert brief["cpu"]["frames"] == 6
    stages = set(brief["cpu"]["stage_cpu_ms_per_frame"])
    assert {s for s in stages if "/" not in s} == {"integrate", "record"}
    # The integrator's own breakdown (issue 15's per-stage CPU budget).
    assert {s for s in stages if "/" in s} == {
        "integrate/fuse", "integrate/foot_model", "integrate/filter_ik",
        "integrate/predict_views"}
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    assert list(report["camera_absences"].values()) == [[[2, 3]]]  # back from frame 4
    assert report["images_missing_with_blobs"] == 1  # camera 1's image of frame 4
    assert report["mosaic"]["frames"] == 3  # frames 0, 2, 4 (deferred, written at the end)
    assert (tmp_path / "run" / "mosaic.mp4").stat().st_size > 0
    assert "absent from" in (tmp_path / "run" / "report.md").read_text()


def test_stage_clock_profile_and_low_priority_set_up(tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    import os
    import pstats

    from mocap.nodes._stats import StageClock, at_low_priority

    clock = StageClock(pc=4, profile_dir=tmp_path / "prof")
    for _ in range(3):
        clock.frame()
        with clock.stage("work"):
            sum(range(20000))
    summary = clock.summary()
    assert summary["frames"] == 3 and summary["stage_cpu_ms_per_frame"]["work"] > 0
    assert summary["process_cpu_ms_per_frame"] >= summary["stage_cpu_ms_per_frame"]["work"]
    assert pstats.Stats(str(tmp_path / "prof" / "pc4_task.prof")).total_calls > 0

    # The set-up runs on a thread of its own, lowered; the caller's priority is unchanged.
    before = os.getpriority(os.PRIO_PROCESS, 0)
    assert at_low_priority(lambda: os.getpriority(os.PRIO_PROCESS, 0)) >= before
    assert os.getpriority(os.PRIO_PROCESS, 0) == before
    with pytest.raises(ValueError, match="boom"):
        at_low_priority(lambda: (_ for _ in ()).throw(ValueError("boom")))


def test_a_frame_that_starts_late_sheds_the_foot_model() -> None:
    """A frame that starts more than foot_model_shed (0.25 frame times, 8.3 ms) after its
    best-case start (the earliest any frame started, relative to its frame number, on the
    node's own clock: a node that fell behind) is fused without the foot model and
    counted; 5 ms late keeps it. The node's clock is the test's, so no timing margin."""
    cam = capture_pre({**STUDIO, "_pc": 1})
    integ = integrate_pre({**STUDIO, "_frame_rate": 30.0})
    assert integ.integrator.foot_model
    clock = [0.0]
    integ.now = lambda: clock[0]
    # Started 0.5 s after frame 0's schedule, then: frame 2 20 ms late (shed), frame 3 5 ms
    # (kept), frame 4 2 ms early (kept: the new best case), frame 5 7 ms late, which is
    # 9 ms after frame 4's best case (shed).
    for frame, late_s in ((0, 0.0), (1, 0.0), (2, 0.020), (3, 0.005), (4, -0.002), (5, 0.007)):
        clock[0] = 0.5 + frame / 30.0 + late_s
        arrays = {"blobs": np.zeros((6, 6), np.float32),
                  "image": np.zeros((240, 320, 2), np.uint8)}
        capture_user({}, outputs(frame, arrays, Sent()), AsyncInputs({}), cam)
        inputs = Inputs(frame, {"blobs": (arrays["blobs"],), "images": (arrays["image"],)},
                        {"blobs": FrameMeta(frame, 123.0)}, False)  # a foreign host's clock
        integrate_user(inputs, outputs(frame, {}, Sent()), AsyncInputs({}), integ)
    assert integ.feet_shed == 2
    assert integrate_post(integ)["foot_model_shed_frames"] == 2
