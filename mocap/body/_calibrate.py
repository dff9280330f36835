"""Segment lengths from a short calibration take of the six tracked points.

Six points cannot separate the upper arm from the forearm, so the model keeps the
anthropometric ratios *within* each chain and scales three things independently:

- the body height, from the rigid head-torso distance (always observable);
- the arms, from the largest hand-to-hand span (the take should contain a T-pose: arms
  straight out to the sides);
- the legs, from the largest torso-to-foot distance (standing with straight legs).

Large percentiles (not maxima) are used so a few noisy frames do not inflate the lengths,
and an estimate that the take cannot support (too few frames with both points seen) falls
back to the height's proportions.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import NDArray

from mocap.layout import HEAD, LEFT_FOOT, LEFT_HAND, N_POINTS, RIGHT_FOOT, RIGHT_HAND, TORSO

from ._model import BodyModel

__all__ = ["CalibrationReport", "calibrate_model"]

Array = NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class CalibrationReport:
    """What :func:`calibrate_model` measured (metres; None = not measurable from the take)."""

    height: float
    head_torso: float
    hand_span: float | None
    torso_foot: float | None
    arm_scale: float
    leg_scale: float
    frames_used: int


def calibrate_model(
    points: Array, *, percentile: float = 98.0, min_frames: int = 5
) -> tuple[BodyModel, CalibrationReport]:
    """Fit a :class:`BodyModel` to a calibration take ``points`` (N, 6, 3) world metres in
    ``POINT_NAMES`` order, NaN = not observed (see the module docstring for what the take
    should contain). Returns the model and what was measured. Raises ``ValueError`` when
    the head-torso distance is seen in fewer than ``min_frames`` frames."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 3 or pts.shape[1:] != (N_POINTS, 3):
        raise ValueError(
            f"points: expected shape (N, {N_POINTS}, 3) in POINT_NAMES order, got {pts.shape}")

    def distances(a: int, b: int) -> Array:
        d = np.linalg.norm(pts[:, a] - pts[:, b], axis=1)
        return d[np.isfinite(d)]

    head_torso = distances(HEAD, TORSO)
    if len(head_torso) < min_frames:
        raise ValueError(
            f"points: the head-torso distance is seen in {len(head_torso)} frames, "
            f"expected at least {min_frames}"
        )
    # The head point sits torso_upper + head_length / 2 above the centroid, rigidly.
    unit = BodyModel.from_height(1.0)
    head = float(np.median(head_torso))
    height = head / (unit.torso_upper + 0.5 * unit.head_length)
    model = BodyModel.from_height(height)

    span_d = distances(LEFT_HAND, RIGHT_HAND)
    span = float(np.percentile(span_d, percentile)) if len(span_d) >= min_frames else None
    legs = np.concatenate([distances(LEFT_FOOT, TORSO), distances(RIGHT_FOOT, TORSO)])
    leg = float(np.percentile(legs, percentile)) if len(legs) >= min_frames else None
    arm_scale = leg_scale = 1.0
    if span is not None:
        # T-pose: span = 2 (shoulder half width + s (L1 + L2)), solved for the scale s.
        s = (0.5 * span - model.shoulder_half_width) / sum(model.link_lengths("left_arm"))
        arm_scale = s if math.isfinite(s) and s > 0.3 else 1.0
    if leg is not None:
        # Straight hanging leg: torso -> hip (0, w, -lower), hip -> ankle (0, 0, -s L),
        # ankle -> foot point (half the toe offset, forward and down).
        half_toe = 0.5 * model.toe_offset
        vertical2 = leg**2 - half_toe[0] ** 2 - model.hip_half_width**2
        if vertical2 > 0:
            s = (math.sqrt(vertical2) - model.torso_lower + half_toe[2]) / (model.thigh + model.shank)
            leg_scale = s if math.isfinite(s) and s > 0.3 else 1.0
    model = dataclasses.replace(
        model,
        upper_arm=model.upper_arm * arm_scale,
        forearm=model.forearm * arm_scale,
        hand=model.hand * arm_scale,
        thigh=model.thigh * leg_scale,
        shank=model.shank * leg_scale,
    )
    report = CalibrationReport(height, head, span, leg, arm_scale, leg_scale, int(len(pts)))
    return model, report
