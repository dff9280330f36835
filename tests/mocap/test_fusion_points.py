"""3-D points from every camera that sees them, with pair and prediction fallbacks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mocap.fusion import Method, fuse_points
from mocap.geometry import Camera, CameraGroup
from mocap.geometry.triangulation import triangulate_pair


def ring(n: int = 6) -> list[Camera]:
    cams = []
    for k in range(n):
        a = 2 * math.pi * k / n
        pos = (3.0 * math.cos(a), 3.0 * math.sin(a), 1.2)
        cams.append(Camera.look_at(f"cam{k + 1}", (320, 240), 300.0, pos, (0.0, 0.0, 1.0)))
    return cams


def body_points(rng: np.random.Generator) -> np.ndarray:
    """Six points inside a standing person's volume (metres). Random, so not body-shaped:
    the tests below switch the left/right label check off (see test_fusion_labels.py)."""
    return rng.uniform((-0.4, -0.4, 0.05), (0.4, 0.4, 1.7), size=(6, 3))


def observe(cams: list[Camera], X: np.ndarray, rng: np.random.Generator, noise_px: float):
    uv = CameraGroup(cams).project(X)
    return uv + rng.normal(0.0, noise_px, uv.shape)


def test_every_camera_is_used_and_the_points_are_accurate() -> None:
    rng = np.random.default_rng(1)
    cams = ring()
    errors = []
    for _ in range(20):
        X = body_points(rng)
        fused = fuse_points(cams, observe(cams, X, rng, 0.5), fix_labels=False)
        assert (fused.method == Method.NVIEW).all()
        assert (fused.n_views == 6).all() and fused.used.all()
        assert (fused.error_px < 4.0).all()
        errors.append(np.linalg.norm(fused.points - X, axis=1))
    # 0.5 px noise, 6 views ~3 m away, f = 300 px: ~5 mm per view, better with six.
    assert np.median(errors) < 0.004
    assert np.max(errors) < 0.015


def test_a_mislabelled_view_is_dropped() -> None:
    rng = np.random.default_rng(2)
    cams = ring()
    X = body_points(rng)
    uv = observe(cams, X, rng, 0.3)
    uv[2, 3] += (25.0, -10.0)  # camera 3 tracked the wrong blob for point 3
    fused = fuse_points(cams, uv, fix_labels=False)
    assert fused.method[3] == Method.NVIEW
    assert not fused.used[2, 3] and fused.n_views[3] == 5
    assert np.linalg.norm(fused.points[3] - X[3]) < 0.01


def test_unusable_views_and_missing_cameras_are_skipped() -> None:
    rng = np.random.default_rng(3)
    cams = ring()
    X = body_points(rng)
    uv = observe(cams, X, rng, 0.3)
    seen = np.ones((6, 6), dtype=bool)
    seen[0, :] = False  # camera 1 did not arrive
    seen[1:4, 2] = False  # point 2 occluded in cameras 2-4
    uv[0] = np.nan
    fused = fuse_points(cams, uv, seen, fix_labels=False)
    assert not fused.used[0].any()
    assert fused.n_views.tolist() == [5, 5, 2, 5, 5, 5]
    assert fused.used[4:, 2].all()
    np.testing.assert_allclose(fused.points, X, atol=0.02)


def test_pair_mode_is_eq5_on_the_selected_pair() -> None:
    rng = np.random.default_rng(4)
    cams = ring()
    X = body_points(rng)
    uv = observe(cams, X, rng, 0.3)
    fused = fuse_points(cams, uv, pair=(2, 3), mode="pair", fix_labels=False)
    assert (fused.method == Method.PAIR).all()
    assert fused.used[[2, 3]].all() and not fused.used[[0, 1, 4, 5]].any()
    expected = triangulate_pair(cams[2], cams[3], uv[2], uv[3])
    np.testing.assert_allclose(fused.points, expected.points, atol=1e-12)
    np.testing.assert_allclose(fused.ray_gap, expected.distance, atol=1e-12)


def test_falls_back_to_the_pair_then_to_the_prediction() -> None:
    rng = np.random.default_rng(5)
    cams = ring()
    X = body_points(rng)
    uv = observe(cams, X, rng, 0.5)
    seen = np.zeros((6, 6), dtype=bool)
    seen[:, 0] = True  # point 0: all cameras, but the N-view test below is impossibly strict
    seen[[1, 2], 1] = True  # point 1: the pair only
    seen[4, 2] = True  # point 2: one camera -> prediction
    predicted = X + 0.01
    fused = fuse_points(
        cams, uv, seen, pair=(1, 2), predicted=predicted, max_reprojection_px=1e-3,
        fix_labels=False,
    )
    assert fused.method.tolist() == [
        Method.PAIR, Method.PAIR, Method.PREDICTED, Method.PREDICTED,
        Method.PREDICTED, Method.PREDICTED,
    ]
    np.testing.assert_allclose(fused.points[2:], predicted[2:])
    assert np.linalg.norm(fused.points[:2] - X[:2], axis=1).max() < 0.03
    assert fused.ray_gap[0] < 0.05 and np.isnan(fused.ray_gap[2])
    # A ray gap over the limit is refused too; with no prediction the point is unknown.
    strict = fuse_points(cams, uv, seen, pair=(1, 2), max_reprojection_px=1e-3, max_ray_gap=0.0,
                         fix_labels=False)
    assert (strict.method == Method.NONE).all() and np.isnan(strict.points).all()


def test_bad_arguments_are_refused() -> None:
    cams = ring(3)
    with pytest.raises(ValueError, match="uv"):
        fuse_points(cams, np.zeros((2, 6, 2)))
    with pytest.raises(ValueError, match="pair"):
        fuse_points(cams, np.zeros((3, 6, 2)), pair=(1, 1))
    with pytest.raises(ValueError, match="predicted"):
        fuse_points(cams, np.zeros((3, 6, 2)), predicted=np.zeros((5, 3)))
