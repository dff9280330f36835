"""The 14-part, 23-DOF articulated body of the paper (section 3.4, Fig. 14) and its FK.

World frame (see docs/ARCHITECTURE.md): right-handed, metres, Z up, floor at z = 0. At
pan 0 the subject faces +X and its left is +Y.

Skeleton
--------
The root is the torso centroid (the tracked ``torso`` point). The torso is one rigid part
carrying the neck/head, the two shoulders and the two hips; each limb is a two-link chain
(upper arm + forearm, thigh + shank) whose end carries a rigid hand or foot. The six
tracked points (:data:`POINT_NAMES`) are joints of this skeleton: ``torso`` (centroid),
``head`` (centre of the head ellipsoid), ``*_hand`` (centre of the hand capsule, on the
forearm's axis) and ``*_foot`` (centre of the foot capsule). So every tracked point is the
centre of its drawn part, which is what a blob tracker measures.

Degrees of freedom (:data:`DOF_NAMES`, 23 angles in radians, as in the paper's eq. 6)
------------------------------------------------------------------------------------
Torso (3): ``torso_pan`` turns the whole body about world +Z (0 = facing +X; the paper's
``R_x^b``); ``torso_pitch`` leans the torso axis forward (positive) or back;
``torso_roll`` leans it to the subject's right (positive) or left. The torso rotation is
``rot_z(pan) @ rot_y(pitch) @ rot_x(roll)``; its +z is the body axis (pelvis -> neck).

Each limb (5 x 4 = 20), ``<limb>`` in ``left_arm, right_arm, left_leg, right_leg``:

- ``<limb>_polar``, ``<limb>_azimuth``: the direction ``d`` from the shoulder/hip to the
  limb's end point (hand centre / ankle), as spherical angles in the torso frame around a
  per-limb *pole* that points into the body where the limb cannot go (see ``_POLES``):
  ``d = B @ (sin(polar) cos(azimuth), sin(polar) sin(azimuth), cos(polar))`` with
  ``B[:, 2]`` the pole. The chart is singular only at the pole and its antipode.
- ``<limb>_swivel``: rotation of the limb's plane (and so of the elbow/knee) about ``d``,
  right-handed about ``-d`` (counter-clockwise seen from behind the shoulder/hip looking
  along ``d``); 0 puts the elbow/knee on the side away from the pole. Set constants in
  the IK (the paper's ``R_x^{l1'}``).
- ``<limb>_offset``: angle between the upper link and ``d``, opening toward the
  elbow/knee side (law of cosines in the IK).
- ``<limb>_flex``: elbow/knee flexion, 0 = straight, positive bends the lower link back
  across ``d``.

Right limbs are the mirror image (y -> -y) of left limbs: the same angles give the
mirrored pose, so poles, swivels and signs need stating only once.

Feet stay flat: each foot's frame is ``rot_z(pan)`` in the world, the toe slightly below
the ankle so that the foot capsule rests on the floor when the ankle is at its standing
height. Hands continue the forearm (no wrist DOF). There is no neck DOF.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from mocap.layout import POINT_NAMES

__all__ = [
    "DOF_NAMES",
    "JOINT_NAMES",
    "LIMB_NAMES",
    "POINT_NAMES",
    "SEGMENTS",
    "BodyModel",
    "Joints",
    "Pose",
    "Segment",
    "forward_kinematics",
    "forward_kinematics_many",
]

Array = NDArray[np.float64]

# -- rotations (3x3, acting on column vectors: v_world = R @ v_local; radians) ------------
# Built with math on purpose: for single 3x3 matrices Python floats beat numpy's
# element-by-element array construction.

# Mirror through the body's sagittal plane (y -> -y). Conjugating a rotation by it
# (M @ R @ M) gives the rotation of the mirror-image limb, which is again proper.
_MIRROR = np.diag([1.0, -1.0, 1.0])


def rot_x(a: float) -> Array:
    """Right-handed rotation by ``a`` radians about +x."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> Array:
    """Right-handed rotation by ``a`` radians about +y."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> Array:
    """Right-handed rotation by ``a`` radians about +z."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def mirror_y(r: Array) -> Array:
    """The rotation of the mirror image (through the x-z plane) of a body rotated by ``r``."""
    return _MIRROR @ r @ _MIRROR


