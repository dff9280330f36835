"""Seeded procedural motion of the body model: named scripts, driven through the IK and FK.

A script is a function of time that places *targets* in the world: the torso centroid
(root), the body pan, the torso lean, both hands and both feet, plus elbow/knee swivel
offsets. :func:`mocap.body.solve_ik` turns the targets into a :class:`~mocap.body.Pose`
(the body's own analytic IK: directions always met, distances clamped to the reachable
range), the swivels are then adjusted, and the ground truth is the forward kinematics of
that pose. So a pose is always one the model can take, and targets may be deliberately
unreachable (the ``reach`` script) without breaking anything.

Scripts (``MOTIONS``; all at 30 fps by default, seconds below):

- ``wave``: standing, swaying a little; the right hand raised beside the head, waving
  side to side at ~1.4 Hz; the left arm hanging.
- ``walk``: walking in place: feet lift alternately ~12 cm at ~1 Hz, arms swing in
  counter-phase, the root bobs, the body pan drifts +-20 degrees.
- ``turn``: turns a full 360 degrees over ``duration`` seconds (so every camera sees the
  front), with small steps and asymmetric arm positions.
- ``cross``: both hands sweep across in front of the face, crossing each other (hand-hand
  and hand-face occlusions), then drop to the chest.
- ``reach``: bends forward and reaches to the floor, overhead and sideways with straight
  arms; the hand targets lie beyond the arms' reach (unreachable goals, clamped).

Seeded variation (``seed``): subject height 1.55-1.90 m is chosen by the studio; here the
seed sets the start pan (except ``turn``, which starts facing a random camera gap), the
tempo (x0.85-1.15), phases and amplitudes (+-20 %). Frame ``t`` maps to time ``t / fps``;
a pose is a pure function of ``(script, seed, model, t)`` (IK is called without history),
so any frame can be rendered in any order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mocap.body import (
    DOF_NAMES,
    BodyModel,
    IKConfig,
    Pose,
    forward_kinematics,
    solve_ik,
)

__all__ = ["MOTIONS", "Motion"]

MOTIONS: tuple[str, ...] = ("wave", "walk", "turn", "cross", "reach")

Array = NDArray[np.float64]
_TAU = 2.0 * math.pi


def _rot_z(a: float) -> Array:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _torso_rotation(pan: float, pitch: float, roll: float) -> Array:
    """rot_z(pan) @ rot_y(pitch) @ rot_x(roll), the body model's torso convention."""
    cy, sy = math.cos(pitch), math.sin(pitch)
    cx, sx = math.cos(roll), math.sin(roll)
    ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
    return _rot_z(pan) @ ry @ rx


def _smoothstep(x: float) -> float:
    x = min(1.0, max(0.0, x))
    return x * x * (3.0 - 2.0 * x)


@dataclass(frozen=True)
class _Targets:
    """What a script asks for at one instant (world metres, radians)."""

    root: Array  # (3,) torso centroid
    pan: float
    pitch: float
    roll: float
    hands: tuple[Array, Array]  # left, right hand points, *torso frame relative to shoulder*
    feet: tuple[Array, Array]  # left, right foot points, world
    swivel: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # added per limb


