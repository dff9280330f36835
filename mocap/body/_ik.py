"""Analytic inverse kinematics from the six tracked points (paper section 3.4.2, eq. 6).

Per frame, in O(1):

1. Root = the torso point. Body pan = a set constant (the paper) or, beyond the paper, an
   estimate from the left-right vectors of the hands and feet (:class:`IKConfig`).
2. Torso axis along ``head - torso`` (the paper's ``R_x^b``/``R_z^b`` formulas): with the
   pan fixed, pitch and roll follow in closed form.
3. Each limb is a two-link chain from the shoulder/hip. The goal's *direction* is always
   met; its *distance* is clamped to ``[|L1 - L2|, L1 + L2]`` (so noisy or unreachable goals
   never break continuity, paper Fig. 14 top left); the two link angles follow from the law
   of cosines; the swivel of the elbow/knee about the goal direction is a set constant.
   The leg's goal is the ankle, placed half a foot behind the foot point along the pan.

Missing points (NaN) keep the corresponding angles of ``previous`` (or of the neutral pose).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from mocap.layout import FEET, HANDS

from ._model import (
    CHART_BASIS,
    FLIP_X,
    LIMB_NAMES,
    POINT_NAMES,
    BodyModel,
    Joints,
    Pose,
    forward_kinematics,
    limb_slice,
    rot_y,
    rot_z,
)

__all__ = ["ARM_SWIVEL", "LEG_SWIVEL", "IKConfig", "IKFlags", "IKResult", "neutral_pose", "solve_ik"]

Array = NDArray[np.float64]

_TWO_PI = 2.0 * math.pi
# Below this the goal sits on the shoulder/hip and has no direction; below this sin(polar)
# the azimuth is undefined (goal along the chart's pole). Both keep the previous angle.
_TINY = 1e-9


# The chart bases as nested tuples of floats, for the scalar IK.
_BASIS_ROWS: dict[str, tuple[tuple[float, ...], ...]] = {
    k: tuple(tuple(float(v) for v in row) for row in b) for k, b in CHART_BASIS.items()
}


def _clip1(x: float) -> float:
    return -1.0 if x < -1.0 else (1.0 if x > 1.0 else x)


def _wrap_near(angle: float, reference: float) -> float:
    """``angle`` plus a multiple of 2 pi, within pi of ``reference`` (angle unwrapping)."""
    return reference + (angle - reference + math.pi) % _TWO_PI - math.pi


def swivel_for_apex(kind: str, direction: Array, apex: Array) -> float:
    """The swivel angle (radians) that puts a LEFT ``kind`` limb's elbow/knee on the side
    ``apex`` (torso frame) of the goal ``direction`` (torso frame, any length)."""
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    c = CHART_BASIS[kind].T @ d
    polar, azimuth = math.acos(_clip1(float(c[2]))), math.atan2(float(c[1]), float(c[0]))
    frame0 = CHART_BASIS[kind] @ rot_z(azimuth) @ rot_y(polar) @ FLIP_X
    a = np.asarray(apex, dtype=np.float64)
    return math.atan2(float(a @ frame0[:, 1]), float(a @ frame0[:, 0]))


# Set constants of the paper (its R_x^{i1}): with the limb hanging, the elbows point back
# and a little out, the knees forward and a little out.
_ARM_REST = np.array([0.0, math.sin(math.radians(8.0)), -math.cos(math.radians(8.0))])
_LEG_REST = np.array([0.0, 0.0, -1.0])
ARM_SWIVEL: float = swivel_for_apex("arm", _ARM_REST, np.array([-1.0, 0.25, 0.0]))
LEG_SWIVEL: float = swivel_for_apex("leg", _LEG_REST, np.array([1.0, 0.1, 0.0]))


@dataclass(frozen=True)
class IKConfig:
    """Set constants and options of :func:`solve_ik`.

    ``pan``: the constant body pan in radians (paper). ``estimate_pan``: estimate the pan
    from the hands' and feet's left-right vectors instead, when their weighted horizontal
    sum is at least ``min_lateral`` metres long (else the previous frame's pan, else
    ``pan``). ``hand_weight`` (None: the model's leg reach over its arm reach, so that an
    arm and the opposite leg swinging by the same angle cancel) and ``foot_weight`` weigh
    the two left-right vectors. ``arm_swivel``/``leg_swivel``: the elbow/knee swivel
    constants in radians (:data:`ARM_SWIVEL`/:data:`LEG_SWIVEL` by default; the same value
    gives mirrored elbows on the two sides).
    """

    pan: float = 0.0
    estimate_pan: bool = False
    min_lateral: float = 0.15
    hand_weight: float | None = None
    foot_weight: float = 1.0
    arm_swivel: float = field(default=ARM_SWIVEL)
    leg_swivel: float = field(default=LEG_SWIVEL)


@dataclass(frozen=True)
class IKFlags:
    """What :func:`solve_ik` did this frame.

    ``pan_source``: ``"constant"`` (``IKConfig.pan``), ``"estimated"`` (from hands/feet) or
    ``"previous"`` (held from the previous frame). ``clamped``: per limb (``LIMB_NAMES``
    order) whether the goal distance was outside ``[|L1-L2|, L1+L2]`` and was clamped.
    ``missing``: per tracked point (``POINT_NAMES`` order) whether it was NaN, so its
    angles were held.
    """

    pan_source: str
    clamped: tuple[bool, bool, bool, bool]
    missing: tuple[bool, bool, bool, bool, bool, bool]


@dataclass(frozen=True)
class IKResult:
    """The fitted ``pose``, its ``joints`` (forward kinematics of ``pose``) and ``flags``."""

    pose: Pose
    joints: Joints
    flags: IKFlags


def _limb_ik(
    kind: str,
    l1: float,
    l2: float,
    goal: tuple[float, float, float],
    swivel: float,
    held: Sequence[float],
) -> tuple[bool, list[float]]:
    """Angles ``[polar, azimuth, swivel, offset, flex]`` of a LEFT limb reaching toward
    ``goal`` (torso frame, relative to the shoulder/hip). ``held`` are the previous angles,
    used for the parts that ``goal`` leaves undefined. Returns (clamped, angles)."""
    gx, gy, gz = goal
    dist = math.sqrt(gx * gx + gy * gy + gz * gz)
    polar, azimuth = float(held[0]), float(held[1])
    if dist > _TINY:
        # Chart coordinates of the unit direction: B^T d.
        (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = _BASIS_ROWS[kind]
        c0 = (b00 * gx + b10 * gy + b20 * gz) / dist
        c1 = (b01 * gx + b11 * gy + b21 * gz) / dist
        c2 = (b02 * gx + b12 * gy + b22 * gz) / dist
        polar = math.acos(_clip1(c2))
        if c0 * c0 + c1 * c1 > _TINY * _TINY:
            azimuth = _wrap_near(math.atan2(c1, c0), azimuth)
    lo, hi = abs(l1 - l2), l1 + l2
    clamped = not (lo <= dist <= hi)
    reach = max(min(dist, hi), lo, _TINY)
    offset = math.acos(_clip1((l1 * l1 + reach * reach - l2 * l2) / (2.0 * l1 * reach)))
    flex = math.pi - math.acos(_clip1((l1 * l1 + l2 * l2 - reach * reach) / (2.0 * l1 * l2)))
    return clamped, [polar, azimuth, swivel, offset, flex]


def _estimate_pan(model: BodyModel, points: Array, config: IKConfig) -> float | None:
    """Pan from the left-right vectors of hands and feet, or None when too short/missing.

    Left minus right points to the subject's left; the facing direction is that turned by
    -90 degrees about +Z. Hands and feet are summed because in gait they swing in
    opposite phases, so their fore-aft parts largely cancel.
    """
    hand_weight = config.hand_weight
    if hand_weight is None:
        hand_weight = sum(model.link_lengths("left_leg")) / sum(model.link_lengths("left_arm"))
    lx = ly = 0.0
    for (left, right), weight in ((HANDS, hand_weight), (FEET, config.foot_weight)):
        v = points[left] - points[right]
        if not (math.isnan(v[0]) or math.isnan(v[1])):
            lx += weight * float(v[0])
            ly += weight * float(v[1])
    if math.hypot(lx, ly) < config.min_lateral:
        return None
    return math.atan2(ly, lx) - 0.5 * math.pi


def solve_ik(
    model: BodyModel,
    points: Array,
    config: IKConfig | None = None,
    previous: Pose | IKResult | None = None,
) -> IKResult:
    """Fit ``model`` to the six tracked ``points`` (6, 3), world metres, ``POINT_NAMES``
    order; a point with a NaN (or infinite) coordinate is not observed.

    ``config``: the set constants (default :class:`IKConfig`). ``previous``: the last
    frame's result or pose; it supplies the angles of unobserved parts and keeps azimuths
    and the pan continuous (no 2 pi jumps). Without it the neutral pose stands in.
    Closed form, O(1); raises ``ValueError`` for a wrong shape only.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.shape != (len(POINT_NAMES), 3):
        raise ValueError(f"points: expected shape ({len(POINT_NAMES)}, 3) in POINT_NAMES order, "
                         f"got {pts.shape}")
    cfg = config if config is not None else IKConfig()
    if isinstance(previous, IKResult):
        previous = previous.pose
    held = previous if previous is not None else neutral_pose(model)
    geo = _limb_geometry(model)
    # Python floats from here on: for 6 points, scalar math beats numpy's per-call overhead.
    p = pts.tolist()
    missing = tuple(not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)) for x, y, z in p)
    angles = held.angles.tolist()

    # 1. Root and pan.
    root = held.root.tolist() if missing[0] else p[0]
    if cfg.estimate_pan:
        estimate = _estimate_pan(model, pts, cfg)
        if estimate is not None:
            pan, pan_source = _wrap_near(estimate, angles[0]), "estimated"
        elif previous is not None:
            pan, pan_source = angles[0], "previous"
        else:
            pan, pan_source = cfg.pan, "constant"
    else:
        pan, pan_source = cfg.pan, "constant"
    angles[0] = pan
    cz, sz = math.cos(pan), math.sin(pan)

    # 2. Torso axis along head - torso, expressed in the panned frame (paper's R^b).
    if not (missing[0] or missing[1]):
        ax, ay, az = p[1][0] - p[0][0], p[1][1] - p[0][1], p[1][2] - p[0][2]
        norm = math.sqrt(ax * ax + ay * ay + az * az)
        if norm > _TINY:
            ux, uy = (cz * ax + sz * ay) / norm, (-sz * ax + cz * ay) / norm
            angles[2] = -math.asin(_clip1(uy))  # roll
            angles[1] = math.atan2(ux, az / norm)  # pitch
    cy, sy = math.cos(angles[1]), math.sin(angles[1])
    cx, sx = math.cos(angles[2]), math.sin(angles[2])
    # Torso -> world rotation rot_z(pan) @ rot_y(pitch) @ rot_x(roll), by rows.
    t00, t01, t02 = cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx
    t10, t11, t12 = sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx
    t20, t21, t22 = -sy, cy * sx, cy * cx

    # 3. The four limbs, each solved in the torso frame (right limbs mirrored to left).
    toe_x, toe_z = geo.toe_half
    clamped = [False, False, False, False]
    for k, (kind, base, (rx, ry, rz), (l1, l2)) in enumerate(geo.limbs):
        swivel = cfg.arm_swivel if kind == "arm" else cfg.leg_swivel
        if missing[2 + k]:
            angles[base + 2] = swivel
            continue
        gx, gy, gz = p[2 + k]
        if kind == "leg":  # the goal is the ankle, half a flat foot behind the foot point
            gx, gy, gz = gx - cz * toe_x, gy - sz * toe_x, gz - toe_z
        wx, wy, wz = gx - root[0], gy - root[1], gz - root[2]
        # torso^T @ w - limb root; y mirrored for the right limbs (ry is already mirrored).
        lx = t00 * wx + t10 * wy + t20 * wz - rx
        ly = t01 * wx + t11 * wy + t21 * wz - ry
        lz = t02 * wx + t12 * wy + t22 * wz - rz
        if k % 2:
            ly = -ly
        clamped[k], values = _limb_ik(kind, l1, l2, (lx, ly, lz), swivel, angles[base:base + 5])
        angles[base:base + 5] = values

    pose = Pose(np.array(root, dtype=np.float64), np.array(angles))
    flags = IKFlags(pan_source, tuple(clamped), missing)  # type: ignore[arg-type]
    return IKResult(pose, forward_kinematics(model, pose), flags)