def euler_zxy(r: Array) -> tuple[float, float, float]:
    """Angles ``(z, x, y)`` in radians with ``r == rot_z(z) @ rot_x(x) @ rot_y(y)``.

    This is the BVH channel order ``Zrotation Xrotation Yrotation`` (each channel's rotation
    is applied in the listed order, intrinsic). ``x`` is in [-pi/2, pi/2]; at the gimbal
    lock (``|x| = pi/2``) ``y`` is set to 0 and the whole turn goes to ``z``.
    """
    sx = max(-1.0, min(1.0, float(r[2, 1])))
    x = math.asin(sx)
    if abs(sx) < 1.0 - 1e-12:
        z = math.atan2(-float(r[0, 1]), float(r[1, 1]))
        y = math.atan2(-float(r[2, 0]), float(r[2, 2]))
    else:
        # Gimbal lock: only z + y (or z - y) is determined.
        z = math.atan2(float(r[1, 0]), float(r[0, 0]))
        y = 0.0
    return z, x, y


# -- skeleton -----------------------------------------------------------------------


JOINT_NAMES: tuple[str, ...] = (
    "torso",
    "pelvis",
    "neck",
    "head",
    "head_top",
    "left_shoulder",
    "left_elbow",
    "left_wrist",
    "left_hand",
    "left_fingertip",
    "right_shoulder",
    "right_elbow",
    "right_wrist",
    "right_hand",
    "right_fingertip",
    "left_hip",
    "left_knee",
    "left_ankle",
    "left_foot",
    "left_toe",
    "right_hip",
    "right_knee",
    "right_ankle",
    "right_foot",
    "right_toe",
)
JOINT_INDEX: dict[str, int] = {name: i for i, name in enumerate(JOINT_NAMES)}
POINT_JOINTS: tuple[int, ...] = tuple(JOINT_INDEX[n] for n in POINT_NAMES)

LIMB_NAMES: tuple[str, ...] = ("left_arm", "right_arm", "left_leg", "right_leg")
_LIMB_FIELDS = ("polar", "azimuth", "swivel", "offset", "flex")
DOF_NAMES: tuple[str, ...] = ("torso_pan", "torso_pitch", "torso_roll") + tuple(
    f"{limb}_{f}" for limb in LIMB_NAMES for f in _LIMB_FIELDS
)
DOF_INDEX: dict[str, int] = {name: i for i, name in enumerate(DOF_NAMES)}
assert len(DOF_NAMES) == 23  # the paper's count; a module invariant, not input validation


def limb_slice(limb: str) -> slice:
    """The 5 angles of ``limb`` in ``Pose.angles``: polar, azimuth, swivel, offset, flex."""
    start = DOF_INDEX[f"{limb}_polar"]
    return slice(start, start + 5)


def _unit(v: tuple[float, float, float]) -> Array:
    a = np.asarray(v, dtype=np.float64)
    return a / np.linalg.norm(a)


# Poles of the limb direction charts, in the torso frame, for the LEFT limbs (right limbs
# mirror them). Each points where the limb cannot point: the arm's pole goes back, across
# and down through the trunk; the leg's goes straight back and a little across (a 90 degree
# hip extension). The antipodes (arm: forward-out-up ~25 degrees, leg: a high kick forward)
# are the only other singular directions.
_POLES: dict[str, Array] = {"arm": _unit((-0.5, -1.0, -0.5)), "leg": _unit((-1.0, -0.3, 0.0))}


def _chart_basis(pole: Array) -> Array:
    """A rotation ``B`` whose third column is ``pole`` (first column: torso -z projected)."""
    ref = np.array([0.0, 0.0, -1.0])
    e1 = ref - float(ref @ pole) * pole
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(pole, e1)
    return np.column_stack([e1, e2, pole])


CHART_BASIS: dict[str, Array] = {k: _chart_basis(p) for k, p in _POLES.items()}


class Segment(NamedTuple):
    """One drawn body part: a capsule (or, for head and torso, an ellipsoid) from joint
    ``a`` to joint ``b`` with cross-section ``radius`` in metres.

    An ellipsoid's centre is the midpoint of a-b, its long semi-axis half the a-b distance
    and its two short semi-axes ``radius``. A capsule is the set of points within
    ``radius`` of the a-b segment.
    """

    name: str
    a: str
    b: str
    radius: float

    @property
    def shape(self) -> str:
        """``"ellipsoid"`` (head, torso) or ``"capsule"`` (limbs, hands, feet)."""
        return "ellipsoid" if self.name in ("head", "torso") else "capsule"

    @property
    def ia(self) -> int:
        """Index of joint ``a`` in :data:`JOINT_NAMES`."""
        return JOINT_INDEX[self.a]

    @property
    def ib(self) -> int:
        """Index of joint ``b`` in :data:`JOINT_NAMES`."""
        return JOINT_INDEX[self.b]


