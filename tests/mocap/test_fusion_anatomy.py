"""Body-model corrections of the fused points: rigid head-torso distance, prediction drift."""

from __future__ import annotations

import numpy as np

from mocap.body import BodyModel
from mocap.fusion._anatomy import head_to_torso, limit_drift, rigid_torso


def test_head_to_torso_is_the_models_rigid_distance() -> None:
    model = BodyModel.from_height(1.7)
    # Torso centroid at 0.700 H, chin at 0.870 H, head centre halfway to the top (0.935 H).
    assert abs(head_to_torso(model) - 0.235 * 1.7) < 1e-9


def test_rigid_torso_removes_the_error_along_the_head_torso_axis() -> None:
    rng = np.random.default_rng(3)
    head = np.array([0.2, -0.1, 1.6])
    axis = np.array([0.3, 0.0, -1.0]) / np.linalg.norm([0.3, 0.0, -1.0])  # leaning
    torso = head + 0.437 * axis
    points = np.vstack([torso, head, rng.normal(size=(4, 3))])
    measured = np.ones(6, dtype=bool)
    # The measured torso is 30 mm off along the axis (lifted by the shoulders): corrected.
    noisy = points.copy()
    noisy[0] = torso - 0.030 * axis
    out = rigid_torso(noisy, measured, 0.437)
    np.testing.assert_allclose(out[0], torso, atol=1e-9)
    np.testing.assert_array_equal(out[1:], noisy[1:])
    # Off across the axis: the across component (angle) stays, the length is fixed.
    side = np.cross(axis, (0.0, 1.0, 0.0))
    noisy[0] = torso + 0.020 * side
    out = rigid_torso(noisy, measured, 0.437)
    assert abs(np.linalg.norm(out[0] - head) - 0.437) < 1e-9
    assert np.linalg.norm(out[0] - torso) < 0.021
    # Head not measured this frame: unchanged (and the input is never modified).
    keep = measured.copy()
    keep[1] = False
    np.testing.assert_array_equal(rigid_torso(noisy, keep, 0.437), noisy)
    assert np.linalg.norm(noisy[0] - torso) > 0.019


def test_limit_drift_clamps_unmeasured_predictions_and_the_floor() -> None:
    anchor = np.full((6, 3), np.nan)
    anchor[4] = (0.0, 0.1, 0.06)
    predicted = np.zeros((6, 3))
    predicted[:, 2] = 1.0
    predicted[4] = (0.5, 0.1, -0.3)  # a lost foot extrapolated 0.6 m away, under the floor
    predicted[5] = (0.0, 0.0, -0.05)
    predicted[3] = np.nan
    out = limit_drift(predicted, anchor, 0.15)
    step = predicted[4] - anchor[4]
    expected = anchor[4] + step * (0.15 / np.linalg.norm(step))  # 0.15 m towards it ...
    expected[2] = max(expected[2], 0.0)  # ... and not under the floor
    np.testing.assert_allclose(out[4], expected, atol=1e-12)
    assert np.linalg.norm(out[4] - anchor[4]) <= 0.15 + 1e-9
    assert out[5, 2] == 0.0 and out[4, 2] >= 0.0
    np.testing.assert_array_equal(out[:3], predicted[:3])  # no anchor: only the floor applies
    assert np.isnan(out[3]).all()


def test_rigid_torso_puts_the_torso_against_the_head_feet_line() -> None:
    """Studio truth: the wave (one arm hangs beside the torso, which pulls the silhouette's
    torso region 30 mm sideways in every frame) and the cross (arms folded in front of the
    chest pull it 22 mm forward). With the body's right-to-left direction given, a torso
    measured that far off comes back within 8 mm of the truth (the model's own offsets
    from the head-feet line: sideways ~0, 27-33 mm behind); without the direction, or with
    a foot unmeasured, or with the feet one in front of the other (the fitted figure's
    pan is unreliable then), only the distance rule applies."""
    from mocap.body import JOINT_NAMES
    from mocap.studio import Studio

    left, right = JOINT_NAMES.index("left_shoulder"), JOINT_NAMES.index("right_shoulder")
    measured = np.ones(6, dtype=bool)
    one_foot = np.array([1, 1, 1, 1, 0, 1], dtype=bool)
    for motion, frames in (("wave", (0, 20, 45)), ("cross", (0, 30))):
        studio = Studio(cameras=2, motion=motion, seed=0, frames=60)
        for frame in frames:
            truth = studio.ground_truth(frame)
            side = truth.joints[left] - truth.joints[right]
            unit = side / np.linalg.norm(side)
            forward = np.cross(unit, (0.0, 0.0, 1.0))
            noisy = truth.points.copy()
            noisy[0] += 0.030 * unit if motion == "wave" else 0.022 * forward
            out = rigid_torso(noisy, measured, 0.437, side=side)
            assert np.linalg.norm(out[0] - truth.points[0]) < 0.008, (motion, frame)
            np.testing.assert_array_equal(out[1:], noisy[1:])
            for kept, direction in ((measured, None), (one_foot, side)):
                plain = rigid_torso(noisy, kept, 0.437, side=direction)
                assert np.linalg.norm(plain[0] - truth.points[0]) > 0.018
            # The feet one behind the other (as in a stride): gated off.
            stride = noisy.copy()
            stride[4, :2] = stride[5, :2] + 0.3 * forward[:2]
            plain = rigid_torso(stride, measured, 0.437, side=side)
            assert np.linalg.norm(plain[0] - truth.points[0]) > 0.018