@dataclass(frozen=True)
class _LimbGeometry:
    # Per limb: kind, index of its first angle, shoulder/hip in the torso frame, (L1, L2).
    limbs: tuple[tuple[str, int, tuple[float, float, float], tuple[float, float]], ...]
    toe_half: tuple[float, float]  # half the ankle -> toe offset: forward, up
    neutral: Pose


_CACHE: list[tuple[BodyModel, _LimbGeometry]] = []


def _limb_geometry(model: BodyModel) -> _LimbGeometry:
    """Per-model constants of the IK, cached by identity (hashing a model costs more)."""
    for cached, geo in _CACHE:
        if cached is model:
            return geo
    limbs = []
    for limb in LIMB_NAMES:
        r = model.limb_root(limb)
        limbs.append((
            "arm" if limb.endswith("arm") else "leg",
            limb_slice(limb).start,
            (float(r[0]), float(r[1]), float(r[2])),
            model.link_lengths(limb),
        ))
    toe = model.toe_offset
    geo = _LimbGeometry(tuple(limbs), (0.5 * float(toe[0]), 0.5 * float(toe[2])), _neutral_pose(model))
    _CACHE.insert(0, (model, geo))
    del _CACHE[8:]  # a few subjects at most; keep the cache small
    return geo


def neutral_pose(model: BodyModel) -> Pose:
    """Standing upright at the origin facing +X (see :func:`_neutral_pose`); cached."""
    return _limb_geometry(model).neutral