# (segment, joint a, joint b, radius as a fraction of height)
_SEGMENT_TABLE: tuple[tuple[str, str, str, float], ...] = (
    ("head", "neck", "head_top", 0.046),
    ("torso", "pelvis", "neck", 0.088),
    ("left_upper_arm", "left_shoulder", "left_elbow", 0.027),
    ("left_lower_arm", "left_elbow", "left_wrist", 0.022),
    ("left_hand", "left_wrist", "left_fingertip", 0.019),
    ("right_upper_arm", "right_shoulder", "right_elbow", 0.027),
    ("right_lower_arm", "right_elbow", "right_wrist", 0.022),
    ("right_hand", "right_wrist", "right_fingertip", 0.019),
    ("left_upper_leg", "left_hip", "left_knee", 0.040),
    ("left_lower_leg", "left_knee", "left_ankle", 0.030),
    ("left_foot", "left_ankle", "left_toe", 0.021),
    ("right_upper_leg", "right_hip", "right_knee", 0.040),
    ("right_lower_leg", "right_knee", "right_ankle", 0.030),
    ("right_foot", "right_ankle", "right_toe", 0.021),
)


@dataclass(frozen=True)
class BodyModel:
    """Segment lengths of one subject, in metres.

    Build one with :meth:`from_height` (anthropometric ratios of Drillis & Contini as
    tabulated by Winter, *Biomechanics and Motor Control of Human Movement*) and override
    single fields with ``dataclasses.replace`` after measuring a calibration take.
    Vertical offsets are along the torso axis; widths are half the left-right distance.
    """

    height: float
    torso_lower: float  # torso centroid -> pelvis (hip-joint level)
    torso_upper: float  # torso centroid -> neck (chin level, base of the head ellipsoid)
    head_length: float  # neck -> head_top; the head point is the midpoint
    shoulder_height: float  # torso centroid -> shoulder joints, along the axis
    shoulder_half_width: float
    hip_half_width: float
    upper_arm: float  # shoulder -> elbow
    forearm: float  # elbow -> wrist
    hand: float  # wrist -> fingertip; the hand point is the midpoint
    thigh: float  # hip -> knee
    shank: float  # knee -> ankle
    foot: float  # ankle -> toe; the foot point is the midpoint
    ankle_height: float  # ankle above the floor when standing (foot flat)
    radius_scale: float = field(default=1.0)  # multiplies the segment radii

    @classmethod
    def from_height(cls, height_m: float = 1.7) -> BodyModel:
        """A model of a subject ``height_m`` metres tall from standard body proportions."""
        h = float(height_m)
        if not (0.5 <= h <= 2.6) or math.isnan(h):
            raise ValueError(f"height_m: expected a human height in metres (0.5-2.6), got {height_m!r}")
        hip_level, neck_level = 0.530 * h, 0.870 * h
        # The torso ellipsoid runs from the hip-joint level to the chin; the torso
        # centroid (the tracked point) is its centre.
        centroid = 0.5 * (hip_level + neck_level)
        return cls(
            height=h,
            torso_lower=centroid - hip_level,
            torso_upper=neck_level - centroid,
            head_length=h - neck_level,
            shoulder_height=0.818 * h - centroid,
            shoulder_half_width=0.5 * 0.259 * h * 0.8,  # joint centres sit inside the acromia
            hip_half_width=0.052 * h,
            upper_arm=0.186 * h,
            forearm=0.146 * h,
            hand=0.108 * h,
            thigh=0.245 * h,
            shank=0.246 * h,
            foot=0.115 * h,  # ankle to toe tip (about 3/4 of the foot's length)
            ankle_height=0.039 * h,
        )

    def __post_init__(self) -> None:
        for name in ("torso_lower", "torso_upper", "head_length", "upper_arm", "forearm",
                     "hand", "thigh", "shank", "foot", "ankle_height"):
            value = getattr(self, name)
            if not value > 0.0:
                raise ValueError(f"BodyModel.{name}: expected a positive length in metres, got {value!r}")

    # -- derived quantities -------------------------------------------------------------
    def link_lengths(self, limb: str) -> tuple[float, float]:
        """``(L1, L2)`` of the two-link chain of ``limb``: the arm ends at the hand point
        (``L2 = forearm + hand/2``), the leg at the ankle."""
        if limb.endswith("arm"):
            return self.upper_arm, self.forearm + 0.5 * self.hand
        return self.thigh, self.shank

    def limb_root(self, limb: str) -> Array:
        """Shoulder/hip position in the torso frame (metres, relative to the centroid)."""
        side = 1.0 if limb.startswith("left") else -1.0
        if limb.endswith("arm"):
            return np.array([0.0, side * self.shoulder_half_width, self.shoulder_height])
        return np.array([0.0, side * self.hip_half_width, -self.torso_lower])

    @property
    def toe_offset(self) -> Array:
        """Ankle -> toe in the foot frame: forward, dropping so the toe's capsule touches
        the floor when the ankle is at :attr:`ankle_height`."""
        radius = _SEGMENT_TABLE[10][3] * self.height * self.radius_scale
        drop = max(0.0, self.ankle_height - radius)
        drop = min(drop, 0.5 * self.foot)
        return np.array([math.sqrt(self.foot**2 - drop**2), 0.0, -drop])

    @property
    def segments(self) -> tuple[Segment, ...]:
        """The 14 drawn parts of this subject (radii scaled with its height)."""
        s = self.height * self.radius_scale
        return tuple(Segment(n, a, b, r * s) for n, a, b, r in _SEGMENT_TABLE)

    def neutral_pose(self) -> Pose:
        """Standing at the origin facing +X: arms hanging slightly away from the body with
        the elbows a little bent and pointing back, knees almost straight, feet on the floor."""
        from ._ik import neutral_pose  # the neutral limb angles are defined through the IK

        return neutral_pose(self)


