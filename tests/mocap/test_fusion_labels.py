"""Left/right label consistency across cameras before triangulation."""

from __future__ import annotations

import math

import numpy as np

from mocap.fusion import Method, fix_left_right, fuse_points
from mocap.geometry import Camera, CameraGroup


def ring(n: int = 6) -> CameraGroup:
    cams = []
    for k in range(n):
        a = 2 * math.pi * k / n
        pos = (3.0 * math.cos(a), 3.0 * math.sin(a), 1.35)
        cams.append(Camera.look_at(f"cam{k + 1}", (320, 240), 300.0, pos, (0.0, 0.0, 0.95)))
    return CameraGroup(cams)


def person(facing_deg: float) -> np.ndarray:
    """Standing, facing ``facing_deg``: feet 10 cm ahead of the torso axis, hands at the sides."""
    a = math.radians(facing_deg)
    f = np.array([math.cos(a), math.sin(a), 0.0])
    left = np.array([-f[1], f[0], 0.0])
    return np.array([
        (0, 0, 1.3), (0, 0, 1.75),
        0.3 * left + 0.1 * f + (0, 0, 1.0), -0.3 * left + 0.1 * f + (0, 0, 1.0),
        0.1 * left + 0.1 * f + (0, 0, 0.05), -0.1 * left + 0.1 * f + (0, 0, 0.05),
    ])


def tracker_labels(group: CameraGroup, X: np.ndarray, facing_deg: float) -> np.ndarray:
    """What trackers without predictions report: in cameras behind the subject the left and
    right labels are exchanged ("facing the camera, left is on the image's right")."""
    uv = group.project(X)
    a = math.radians(facing_deg)
    for c, cam in enumerate(group):
        if cam.center[:2] @ (math.cos(a), math.sin(a)) < 0:
            uv[c, [2, 3]] = uv[c, [3, 2]]
            uv[c, [4, 5]] = uv[c, [5, 4]]
    return uv


def test_cameras_behind_the_subject_are_relabelled_without_a_prediction() -> None:
    group = ring()
    for facing in (0.0, 75.0, 200.0, 290.0):
        X = person(facing)
        uv = tracker_labels(group, X, facing)
        ok = np.ones((6, 6), dtype=bool)
        fixed = fix_left_right(group, uv, ok)
        np.testing.assert_allclose(fixed.uv, group.project(X), atol=1e-9)
        behind = np.array([c.center[:2] @ (math.cos(math.radians(facing)),
                                           math.sin(math.radians(facing))) < 0 for c in group])
        assert (fixed.swapped[:, 0] == behind).all() and (fixed.swapped[:, 1] == behind).all()
        # And so the fused points are right (without the fix, they would be pulled together).
        fused = fuse_points(list(group), uv)
        assert (fused.method == Method.NVIEW).all()
        np.testing.assert_allclose(fused.points, X, atol=1e-6)
        unfixed = fuse_points(list(group), uv, fix_labels=False)
        assert np.linalg.norm(unfixed.points[2] - X[2]) > 0.05


def test_the_prediction_orients_the_labelling() -> None:
    group = ring()
    X = person(30.0)
    uv = group.project(X)
    uv[:, [4, 5]] = uv[:, [5, 4]]  # every camera has the feet the wrong way round
    ok = np.ones((6, 6), dtype=bool)
    fixed = fix_left_right(group, uv, ok, predicted=X + 0.02)
    np.testing.assert_allclose(fixed.uv, group.project(X), atol=1e-9)
    assert fixed.swapped[:, 1].all() and not fixed.swapped[:, 0].any()


def test_a_one_sided_observation_goes_to_the_nearer_point() -> None:
    group = ring()
    X = person(0.0)
    uv = group.project(X)
    ok = np.ones((6, 6), dtype=bool)
    # Camera 3 sees only one hand and calls it "left", but it is the right one.
    uv[2, 2] = uv[2, 3]
    uv[2, 3] = np.nan
    ok[2, 3] = False
    fixed = fix_left_right(group, uv, ok)
    assert fixed.ok[2, 3] and not fixed.ok[2, 2] and fixed.swapped[2, 0]
    np.testing.assert_allclose(fixed.uv[2, 3], group.project(X)[2, 3], atol=1e-9)
    # Inputs are left alone.
    assert ok[2, 2] and not ok[2, 3]


