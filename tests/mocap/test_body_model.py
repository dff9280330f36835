"""The body model and its forward kinematics (issue 7, paper 3.4 / Fig. 14)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mocap.body import (
    DOF_NAMES,
    JOINT_NAMES,
    POINT_NAMES,
    SEGMENTS,
    BodyModel,
    Pose,
    forward_kinematics,
)

MODEL = BodyModel.from_height(1.7)


def random_pose(rng: np.random.Generator) -> Pose:
    angles = rng.uniform(-math.pi, math.pi, 23)
    return Pose(rng.normal(0.0, 1.0, 3), angles)


def test_counts_match_the_paper() -> None:
    assert POINT_NAMES == ("torso", "head", "left_hand", "right_hand", "left_foot", "right_foot")
    assert len(DOF_NAMES) == 23
    assert len(SEGMENTS) == 14
    assert len({s.name for s in SEGMENTS}) == 14
    for seg in SEGMENTS:
        assert seg.a in JOINT_NAMES and seg.b in JOINT_NAMES
        assert 0.01 < seg.radius < 0.2
    assert {s.name for s in SEGMENTS if s.shape == "ellipsoid"} == {"head", "torso"}
    for p in POINT_NAMES:
        assert p in JOINT_NAMES


def test_from_height_scales_and_is_plausible() -> None:
    small, tall = BodyModel.from_height(1.5), BodyModel.from_height(1.9)
    assert tall.thigh / small.thigh == pytest.approx(1.9 / 1.5)
    assert MODEL.upper_arm == pytest.approx(0.316, abs=0.01)
    assert MODEL.thigh + MODEL.shank == pytest.approx(0.83, abs=0.03)
    with pytest.raises(ValueError, match="height_m"):
        BodyModel.from_height(17.0)


def test_neutral_pose_stands_on_the_floor_facing_x() -> None:
    j = forward_kinematics(MODEL, MODEL.neutral_pose())
    # Head top at the subject's height (knees bent 4 degrees lower it by well under 1 cm).
    assert j["head_top"][2] == pytest.approx(MODEL.height, abs=0.01)
    toe_radius = dict((s.name, s.radius) for s in MODEL.segments)["left_foot"]
    for side in ("left", "right"):
        assert j[f"{side}_ankle"][2] == pytest.approx(MODEL.ankle_height, abs=1e-9)
        assert j[f"{side}_toe"][2] == pytest.approx(toe_radius, abs=1e-9)
        assert j[f"{side}_toe"][0] > j[f"{side}_ankle"][0] + 0.1  # toes point to +X
    assert j["left_hand"][1] > 0.2 > -0.2 > j["right_hand"][1]  # left is +Y
    assert j["left_elbow"][0] < -0.02  # elbows point back
    assert j["left_knee"][0] > 0.005  # knees point forward


def test_fk_keeps_segment_lengths_and_points_are_part_centres() -> None:
    rng = np.random.default_rng(1)
    lengths = {
        "upper_arm": MODEL.upper_arm, "lower_arm": MODEL.forearm, "hand": MODEL.hand,
        "upper_leg": MODEL.thigh, "lower_leg": MODEL.shank, "foot": MODEL.foot,
        "head": MODEL.head_length, "torso": MODEL.torso_lower + MODEL.torso_upper,
    }
    for _ in range(200):
        j = forward_kinematics(MODEL, random_pose(rng))
        for seg in SEGMENTS:
            key = seg.name.removeprefix("left_").removeprefix("right_")
            assert np.linalg.norm(j[seg.b] - j[seg.a]) == pytest.approx(lengths[key], abs=1e-12)
        for name in ("head", "left_hand", "right_foot"):
            s = next(x for x in SEGMENTS if x.name == name)
            np.testing.assert_allclose(j[name], 0.5 * (j[s.a] + j[s.b]), atol=1e-12)
        # Torso point is the root and the torso ellipsoid's centre.
        np.testing.assert_allclose(j["torso"], 0.5 * (j["pelvis"] + j["neck"]), atol=1e-12)
        assert j.points.shape == (6, 3)
        # Bone frames are rotations.
        for r in j.frames:
            np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
            assert np.linalg.det(r) == pytest.approx(1.0)


def test_same_angles_give_mirror_image_limbs() -> None:
    rng = np.random.default_rng(2)
    for _ in range(50):
        a = rng.uniform(-math.pi, math.pi, 23)
        a[:3] = 0.0  # torso upright facing +X: its mirror plane is the world x-z plane
        a[8:13] = a[3:8]
        a[18:23] = a[13:18]
        j = forward_kinematics(MODEL, Pose(np.zeros(3), a)).positions
        for i, name in enumerate(JOINT_NAMES):
            if name.startswith("left_"):
                k = JOINT_NAMES.index("right_" + name.removeprefix("left_"))
                np.testing.assert_allclose(j[k], j[i] * [1, -1, 1], atol=1e-12)


def test_pan_turns_the_whole_body_about_z() -> None:
    pose = MODEL.neutral_pose()
    base = forward_kinematics(MODEL, pose).positions
    turned = forward_kinematics(MODEL, pose.replace(torso_pan=math.pi / 2)).positions
    c = pose.root
    rz = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(turned - c, (base - c) @ rz.T, atol=1e-12)


def test_pose_validates_shapes() -> None:
    with pytest.raises(ValueError, match="angles"):
        Pose(np.zeros(3), np.zeros(22))
    with pytest.raises(ValueError, match="unknown DOF"):
        MODEL.neutral_pose().replace(elbow=1.0)


def test_public_api_is_sorted_and_importable() -> None:
    import mocap.body

    exported = list(mocap.body.__all__)
    assert exported == sorted(exported)
    for name in exported:
        assert hasattr(mocap.body, name), name


def test_calibration_take_recovers_height_and_limb_scales() -> None:
    import dataclasses

    from mocap.body import calibrate_model, solve_ik

    base = BodyModel.from_height(1.82)
    truth = dataclasses.replace(
        base, upper_arm=base.upper_arm * 1.06, forearm=base.forearm * 1.06, hand=base.hand * 1.06,
        thigh=base.thigh * 0.96, shank=base.shank * 0.96,
    )
    j = forward_kinematics(truth, truth.neutral_pose())
    frames = []
    rng = np.random.default_rng(21)
    for k in range(60):
        pts = j.points.copy()
        if k % 2:  # T-pose: hands far out to the sides -> straight horizontal arms
            pts[2] = j["left_shoulder"] + [0.0, 5.0, 0.0]
            pts[3] = j["right_shoulder"] + [0.0, -5.0, 0.0]
        pts[4:] -= [0.0, 0.0, 5.0]  # straight legs
        fk = solve_ik(truth, pts).joints.points
        frames.append(fk + rng.normal(0.0, 0.002, (6, 3)))  # 2 mm triangulation noise
    take = np.stack(frames)
    take[::7, 3] = np.nan  # the right hand is sometimes unseen
    model, report = calibrate_model(take)
    assert report.height == pytest.approx(1.82, abs=0.02)
    assert model.upper_arm == pytest.approx(truth.upper_arm, rel=0.02)
    assert model.thigh + model.shank == pytest.approx(truth.thigh + truth.shank, rel=0.01)
    assert report.arm_scale > 1.03 and report.leg_scale < 0.98
    with pytest.raises(ValueError, match="head-torso"):
        calibrate_model(np.full((10, 6, 3), np.nan))


def test_batched_fk_matches_the_readable_composition_of_rotations() -> None:
    # forward_kinematics_many uses closed-form products; limb_frames/torso_rotation spell
    # the same chain out factor by factor (the docstring's definition).
    from mocap.body._model import LIMB_NAMES, limb_frames, limb_slice, mirror_y, torso_rotation

    rng = np.random.default_rng(3)
    for _ in range(100):
        pose = random_pose(rng)
        j = forward_kinematics(MODEL, pose)
        torso = torso_rotation(*pose.angles[:3])
        np.testing.assert_allclose(j.frames[0], torso, atol=1e-12)
        for k, limb in enumerate(LIMB_NAMES):
            kind = "arm" if limb.endswith("arm") else "leg"
            d, upper, lower = limb_frames(kind, *pose.angles[limb_slice(limb)])
            if limb.startswith("right"):
                upper, lower, d = mirror_y(upper), mirror_y(lower), d * [1, -1, 1]
            np.testing.assert_allclose(j.frames[1 + 2 * k], torso @ upper, atol=1e-12)
            np.testing.assert_allclose(j.frames[2 + 2 * k], torso @ lower, atol=1e-12)
