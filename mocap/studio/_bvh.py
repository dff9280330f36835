"""Drive the studio's figure from a BVH file (as written by :func:`mocap.body.write_bvh`).

:func:`read_bvh` is a small, general BVH parser (HIERARCHY with ROOT/JOINT/End Site,
OFFSET, CHANNELS in any order; MOTION with ``Frames`` and ``Frame Time``) plus forward
kinematics: each joint's local rotation is the product of its rotation channels in the
order listed (intrinsic), world rotation ``R = R_parent @ R_local``, world position
``p = p_parent + R_parent @ offset`` (the root adds its position channels).

:class:`BvhMotion` maps the BVH joints to our :data:`~mocap.body.JOINT_NAMES` through
:data:`mocap.body.BVH_JOINTS` (so it reads *our* BVH files: Y up, facing +Z, centimetres by
default, converted back to our Z-up metres) and gives the studio exact joint positions per
frame. Its ``pose(frame)`` (the ground truth's angles) is the body IK's fit of the six
tracked points, because a BVH carries bone rotations rather than our 23 angles; the points
and joints in the ground truth are the BVH's own.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from mocap.body import (
    BVH_JOINTS,
    JOINT_NAMES,
    POINT_NAMES,
    BodyModel,
    IKConfig,
    Pose,
    solve_ik,
)

__all__ = ["BvhData", "BvhMotion", "read_bvh"]

Array = NDArray[np.float64]
_TO_Y_UP = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])


@dataclass
class _Node:
    name: str  # "Joint" or "Parent/End Site"
    parent: int | None
    offset: Array
    channels: list[str] = field(default_factory=list)
    channel_start: int = 0


@dataclass(frozen=True)
class BvhData:
    """A parsed BVH file: ``names`` of joints and end sites (end sites are
    ``"<parent>/End Site"``), ``parents`` (-1 for the root), ``offsets`` (N, 3) in file units,
    per-joint channel lists, ``motion`` (F, channels) and ``frame_time`` in seconds."""

    names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: Array
    channels: tuple[tuple[str, ...], ...]
    channel_starts: tuple[int, ...]
    motion: Array
    frame_time: float

    @property
    def frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    def positions(self, frame: int) -> Array:
        """World positions (N, 3) of every joint and end site at ``frame``, file units/axes."""
        values = self.motion[frame]
        n = len(self.names)
        rot = np.empty((n, 3, 3))
        pos = np.empty((n, 3))
        for i in range(n):
            local = np.eye(3)
            trans = np.zeros(3)
            start = self.channel_starts[i]
            for k, ch in enumerate(self.channels[i]):
                v = float(values[start + k])
                axis = ch[0].lower()
                if ch.endswith("position"):
                    trans["xyz".index(axis)] = v
                else:
                    local = local @ _axis_rotation(axis, math.radians(v))
            p = self.parents[i]
            if p < 0:
                rot[i] = local
                pos[i] = self.offsets[i] + trans
            else:
                rot[i] = rot[p] @ local
                pos[i] = pos[p] + rot[p] @ self.offsets[i] + trans
        return pos


def _axis_rotation(axis: str, a: float) -> Array:
    c, s = math.cos(a), math.sin(a)
    if axis == "x":
        return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    if axis == "y":
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def read_bvh(path: str | os.PathLike[str]) -> BvhData:
    """Parse a BVH file. Raises ``FileNotFoundError``, or ``ValueError`` naming the line."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"BVH file not found: {p}")
    lines = p.read_text().splitlines()
    nodes: list[_Node] = []
    stack: list[int] = []
    pending: str | None = None
    n_channels = 0
    i = 0

    def fail(msg: str) -> ValueError:
        return ValueError(f"{p}:{i + 1}: {msg}")

    while i < len(lines):
        words = lines[i].split()
        i += 1
        if not words:
            continue
        key = words[0]
        if key == "HIERARCHY":
            continue
        if key in ("ROOT", "JOINT"):
            if len(words) < 2:
                raise fail(f"{key} without a name")
            pending = words[1]
        elif key == "End" and len(words) > 1 and words[1] == "Site":
            if not stack:
                raise fail("End Site outside a joint")
            pending = f"{nodes[stack[-1]].name}/End Site"
        elif key == "{":
            if pending is None:
                raise fail("'{' without ROOT/JOINT/End Site")
            nodes.append(_Node(pending, stack[-1] if stack else None, np.zeros(3)))
            stack.append(len(nodes) - 1)
            pending = None
        elif key == "}":
            if not stack:
                raise fail("unbalanced '}'")
            stack.pop()
        elif key == "OFFSET":
            try:
                nodes[stack[-1]].offset = np.array([float(v) for v in words[1:4]])
            except (ValueError, IndexError) as exc:
                raise fail("OFFSET needs three numbers") from exc
        elif key == "CHANNELS":
            count = int(words[1])
            names = words[2 : 2 + count]
            if len(names) != count or any(
                not re.fullmatch(r"[XYZ](position|rotation)", c) for c in names
            ):
                raise fail(f"bad CHANNELS line: {' '.join(words)}")
            nodes[stack[-1]].channels = names
            nodes[stack[-1]].channel_start = n_channels
            n_channels += count
        elif key == "MOTION":
            break
        else:
            raise fail(f"unexpected {key!r} in HIERARCHY")
    if stack or not nodes:
        raise ValueError(f"{p}: incomplete HIERARCHY")
    frames = frame_time = None
    values: list[list[float]] = []
    while i < len(lines):
        line = lines[i].strip()
        i += 1
        if not line:
            continue
        if line.startswith("Frames:"):
            frames = int(line.split(":")[1])
        elif line.startswith("Frame Time:"):
            frame_time = float(line.split(":")[1])
        else:
            row = [float(v) for v in line.split()]
            if len(row) != n_channels:
                raise fail(f"expected {n_channels} values, got {len(row)}")
            values.append(row)
    if frames is None or frame_time is None or frame_time <= 0:
        raise ValueError(f"{p}: MOTION needs 'Frames:' and a positive 'Frame Time:'")
    if len(values) != frames:
        raise ValueError(f"{p}: 'Frames: {frames}' but {len(values)} frame lines")
    return BvhData(
        names=tuple(n.name for n in nodes),
        parents=tuple(-1 if n.parent is None else n.parent for n in nodes),
        offsets=np.stack([n.offset for n in nodes]),
        channels=tuple(tuple(n.channels) for n in nodes),
        channel_starts=tuple(n.channel_start for n in nodes),
        motion=np.asarray(values, dtype=np.float64).reshape(frames, n_channels),
        frame_time=float(frame_time),
    )