def _neutral_pose(model: BodyModel) -> Pose:
    """Standing upright at the origin facing +X, arms hanging 8 degrees out with the elbows
    bent 15 degrees, knees bent 4 degrees; root height puts the ankles at
    ``model.ankle_height`` so the feet rest on the floor."""
    angles = np.zeros(23)
    for limb in LIMB_NAMES:
        kind = "arm" if limb.endswith("arm") else "leg"
        l1, l2 = model.link_lengths(limb)
        flex = math.radians(15.0 if kind == "arm" else 4.0)
        reach = math.sqrt(l1 * l1 + l2 * l2 + 2.0 * l1 * l2 * math.cos(flex))
        direction = _ARM_REST if kind == "arm" else _LEG_REST
        swivel = ARM_SWIVEL if kind == "arm" else LEG_SWIVEL
        g = direction * reach
        _, values = _limb_ik(kind, l1, l2, (float(g[0]), float(g[1]), float(g[2])), swivel, [0.0] * 5)
        angles[limb_slice(limb)] = values
    l1, l2 = model.link_lengths("left_leg")
    reach = math.sqrt(l1 * l1 + l2 * l2 + 2.0 * l1 * l2 * math.cos(math.radians(4.0)))
    root_z = model.ankle_height + reach + model.torso_lower
    return Pose(np.array([0.0, 0.0, root_z]), angles)