class Motion:
    """A named, seeded motion script for ``model``: :meth:`pose` of any frame number.

    ``duration`` (seconds) sets the length of one full turn for ``turn``; the other
    scripts loop with their own periods. Raises ``ValueError`` for an unknown script.
    """

    def __init__(
        self,
        name: str,
        model: BodyModel,
        *,
        seed: int = 0,
        fps: float = 30.0,
        duration: float = 10.0,
    ) -> None:
        if name not in MOTIONS:
            raise ValueError(f"motion: unknown script {name!r}; expected one of {list(MOTIONS)}")
        if fps <= 0 or duration <= 0:
            raise ValueError(f"motion: fps and duration must be positive, got {fps}, {duration}")
        self.name = name
        self.model = model
        self.seed = int(seed)
        self.fps = float(fps)
        self.duration = float(duration)
        rng = np.random.default_rng([self.seed, MOTIONS.index(name), 7])
        self._tempo = float(rng.uniform(0.85, 1.15))
        self._amp = float(rng.uniform(0.8, 1.2))
        self._phase = float(rng.uniform(0.0, _TAU))
        self._pan0 = float(rng.uniform(0.0, _TAU))
        if name == "turn":  # start between two cameras of the default rig
            self._pan0 = math.radians(30.0 + 60.0 * int(rng.integers(0, 6)))
        neutral = model.neutral_pose()
        joints = forward_kinematics(model, neutral)
        self._root_z = float(neutral.root[2])
        self._foot_z = float(joints["left_foot"][2])
        self._foot_fwd = float(joints["left_foot"][0])
        self._foot_side = float(joints["left_foot"][1])
        self._hang = joints["left_hand"] - joints["left_shoulder"]  # torso frame at pan 0
        self._shoulder = (model.limb_root("left_arm"), model.limb_root("right_arm"))
        self._cache: dict[int, Pose] = {}

    # ------------------------------------------------------------------ public
    def pose(self, frame: int) -> Pose:
        """The body pose at frame ``frame`` (>= 0); a pure function of the frame number."""
        if frame < 0:
            raise ValueError(f"motion: frame must be >= 0, got {frame}")
        cached = self._cache.get(frame)
        if cached is not None:
            return cached
        targets = getattr(self, f"_{self.name}")(frame / self.fps)
        pose = self._solve(targets)
        if len(self._cache) > 4096:
            self._cache.clear()
        self._cache[frame] = pose
        return pose

    # ------------------------------------------------------------------ helpers
    def _feet(self, pan: float, lift: tuple[float, float] = (0.0, 0.0),
              fwd: tuple[float, float] = (0.0, 0.0)) -> tuple[Array, Array]:
        """Both foot points in the world: standing stance rotated by ``pan`` about the
        origin's vertical, each raised by ``lift`` and moved forward by ``fwd`` metres."""
        rz = _rot_z(pan)
        left = rz @ np.array([self._foot_fwd + fwd[0], self._foot_side, self._foot_z + lift[0]])
        right = rz @ np.array([self._foot_fwd + fwd[1], -self._foot_side, self._foot_z + lift[1]])
        return left, right

    def _hang_hand(self, side: int, forward: float = 0.0, out: float = 0.0,
                   up: float = 0.0) -> Array:
        """Hand target relative to its shoulder (torso frame) near the hanging position."""
        v = self._hang.copy()
        if side:  # right side mirrors y
            v[1] = -v[1]
        sign = 1.0 if side == 0 else -1.0
        return v + np.array([forward, sign * out, up])

    def _solve(self, tg: _Targets) -> Pose:
        torso = _torso_rotation(tg.pan, tg.pitch, tg.roll)
        head = tg.root + torso @ np.array(
            [0.0, 0.0, self.model.torso_upper + 0.5 * self.model.head_length]
        )
        hands = [
            tg.root + torso @ (self._shoulder[k] + tg.hands[k]) for k in range(2)
        ]
        points = np.stack([tg.root, head, hands[0], hands[1], tg.feet[0], tg.feet[1]])
        result = solve_ik(self.model, points, IKConfig(pan=tg.pan))
        angles = result.pose.angles.copy()
        for k, limb in enumerate(("left_arm", "right_arm", "left_leg", "right_leg")):
            angles[DOF_NAMES.index(f"{limb}_swivel")] += tg.swivel[k]
        return Pose(result.pose.root, angles)

    # ------------------------------------------------------------------ scripts
    def _wave(self, t: float) -> _Targets:
        w = _TAU * 1.4 * self._tempo
        pan = self._pan0 + 0.15 * math.sin(0.3 * t + self._phase)
        root = np.array([0.0, 0.0, self._root_z]) + 0.01 * math.sin(0.5 * t) * np.array(
            [1.0, 0.0, 0.0]
        )
        lateral = 0.14 * self._amp * math.sin(w * t + self._phase)
        right = np.array([0.12, -0.22 + lateral, 0.38 + 0.04 * math.cos(w * t)])
        left = self._hang_hand(0, forward=0.03 * math.sin(0.7 * t), out=0.02)
        return _Targets(root, pan, 0.02, 0.02 * math.sin(0.3 * t), (left, right),
                        self._feet(pan), swivel=(0.0, -1.3, 0.0, 0.0))

    def _walk(self, t: float) -> _Targets:
        w = _TAU * 1.0 * self._tempo
        s = math.sin(w * t + self._phase)
        pan = self._pan0 + math.radians(20.0) * math.sin(0.25 * t)
        lift = (0.12 * self._amp * max(0.0, s), 0.12 * self._amp * max(0.0, -s))
        fwd = (0.05 * max(0.0, s), 0.05 * max(0.0, -s))
        root = np.array([0.0, 0.0, self._root_z - 0.02 + 0.015 * abs(s)])
        swing = 0.22 * self._amp * s
        left = self._hang_hand(0, forward=-swing, out=0.02, up=0.04 * abs(s))
        right = self._hang_hand(1, forward=swing, out=0.02, up=0.04 * abs(s))
        return _Targets(root, pan, 0.04, 0.03 * s, (left, right), self._feet(pan, lift, fwd))

    def _turn(self, t: float) -> _Targets:
        pan = self._pan0 + _TAU * (t / self.duration)
        s = math.sin(_TAU * 1.5 * self._tempo * t)
        lift = (0.05 * max(0.0, s), 0.05 * max(0.0, -s))
        root = np.array([0.0, 0.0, self._root_z - 0.01])
        left = np.array([0.30, 0.18, -0.30 + 0.05 * math.sin(1.1 * t)])  # out in front, low
        right = np.array([0.25, -0.05, -0.12 + 0.05 * math.cos(0.9 * t)])  # at the chest
        return _Targets(root, pan, 0.03, 0.0, (left, right), self._feet(pan, lift),
                        swivel=(0.6, 0.4, 0.0, 0.0))

    def _cross(self, t: float) -> _Targets:
        period = 3.2 / self._tempo
        phase = (t / period + self._phase / _TAU) % 1.0
        # 0-0.7: a full sweep across the face and back; 0.7-1: hands down at the chest.
        if phase < 0.7:
            sweep = math.cos(_TAU * phase / 0.7)  # +1 own side -> -1 other side -> +1
            height = 1.0
        else:
            sweep = 1.0
            height = 1.0 - math.sin(math.pi * (phase - 0.7) / 0.3)
        pan = self._pan0 + 0.1 * math.sin(0.2 * t)
        root = np.array([0.0, 0.0, self._root_z])
        m = self.model
        face = m.torso_upper + 0.5 * m.head_length - m.shoulder_height  # above the shoulders
        reach_y = 0.20 * self._amp
        z = -0.15 + (face + 0.15) * height
        left = np.array([0.36, -m.shoulder_half_width + reach_y * sweep, z + 0.03])
        right = np.array([0.28, m.shoulder_half_width - reach_y * sweep, z - 0.02])
        return _Targets(root, pan, 0.0, 0.0, (left, right), self._feet(pan),
                        swivel=(0.8, 0.8, 0.0, 0.0))

    def _reach(self, t: float) -> _Targets:
        period = 8.0 / self._tempo
        phase = (t / period + self._phase / _TAU) % 1.0
        quarter = int(phase * 4)
        blend = _smoothstep((phase * 4 - quarter) * 2.0)  # move in the first half, hold
        far = 1.5  # metres from the shoulder: beyond any arm
        goals = (
            (np.array([far, 0.3, -far]), np.array([far, -0.3, -far]), 0.8),  # to the floor
            (np.array([0.2, 0.3, far]), np.array([0.2, -0.3, far]), 0.0),  # overhead
            (np.array([0.3, far, 0.2]), np.array([0.3, -far, 0.2]), 0.1),  # sideways
            (np.array([far, 0.2, 0.1]), np.array([far, -0.2, 0.1]), 0.3),  # forward
        )
        prev = goals[(quarter - 1) % 4]
        cur = goals[quarter]
        left = (1 - blend) * prev[0] + blend * cur[0]
        right = (1 - blend) * prev[1] + blend * cur[1]
        pitch = ((1 - blend) * prev[2] + blend * cur[2]) * self._amp
        pan = self._pan0
        # Bending: the centroid drops and the hips go back so the feet stay put.
        # (The knees bend to absorb the drop; legs stay within reach of the planted feet.)
        back = 0.05 * math.sin(pitch)
        root = _rot_z(pan) @ np.array([-back, 0.0, self._root_z - 0.2 * math.sin(pitch)])
        return _Targets(root, pan, pitch, 0.0, (left, right), self._feet(pan))
