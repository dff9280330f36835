"""The silhouette foot model (mocap.fusion.foot_offsets, foot_pan) and the doubtful-view
fallback of fuse_points, against the studio's ground truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mocap.fusion import Method, foot_offsets, foot_pan, fuse_points
from mocap.geometry import Camera, CameraGroup
from mocap.offline import make_studio
from mocap.pipeline import Integrator
from mocap.track2d import feet_with_doubt


@pytest.fixture(scope="module")
def studio():  # type: ignore[no-untyped-def]
    return make_studio(6, "wave", 0, 30)


def test_the_synthetic_foot_points_match_the_tracker_rule_on_the_studio_silhouette(
    studio,  # type: ignore[no-untyped-def]
) -> None:
    """With the true figure, the synthetic foot point of every camera is where the
    tracker's foot rule puts the foot on the studio's own (noise-free) silhouette: within
    1 px in every view (0.5 px in most), while those points themselves lie up to ~3 px off
    the projected foot points -- the bias the model removes."""
    group = CameraGroup(list(studio.cameras))
    gaps, biases = [], []
    for frame in (0, 20):
        truth = studio.ground_truth(frame)
        offsets = foot_offsets(group, studio.model, studio.joints(frame), truth.uv[:, 4:6])
        for cam in range(len(group)):
            ids = studio.part_ids(cam, frame)
            person = ((ids > 0) & (ids < 200)).astype(np.uint8) * 255
            rows = np.flatnonzero(person.any(axis=1))
            height = float(rows[-1] - rows[0] + 1)
            tracked, _, _, _ = feet_with_doubt(person, truth.uv[cam, 4:6], height)
            synthetic = truth.uv[cam, 4:6] + offsets[cam]
            gaps.append(np.linalg.norm(tracked - synthetic, axis=1))
            biases.append(np.linalg.norm(tracked - truth.uv[cam, 4:6], axis=1))
    gap = np.concatenate(gaps)
    bias = np.concatenate(biases)
    assert np.isfinite(gap).all()
    assert gap.max() < 1.0 and np.median(gap) < 0.5
    assert np.median(bias) > 1.0 and bias.max() > 2.0


def test_foot_offsets_are_nan_where_the_figure_or_the_camera_is_unusable(
    studio,  # type: ignore[no-untyped-def]
) -> None:
    joints = studio.joints(0).positions
    nan = foot_offsets(list(studio.cameras), studio.model, np.full_like(joints, np.nan))
    assert nan.shape == (6, 2, 2) and np.isnan(nan).all()
    some = foot_offsets(list(studio.cameras), studio.model, joints,
                        wanted=np.array([True, False, True, False, False, False]))
    assert np.isfinite(some[[0, 2]]).all() and np.isnan(some[[1, 3, 4, 5]]).all()


def test_foot_pan_moves_towards_the_feet_facing_within_the_gate() -> None:
    # Feet side by side for a subject facing +Y (pan 90 deg): left foot at -X.
    left, right = np.array([-0.1, 0.0, 0.05]), np.array([0.1, 0.0, 0.05])
    facing = math.pi / 2
    assert foot_pan(left, right, facing) == pytest.approx(facing)
    # The body pan 20 degrees off: moved 30 % of the way back.
    off = facing + math.radians(20)
    assert foot_pan(left, right, off) == pytest.approx(off - 0.3 * math.radians(20))
    # Beyond the gate (e.g. crossed arms turned the body pan round), or feet together, or a
    # foot not measured: the body pan as given.
    assert foot_pan(left, right, facing + math.pi) == pytest.approx(facing + math.pi)
    assert foot_pan(left, left + (0.05, 0.0, 0.0), off) == pytest.approx(off)
    assert foot_pan(left, np.full(3, np.nan), off) == pytest.approx(off)


def ring(n: int = 6) -> list[Camera]:
    cams = []
    for k in range(n):
        a = 2 * math.pi * k / n
        pos = (3.0 * math.cos(a), 3.0 * math.sin(a), 1.2)
        cams.append(Camera.look_at(f"cam{k + 1}", (320, 240), 300.0, pos, (0.0, 0.0, 1.0)))
    return cams


def test_doubtful_views_measure_a_point_that_the_good_views_cannot() -> None:
    rng = np.random.default_rng(3)
    cams = ring()
    X = rng.uniform((-0.3, -0.3, 0.05), (0.3, 0.3, 1.7), size=(6, 3))
    uv = CameraGroup(cams).project(X) + rng.normal(0.0, 0.3, (6, 6, 2))
    seen = np.ones((6, 6), bool)
    seen[1:, 4] = False  # point 4: one good view only
    doubtful = np.zeros((6, 6), bool)
    doubtful[[2, 3, 4], 4] = True
    uv[4, 4] += (40.0, 0.0)  # a doubtful view that is wrong: left out as the worst view
    doubtful[4, 4] = True
    predicted = X + 0.2
    plain = fuse_points(cams, uv, seen, predicted=predicted, fix_labels=False)
    assert plain.method[4] == Method.PREDICTED
    fused = fuse_points(cams, uv, seen, predicted=predicted, fix_labels=False,
                        doubtful=doubtful)
    assert fused.method[4] == Method.NVIEW
    assert fused.used[:, 4].tolist() == [True, False, True, True, False, False]
    assert np.linalg.norm(fused.points[4] - X[4]) < 0.01  # metres, 0.3 px noise
    # Points the good views reconstruct are not touched by the doubtful ones.
    np.testing.assert_allclose(fused.points[[0, 1, 2, 3, 5]], plain.points[[0, 1, 2, 3, 5]])


def test_the_integrator_removes_the_silhouette_bias_of_the_feet(
    studio,  # type: ignore[no-untyped-def]
) -> None:
    """Cameras that report each foot where the tracker's rule would put it on the true
    figure (the projected foot point plus the synthetic offset given the predictions the
    trackers had) and every other point exactly. Without the foot model the feet are off by
    the bias (~17 mm median); with it a third of that or more goes. Not all: the figure
    the offsets come from stands where the raw feet put it, ~15 mm off, and with the feet
    sharing a blob in some views the offsets are not quite translation-invariant."""
    cams = list(studio.cameras)
    group = CameraGroup(cams)

    def run(foot_model: bool) -> float:
        integ = Integrator(cams, fps=studio.fps, model=studio.model, foot_model=foot_model,
                           body_occlusion=False)
        errors = []
        for frame in range(12):
            views = integ.predicted_views()
            truth = studio.ground_truth(frame)
            uv = truth.uv.copy()
            # The trackers' feet predictions are the integrator's (none on the first frame).
            uv[:, 4:6] += foot_offsets(group, studio.model, studio.joints(frame),
                                       views.uv[:, 4:6])
            result = integ.integrate(frame, frame / studio.fps, uv)
            if frame >= 4:
                errors.append(np.linalg.norm(result.points[4:6] - truth.points[4:6], axis=1))
        return float(np.median(errors))

    with_model, without = run(True), run(False)
    print(f"feet median error: {with_model * 1e3:.1f} mm with the foot model, "
          f"{without * 1e3:.1f} mm without")
    assert without > 0.014
    assert with_model < 0.8 * without


def test_a_frame_without_the_foot_model_is_the_plain_integration(
    studio,  # type: ignore[no-untyped-def]
) -> None:
    """``integrate(foot_model=False)`` (the live node shedding it for a late frame) fuses
    the frame exactly as an integrator without the foot model would; the next frame uses
    it again (its feet differ from the plain integrator's)."""
    cams = list(studio.cameras)
    shed = Integrator(cams, fps=studio.fps, model=studio.model)
    plain = Integrator(cams, fps=studio.fps, model=studio.model, foot_model=False)
    results = []
    for frame in range(4):
        for integ in (shed, plain):
            integ.predicted_views()
        truth = studio.ground_truth(frame)
        uv = truth.uv + 0.7  # a constant 0.7 px bias: the foot model has work to do
        results.append((shed.integrate(frame, frame / studio.fps, uv, foot_model=frame < 3),
                        plain.integrate(frame, frame / studio.fps, uv)))
    # Frames 1 and 2 ran the foot model (frame 0 has no feet predictions yet): feet differ.
    assert np.abs(results[2][0].points[4:6] - results[2][1].points[4:6]).max() > 1e-6
    # Frame 3 shed it: the same fusion as without (the filters differ by the earlier feet).
    a, b = results[3]
    np.testing.assert_array_equal(a.method, b.method)
    np.testing.assert_array_equal(a.uv_used[:, 4:6], b.uv_used[:, 4:6])
