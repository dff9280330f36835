"""The synthetic studio: rig, rendering, masks, visibility and motion scripts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mocap.body import POINT_NAMES, forward_kinematics
from mocap.studio import (
    MOTIONS,
    NoiseTable,
    Studio,
    bgr_to_yuyv,
    default_rig,
    read_frame_index,
    yuyv_to_bgr,
)

HAND_POINTS = (POINT_NAMES.index("left_hand"), POINT_NAMES.index("right_hand"))


@pytest.fixture(scope="module")
def cross_studio() -> Studio:
    return Studio(6, "cross", seed=3, frames=120)


def _chroma(bgr: np.ndarray) -> np.ndarray:
    bgr = np.asarray(bgr, dtype=np.float64)
    return bgr[..., :2] / bgr.sum(axis=-1, keepdims=True)


def test_default_rig_is_a_circle_looking_at_the_subject() -> None:
    rig = default_rig(6)
    assert rig.names == [f"cam{i:02d}" for i in range(1, 7)]
    centers = rig.centers
    np.testing.assert_allclose(np.hypot(centers[:, 0], centers[:, 1]), 3.0, atol=1e-12)
    angles = np.degrees(np.arctan2(centers[:, 1], centers[:, 0]))
    wrapped = (angles - np.arange(0, 360, 60) + 180) % 360 - 180  # camera i at 60 i degrees
    np.testing.assert_allclose(wrapped, 0.0, atol=1e-9)
    # The subject's centre projects to the image centre of every camera.
    uv = rig.project(np.array([[0.0, 0.0, 1.2]]))[:, 0]
    np.testing.assert_allclose(uv, np.tile([159.5, 119.5], (6, 1)), atol=1e-9)
    assert len(default_rig(2)) == 2 and len(default_rig(8)) == 8
    with pytest.raises(ValueError, match="2 to 8"):
        default_rig(9)


def test_render_shapes_and_determinism() -> None:
    a = Studio(4, "wave", seed=1)
    b = Studio(4, "wave", seed=1)
    va, vb = a.render(2, 17), b.render("cam03", 17)
    assert va.bgr.shape == (240, 320, 3) and va.bgr.dtype == np.uint8
    assert va.yuyv.shape == (240, 320, 2) and va.yuyv.dtype == np.uint8
    assert va.part_ids.shape == (240, 320)
    assert np.array_equal(va.bgr, vb.bgr) and np.array_equal(va.part_ids, vb.part_ids)
    np.testing.assert_array_equal(va.yuyv, bgr_to_yuyv(va.bgr))
    # Another seed is another subject/room/noise.
    assert not np.array_equal(Studio(4, "wave", seed=2).render(2, 17).bgr, va.bgr)
    # Consecutive frames get different noise even where nothing moves (background).
    bg = va.part_ids == 0
    diff = a.render(2, 18).bgr.astype(int) - va.bgr.astype(int)
    assert np.abs(diff[bg]).mean() > 0.5


def test_yuyv_round_trip_is_close() -> None:
    view = Studio(2, "turn", seed=0, noise=0.0).render(0, 0)
    back = yuyv_to_bgr(view.yuyv)
    # 4:2:2 chroma subsampling and rounding: small mean error on smooth content.
    assert np.abs(back.astype(int) - view.bgr.astype(int)).mean() < 4.0
    with pytest.raises(ValueError, match="even width"):
        bgr_to_yuyv(np.zeros((4, 5, 3), np.uint8))


def test_background_is_textured_and_cameras_differ_in_look() -> None:
    studio = Studio(6, "turn", seed=0)
    bg = studio.background(0).astype(np.float64)
    assert bg.std() > 15.0  # not a flat grey
    # Same room, different exposure/white balance: mean colours differ between cameras.
    means = np.array([studio.background(c).reshape(-1, 3).mean(axis=0) for c in range(6)])
    assert np.ptp(means, axis=0).max() > 5.0


def test_noise_table_statistics() -> None:
    table = NoiseTable((320, 240), 3.0, seed=5)
    img = np.full((240, 320, 3), 128, np.uint8)
    table.add(img, 7)
    d = img.astype(np.float64) - 128
    assert abs(d.mean()) < 0.1 and 2.7 < d.std() < 3.3


@pytest.mark.parametrize("distorted", [False, True])
def test_every_body_pixel_has_its_parts_colour(distorted: bool) -> None:
    # Without noise, each pixel's chromaticity is exactly its part's (shading only scales
    # intensity): the part-id buffer covers precisely what each part's colours drew.
    from mocap.geometry import CameraGroup

    rig = default_rig(6)
    if distorted:
        rig = CameraGroup(c.replace(dist=np.array([-0.25, 0.08, 0.001, -0.001, 0.0]))
                          for c in rig)
    studio = Studio(rig, "cross", seed=1, frames=90, noise=0.0)
    for t in (0, 30, 60):
        for c in range(6):
            view = studio.render(c, t)
            body = view.part_ids > 0
            expected = _chroma(studio._colors[c][view.part_ids[body]])
            # 0.01: uint8 rounding of dark shading layers.
            assert np.abs(_chroma(view.bgr[body]) - expected).max() < 0.01


def test_part_ids_match_drawing_and_skin_mask(cross_studio: Studio) -> None:
    view = cross_studio.render(0, 10)
    names = cross_studio.part_names
    assert set(np.unique(view.part_ids)) <= set(range(len(names) + 1))
    # Each part shows its own colour family: head pixels are skin, torso pixels are not.
    head = view.part_ids == 1 + names.index("head")
    torso = view.part_ids == 1 + names.index("torso")
    assert head.sum() > 50 and torso.sum() > 500
    skin_rg = _chroma(cross_studio._colors[0][1 + names.index("head")])
    assert np.abs(_chroma(view.bgr[head]) - skin_rg).max(axis=1).mean() < 0.02
    assert np.abs(_chroma(view.bgr[torso]) - skin_rg).max(axis=1).mean() > 0.05
    np.testing.assert_array_equal(view.skin_mask, np.isin(view.part_ids, cross_studio.skin_parts))
    # The part-id-only path (a fresh studio: no cached buffer) draws the same buffer.
    fresh = Studio(6, "cross", seed=3, frames=120)
    np.testing.assert_array_equal(fresh.part_ids(0, 10), view.part_ids)


def _check_visible_hands_on_skin(studio: Studio, frames: range) -> int:
    names = studio.part_names
    checked = 0
    for t in frames:
        truth = studio.ground_truth(t)
        for c in range(len(studio.cameras)):
            view = studio.render(c, t)
            skin_rg = _chroma(studio._colors[c][1 + names.index("left_hand")])
            for k in HAND_POINTS:
                if not truth.visible[c, k]:
                    continue
                x, y = (int(round(v)) for v in truth.uv[c, k])
                assert view.skin_mask[y, x]
                # The pixel's chromaticity is the (camera-adjusted) skin tone's, despite
                # shading and noise (tolerance 0.03 in normalised r, g).
                assert np.abs(_chroma(view.bgr[y, x]) - skin_rg).max() < 0.03
                checked += 1
    return checked


def test_visible_hands_lie_on_skin_pixels(cross_studio: Studio) -> None:
    assert _check_visible_hands_on_skin(cross_studio, range(0, 120, 7)) > 100


@pytest.mark.parametrize("motion", [m for m in MOTIONS if m != "cross"])
def test_visible_hands_on_skin_in_every_motion(motion: str) -> None:
    studio = Studio(6, motion, seed=7, frames=150)
    assert _check_visible_hands_on_skin(studio, range(0, 150, 25)) > 20


def test_distorted_cameras_keep_truth_consistent() -> None:
    from mocap.geometry import CameraGroup

    rig = CameraGroup(c.replace(dist=np.array([-0.25, 0.08, 0.001, -0.001, 0.0]))
                      for c in default_rig(4))
    studio = Studio(rig, "cross", seed=1, frames=60)
    truth = studio.ground_truth(20)
    np.testing.assert_allclose(truth.uv, rig.project(truth.points), atol=1e-12)
    assert _check_visible_hands_on_skin(studio, range(0, 60, 10)) > 10


def test_cross_motion_occludes_and_visibility_follows_the_id_buffer(cross_studio: Studio) -> None:
    occluded = 0
    for t in range(0, 120, 5):
        truth = cross_studio.ground_truth(t)
        assert truth.in_view.all()  # the subject stays in every camera's image
        for c in range(6):
            ids = cross_studio.part_ids(c, t)
            for k in range(6):
                x, y = (int(round(v)) for v in truth.uv[c, k])
                own = 1 + cross_studio.part_names.index(POINT_NAMES[k])
                assert truth.visible[c, k] == (ids[y, x] == own)
        occluded += int((~truth.visible[:, list(HAND_POINTS) + [1]]).sum())
    assert occluded > 20  # hands crossing the face and each other really hide things


def test_ground_truth_is_forward_kinematics_and_projection() -> None:
    studio = Studio(3, "walk", seed=4)
    truth = studio.ground_truth(23)
    joints = forward_kinematics(studio.model, truth.pose)
    np.testing.assert_allclose(truth.points, joints.points, atol=1e-12)
    np.testing.assert_allclose(truth.uv, studio.cameras.project(truth.points), atol=1e-12)
    assert truth.time == pytest.approx(23 / 30)
    np.testing.assert_array_equal(studio.points(23), truth.points)
    views = studio.views(23)
    assert len(views) == 3
    np.testing.assert_array_equal(views[2].bgr, studio.render(2, 23).bgr)


@pytest.mark.parametrize("motion", MOTIONS)
def test_motions_keep_feet_on_floor_and_subject_in_view(motion: str) -> None:
    studio = Studio(6, motion, seed=2, frames=90)
    lowest = []
    for t in range(0, 90, 6):
        truth = studio.ground_truth(t)
        assert np.isfinite(truth.points).all()
        assert truth.in_view.all(), f"{motion} frame {t}: a point leaves an image"
        lowest.append(truth.joints[:, 2].min())
        # Segment lengths are the model's: the pose is one the body can take.
        upper = np.linalg.norm(truth.joints[6] - truth.joints[5])
        assert upper == pytest.approx(studio.model.upper_arm, abs=1e-9)
    # Some foot rests on (or just above) the floor in every checked frame.
    assert max(lowest) < 0.05 and min(lowest) > -0.01


def test_turn_makes_a_full_revolution() -> None:
    studio = Studio(6, "turn", seed=0, frames=120)
    pans = np.unwrap([studio.pose(t).pan for t in range(120)])
    assert pans[-1] - pans[0] == pytest.approx(2 * math.pi * 119 / 120, abs=1e-6)
    # Every camera sees the subject's face (head visible and facing it) at some point.
    faced = np.zeros(6, bool)
    for t in range(0, 120, 4):
        pan = studio.pose(t).pan
        facing = np.array([math.cos(pan), math.sin(pan)])
        to_cam = studio.cameras.centers[:, :2] / 3.0
        faced |= to_cam @ facing > 0.9
    assert faced.all()


def test_reach_has_unreachable_goals() -> None:
    from mocap.body import solve_ik

    studio = Studio(2, "reach", seed=0)
    # Arms are fully stretched (elbow flex ~0) while reaching for out-of-range targets.
    flexes = [studio.pose(t).dof("left_arm_flex") for t in range(0, 240, 10)]
    assert min(flexes) < 1e-6
    # The IK applied to the motion's own targets reports clamping at those frames.
    motion = studio.motion
    tg = motion._reach(60 / 30.0)
    assert np.linalg.norm(tg.hands[0]) > sum(studio.model.link_lengths("left_arm"))
    truth = studio.ground_truth(60)
    assert solve_ik(studio.model, truth.points).pose is not None


def test_frame_mark_and_mark_part() -> None:
    studio = Studio(2, "wave", seed=0, mark=True)
    view = studio.render(1, 1234)
    assert read_frame_index(view.bgr) == 1234
    assert (view.part_ids[-4:, :88] == 255).all()
    assert read_frame_index(Studio(2, "wave", seed=0).render(1, 5).bgr) is None


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="unknown script"):
        Studio(2, "dance")
    studio = Studio(2, "wave")
    with pytest.raises(ValueError, match="out of range"):
        studio.render(2, 0)
    with pytest.raises(ValueError, match="not in this studio"):
        studio.render("cam09", 0)
    with pytest.raises(ValueError, match="frame must be >= 0"):
        studio.render(0, -1)


def test_bvh_drives_the_studio_exactly(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from mocap.body import write_bvh
    from mocap.studio import BvhMotion, read_bvh

    studio = Studio(3, "cross", seed=3, frames=20)
    path = write_bvh(tmp_path / "take.bvh", studio.model, [studio.pose(t) for t in range(20)],
                     30.0)
    data = read_bvh(path)
    assert data.frames == 20 and data.fps == pytest.approx(30.0, rel=1e-6)
    motion = BvhMotion.from_file(path)
    assert motion.fps == 30.0 and motion.name == "bvh:take.bvh"
    replay = Studio(3, motion, seed=3, frames=20)
    for t in (0, 7, 19):
        # The writer prints 6 decimals of cm and degrees: positions agree to ~1e-7 m.
        np.testing.assert_allclose(replay.joints(t).positions, studio.joints(t).positions,
                                   atol=1e-6)
        assert np.array_equal(replay.render(1, t).part_ids, studio.render(1, t).part_ids)
    # Looping past the end of the take; a 15 fps studio shows every other BVH frame.
    np.testing.assert_allclose(motion.joint_positions(20), motion.joint_positions(0))
    half = BvhMotion(data, fps=15.0)
    np.testing.assert_allclose(half.joint_positions(3), motion.joint_positions(6))
    # The truth's angles are the IK fit of the points: its FK reproduces the points, and
    # all angles but the free elbow/knee swivels are the original ones.
    truth = replay.ground_truth(7)
    fit = forward_kinematics(replay.model, truth.pose).points
    assert np.abs(fit - truth.points).max() < 1e-6
    from mocap.body import DOF_NAMES

    keep = [i for i, n in enumerate(DOF_NAMES) if not n.endswith("swivel")]
    diff = truth.pose.angles[keep] - studio.pose(7).angles[keep]
    np.testing.assert_allclose(np.angle(np.exp(1j * diff)), 0.0, atol=1e-6)  # modulo 2 pi


def test_bvh_errors(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from mocap.studio import BvhMotion, read_bvh

    with pytest.raises(FileNotFoundError):
        read_bvh(tmp_path / "none.bvh")
    foreign = tmp_path / "foreign.bvh"
    foreign.write_text(
        "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 6 Xposition Yposition Zposition "
        "Zrotation Xrotation Yrotation\n  End Site\n  {\n    OFFSET 0 10 0\n  }\n}\n"
        "MOTION\nFrames: 1\nFrame Time: 0.0333333\n0 90 0 0 0 0\n"
    )
    data = read_bvh(foreign)
    np.testing.assert_allclose(data.positions(0), [[0, 90, 0], [0, 100, 0]])
    with pytest.raises(ValueError, match="no joint for"):
        BvhMotion(data)
    broken = tmp_path / "broken.bvh"
    broken.write_text(foreign.read_text().replace("0 90 0 0 0 0", "0 90 0"))
    with pytest.raises(ValueError, match="expected 6 values"):
        read_bvh(broken)
