"""Camera model against OpenCV and against images resized/rotated by OpenCV."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from mocap.geometry import Camera, CameraGroup

DIST = (-0.21, 0.06, 0.0012, -0.0017, 0.011)


def _camera(dist: tuple[float, ...] = DIST) -> Camera:
    return Camera.look_at("a", (640, 480), 520.0, (3.0, -2.0, 1.6), (0.1, 0.2, 1.0), dist=dist)


def _points(n: int = 50, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(-0.8, 0.8, (n, 3)) + [0.0, 0.0, 1.0]


def test_project_agrees_with_opencv() -> None:
    cam = _camera()
    X = _points()
    ref = cv2.projectPoints(X, cam.rvec, cam.t, cam.K, cam.dist)[0].reshape(-1, 2)
    np.testing.assert_allclose(cam.project(X), ref, atol=1e-9)


def test_look_at_geometry() -> None:
    cam = Camera.look_at("c", (640, 480), 500.0, (0.0, -4.0, 1.0), (0.0, 0.0, 1.0))
    np.testing.assert_allclose(cam.center, [0.0, -4.0, 1.0], atol=1e-12)
    # The target projects to the principal point; a point above it is higher in the image
    # (smaller v); a point at +x world is on the right for a camera looking along +y.
    uv = cam.project([[0.0, 0.0, 1.0], [0.0, 0.0, 1.5], [0.5, 0.0, 1.0]])
    np.testing.assert_allclose(uv[0], [319.5, 239.5], atol=1e-9)
    assert uv[1, 1] < 239.5 - 50 and abs(uv[1, 0] - 319.5) < 1e-9
    assert uv[2, 0] > 319.5 + 50
    with pytest.raises(ValueError, match="parallel"):
        Camera.look_at("d", (640, 480), 500.0, (0, 0, 3), (0, 0, 0))


def test_behind_and_nan_project_to_nan() -> None:
    cam = Camera.look_at("c", (640, 480), 500.0, (0.0, -4.0, 1.0), (0.0, 0.0, 1.0))
    X = np.array([[0.0, -6.0, 1.0], [np.nan, 0.0, 0.0], [0.0, 0.0, 1.0]])
    uv = cam.project(X)
    assert np.isnan(uv[:2]).all() and np.isfinite(uv[2]).all()
    np.testing.assert_array_equal(cam.in_front(X), [False, False, True])
    np.testing.assert_allclose(cam.depth(X[2:]), [4.0])


def test_undistort_inverts_project_and_matches_opencv() -> None:
    cam = _camera()
    X = _points()
    uv = cam.project(X)
    xy = cam.undistort_points(uv)
    xc = cam.to_camera(X)
    np.testing.assert_allclose(xy, xc[:, :2] / xc[:, 2:], atol=1e-10)
    ref = cv2.undistortPoints(
        uv.reshape(-1, 1, 2), cam.K, cam.dist, None, None, None,
        (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-15),
    ).reshape(-1, 2)
    np.testing.assert_allclose(xy, ref, atol=1e-9)
    ideal = cam.undistort_points(uv, pixels=True)
    pinhole = _camera(dist=(0, 0, 0, 0, 0)).project(X)
    np.testing.assert_allclose(ideal, pinhole, atol=1e-7)


def test_rays_pass_through_points() -> None:
    cam = _camera()
    X = _points()
    origins, dirs = cam.rays(cam.project(X))
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(origins, np.broadcast_to(cam.center, X.shape), atol=1e-12)
    v = X - origins
    along = np.sum(v * dirs, axis=1)
    assert (along > 0).all()  # directions point out of the camera, towards the scene
    np.testing.assert_allclose(v - along[:, None] * dirs, 0.0, atol=1e-9)


def test_group_matches_cameras() -> None:
    cams = [_camera().with_name("a"),
            Camera.look_at("b", (320, 240), 300.0, (-3.0, -1.0, 2.0), (0, 0, 1), dist=DIST)]
    group = CameraGroup(cams)
    X = _points(7)
    uv = group.project(X)
    assert uv.shape == (2, 7, 2)
    for i, cam in enumerate(cams):
        np.testing.assert_allclose(uv[i], cam.project(X), atol=1e-12)
        np.testing.assert_allclose(group.undistort_points(uv)[i], cam.undistort_points(uv[i]),
                                   atol=1e-12)
        np.testing.assert_allclose(group.depth(X)[i], cam.depth(X), atol=1e-12)
    assert group["b"] is cams[1] and group.names == ["a", "b"]
    with pytest.raises(ValueError, match="unique"):
        CameraGroup([cams[0], cams[0]])
    with pytest.raises(ValueError, match=r"uv: expected shape \(2, N, 2\)"):
        group.undistort_points(np.zeros((3, 4, 2)))


def test_arrays_are_read_only() -> None:
    cam = _camera()
    with pytest.raises(ValueError):
        cam.K[0, 0] = 1.0


def _dot_image(cam: Camera, X: np.ndarray) -> np.ndarray:
    """A smooth Gaussian dot (sigma 4 px) at the projection of X, float32."""
    w, h = cam.size
    u, v = cam.project(X[None])[0]
    xx, yy = np.meshgrid(np.arange(w), np.arange(h))
    return np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * 4.0**2)).astype(np.float32)


def _centroid(img: np.ndarray) -> np.ndarray:
    yy, xx = np.mgrid[: img.shape[0], : img.shape[1]]
    return np.array([(xx * img).sum(), (yy * img).sum()]) / img.sum()


def test_resized_matches_cv2_resize() -> None:
    # A portrait 1080x1920 calibration used at 240x426 (non-uniform scale 0.2222 x 0.2219);
    # checked at a smaller stand-in, 540x960 → 120x213, same ratios.
    cam = Camera.look_at("p", (540, 960), 800.0, (0.0, -4.0, 1.0), (0, 0, 1.0), dist=DIST)
    X = np.array([0.4, 0.0, 1.6])
    small = cv2.resize(_dot_image(cam, X), (120, 213), interpolation=cv2.INTER_AREA)
    rc = cam.resized(120, 213)
    assert rc.size == (120, 213)
    # Tolerance: 0.02 px — the blob centroid after area resampling, not the model, limits it.
    np.testing.assert_allclose(_centroid(small), rc.project(X[None])[0], atol=0.02)
    np.testing.assert_allclose(rc.center, cam.center, atol=1e-12)


@pytest.mark.parametrize(
    ("degrees", "code"),
    [(90, cv2.ROTATE_90_CLOCKWISE), (180, cv2.ROTATE_180), (270, cv2.ROTATE_90_COUNTERCLOCKWISE)],
)
def test_rotated_matches_cv2_rotate(degrees: int, code: int) -> None:
    cam = Camera.look_at("r", (160, 120), 150.0, (2.0, -3.0, 1.2), (0, 0, 1.0), dist=DIST)
    X = _points(20, seed=3)
    X = X[cam.in_front(X)]
    rot = cam.rotated(degrees)
    w, h = cam.size
    assert rot.size == ((h, w) if degrees != 180 else (w, h))
    # Every pixel lands where cv2.rotate moves it: use a coordinate image.
    uv = cam.project(X)
    coords = np.zeros((h, w, 2), np.float32)
    coords[..., 0], coords[..., 1] = np.meshgrid(np.arange(w), np.arange(h))
    moved = cv2.rotate(coords, code)  # moved[v', u'] = original (u, v)
    ruv = rot.project(X)
    iu, iv = np.round(ruv).astype(int).T
    ok = (iu >= 0) & (iu < rot.size[0]) & (iv >= 0) & (iv < rot.size[1])
    assert ok.sum() >= 10
    # Integer pixel positions map exactly; compare fractional positions through the offset.
    back = moved[iv[ok], iu[ok]] + (ruv[ok] - np.stack([iu[ok], iv[ok]], 1)) @ _jac(degrees)
    np.testing.assert_allclose(back, uv[ok], atol=1e-4)
    np.testing.assert_allclose(rot.center, cam.center, atol=1e-12)
    np.testing.assert_allclose(rot.rotated(360 - degrees).project(X), uv, atol=1e-9)


def _jac(degrees: int) -> np.ndarray:
    """d(original u, v)/d(rotated u', v') as a row-vector transform (rotation by -degrees)."""
    a = np.deg2rad(degrees)
    c, s = round(np.cos(a)), round(np.sin(a))
    # 90°: u = v', v = h-1-u'; 180°: u = w-1-u', v = h-1-v'; 270°: u = w-1-v', v = u'.
    return np.array([[c, -s], [s, c]], dtype=float)


def test_rotated_rejects_bad_angle() -> None:
    with pytest.raises(ValueError, match="90, 180 or 270"):
        _camera().rotated(45)


def test_geometry_all_is_sorted_and_importable() -> None:
    import mocap.geometry as geometry

    assert geometry.__all__ == sorted(geometry.__all__)
    for name in geometry.__all__:
        assert hasattr(geometry, name), name
