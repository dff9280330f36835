"""Analytic two-link IK against forward kinematics (issue 7 "done when", paper eq. 6)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mocap.body import (
    JOINT_NAMES,
    LIMB_NAMES,
    BodyModel,
    IKConfig,
    IKResult,
    Pose,
    forward_kinematics,
    solve_ik,
)
from mocap.body._model import CHART_BASIS, forward_kinematics_many, limb_slice

MODEL = BodyModel.from_height(1.7)
N_POSES = 2000
LIMB_ROOT = {"left_arm": "left_shoulder", "right_arm": "right_shoulder",
             "left_leg": "left_hip", "right_leg": "right_hip"}
LIMB_END = {"left_arm": "left_hand", "right_arm": "right_hand",
            "left_leg": "left_ankle", "right_leg": "right_ankle"}
J = {name: i for i, name in enumerate(JOINT_NAMES)}


def law_of_cosines(l1: float, l2: float, reach: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    offset = np.arccos((l1**2 + reach**2 - l2**2) / (2 * l1 * reach))
    flex = math.pi - np.arccos((l1**2 + l2**2 - reach**2) / (2 * l1 * l2))
    return offset, flex


def consistent_angles(rng: np.random.Generator, n: int, swivel: tuple[float, float],
                      margin: float = 0.15) -> np.ndarray:
    """Random poses (n, 23) of the IK's own family: upper link opened by the law-of-cosines
    angle, swivel the given constants, goal directions away from the chart's two poles."""
    a = np.empty((n, 23))
    a[:, 0] = rng.uniform(-math.pi, math.pi, n)
    a[:, 1:3] = rng.uniform(-1.3, 1.3, (n, 2))
    for limb in LIMB_NAMES:
        s = limb_slice(limb)
        l1, l2 = MODEL.link_lengths(limb)
        cos_polar = rng.uniform(-math.cos(margin), math.cos(margin), n)
        a[:, s.start] = np.arccos(cos_polar)
        a[:, s.start + 1] = rng.uniform(-math.pi, math.pi, n)
        a[:, s.start + 2] = swivel[0] if limb.endswith("arm") else swivel[1]
        reach = rng.uniform(abs(l1 - l2) + 1e-3, l1 + l2 - 1e-3, n)
        a[:, s.start + 3], a[:, s.start + 4] = law_of_cosines(l1, l2, reach)
    return a


def test_round_trip_recovers_angles_of_ik_family_poses() -> None:
    rng = np.random.default_rng(7)
    sw = (0.4, -0.3)
    angles = consistent_angles(rng, N_POSES, sw)
    roots = rng.uniform(-2.0, 2.0, (N_POSES, 3))
    truth, _ = forward_kinematics_many(MODEL, roots, angles)
    worst_pos = worst_ang = 0.0
    for i in range(N_POSES):
        cfg = IKConfig(pan=angles[i, 0], arm_swivel=sw[0], leg_swivel=sw[1])
        res = solve_ik(MODEL, truth[i][[0, 3, 8, 13, 18, 23]], cfg)
        worst_pos = max(worst_pos, float(np.abs(res.joints.positions - truth[i]).max()))
        diff = (res.pose.angles - angles[i] + math.pi) % (2 * math.pi) - math.pi
        worst_ang = max(worst_ang, float(np.abs(diff).max()))
        assert res.flags.clamped == (False, False, False, False)
        assert res.flags.pan_source == "constant"
    assert worst_pos < 1e-9  # metres: every joint, not only the end effectors
    assert worst_ang < 1e-7  # radians


def test_reachable_goals_of_arbitrary_poses_are_reached() -> None:
    # Any angles at all (offsets and flexions not from the law of cosines, any swivel):
    # the six points are still reached exactly, only the elbows/knees may differ.
    rng = np.random.default_rng(8)
    angles = rng.uniform(-math.pi, math.pi, (N_POSES, 23))
    angles[:, 1:3] = rng.uniform(-1.4, 1.4, (N_POSES, 2))
    truth, _ = forward_kinematics_many(MODEL, rng.normal(0, 1, (N_POSES, 3)), angles)
    worst = 0.0
    for i in range(N_POSES):
        points = truth[i][[0, 3, 8, 13, 18, 23]]
        res = solve_ik(MODEL, points, IKConfig(pan=angles[i, 0]))
        worst = max(worst, float(np.abs(res.joints.points - points).max()))
    assert worst < 1e-6


