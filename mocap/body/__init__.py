"""The 14-part, 23-DOF body model of the paper (section 3.4, Fig. 14).

Forward kinematics, analytic two-link IK from the six tracked points, a causal filter for
those points, exports (BVH, JSON, CSV, TRC) and drawing. Pure functions on numpy arrays.
World frame: metres, Z up, floor z = 0, the subject faces +X at pan 0. See
docs/body-model.md.
"""

from __future__ import annotations

from ._calibrate import CalibrationReport, calibrate_model
from ._draw import Projector, draw_body
from ._export import (
    BVH_JOINTS,
    bvh_text,
    read_points_csv,
    read_points_json,
    write_bvh,
    write_points_csv,
    write_points_json,
    write_trc,
)
from ._filter import FilterOutput, LagReport, PointFilter, measure_lag
from ._ik import ARM_SWIVEL, LEG_SWIVEL, IKConfig, IKFlags, IKResult, solve_ik
from ._model import (
    DOF_NAMES,
    JOINT_NAMES,
    LIMB_NAMES,
    POINT_NAMES,
    SEGMENTS,
    BodyModel,
    Joints,
    Pose,
    Segment,
    forward_kinematics,
    forward_kinematics_many,
)

__all__ = [
    "ARM_SWIVEL",
    "BVH_JOINTS",
    "BodyModel",
    "CalibrationReport",
    "DOF_NAMES",
    "FilterOutput",
    "IKConfig",
    "IKFlags",
    "IKResult",
    "JOINT_NAMES",
    "Joints",
    "LEG_SWIVEL",
    "LIMB_NAMES",
    "LagReport",
    "POINT_NAMES",
    "PointFilter",
    "Pose",
    "Projector",
    "SEGMENTS",
    "Segment",
    "bvh_text",
    "calibrate_model",
    "draw_body",
    "forward_kinematics",
    "forward_kinematics_many",
    "measure_lag",
    "read_points_csv",
    "read_points_json",
    "solve_ik",
    "write_bvh",
    "write_points_csv",
    "write_points_json",
    "write_trc",
]
