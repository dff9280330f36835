"""Viewpoint selection (paper 3.5.2, Fig. 16) on the paper's 6-camera ring."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mocap.fusion import camera_ring, feet_camera_angles, select_pair
from mocap.geometry import Camera


def ring_cameras(n: int = 6, radius: float = 3.0, start_deg: float = 0.0) -> list[Camera]:
    """n cameras on a circle, 360/n degrees apart, all looking at the subject's middle."""
    cams = []
    for k in range(n):
        a = math.radians(start_deg + 360.0 * k / n)
        pos = (radius * math.cos(a), radius * math.sin(a), 1.2)
        cams.append(Camera.look_at(f"cam{k + 1}", (320, 240), 300.0, pos, (0.0, 0.0, 1.0)))
    return cams


def feet_facing(facing_deg: float, half_span: float = 0.15) -> tuple[np.ndarray, np.ndarray]:
    """Left and right foot of a subject at the origin facing ``facing_deg`` (from +x, CCW)."""
    a = math.radians(facing_deg)
    left = np.array([-math.sin(a), math.cos(a), 0.0])  # facing rotated +90 degrees about Z
    return half_span * left, -half_span * left


def azimuth_deg(cam: Camera) -> float:
    c = cam.center
    return math.degrees(math.atan2(c[1], c[0]))


def angle_diff_deg(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def test_ring_order_is_by_azimuth() -> None:
    cams = ring_cameras()
    shuffled = [cams[i] for i in (3, 0, 5, 1, 4, 2)]
    order = camera_ring([c.center for c in shuffled])
    azimuths = [azimuth_deg(shuffled[i]) for i in order]
    assert azimuths == sorted(azimuths)


def test_angles_are_right_angle_for_a_camera_straight_ahead() -> None:
    cams = ring_cameras()
    left, right = feet_facing(0.0)  # facing camera 1 at +x
    angles, frontal = feet_camera_angles([c.center for c in cams], left, right)
    assert angles[0] == pytest.approx(math.pi / 2, abs=1e-9)
    assert frontal[0] == pytest.approx(1.0, abs=1e-9)
    assert frontal[3] == pytest.approx(-1.0, abs=1e-9)  # camera 4 sees the back
    # Camera 2 is 60 degrees round: the feet vector is at 90 + 60 degrees to its direction.
    assert math.degrees(angles[1]) == pytest.approx(150.0, abs=1e-6)


@pytest.mark.parametrize("facing_deg", np.arange(0.0, 360.0, 7.5).tolist())
def test_the_pair_chosen_straddles_the_facing_direction(facing_deg: float) -> None:
    cams = ring_cameras()
    centers = [c.center for c in cams]
    left, right = feet_facing(facing_deg)
    choice = select_pair(centers, left, right)
    i, j = choice.pair
    assert choice.from_feet
    # Adjacent on the ring (60 degrees apart) and both within 60 degrees of the facing direction,
    # i.e. the pair that sees the front most squarely (ties at the camera directions allowed).
    assert angle_diff_deg(azimuth_deg(cams[i]), azimuth_deg(cams[j])) == pytest.approx(60.0)
    for k in (i, j):
        assert angle_diff_deg(azimuth_deg(cams[k]), facing_deg) <= 60.0 + 1e-6
        assert choice.frontal[k] >= 0.5 - 1e-9


@pytest.mark.parametrize("facing_deg", [10.0, 100.0, 250.0])
def test_paper_criterion_accepts_front_or_back(facing_deg: float) -> None:
    cams = ring_cameras()
    left, right = feet_facing(facing_deg)
    # Paper's criterion alone: the front pair and the mirrored back pair cost the same.
    plain = select_pair([c.center for c in cams], left, right, prefer_front=False)
    mid = [azimuth_deg(cams[k]) for k in plain.pair]
    off = min(angle_diff_deg(m, facing_deg) for m in mid)
    off_back = min(angle_diff_deg(m, facing_deg + 180.0) for m in mid)
    assert min(off, off_back) <= 60.0
    front = select_pair([c.center for c in cams], left, right, prefer_front=True)
    assert plain.score == pytest.approx(front.score, abs=1e-9)


def test_unknown_or_coincident_feet_keep_the_previous_pair() -> None:
    centers = [c.center for c in ring_cameras()]
    nan = np.full(3, np.nan)
    choice = select_pair(centers, nan, (0.1, 0.0, 0.0), previous=(2, 3))
    assert choice.pair == (2, 3) and not choice.from_feet
    assert np.isnan(choice.angles).all() and math.isnan(choice.score)
    same = select_pair(centers, (0.1, 0.2, 0.0), (0.1, 0.2, 0.3))  # one above the other
    assert not same.from_feet


def test_two_cameras_give_their_only_pair_and_bad_input_is_refused() -> None:
    cams = ring_cameras(2)
    left, right = feet_facing(90.0)
    assert set(select_pair([c.center for c in cams], left, right).pair) == {0, 1}
    with pytest.raises(ValueError, match="centers"):
        select_pair(np.zeros((3, 2)), left, right)
    with pytest.raises(ValueError, match="at least 2"):
        select_pair(np.zeros((1, 3)), left, right)


def test_a_pair_with_a_missing_camera_gives_way_to_a_complete_one() -> None:
    cams = ring_cameras()
    centers = [c.center for c in cams]
    left, right = feet_facing(30.0)  # straight between cameras 1 and 2
    assert set(select_pair(centers, left, right).pair) == {0, 1}
    here = np.array([True, False, True, True, True, True])
    choice = select_pair(centers, left, right, available=here)
    # Cameras 6 and 1 (300 and 0 degrees) see the front best without camera 2.
    assert set(choice.pair) == {5, 0}