SEGMENTS: tuple[Segment, ...] = BodyModel.from_height(1.7).segments
"""The 14 parts of the default 1.7 m subject (use ``BodyModel.segments`` for others)."""


@dataclass(frozen=True)
class Pose:
    """One body pose: ``root`` (3,) the torso centroid in world metres, and ``angles`` (23,)
    in radians ordered as :data:`DOF_NAMES` (documented in this module's docstring)."""

    root: Array
    angles: Array

    def __post_init__(self) -> None:
        root = np.asarray(self.root, dtype=np.float64).reshape(-1)
        angles = np.asarray(self.angles, dtype=np.float64).reshape(-1)
        if root.shape != (3,):
            raise ValueError(f"Pose.root: expected shape (3,), got {np.shape(self.root)}")
        if angles.shape != (len(DOF_NAMES),):
            raise ValueError(f"Pose.angles: expected shape (23,), got {np.shape(self.angles)}")
        object.__setattr__(self, "root", root)
        object.__setattr__(self, "angles", angles)

    @property
    def pan(self) -> float:
        """Body pan in radians about world +Z (0 = facing +X)."""
        return float(self.angles[0])

    def dof(self, name: str) -> float:
        """One angle by its :data:`DOF_NAMES` name."""
        return float(self.angles[DOF_INDEX[name]])

    def replace(self, root: Array | None = None, **dofs: float) -> Pose:
        """A copy with ``root`` and/or named angles changed: ``pose.replace(torso_pan=0.3)``."""
        angles = self.angles.copy()
        for name, value in dofs.items():
            if name not in DOF_INDEX:
                raise ValueError(f"Pose.replace: unknown DOF {name!r}; expected one of DOF_NAMES")
            angles[DOF_INDEX[name]] = value
        return Pose(self.root.copy() if root is None else root, angles)


@dataclass(frozen=True)
class Joints:
    """World positions of every joint: ``positions`` (J, 3) metres ordered as
    :data:`JOINT_NAMES`. ``frames`` (F, 3, 3) are the bone rotations the BVH export uses
    (see :data:`FRAME_NAMES`)."""

    positions: Array
    frames: Array

    @property
    def points(self) -> Array:
        """The six tracked points (6, 3) in :data:`POINT_NAMES` order."""
        return self.positions[list(POINT_JOINTS)]

    def __getitem__(self, name: str) -> Array:
        """Position (3,) of the joint called ``name``."""
        return self.positions[JOINT_INDEX[name]]


# Bone frames computed by the FK, world rotations (bone -> world).
FRAME_NAMES: tuple[str, ...] = ("torso",) + tuple(
    f"{limb}_{part}" for limb in LIMB_NAMES for part in ("upper", "lower")
) + ("left_foot", "right_foot")
FRAME_INDEX: dict[str, int] = {n: i for i, n in enumerate(FRAME_NAMES)}


