"""The in-process pipeline: trackers -> fusion -> filter -> IK, on the synthetic studio."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mocap.fusion import Method
from mocap.offline import make_studio, run_offline, studio_pipeline
from mocap.pipeline import Pipeline
from mocap.track2d import Observation2D


class TruthTracker:
    """A tracker double: the studio's true 2-D points plus seeded noise, visible as in the
    ground truth. Records what the pipeline predicted for it."""

    def __init__(self, studio, cam: int, noise_px: float, seed: int) -> None:
        self.studio, self.cam, self.noise = studio, cam, noise_px
        self.rng = np.random.default_rng(seed)
        self.frame = 0
        self.predictions: list[tuple[np.ndarray, np.ndarray]] = []

    def update(self, frame, predicted_2d=None, predicted_visible=None) -> Observation2D:
        self.predictions.append((np.array(predicted_2d), np.array(predicted_visible)))
        gt = self.studio.ground_truth(self.frame)
        self.frame += 1
        uv = gt.uv[self.cam] + self.rng.normal(0.0, self.noise, (6, 2))
        vis = gt.visible[self.cam].copy()
        return Observation2D(
            positions=np.where(vis[:, None], uv, np.nan), covariances=np.full((6, 2, 2), np.nan),
            areas=np.zeros(6), confidence=vis.astype(float), visible=vis,
            occluded=np.zeros(6, bool),
        )


def test_pipeline_logic_on_true_2d_points_six_cameras() -> None:
    studio = make_studio(6, "turn", seed=1, frames=60)
    trackers = [TruthTracker(studio, c, 0.5, seed=c) for c in range(6)]
    pipe = Pipeline(list(studio.cameras), trackers, fps=30.0, model=studio.model)
    errors, smooth = [], []
    for f in range(60):
        res = pipe.step(f, f / 30.0, [np.zeros((240, 320, 2), np.uint8)] * 6)
        truth = studio.ground_truth(f).points
        ok = res.method >= Method.PAIR
        errors.append(np.where(ok, np.linalg.norm(res.points - truth, axis=1), np.nan))
        smooth.append(np.linalg.norm(res.smoothed - truth, axis=1))
        assert res.joints is not None and np.isfinite(res.joints.positions).all()
    errors_mm, smooth_mm = np.array(errors) * 1e3, np.array(smooth) * 1e3
    # 0.5 px noise, ~5 mm per view at 3 m and f = 300 px, through the 4-6 cameras that see
    # each point: ~5 mm measured; the Kalman estimate of a moving body lags a little, so it
    # gets a looser bound.
    assert np.nanmedian(errors_mm) < 8.0
    assert np.isfinite(errors_mm).mean() > 0.97
    assert np.median(smooth_mm[5:]) < 15.0
    # From frame 1 on, every tracker was given predicted positions near the truth.
    pred, vis = trackers[0].predictions[10]
    truth_uv = studio.ground_truth(10).uv[0]
    assert np.nanmax(np.linalg.norm(pred - truth_uv, axis=1)) < 5.0
    assert vis.dtype == bool and vis.shape == (6,)
    # Frame 0 has no prediction: the trackers are told nothing is occluded.
    assert trackers[0].predictions[0][1].all() and np.isnan(trackers[0].predictions[0][0]).all()


def test_a_camera_that_sends_nothing_is_skipped_and_readmitted() -> None:
    studio = make_studio(6, "wave", seed=2, frames=20)
    trackers = [TruthTracker(studio, c, 0.3, seed=c) for c in range(6)]
    pipe = Pipeline(list(studio.cameras), trackers, fps=30.0)
    image = np.zeros((240, 320, 2), np.uint8)
    counts = []
    for f in range(20):
        gone = 5 <= f < 10
        if gone:
            trackers[2].frame += 1  # its camera still moves on in time
        res = pipe.step(f, f / 30, [None if (gone and c == 2) else image for c in range(6)])
        counts.append(res.n_cameras)
        assert np.isfinite(res.points).all()
    assert counts == [6] * 5 + [5] * 5 + [6] * 10


@pytest.mark.slow
def test_two_camera_studio_session_end_to_end(tmp_path: Path) -> None:
    # The real trackers on rendered images: 2 adjacent cameras, 45 frames of waving.
    studio = make_studio(2, "wave", seed=0, frames=45)
    pipe = studio_pipeline(studio)
    run = run_offline(
        pipe, range(45), lambda c, f: studio.render(c, f).yuyv, fps=30.0, folder=tmp_path / "run",
        ground_truth=lambda f: studio.ground_truth(f).points, mosaic_every=3,
    )
    err = run.summary["error_3d"]["reconstructed"]
    # Stated tolerances (mm) for this short session, set from the measured figures with
    # margin; they bound the whole chain (2-D tracking dominates), see docs in the report.
    assert err["head"]["median_mm"] < 15.0
    assert err["left_hand"]["median_mm"] < 40.0 and err["right_hand"]["median_mm"] < 60.0
    assert err["head"]["n"] >= 40 and err["left_hand"]["n"] >= 40
    doc = json.loads((tmp_path / "run" / "points3d.json").read_text())
    assert len(doc["frames"]) == 45
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    assert report["frames"]["delivered"] == 45
    assert report["frames_by_contributing_cameras"] == {"2": 45}


@pytest.mark.slow
def test_a_session_folder_replays_like_the_studio(tmp_path: Path) -> None:
    from mocap.cli import main
    from mocap.studio import write_session

    studio = make_studio(2, "wave", seed=0, frames=20)
    write_session(studio, tmp_path / "session")
    assert main(["run", "--session", str(tmp_path / "session"), "-o", str(tmp_path / "run"),
                 "--no-mosaic"]) == 0
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    assert report["frames"]["delivered"] == 20
    # Lossless videos and the synthesising studio's room and skin model: the same figures
    # as the live studio, within the tolerances of the end-to-end test above.
    err = report["error_3d"]["reconstructed"]
    assert err["head"]["median_mm"] < 15.0 and err["left_hand"]["median_mm"] < 40.0
    assert report["input"].startswith("session ")
    assert not (tmp_path / "run" / "mosaic.mp4").exists()


def test_mocap_run_refuses_bad_arguments(tmp_path: Path) -> None:
    from mocap.cli import main

    assert main(["run", "--session", str(tmp_path / "missing")]) == 2
    assert main(["run", "--cameras", "1"]) == 2


def test_two_camera_studio_is_the_adjacent_frontal_pair_everywhere() -> None:
    import math

    from mocap.offline import make_studio
    from mocap.studio import Studio, frontal_pair

    for motion in ("turn", "wave", "walk"):
        a = make_studio(2, motion, 0, 30)
        b = Studio(cameras=2, motion=motion, seed=0, frames=30)  # what `mocap synth` builds
        assert [c.name for c in a.cameras] == [c.name for c in b.cameras]
        c0, c1 = (np.asarray(c.center, dtype=float)[:2] for c in a.cameras)
        angle = math.degrees(math.acos(c0 @ c1 / (np.linalg.norm(c0) * np.linalg.norm(c1))))
        assert abs(angle - 60.0) < 1e-6  # adjacent cameras of the six-rig, not opposite
        # The pair's bisector is within 30 degrees of the subject's facing at frame 0.
        pan = a.pose(0).pan
        mid = (c0 + c1) / 2
        off = math.degrees(abs(math.remainder(math.atan2(mid[1], mid[0]) - pan, 2 * math.pi)))
        assert off <= 30.0 + 1e-6
    assert [c.name for c in frontal_pair(math.radians(-90))] == ["cam05", "cam06"]