@pytest.mark.parametrize("limb", LIMB_NAMES)
def test_unreachable_goals_meet_the_direction_and_clamp_the_distance(limb: str) -> None:
    rng = np.random.default_rng(9 + LIMB_NAMES.index(limb))
    l1, l2 = MODEL.link_lengths(limb)
    lo, hi = abs(l1 - l2), l1 + l2
    base = forward_kinematics(MODEL, MODEL.neutral_pose())
    point = 2 + LIMB_NAMES.index(limb)
    toe_half = 0.5 * (base["left_toe"] - base["left_ankle"])  # pan 0
    root = base[LIMB_ROOT[limb]]
    for trial in range(300):
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        dist = rng.uniform(hi * 1.0001, 3 * hi) if trial % 3 else rng.uniform(1e-4, lo * 0.999)
        end_goal = root + dist * direction
        points = base.points.copy()
        points[point] = end_goal if limb.endswith("arm") else end_goal + toe_half
        res = solve_ik(MODEL, points)
        assert res.flags.clamped[LIMB_NAMES.index(limb)]
        reached = res.joints[LIMB_END[limb]] - res.joints[LIMB_ROOT[limb]]
        np.testing.assert_allclose(res.joints[LIMB_ROOT[limb]], root, atol=1e-12)
        assert np.linalg.norm(reached) == pytest.approx(min(max(dist, lo), hi), abs=1e-9)
        cos = float(reached @ direction / np.linalg.norm(reached))
        assert math.acos(min(1.0, cos)) < 1e-6  # radians: the direction is exact


