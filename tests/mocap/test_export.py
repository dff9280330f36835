"""Exports: BVH read back by the independent ``bvh`` package, points JSON/CSV, TRC."""

from __future__ import annotations

import math
from pathlib import Path

import bvh
import numpy as np
import pytest

from mocap.body import (
    BVH_JOINTS,
    JOINT_NAMES,
    POINT_NAMES,
    BodyModel,
    Pose,
    forward_kinematics,
    read_points_csv,
    read_points_json,
    write_bvh,
    write_points_csv,
    write_points_json,
    write_trc,
)

MODEL = BodyModel.from_height(1.75)


def random_poses(n: int, seed: int) -> list[Pose]:
    rng = np.random.default_rng(seed)
    poses = []
    for _ in range(n):
        a = rng.uniform(-math.pi, math.pi, 23)
        poses.append(Pose(rng.uniform(-2, 2, 3), a))
    return poses


def _elementary(axis: str, degrees: float) -> np.ndarray:
    c, s = math.cos(math.radians(degrees)), math.sin(math.radians(degrees))
    if axis == "X":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "Y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def bvh_forward_kinematics(mocap: bvh.Bvh, frame: int) -> dict[str, np.ndarray]:
    """Joint (and end site) positions of one frame, computed from the parsed file alone:
    each joint's rotation is the product of its rotation channels in the listed order, its
    position the parent's plus the parent's rotation times its OFFSET."""
    positions: dict[str, np.ndarray] = {}
    rotations: dict[str, np.ndarray] = {}
    for name in mocap.get_joints_names():
        channels = mocap.joint_channels(name)
        values = mocap.frame_joint_channels(frame, name, channels)
        local = np.eye(3)
        translation = np.zeros(3)
        for ch, v in zip(channels, values, strict=True):
            if ch.endswith("rotation"):
                local = local @ _elementary(ch[0], float(v))
            else:
                translation["XYZ".index(ch[0])] = float(v)
        offset = np.array(mocap.joint_offset(name), dtype=float)
        parent = mocap.joint_parent(name)
        if parent is None:
            rotations[name] = local
            positions[name] = offset + translation
        else:
            rotations[name] = rotations[parent.name] @ local
            positions[name] = positions[parent.name] + rotations[parent.name] @ offset
        end = mocap.get_joint(name).filter("End")
        for site in end:
            site_offset = np.array([float(x) for x in site["OFFSET"]])
            positions[f"{name}/End Site"] = positions[name] + rotations[name] @ site_offset
    return positions


def test_bvh_loads_in_the_independent_reader_and_reproduces_our_joints(tmp_path: Path) -> None:
    poses = random_poses(40, seed=5)
    path = write_bvh(tmp_path / "take.bvh", MODEL, poses, frame_rate=30.0)
    mocap = bvh.Bvh(path.read_text())
    names = mocap.get_joints_names()
    assert len(names) == 20  # 14 parts' joints + neck, pelvis, wrists and the mid-foot/hand points
    assert sum(len(mocap.joint_channels(n)) for n in names) == 6 + 19 * 3
    assert mocap.nframes == 40
    assert mocap.frame_time == pytest.approx(1 / 30.0, abs=1e-8)
    # Y up, centimetres: ours (x, y, z) metres -> (y, z, x) * 100.
    to_bvh = np.array([[0, 1, 0], [0, 0, 1], [1, 0, 0]]) * 100.0
    worst = 0.0
    covered = set()
    for f, pose in enumerate(poses):
        ours = forward_kinematics(MODEL, pose)
        theirs = bvh_forward_kinematics(mocap, f)
        for joint in JOINT_NAMES:
            key = BVH_JOINTS[joint]
            covered.add(joint)
            err_cm = np.linalg.norm(theirs[key] - to_bvh @ ours[joint])
            worst = max(worst, float(err_cm))
    assert covered == set(JOINT_NAMES)
    assert worst < 0.1  # centimetres = 1 mm (the file has 1e-6 cm / 1e-6 degree precision)


def test_bvh_without_axis_change_keeps_metres_and_z_up(tmp_path: Path) -> None:
    poses = random_poses(3, seed=6)
    path = write_bvh(tmp_path / "z.bvh", MODEL, poses, frame_rate=60.0, scale=1.0, y_up=False)
    mocap = bvh.Bvh(path.read_text())
    assert mocap.frame_time == pytest.approx(1 / 60.0, abs=1e-8)
    theirs = bvh_forward_kinematics(mocap, 2)
    ours = forward_kinematics(MODEL, poses[2])
    for joint in JOINT_NAMES:
        np.testing.assert_allclose(theirs[BVH_JOINTS[joint]], ours[joint], atol=1e-5)


def _points(n: int) -> np.ndarray:
    rng = np.random.default_rng(4)
    pts = rng.uniform(-2, 2, (n, 6, 3))
    pts[1, 3] = np.nan  # right hand missing in frame 1
    return pts


def test_points_json_and_csv_round_trip_with_missing_points(tmp_path: Path) -> None:
    pts = _points(5)
    frames = [10, 11, 12, 14, 15]
    nums, back, rate = read_points_json(write_points_json(tmp_path / "p.json", pts, 30.0, frames))
    assert nums == frames and rate == 30.0
    np.testing.assert_array_equal(np.isnan(back), np.isnan(pts))
    np.testing.assert_allclose(back, pts, equal_nan=True)
    nums, back = read_points_csv(write_points_csv(tmp_path / "p.csv", pts, 30.0, frames))
    assert nums == frames
    np.testing.assert_allclose(back, pts, atol=5e-7, equal_nan=True)  # 6 decimals in metres
    header = (tmp_path / "p.csv").read_text().splitlines()[0].split(",")
    assert header[:5] == ["frame", "time", "torso_x", "torso_y", "torso_z"]


def test_trc_layout(tmp_path: Path) -> None:
    pts = _points(4)
    path = write_trc(tmp_path / "m.trc", pts, 30.0)
    lines = path.read_text().splitlines()
    assert lines[0].split("\t")[:3] == ["PathFileType", "4", "(X/Y/Z)"]
    rate, cam, nframes, nmarkers, units = lines[2].split("\t")[:5]
    assert (float(rate), float(cam), int(nframes), int(nmarkers), units) == (30.0, 30.0, 4, 6, "mm")
    assert [c for c in lines[3].split("\t") if c][2:] == list(POINT_NAMES)
    row = lines[6].split("\t")
    assert row[0] == "1" and float(row[1]) == 0.0
    # Y up in millimetres: ours (x, y, z) -> (y, z, x) * 1000.
    np.testing.assert_allclose([float(v) for v in row[2:5]], 1000 * pts[0, 0, [1, 2, 0]], atol=1e-4)
    missing = lines[7].split("\t")[2 + 9:2 + 12]
    assert missing == ["", "", ""]


def test_exports_reject_bad_input(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="points"):
        write_points_csv(tmp_path / "x.csv", np.zeros((3, 5, 3)), 30.0)
    with pytest.raises(ValueError, match="frame_rate"):
        write_bvh(tmp_path / "x.bvh", MODEL, random_poses(1, 0), 0.0)
