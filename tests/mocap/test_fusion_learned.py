"""Fusion for a learned 2-D detector: per-view left/right labels, confidence-weighted DLT,
outlier views (mocap.fusion with the options of mocap.pipeline.LEARNED_DETECTOR)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mocap.fusion import Method, fix_left_right_body, fuse_points
from mocap.geometry import Camera, CameraGroup
from mocap.geometry.triangulation import triangulate_views
from mocap.pipeline import LEARNED_DETECTOR


def ring(n: int = 4) -> CameraGroup:
    """The hard studio's rig: n cameras round the subject, 3 m away, portrait 240x426."""
    cams = []
    for k in range(n):
        a = 2 * math.pi * k / n
        pos = (3.0 * math.cos(a), 3.0 * math.sin(a), 1.4)
        cams.append(Camera.look_at(f"cam{k + 1}", (240, 426), 380.0, pos, (0.0, 0.0, 0.95)))
    return CameraGroup(cams)


def person(facing_deg: float, hand_forward: float = 0.0) -> np.ndarray:
    """Standing, facing ``facing_deg``: feet 10 cm ahead of the torso axis, hands at the sides
    (the left one ``hand_forward`` m ahead, so the hands are not symmetric)."""
    a = math.radians(facing_deg)
    f = np.array([math.cos(a), math.sin(a), 0.0])
    left = np.array([-f[1], f[0], 0.0])
    return np.array([
        (0, 0, 1.3), (0, 0, 1.75),
        0.3 * left + (0.1 + hand_forward) * f + (0, 0, 1.0), -0.3 * left + 0.1 * f + (0, 0, 1.0),
        0.12 * left + 0.1 * f + (0, 0, 0.05), -0.12 * left + 0.1 * f + (0, 0, 0.05),
    ])


def mirrored(uv: np.ndarray, cams: list[int], pairs: tuple[int, ...] = (0, 1)) -> np.ndarray:
    out = uv.copy()
    for c in cams:
        if 0 in pairs:
            out[c, [2, 3]] = uv[c, [3, 2]]
        if 1 in pairs:
            out[c, [4, 5]] = uv[c, [5, 4]]
    return out


@pytest.mark.parametrize("facing", [0.0, 40.0, 130.0, 250.0])
def test_a_view_the_model_mirrored_is_swapped_back(facing: float) -> None:
    """A keypoint model that sees the subject from behind labels the whole view mirrored;
    the labels that minimise the multi-view reprojection error are restored, in that view
    only, without a prediction."""
    group = ring()
    X = person(facing, hand_forward=0.15)
    truth = group.project(X)
    back = [c for c, cam in enumerate(group)
            if cam.center[:2] @ (math.cos(math.radians(facing)), math.sin(math.radians(facing)))
            < -0.5]
    assert back, "the test needs a camera behind the subject"
    uv = mirrored(truth, back)
    fixed = fix_left_right_body(group, uv, np.ones((4, 6), dtype=bool))
    np.testing.assert_allclose(fixed.uv, truth, atol=1e-9)
    assert set(np.flatnonzero(fixed.swapped.all(axis=1))) == set(back)
    fused = fuse_points(list(group), uv, labels="body", max_reprojection_px=8.0)
    assert (fused.method == Method.NVIEW).all()
    np.testing.assert_allclose(fused.points, X, atol=1e-6)


def test_a_view_with_only_the_hands_swapped_is_fixed_too() -> None:
    group = ring()
    X = person(20.0, hand_forward=0.2)
    truth = group.project(X)
    uv = mirrored(truth, [1], pairs=(0,))  # a side view: the model swapped the arms only
    fixed = fix_left_right_body(group, uv, np.ones((4, 6), dtype=bool))
    np.testing.assert_allclose(fixed.uv, truth, atol=1e-9)
    assert fixed.swapped[1].tolist() == [True, False]


def test_the_prediction_orients_the_labelling_when_the_feet_say_nothing() -> None:
    """Feet together (no body cue): every view mirrored is as consistent as none; the
    prediction decides."""
    group = ring()
    X = person(0.0, hand_forward=0.1)
    X[4, :2] = X[5, :2] = X[0, :2] + (0.1, 0.0)  # feet at one spot
    truth = group.project(X)
    uv = mirrored(truth, [0, 1, 2, 3])
    fixed = fix_left_right_body(group, uv, np.ones((4, 6), dtype=bool), predicted=X + 0.02)
    np.testing.assert_allclose(fixed.uv[:, 2:4], truth[:, 2:4], atol=1e-9)


