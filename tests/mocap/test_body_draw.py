"""draw_body through a duck-typed camera (a tiny pinhole stand-in, not mocap.geometry)."""

from __future__ import annotations

import numpy as np
import pytest

from mocap.body import SEGMENTS, BodyModel, draw_body, forward_kinematics

MODEL = BodyModel.from_height(1.7)
JOINTS = forward_kinematics(MODEL, MODEL.neutral_pose())


class Pinhole:
    """Looks at the subject from (4, 0, 1) towards -X (so the subject's left is image right):
    x_cam = y, y_cam = -(z - 1), z_cam = 4 - x; u = f x/z + cx."""

    def __init__(self, f: float = 400.0, size: tuple[int, int] = (640, 480), with_depth: bool = True):
        self.f, self.c = f, np.array(size, dtype=float) / 2
        if with_depth:
            self.in_front = lambda X: self._cam(X)[:, 2] > 0.1
            self.depth = lambda X: self._cam(X)[:, 2]

    def _cam(self, X: np.ndarray) -> np.ndarray:
        X = np.asarray(X, dtype=float)
        return np.stack([X[:, 1], -(X[:, 2] - 1.0), 4.0 - X[:, 0]], axis=1)

    def project(self, X: np.ndarray) -> np.ndarray:
        c = self._cam(X)
        return self.f * c[:, :2] / c[:, 2:3] + self.c


def blank() -> np.ndarray:
    return np.zeros((480, 640, 3), np.uint8)


def test_lines_are_drawn_where_the_segments_project() -> None:
    cam = Pinhole()
    img = draw_body(blank(), cam, JOINTS, style="lines", joint_radius=0)
    uv = cam.project(JOINTS.positions)
    for seg in SEGMENTS:
        mid = 0.5 * (uv[seg.ia] + uv[seg.ib])
        u, v = int(round(mid[0])), int(round(mid[1]))
        assert img[v - 1:v + 2, u - 1:u + 2].max() > 100, seg.name
    left = JOINTS["left_elbow"] * 0.5 + JOINTS["left_shoulder"] * 0.5
    u, v = np.round(cam.project(left[None])[0]).astype(int)
    patch = img[v - 1:v + 2, u - 1:u + 2].reshape(-1, 3).astype(int)
    assert patch[:, 0].max() > patch[:, 2].max()  # the subject's left is blue (BGR)
    assert u > 320  # ... and on the image's right, seen from the front
    assert img[:40].max() == 0 and img[:, :200].max() == 0  # nothing drawn far away


def test_capsules_have_the_projected_radius() -> None:
    cam = Pinhole()
    img = draw_body(blank(), cam, JOINTS, joint_radius=0)
    # Across the lower leg's middle: width ~ 2 r f / z pixels.
    seg = next(s for s in SEGMENTS if s.name == "right_lower_leg")
    mid = 0.5 * (JOINTS[seg.a] + JOINTS[seg.b])
    u, v = cam.project(mid[None])[0]
    row = img[int(round(v))].max(axis=1) > 150  # the fill (230), not the outline or AA halo
    expected = 2 * seg.radius * cam.f / (4.0 - mid[0])
    # The run of lit pixels containing u.
    i = int(round(u))
    lo = i
    while lo > 0 and row[lo - 1]:
        lo -= 1
    hi = i
    while hi < len(row) - 1 and row[hi + 1]:
        hi += 1
    assert hi - lo + 1 == pytest.approx(expected, abs=2.5)  # pixels (anti-aliased edges)


def test_missing_and_hidden_joints_are_skipped() -> None:
    pos = JOINTS.positions.copy()
    pos[6] = np.nan  # left elbow: both arm segments touching it disappear
    cam = Pinhole()
    img = draw_body(blank(), cam, pos, style="lines", joint_radius=0)
    uv = cam.project(JOINTS.positions)
    u, v = np.round(0.5 * (uv[5] + uv[6])).astype(int)
    assert img[v - 1:v + 2, u - 1:u + 2].max() == 0
    # A camera that sees the subject behind it draws nothing.
    behind = Pinhole()
    behind.in_front = lambda X: np.zeros(len(X), dtype=bool)
    assert draw_body(blank(), behind, JOINTS).max() == 0
    # A camera with nothing but project() works too.
    assert draw_body(blank(), Pinhole(with_depth=False), JOINTS).max() > 0


def test_observed_points_are_marked() -> None:
    cam = Pinhole()
    pts = JOINTS.points.copy()
    pts[0] += [0.0, 0.3, 0.0]  # an observation 30 cm beside the torso
    pts[1] = np.nan
    img = draw_body(blank(), cam, JOINTS, points=pts, style="lines", joint_radius=0)
    u, v = np.round(cam.project(pts[:1])[0]).astype(int)
    assert tuple(img[v, u]) == (0, 255, 255)


def test_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError, match="image"):
        draw_body(np.zeros((10, 10), np.uint8), Pinhole(), JOINTS)
    with pytest.raises(ValueError, match="style"):
        draw_body(blank(), Pinhole(), JOINTS, style="wire")
    with pytest.raises(ValueError, match="joints"):
        draw_body(blank(), Pinhole(), JOINTS.positions[:5])