def torso_rotation(pan: float, pitch: float, roll: float) -> Array:
    """Torso -> world rotation ``rot_z(pan) @ rot_y(pitch) @ rot_x(roll)``."""
    return rot_z(pan) @ rot_y(pitch) @ rot_x(roll)


def limb_frames(kind: str, polar: float, azimuth: float, swivel: float, offset: float,
                flex: float) -> tuple[Array, Array, Array]:
    """For a LEFT limb of ``kind`` ("arm"/"leg"): the goal direction ``d`` (3,) and the upper
    and lower bone rotations (3, 3), all in the torso frame. Each bone lies along its own
    -z axis; the elbow/knee bends about the bone's y axis and points along its +x."""
    chart = CHART_BASIS[kind] @ rot_z(azimuth) @ rot_y(polar)
    d = chart[:, 2].copy()
    # Flip so that the frame's -z is d, then swivel about d, then open the offset angle.
    frame = chart @ FLIP_X @ rot_z(swivel)
    upper = frame @ rot_y(-offset)
    lower = upper @ rot_y(flex)
    return d, upper, lower


FLIP_X = rot_x(math.pi).round()  # exact diag(1, -1, -1)


def forward_kinematics(model: BodyModel, pose: Pose) -> Joints:
    """World positions (J, 3) of every joint of ``model`` in ``pose`` (metres)."""
    pos, frames = forward_kinematics_many(model, pose.root[None, :], pose.angles[None, :])
    return Joints(pos[0], frames[0])


# Per limb (LIMB_NAMES order): chart basis, and the sign pattern that mirrors a rotation
# (M @ R @ M with M = diag(1, -1, 1) flips the sign of the off-diagonal y entries).
_LIMB_BASIS = np.stack([CHART_BASIS["arm"], CHART_BASIS["arm"], CHART_BASIS["leg"], CHART_BASIS["leg"]])
_MIRROR_SIGNS = np.outer([1.0, -1.0, 1.0], [1.0, -1.0, 1.0])
_LIMB_SIGNS = np.stack([np.ones((3, 3)), _MIRROR_SIGNS, np.ones((3, 3)), _MIRROR_SIGNS])


def _limb_rotations(la: Array) -> tuple[Array, Array]:
    """Upper and lower bone rotations (..., 4, 3, 3) in the torso frame for limb angles
    ``la`` (..., 4, 5); the closed-form products of :func:`limb_frames` for all limbs."""
    cos, sin = np.cos(la), np.sin(la)  # one call each: per-call overhead dominates here
    cp, ca, cs, co, cf = (cos[..., i] for i in range(5))
    sp, sa, ss, so, sf = (sin[..., i] for i in range(5))
    shape = la.shape[:-1] + (3, 3)
    a = np.empty(shape)  # rot_z(azimuth) @ rot_y(polar)
    a[..., 0, 0], a[..., 0, 1], a[..., 0, 2] = ca * cp, -sa, ca * sp
    a[..., 1, 0], a[..., 1, 1], a[..., 1, 2] = sa * cp, ca, sa * sp
    a[..., 2, 0], a[..., 2, 1], a[..., 2, 2] = -sp, 0.0, cp
    q = np.empty(shape)  # FLIP_X @ rot_z(swivel) @ rot_y(-offset)
    q[..., 0, 0], q[..., 0, 1], q[..., 0, 2] = cs * co, -ss, -cs * so
    q[..., 1, 0], q[..., 1, 1], q[..., 1, 2] = -ss * co, -cs, ss * so
    q[..., 2, 0], q[..., 2, 1], q[..., 2, 2] = -so, 0.0, -co
    upper = (_LIMB_BASIS @ a @ q) * _LIMB_SIGNS
    f = np.zeros(shape)  # rot_y(flex), mirrored for the right limbs
    f[..., 0, 0], f[..., 0, 2], f[..., 1, 1] = cf, sf, 1.0
    f[..., 2, 0], f[..., 2, 2] = -sf, cf
    lower = upper @ (f * _LIMB_SIGNS)
    return upper, lower