def smooth_path(n: int, rng: np.random.Generator) -> np.ndarray:
    """Angles (n, 23) moving smoothly (two sinusoids per DOF) through the IK family."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    a = np.empty((n, 23))

    def wave(lo: float, hi: float, k: int) -> np.ndarray:
        f = rng.uniform(0.5, 1.5, (2, k))
        ph = rng.uniform(0, 2 * math.pi, (2, k))
        w = 0.5 * (np.sin(2 * math.pi * f[0] * t + ph[0]) + np.sin(2 * math.pi * f[1] * t + ph[1]))
        return lo + (hi - lo) * 0.5 * (1 + w)

    a[:, 0:1] = wave(-4.0, 4.0, 1)  # pan sweeps more than a full turn: no 2 pi jumps allowed
    a[:, 1:3] = wave(-0.8, 0.8, 2)
    for limb in LIMB_NAMES:
        s = limb_slice(limb)
        l1, l2 = MODEL.link_lengths(limb)
        a[:, s.start:s.start + 1] = wave(0.5, math.pi - 0.5, 1)
        a[:, s.start + 1:s.start + 2] = wave(-5.0, 5.0, 1)  # azimuth wraps around too
        a[:, s.start + 2] = 0.2
        reach = wave(abs(l1 - l2) + 0.05, l1 + l2 - 0.05, 1)[:, 0]
        a[:, s.start + 3], a[:, s.start + 4] = law_of_cosines(l1, l2, reach)
    return a


def test_smooth_goal_path_gives_smooth_angles_without_flips() -> None:
    rng = np.random.default_rng(10)
    n = 600
    angles = smooth_path(n, rng)
    truth, _ = forward_kinematics_many(MODEL, np.zeros((n, 3)) + [0, 0, 1.1], angles)
    previous: IKResult | None = None
    got = np.empty_like(angles)
    for i in range(n):
        previous = solve_ik(MODEL, truth[i][[0, 3, 8, 13, 18, 23]],
                            IKConfig(pan=angles[i, 0], arm_swivel=0.2, leg_swivel=0.2), previous)
        got[i] = previous.pose.angles
    # Continuity with the previous frame: the solved angles follow the truth exactly,
    # including azimuths past +-pi (unwrapped, so no 2 pi flips), up to the start offset.
    diff = got - angles
    offset = np.round(diff[0] / (2 * math.pi)) * 2 * math.pi
    np.testing.assert_allclose(diff, np.broadcast_to(offset, diff.shape), atol=1e-7)
    steps = np.abs(np.diff(got, axis=0))
    assert steps.max() < 0.1  # radians per frame; the truth's own largest step is ~0.05
    assert steps.max() <= np.abs(np.diff(angles, axis=0)).max() + 1e-7


def _circle_in_and_out(n: int) -> tuple[float, float]:
    """Largest per-frame elbow step (m) and polar/azimuth step (rad) for the left hand
    circling the shoulder in the sagittal plane in ``n`` frames while its distance swings
    from 0.6x the minimum reach to 1.5x the maximum. Checks the direction every frame."""
    l1, l2 = MODEL.link_lengths("left_arm")
    base = forward_kinematics(MODEL, MODEL.neutral_pose())
    shoulder = base["left_shoulder"]
    t = np.linspace(0, 2 * math.pi, n)
    lo, hi = abs(l1 - l2) * 0.6, 1.5 * (l1 + l2)
    dist = lo + (hi - lo) * 0.5 * (1 - np.cos(3 * t))
    dirs = np.stack([np.cos(t), 0.1 + 0 * t, np.sin(t)], axis=1)
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    previous: IKResult | None = None
    elbows, angles = [], []
    points = base.points.copy()
    for i in range(n):
        points[2] = shoulder + dist[i] * dirs[i]
        previous = solve_ik(MODEL, points, previous=previous)
        elbows.append(previous.joints["left_elbow"])
        angles.append(previous.pose.angles[limb_slice("left_arm")])
        reached = previous.joints["left_hand"] - shoulder
        assert reached @ dirs[i] / np.linalg.norm(reached) > 1 - 1e-12
    elbow_steps = np.linalg.norm(np.diff(np.array(elbows), axis=0), axis=1)
    direction_steps = np.abs(np.diff(np.array(angles)[:, :2], axis=0))
    return float(elbow_steps.max()), float(direction_steps.max())


def test_goal_path_in_and_out_of_reach_is_continuous() -> None:
    coarse_elbow, coarse_dir = _circle_in_and_out(400)
    fine_elbow, fine_dir = _circle_in_and_out(1600)
    # The law of cosines has a square-root profile at full extension and full folding, so
    # the elbow may move faster than the goal there, but it never jumps: with 4x finer
    # sampling its largest step shrinks (about 2x for a square root; a jump would stay).
    assert fine_elbow < 0.6 * coarse_elbow
    assert fine_elbow < 0.1  # metres per frame at 1600 frames per circle
    # The direction angles never flip (no 2 pi jumps, no pole crossings on this path).
    assert coarse_dir < 0.1 and fine_dir < 0.3 * coarse_dir


def test_missing_points_hold_the_previous_angles() -> None:
    rng = np.random.default_rng(11)
    angles = consistent_angles(rng, 2, (0.3, 0.3))
    angles[:, 0] = 0.0
    truth, _ = forward_kinematics_many(MODEL, np.array([[0, 0, 1.0], [0.3, 0.1, 1.0]]), angles)
    cfg = IKConfig(arm_swivel=0.3, leg_swivel=0.3)
    first = solve_ik(MODEL, truth[0][[0, 3, 8, 13, 18, 23]], cfg)
    points = truth[1][[0, 3, 8, 13, 18, 23]].copy()
    points[3] = np.nan  # right hand
    points[1, 2] = np.nan  # head (one coordinate is enough to be "missing")
    res = solve_ik(MODEL, points, cfg, first)
    assert res.flags.missing == (False, True, False, True, False, False)
    s = limb_slice("right_arm")
    np.testing.assert_allclose(res.pose.angles[s], first.pose.angles[s])
    np.testing.assert_allclose(res.pose.angles[1:3], first.pose.angles[1:3])  # torso tilt held
    np.testing.assert_allclose(res.pose.root, truth[1][0])
    # Torso missing too: the root is held.
    points[0] = np.nan
    res2 = solve_ik(MODEL, points, cfg, res)
    np.testing.assert_allclose(res2.pose.root, res.pose.root)
    # An infinite coordinate counts as unobserved too.
    points[5, 0] = np.inf
    assert solve_ik(MODEL, points, cfg, res).flags.missing[5]
    # Nothing observed and no previous frame: the neutral pose.
    res3 = solve_ik(MODEL, np.full((6, 3), np.nan))
    np.testing.assert_allclose(res3.pose.angles, MODEL.neutral_pose().angles, atol=1e-12)
    assert np.isfinite(res3.joints.positions).all()


def test_pan_estimated_from_hands_and_feet() -> None:
    rng = np.random.default_rng(12)
    neutral = MODEL.neutral_pose()
    for _ in range(200):
        pan = rng.uniform(-math.pi, math.pi)
        a = neutral.angles.copy()
        a[0] = pan
        # Walking-like swing: one leg forward, the opposite arm forward.
        swing = rng.uniform(-0.4, 0.4)
        for limb, sign in (("left_leg", 1), ("right_leg", -1), ("left_arm", -1), ("right_arm", 1)):
            s = limb_slice(limb)
            d = np.array([math.sin(sign * swing), 0.0, -math.cos(sign * swing)])
            c = CHART_BASIS["arm" if limb.endswith("arm") else "leg"].T @ d
            a[s.start] = math.acos(c[2])
            a[s.start + 1] = math.atan2(c[1], c[0])
        points = forward_kinematics(MODEL, Pose(neutral.root, a)).points
        res = solve_ik(MODEL, points, IKConfig(pan=0.0, estimate_pan=True))
        assert res.flags.pan_source == "estimated"
        err = (res.pose.pan - pan + math.pi) % (2 * math.pi) - math.pi
        assert abs(err) < math.radians(2.0)
    # Hands and feet together (no lateral spread): fall back to the constant, then hold.
    points = np.zeros((6, 3))
    points[:, 2] = [1.1, 1.5, 0.8, 0.8, 0.05, 0.05]
    res = solve_ik(MODEL, points, IKConfig(pan=0.25, estimate_pan=True))
    assert res.flags.pan_source == "constant" and res.pose.pan == pytest.approx(0.25)
    held = solve_ik(MODEL, points, IKConfig(pan=0.0, estimate_pan=True), res)
    assert held.flags.pan_source == "previous" and held.pose.pan == pytest.approx(0.25)


def test_rejects_bad_shapes() -> None:
    with pytest.raises(ValueError, match=r"points: expected shape \(6, 3\)"):
        solve_ik(MODEL, np.zeros((5, 3)))