def test_optionally_hands_on_the_wrong_sides_are_relabelled_against_the_prediction() -> None:
    # After the hands crossed, every camera (following a swapped prediction) calls the right
    # hand "left". Hands 0.6 m apart against feet 0.2 m apart: the body cue overrules.
    group = ring()
    X = person(0.0)
    uv = group.project(X)
    uv[:, [2, 3]] = uv[:, [3, 2]]
    swapped_prediction = X.copy()
    swapped_prediction[[2, 3]] = X[[3, 2]]
    fixed = fix_left_right(group, uv, np.ones((6, 6), bool), predicted=swapped_prediction,
                           overrule_hands=True)
    np.testing.assert_allclose(fixed.uv, group.project(X), atol=1e-9)
    assert fixed.swapped[:, 0].all()
    # Off by default, the prediction decides while the hands are under 0.5 m apart
    # (here 0.4 m: arms crossed put them up to 0.44 m apart the other way round) ...
    near = X.copy()
    near[2], near[3] = X[2] * (2 / 3, 2 / 3, 1.0), X[3] * (2 / 3, 2 / 3, 1.0)
    uv_near = group.project(near)
    uv_near[:, [2, 3]] = uv_near[:, [3, 2]]
    near_prediction = near.copy()
    near_prediction[[2, 3]] = near[[3, 2]]
    plain = fix_left_right(group, uv_near, np.ones((6, 6), bool), predicted=near_prediction)
    assert not plain.swapped[:, 0].any()
    # ... and beyond that (0.6 m) the hands are relabelled even so: a swap picked up at
    # acquisition that the prediction would carry for good (the hard studio's `turn`).
    far = fix_left_right(group, uv, np.ones((6, 6), bool), predicted=swapped_prediction)
    np.testing.assert_allclose(far.uv, group.project(X), atol=1e-9)
    assert far.swapped[:, 0].all()
    # Hands close together (crossing in front of the chest): the prediction decides.
    Y = X.copy()
    Y[2], Y[3] = X[2] * (0.1, 0.1, 1.0), X[3] * (0.1, 0.1, 1.0)
    uv = group.project(Y)
    uv[:, [2, 3]] = uv[:, [3, 2]]
    keep = Y.copy()
    keep[[2, 3]] = Y[[3, 2]]
    fixed = fix_left_right(group, uv, np.ones((6, 6), bool), predicted=keep,
                           overrule_hands=True)
    assert not fixed.swapped[:, 0].any()


def test_feet_on_the_wrong_sides_are_relabelled_even_against_the_prediction() -> None:
    # Every camera and the prediction carry swapped feet (the trackers' "facing the
    # camera" rule in the back views, then followed by the filter): the foot points lie
    # 0.1 m ahead of the torso axis, so the mirrored labelling (feet 0.1 m *behind*) loses.
    group = ring()
    for facing in (0.0, 130.0, 250.0):
        X = person(facing)
        uv = group.project(X)
        uv[:, [4, 5]] = uv[:, [5, 4]]
        swapped_prediction = X.copy()
        swapped_prediction[[4, 5]] = X[[5, 4]]
        ok = np.ones((6, 6), dtype=bool)
        fixed = fix_left_right(group, uv, ok, predicted=swapped_prediction)
        np.testing.assert_allclose(fixed.uv, group.project(X), atol=1e-9)
        assert fixed.swapped[:, 1].all() and not fixed.swapped[:, 0].any()
        # Turned off, the prediction decides and the swap stays.
        plain = fix_left_right(group, uv, ok, predicted=swapped_prediction,
                               overrule_feet=False)
        assert not plain.swapped[:, 1].any()


def test_feet_close_together_leave_the_decision_to_the_prediction() -> None:
    # Feet 6 cm apart: the facing direction from the feet is unreliable, so the cue does
    # not overrule (the swapped prediction wins, the labels stay as the cameras gave them).
    group = ring()
    X = person(0.0)
    X[4], X[5] = (0.1, 0.03, 0.05), (0.1, -0.03, 0.05)
    uv = group.project(X)
    uv[:, [4, 5]] = uv[:, [5, 4]]
    swapped_prediction = X.copy()
    swapped_prediction[[4, 5]] = X[[5, 4]]
    fixed = fix_left_right(group, uv, np.ones((6, 6), bool), predicted=swapped_prediction)
    assert not fixed.swapped[:, 1].any()