def test_confidence_weighting_pulls_the_point_towards_the_sure_views() -> None:
    group = ring()
    X = person(0.0)
    uv = group.project(X)
    uv[2, 2] += (5.0, -4.0)  # one unsure view of the left hand, 6.4 px off
    conf = np.ones((4, 6))
    conf[2, 2] = 0.1
    plain = triangulate_views(group, uv).points[2]
    weighted = triangulate_views(group, uv, weights=conf).points[2]
    err_plain = np.linalg.norm(plain - X[2])
    err_weighted = np.linalg.norm(weighted - X[2])
    assert err_plain > 0.01  # the off view drags the unweighted point by > 1 cm
    assert err_weighted < 0.35 * err_plain
    fused = fuse_points(list(group), uv, confidence=conf, max_reprojection_px=8.0)
    assert np.linalg.norm(fused.points[2] - X[2]) < 0.35 * err_plain


def test_a_corrupted_view_is_rejected() -> None:
    """A view that put the hand 40 px off (on the bystander, say), with full confidence, is
    dropped; the point comes from the other three."""
    group = ring()
    X = person(30.0)
    uv = group.project(X)
    uv[1, 3] += (-35.0, -20.0)
    conf = np.full((4, 6), 0.9)
    fused = fuse_points(list(group), uv, confidence=conf, labels="body",
                        max_reprojection_px=LEARNED_DETECTOR["max_reprojection_px"])
    assert not fused.used[1, 3]
    assert fused.used[[0, 2, 3], 3].all()
    assert np.linalg.norm(fused.points[3] - X[3]) < 1e-3
    assert fused.error_px[3] < 0.01


def test_bad_confidence_or_weights_are_named() -> None:
    group = ring()
    uv = group.project(person(0.0))
    with pytest.raises(ValueError, match="confidence"):
        fuse_points(list(group), uv, confidence=np.ones((3, 6)))
    with pytest.raises(ValueError, match="weights"):
        triangulate_views(group, uv, weights=np.ones((4, 5)))
    with pytest.raises(ValueError, match="labels"):
        fuse_points(list(group), uv, labels="sideways")  # type: ignore[arg-type]


def test_the_views_that_agree_win_over_the_worst_view_rule() -> None:
    """Two of four views put the left hand 30 and 11 px off (a hidden hand guessed, the
    other hand's landmarks). Dropping the worst view while over 8 px drops a good one (the
    bad ones pulled the point towards themselves): 36 mm off. The consensus of the found
    views (mocap.fusion._learned) keeps the two that agree: exact."""
    group = ring()
    X = person(30.0)
    uv = group.project(X)
    uv[1, 2] += (-23.6, -18.8)
    uv[2, 2] += (8.5, 7.4)
    old = fuse_points(list(group), uv, labels="body", consensus=False, max_reprojection_px=8.0)
    assert np.linalg.norm(old.points[2] - X[2]) > 0.02
    new = fuse_points(list(group), uv, labels="body", max_reprojection_px=8.0)
    assert new.used[:, 2].tolist() == [True, False, False, True]
    assert np.linalg.norm(new.points[2] - X[2]) < 1e-3


def test_the_consensus_prefers_the_views_near_the_prediction() -> None:
    """Two views agree on the true hand, two others on a point 0.3 m away (the other hand's
    landmarks, say): equal support; the filter's prediction decides."""
    from mocap.fusion._learned import consensus_points

    group = ring()
    X = person(0.0)
    uv = group.project(X)
    wrong = X[2] + (0.0, 0.0, 0.3)
    uv[[1, 2], 2] = group.project(wrong[None])[[1, 2], 0]
    found = np.ones((4, 6), dtype=bool)
    for target in (X[2], wrong):
        pred = np.full((6, 3), np.nan)
        pred[2] = target + 0.02
        points, used, _ = consensus_points(group, uv, found, predicted=pred)
        assert np.linalg.norm(points[2] - target) < 1e-3, target
        assert used[:, 2].sum() == 2