class BvhMotion:
    """A studio motion played from BVH data of our skeleton.

    Frame ``t`` of the studio (at ``fps``, default the file's rate) shows BVH frame
    ``floor(t * fps_bvh / fps)``, looping. ``scale`` is file units per metre (100 = cm) and
    ``y_up`` says the file is Y up / facing +Z (our writer's default). ``model`` gives the
    part radii and the IK used for ``pose``; by default it is built from the height of the
    BVH skeleton. Raises ``ValueError`` when the file lacks one of our joints.
    """

    def __init__(
        self,
        data: BvhData,
        *,
        fps: float | None = None,
        scale: float = 100.0,
        y_up: bool = True,
        model: BodyModel | None = None,
        name: str = "bvh",
    ) -> None:
        index = {n: i for i, n in enumerate(data.names)}
        missing = [j for j in JOINT_NAMES if BVH_JOINTS.get(j) not in index]
        if missing:
            raise ValueError(f"BVH: no joint for {missing} (expected mocap.body.BVH_JOINTS names)")
        self.data = data
        self.name = name
        # Frame Time is printed with a few decimals: 0.03333333 s means 30 fps, not 30.000003.
        file_fps = round(data.fps) if abs(data.fps - round(data.fps)) < 1e-3 else data.fps
        self.fps = float(fps) if fps else float(file_fps)
        self._select = [index[BVH_JOINTS[j]] for j in JOINT_NAMES]
        self._axes = (_TO_Y_UP.T if y_up else np.eye(3)) / float(scale)
        self.model = model if model is not None else self._model_from_rest()
        self._points = [JOINT_NAMES.index(n) for n in POINT_NAMES]

    @classmethod
    def from_file(cls, path: str | os.PathLike[str], **kwargs: object) -> BvhMotion:
        """Read ``path`` (see :func:`read_bvh`) and wrap it; keyword arguments as __init__."""
        data = read_bvh(path)
        kwargs.setdefault("name", f"bvh:{Path(path).name}")
        return cls(data, **kwargs)  # type: ignore[arg-type]

    def _model_from_rest(self) -> BodyModel:
        pos = self.joint_positions(0)
        j = {n: pos[i] for i, n in enumerate(JOINT_NAMES)}

        def d(a: str, b: str) -> float:
            return float(np.linalg.norm(j[a] - j[b]))

        head_length = d("neck", "head_top")
        height = head_length / 0.13  # BodyModel.from_height: head = 13 % of the height
        base = BodyModel.from_height(min(2.5, max(0.6, height)))
        return replace(
            base,
            torso_lower=d("torso", "pelvis"),
            torso_upper=d("torso", "neck"),
            head_length=head_length,
            upper_arm=d("left_shoulder", "left_elbow"),
            forearm=d("left_elbow", "left_wrist"),
            hand=d("left_wrist", "left_fingertip"),
            thigh=d("left_hip", "left_knee"),
            shank=d("left_knee", "left_ankle"),
            foot=d("left_ankle", "left_toe"),
        )

    def _bvh_frame(self, frame: int) -> int:
        rate = 1.0 / self.data.frame_time
        if abs(rate - round(rate)) < 1e-3:
            rate = float(round(rate))
        return int(math.floor(frame * rate / self.fps + 1e-9)) % self.data.frames

    def joint_positions(self, frame: int) -> Array:
        """(J, 3) world metres of every joint of ``JOINT_NAMES`` at studio frame ``frame``."""
        pos = self.data.positions(self._bvh_frame(int(frame)))[self._select]
        out: Array = pos @ self._axes.T
        return out

    def pose(self, frame: int) -> Pose:
        """The body IK's fit of this frame's six tracked points (the 23 angles' truth).

        The body pan is read from the skeleton itself: the torso's forward axis is
        (left shoulder - right shoulder) x (neck - pelvis), and its heading is the pan
        whatever the torso's pitch and roll.
        """
        pos = self.joint_positions(frame)
        j = JOINT_NAMES.index
        left = pos[j("left_shoulder")] - pos[j("right_shoulder")]
        up = pos[j("neck")] - pos[j("pelvis")]
        forward = np.cross(left, up)
        pan = math.atan2(float(forward[1]), float(forward[0]))
        return solve_ik(self.model, pos[self._points], IKConfig(pan=pan)).pose