def forward_kinematics_many(model: BodyModel, roots: Array, angles: Array) -> tuple[Array, Array]:
    """Forward kinematics of N poses at once.

    ``roots`` (N, 3) metres and ``angles`` (N, 23) radians as in :class:`Pose`. Returns the
    joint positions (N, J, 3) in :data:`JOINT_NAMES` order and the bone rotations
    (N, F, 3, 3) in :data:`FRAME_NAMES` order (bone -> world).
    """
    roots = np.asarray(roots, dtype=np.float64)
    angles = np.asarray(angles, dtype=np.float64)
    if roots.ndim != 2 or roots.shape[1] != 3 or angles.shape != (roots.shape[0], len(DOF_NAMES)):
        raise ValueError(f"roots, angles: expected shapes (N, 3) and (N, 23), got {roots.shape} and {angles.shape}")
    n = roots.shape[0]
    cos, sin = np.cos(angles[:, :3]), np.sin(angles[:, :3])
    cz, cy, cx = cos[:, 0], cos[:, 1], cos[:, 2]  # pan, pitch, roll
    sz, sy, sx = sin[:, 0], sin[:, 1], sin[:, 2]
    torso = np.empty((n, 3, 3))  # rot_z(pan) @ rot_y(pitch) @ rot_x(roll)
    torso[:, 0, 0], torso[:, 0, 1], torso[:, 0, 2] = cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx
    torso[:, 1, 0], torso[:, 1, 1], torso[:, 1, 2] = sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx
    torso[:, 2, 0], torso[:, 2, 1], torso[:, 2, 2] = -sy, cy * sx, cy * cx
    feet = np.zeros((n, 3, 3))  # rot_z(pan): the feet stay flat, turned with the body
    feet[:, 0, 0], feet[:, 0, 1], feet[:, 1, 0], feet[:, 1, 1], feet[:, 2, 2] = cz, -sz, sz, cz, 1.0

    upper, lower = _limb_rotations(angles[:, 3:].reshape(n, 4, 5))
    g_upper = torso[:, None] @ upper  # (N, 4, 3, 3)
    g_lower = torso[:, None] @ lower
    geo = _geometry(model)
    axis = torso[:, :, 2]
    pos = np.empty((n, len(JOINT_NAMES), 3))
    pos[:, 0] = roots
    pos[:, 1] = roots - model.torso_lower * axis
    pos[:, 2] = roots + model.torso_upper * axis
    pos[:, 3] = pos[:, 2] + 0.5 * model.head_length * axis
    pos[:, 4] = pos[:, 2] + model.head_length * axis
    limb_roots = roots[:, None, :] + np.einsum("nij,kj->nki", torso, geo.limb_roots)  # (N, 4, 3)
    elbows = limb_roots - geo.l_upper[None, :, None] * g_upper[..., 2]
    down = -g_lower[..., 2]
    ends = elbows + geo.l_lower[None, :, None] * down  # wrists, ankles
    toe = feet @ geo.toe  # (N, 3)
    for k in range(4):
        base = 5 + 5 * k  # shoulder/hip index: 5, 10, 15, 20
        pos[:, base] = limb_roots[:, k]
        pos[:, base + 1] = elbows[:, k]
        pos[:, base + 2] = ends[:, k]
        if k < 2:  # hand centre and fingertip continue the forearm
            pos[:, base + 3] = ends[:, k] + 0.5 * model.hand * down[:, k]
            pos[:, base + 4] = ends[:, k] + model.hand * down[:, k]
        else:
            pos[:, base + 3] = ends[:, k] + 0.5 * toe
            pos[:, base + 4] = ends[:, k] + toe
    frames = np.empty((n, len(FRAME_NAMES), 3, 3))
    frames[:, 0] = torso
    frames[:, 1:9:2] = g_upper
    frames[:, 2:9:2] = g_lower
    frames[:, 9] = feet
    frames[:, 10] = feet
    return pos, frames


@dataclass(frozen=True)
class _Geometry:
    limb_roots: Array  # (4, 3) torso frame
    l_upper: Array  # (4,)
    l_lower: Array  # (4,) forearm (to the wrist) or shank
    toe: Array  # (3,) ankle -> toe in the foot frame


_GEOMETRY_CACHE: list[tuple[BodyModel, _Geometry]] = []


def _geometry(model: BodyModel) -> _Geometry:
    """Per-model constants of the FK, cached by identity (hashing a model costs more)."""
    for cached, geo in _GEOMETRY_CACHE:
        if cached is model:
            return geo
    geo = _Geometry(
        np.stack([model.limb_root(limb) for limb in LIMB_NAMES]),
        np.array([model.upper_arm, model.upper_arm, model.thigh, model.thigh]),
        np.array([model.forearm, model.forearm, model.shank, model.shank]),
        model.toe_offset,
    )
    _GEOMETRY_CACHE.insert(0, (model, geo))
    del _GEOMETRY_CACHE[8:]  # a few subjects at most; keep the cache small
    return geo
