"""The integration node's per-frame step on synthetic observations (no images)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mocap.fusion import Method
from mocap.geometry import Camera, CameraGroup
from mocap.pipeline import Integrator


class PassThrough:
    """A filter double: the estimate is the measurement, the prediction the last estimate."""

    def __init__(self) -> None:
        self.last = np.full((6, 3), np.nan)

    def step(self, measured: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.last = np.where(np.isfinite(measured), measured, self.last)
        return self.last.copy(), self.last.copy()


def ring(n: int = 6) -> list[Camera]:
    cams = []
    for k in range(n):
        a = 2 * math.pi * k / n
        pos = (3.0 * math.cos(a), 3.0 * math.sin(a), 1.2)
        cams.append(Camera.look_at(f"cam{k + 1}", (320, 240), 300.0, pos, (0.0, 0.0, 1.0)))
    return cams


def standing(facing_rad: float) -> np.ndarray:
    """Six points of a person at the origin facing ``facing_rad``; world metres."""
    f = np.array([math.cos(facing_rad), math.sin(facing_rad), 0.0])
    left = np.array([-f[1], f[0], 0.0])
    return np.array([
        (0.0, 0.0, 1.05),
        (0.0, 0.0, 1.6),
        *(0.3 * left + 0.15 * f + (0, 0, 1.0),),
        *(-0.3 * left + 0.15 * f + (0, 0, 1.0),),
        *(0.12 * left + 0.05 * f + (0, 0, 0.06),),
        *(-0.12 * left + 0.05 * f + (0, 0, 0.06),),
    ])


def test_a_turning_subject_is_reconstructed_and_the_pair_follows_the_front() -> None:
    rng = np.random.default_rng(7)
    cams = ring()
    group = CameraGroup(cams)
    integ = Integrator(cams, fps=30.0, filter=PassThrough())
    errors = []
    pairs = set()
    for frame in range(72):
        facing = 2 * math.pi * frame / 72
        X = standing(facing)
        uv = group.project(X) + rng.normal(0.0, 0.5, (6, 6, 2))
        if frame >= 1:
            # The prediction (last frame's points) must be close to this frame's truth.
            assert np.linalg.norm(integ.predicted - X, axis=1).max() < 0.1
        res = integ.integrate(frame, frame / 30.0, uv)
        assert (res.method == Method.NVIEW).all() and res.contributing == 6
        errors.append(np.linalg.norm(res.points - X, axis=1))
        if frame >= 1:
            # The pair is chosen from the predicted feet: both cameras in front of the subject.
            for c in res.pair:
                to_cam = cams[c].center[:2] / np.linalg.norm(cams[c].center[:2])
                assert to_cam @ (math.cos(facing), math.sin(facing)) > 0.3
        pairs.add(tuple(sorted(res.pair)))
    assert np.median(errors) < 0.005
    assert len(pairs) == 6  # a full turn visits every adjacent pair


def test_missing_cameras_and_occluded_points_degrade_gracefully() -> None:
    rng = np.random.default_rng(8)
    cams = ring()
    group = CameraGroup(cams)
    integ = Integrator(cams, filter=PassThrough())
    X = standing(0.0)
    integ.integrate(0, 0.0, group.project(X))
    uv = group.project(X) + rng.normal(0.0, 0.3, (6, 6, 2))
    present = np.array([True, False, True, False, False, False])
    uv[~present] = np.nan
    seen = np.ones((6, 6), dtype=bool)
    seen[2, 3] = False  # right hand occluded in camera 3: only camera 1 sees it
    res = integ.integrate(1, 1 / 30, uv, seen, present)
    assert res.n_cameras == 2 and res.contributing == 2
    assert res.method[3] == Method.PREDICTED
    assert (res.method[[0, 1, 2, 4, 5]] == Method.NVIEW).all()
    np.testing.assert_allclose(res.points, X, atol=0.02)
    assert np.isnan(res.uv_used[1]).all() and np.isnan(res.uv_used[2, 3]).all()
    # Nothing at all arrives: every point is predicted, poses keep coming.
    res = integ.integrate(2, 2 / 30, np.full((6, 6, 2), np.nan))
    assert (res.method == Method.PREDICTED).all() and res.contributing == 0
    assert np.isfinite(res.smoothed).all()


def test_predicted_views_are_the_reprojected_prediction() -> None:
    cams = ring()
    group = CameraGroup(cams)
    integ = Integrator(cams, filter=PassThrough())
    assert not integ.predicted_views().visible.any()  # nothing predicted yet
    X = standing(0.0)
    X[3] = (0.3, 0.0, 1.05)  # right hand straight in front of the torso
    integ.integrate(0, 0.0, group.project(X))
    views = integ.predicted_views()
    np.testing.assert_allclose(views.uv, group.project(X), atol=1e-6)
    assert views.visible[:, 0].all()  # the torso is seen from everywhere
    assert views.visible[0, 3]  # camera 1, in front, sees the hand
    assert not views.visible[3, 3]  # camera 4, behind, has the torso in the way


def test_wrong_shapes_are_refused() -> None:
    integ = Integrator(ring(3), filter=PassThrough())
    with pytest.raises(ValueError, match="uv"):
        integ.integrate(0, 0.0, np.zeros((2, 6, 2)))
    with pytest.raises(ValueError, match="at least 2"):
        Integrator(ring(1), filter=PassThrough())


def test_the_reported_torso_keeps_the_models_distance_from_the_head() -> None:
    from mocap.body import BodyModel

    model = BodyModel.from_height(1.7)
    d = model.torso_upper + 0.5 * model.head_length  # 0.3995 m
    cams = ring()
    group = CameraGroup(cams)
    X = standing(0.0)  # facing +X
    # The truth as the body model has it (see rigid_torso): the torso centroid 30 mm behind
    # the line from the head centre to the feet's midpoint, at distance d from the head.
    line = 0.5 * (X[4] + X[5]) - X[1]
    line /= np.linalg.norm(line)
    forward = np.array([line[2], 0.0, -line[0]])
    forward *= np.sign(forward[0]) / np.linalg.norm(forward)
    X[0] = X[1] + math.sqrt(d * d - 0.03**2) * line - 0.03 * forward
    lifted = X.copy()
    # The 2-D torso region sits high in every view: 25 mm up the axis, toward the head.
    lifted[0] += 0.025 * (X[1] - X[0]) / d
    uv = group.project(lifted)
    on = Integrator(cams, fps=30.0, model=model, filter=PassThrough())
    off = Integrator(cams, fps=30.0, model=model, filter=PassThrough(), torso_from_head=False)
    r_on = on.integrate(0, 0.0, uv)
    r_off = off.integrate(0, 0.0, uv)
    assert (r_on.method == Method.NVIEW).all()
    np.testing.assert_allclose(r_on.points[0], X[0], atol=1e-4)
    np.testing.assert_allclose(r_off.points[0], lifted[0], atol=1e-4)
    np.testing.assert_allclose(r_on.points[1:], X[1:], atol=1e-4)
    # Output only: the filter got the triangulated torso (see Integrator).
    np.testing.assert_allclose(r_on.smoothed[0], lifted[0], atol=1e-4)


def test_the_prediction_of_a_lost_point_stays_near_its_last_measurement() -> None:
    class Runaway(PassThrough):
        """Coasts an unmeasured point 0.1 m a frame along +X (a constant velocity)."""

        def __init__(self) -> None:
            super().__init__()
            self.coast = np.zeros(6)

        def step(self, measured: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            est, _ = super().step(measured)
            lost = ~np.isfinite(measured).all(axis=1)
            self.coast = np.where(lost, self.coast + 0.1, 0.0)
            return est, est + self.coast[:, None] * (1.0, 0.0, 0.0)

    cams = ring()
    group = CameraGroup(cams)
    X = standing(0.0)
    integ = Integrator(cams, fps=30.0, filter=Runaway())
    integ.integrate(0, 0.0, group.project(X))
    uv = group.project(X)
    uv[:, 4] = np.nan  # the left foot is lost from now on
    for frame in range(1, 6):
        integ.integrate(frame, frame / 30.0, uv)
    pred = integ.predicted
    assert np.linalg.norm(pred[4] - X[4]) <= 0.15 + 1e-9  # clamped (unclamped: 0.6 m)
    np.testing.assert_allclose(pred[5], X[5], atol=1e-6)  # the measured foot is untouched
    # Without the limit the filter's coasting would stand (0.5 m after 5 frames).
    free = Integrator(cams, fps=30.0, filter=Runaway(), max_drift=None)
    free.integrate(0, 0.0, group.project(X))
    for frame in range(1, 6):
        free.integrate(frame, frame / 30.0, uv)
    assert np.linalg.norm(free.predicted[4] - X[4]) > 0.45
