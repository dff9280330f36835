"""Exports of a capture: BVH (the fitted body), points as JSON and CSV, and TRC.

BVH: a HIERARCHY whose OFFSETs are the subject's segment lengths and a MOTION section with
one line per frame at the capture rate. Every joint has the channels ``Zrotation Xrotation
Yrotation`` (intrinsic, applied in that order); the root also has ``X/Y/Zposition``. By
default the file is **Y up, facing +Z, in centimetres** (what most BVH tools expect): our
world (x forward at pan 0, y left, z up, metres) maps to BVH ``(x, y, z) = (y, z, x) * 100``.
The rest pose (all rotations 0) has the arms and legs hanging straight down.
:data:`BVH_JOINTS` names the BVH joint of each of our joints (end sites included).

Points (JSON, CSV, TRC): the six tracked points per frame in world metres (TRC: in
millimetres, Y up like OpenSim expects), NaN = not observed (JSON ``null``, empty CSV/TRC
field). :func:`read_points_json` and :func:`read_points_csv` read our own files back
(the CSV is the run folder's ``points3d.csv`` layout, one format).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ._model import FRAME_INDEX, POINT_NAMES, BodyModel, Pose, euler_zxy, forward_kinematics_many

__all__ = [
    "BVH_JOINTS",
    "bvh_text",
    "read_points_csv",
    "read_points_json",
    "write_bvh",
    "write_points_csv",
    "write_points_json",
    "write_trc",
]

Array = NDArray[np.float64]
PathLike = str | os.PathLike[str]

# World (x fwd, y left, z up) -> Y-up BVH/TRC (x left, y up, z fwd): a cyclic permutation,
# so a proper rotation (handedness kept).
_TO_Y_UP = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])

# (BVH joint, our joint, parent BVH joint, bone frame it rotates with, end-site joint or None)
# The "frame" is the FK bone rotation whose local part (relative to the parent's) is the
# joint's channels; None = rigidly attached to the parent (channels 0).
_HIERARCHY: tuple[tuple[str, str, str | None, str | None, str | None], ...] = (
    ("Torso", "torso", None, "torso", None),
    ("Neck", "neck", "Torso", None, None),
    ("Head", "head", "Neck", None, "head_top"),
    ("LeftShoulder", "left_shoulder", "Torso", "left_arm_upper", None),
    ("LeftElbow", "left_elbow", "LeftShoulder", "left_arm_lower", None),
    ("LeftWrist", "left_wrist", "LeftElbow", None, None),
    ("LeftHand", "left_hand", "LeftWrist", None, "left_fingertip"),
    ("RightShoulder", "right_shoulder", "Torso", "right_arm_upper", None),
    ("RightElbow", "right_elbow", "RightShoulder", "right_arm_lower", None),
    ("RightWrist", "right_wrist", "RightElbow", None, None),
    ("RightHand", "right_hand", "RightWrist", None, "right_fingertip"),
    ("Pelvis", "pelvis", "Torso", None, None),
    ("LeftHip", "left_hip", "Pelvis", "left_leg_upper", None),
    ("LeftKnee", "left_knee", "LeftHip", "left_leg_lower", None),
    ("LeftAnkle", "left_ankle", "LeftKnee", "left_foot", None),
    ("LeftFoot", "left_foot", "LeftAnkle", None, "left_toe"),
    ("RightHip", "right_hip", "Pelvis", "right_leg_upper", None),
    ("RightKnee", "right_knee", "RightHip", "right_leg_lower", None),
    ("RightAnkle", "right_ankle", "RightKnee", "right_foot", None),
    ("RightFoot", "right_foot", "RightAnkle", None, "right_toe"),
)

BVH_JOINTS: dict[str, str] = {ours: name for name, ours, _, _, _ in _HIERARCHY}
"""Our joint name -> BVH joint name; end sites are ``"<parent BVH joint>/End Site"``."""
BVH_JOINTS.update({end: f"{name}/End Site" for name, _, _, _, end in _HIERARCHY if end})


def _rest_offsets(model: BodyModel) -> dict[str, Array]:
    """Each BVH joint's (and end site's) offset from its parent, in the parent's bone frame
    (world axes, metres): the rest pose hangs the limbs along the bone's -z."""
    half_toe = 0.5 * model.toe_offset
    z = np.array([0.0, 0.0, 1.0])
    off: dict[str, Array] = {
        "Torso": np.zeros(3),
        "Neck": model.torso_upper * z,
        "Head": 0.5 * model.head_length * z,
        "Head/End Site": 0.5 * model.head_length * z,
        "Pelvis": -model.torso_lower * z,
    }
    for side, sign in (("Left", 1.0), ("Right", -1.0)):
        off[f"{side}Shoulder"] = np.array([0.0, sign * model.shoulder_half_width, model.shoulder_height])
        off[f"{side}Elbow"] = -model.upper_arm * z
        off[f"{side}Wrist"] = -model.forearm * z
        off[f"{side}Hand"] = -0.5 * model.hand * z
        off[f"{side}Hand/End Site"] = -0.5 * model.hand * z
        off[f"{side}Hip"] = np.array([0.0, sign * model.hip_half_width, 0.0])
        off[f"{side}Knee"] = -model.thigh * z
        off[f"{side}Ankle"] = -model.shank * z
        off[f"{side}Foot"] = half_toe
        off[f"{side}Foot/End Site"] = half_toe
    return off


def _fmt(v: float) -> str:
    s = f"{v:.6f}"
    return "0.000000" if s == "-0.000000" else s


def bvh_text(
    model: BodyModel,
    poses: Sequence[Pose],
    frame_rate: float,
    *,
    scale: float = 100.0,
    y_up: bool = True,
) -> str:
    """The BVH file (as text) of ``poses`` captured at ``frame_rate`` Hz.

    ``scale`` multiplies metres (100 = centimetres); ``y_up`` converts to the Y-up, facing +Z
    convention (else our Z-up world axes are kept).
    """
    if not frame_rate > 0:
        raise ValueError(f"frame_rate: expected a positive rate in Hz, got {frame_rate!r}")
    if len(poses) == 0:
        raise ValueError("poses: expected at least one frame, got none")
    axes = _TO_Y_UP if y_up else np.eye(3)
    offsets = _rest_offsets(model)
    children: dict[str | None, list[int]] = {}
    for i, (_, _, parent, _, _) in enumerate(_HIERARCHY):
        children.setdefault(parent, []).append(i)

    out = io.StringIO()
    out.write("HIERARCHY\n")

    def vec(v: Array) -> str:
        return " ".join(_fmt(float(x)) for x in scale * (axes @ v))

    def emit(i: int, depth: int) -> None:
        name, _, parent, _, end = _HIERARCHY[i]
        pad = "  " * depth
        out.write(f"{pad}{'ROOT' if parent is None else 'JOINT'} {name}\n{pad}{{\n")
        out.write(f"{pad}  OFFSET {vec(offsets[name])}\n")
        if parent is None:
            out.write(f"{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n")
        else:
            out.write(f"{pad}  CHANNELS 3 Zrotation Xrotation Yrotation\n")
        for child in children.get(name, []):
            emit(child, depth + 1)
        if end is not None:
            out.write(f"{pad}  End Site\n{pad}  {{\n{pad}    OFFSET {vec(offsets[name + '/End Site'])}\n")
            out.write(f"{pad}  }}\n")
        out.write(f"{pad}}}\n")

    emit(0, 0)
    roots = np.stack([p.root for p in poses])
    angles = np.stack([p.angles for p in poses])
    _, frames = forward_kinematics_many(model, roots, angles)
    out.write(f"MOTION\nFrames: {len(poses)}\nFrame Time: {1.0 / frame_rate:.8f}\n")
    # Each joint's world rotation: its own bone frame, or its parent's when rigid.
    world_of: dict[str, str] = {}
    for name, _, parent, frame, _ in _HIERARCHY:
        world_of[name] = frame if frame is not None else world_of[parent]  # type: ignore[index]
    for f in range(len(poses)):
        values: list[float] = list(scale * (axes @ roots[f]))
        for name, _, parent, _, _ in _HIERARCHY:
            g = frames[f, FRAME_INDEX[world_of[name]]]
            local = g if parent is None else frames[f, FRAME_INDEX[world_of[parent]]].T @ g
            z, x, y = euler_zxy(axes @ local @ axes.T)
            values += [math.degrees(z), math.degrees(x), math.degrees(y)]
        out.write(" ".join(_fmt(v) for v in values) + "\n")
    return out.getvalue()


def write_bvh(
    path: PathLike,
    model: BodyModel,
    poses: Sequence[Pose],
    frame_rate: float,
    *,
    scale: float = 100.0,
    y_up: bool = True,
) -> Path:
    """Write :func:`bvh_text` to ``path``; returns the path."""
    p = Path(path)
    p.write_text(bvh_text(model, poses, frame_rate, scale=scale, y_up=y_up))
    return p


def _as_points(points: Array) -> Array:
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[1:] != (len(POINT_NAMES), 3):
        raise ValueError(f"points: expected shape (N, {len(POINT_NAMES)}, 3) in POINT_NAMES "
                         f"order, got {arr.shape}")
    return arr


def _frame_numbers(n: int, frames: Sequence[int] | None) -> list[int]:
    if frames is None:
        return list(range(n))
    if len(frames) != n:
        raise ValueError(f"frames: expected {n} frame numbers, got {len(frames)}")
    return [int(f) for f in frames]


def write_points_json(
    path: PathLike, points: Array, frame_rate: float, frames: Sequence[int] | None = None
) -> Path:
    """Write points (N, 6, 3) metres as JSON: ``{"format": "mocap.points/1", "frame_rate",
    "units": "m", "point_names", "frames": [{"frame", "time", "points": [[x, y, z] | null,
    ...]}]}``. ``frames``: the capture frame numbers (default 0..N-1); time = frame / rate."""
    arr = _as_points(points)
    numbers = _frame_numbers(len(arr), frames)
    doc = {
        "format": "mocap.points/1",
        "frame_rate": float(frame_rate),
        "units": "m",
        "point_names": list(POINT_NAMES),
        "frames": [
            {
                "frame": num,
                "time": num / frame_rate,
                "points": [None if np.isnan(p).any() else [float(v) for v in p] for p in arr[i]],
            }
            for i, num in enumerate(numbers)
        ],
    }
    p = Path(path)
    p.write_text(json.dumps(doc, indent=1))
    return p


def read_points_json(path: PathLike) -> tuple[list[int], Array, float]:
    """Read :func:`write_points_json` output: (frame numbers, points (N, 6, 3), frame rate)."""
    doc = json.loads(Path(path).read_text())
    if doc.get("format") != "mocap.points/1":
        raise ValueError(f"{path}: expected format 'mocap.points/1', got {doc.get('format')!r}")
    if list(doc["point_names"]) != list(POINT_NAMES):
        raise ValueError(f"{path}: point_names {doc['point_names']} differ from POINT_NAMES")
    numbers = [int(f["frame"]) for f in doc["frames"]]
    pts = np.array(
        [[[np.nan] * 3 if p is None else p for p in f["points"]] for f in doc["frames"]], dtype=np.float64
    ).reshape(len(numbers), len(POINT_NAMES), 3)
    return numbers, pts, float(doc["frame_rate"])


def _csv_header() -> list[str]:
    header = ["frame", "time"]
    for name in POINT_NAMES:
        header += [f"{name}_x", f"{name}_y", f"{name}_z", f"{name}_method"]
    return header


def write_points_csv(
    path: PathLike, points: Array, frame_rate: float, frames: Sequence[int] | None = None,
    methods: Sequence[Sequence[str]] | None = None, *, times: Sequence[float] | None = None,
) -> Path:
    """Write points (N, 6, 3) metres as CSV, the run folder's ``points3d.csv`` layout: one row
    per frame, ``frame,time``, then per point ``<point>_x,_y,_z,_method`` (empty fields for
    NaN; ``methods`` (N, 6) names like ``nview``/``predicted``, empty without; ``times``
    the capture times, default frame / rate)."""
    arr = _as_points(points)
    numbers = _frame_numbers(len(arr), frames)
    if methods is not None and len(methods) != len(arr):
        raise ValueError(f"methods: expected {len(arr)} rows, got {len(methods)}")
    p = Path(path)
    with p.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(_csv_header())
        for i, num in enumerate(numbers):
            t = num / frame_rate if times is None else float(times[i])
            row = [str(num), f"{t:.6f}"]
            for k in range(len(POINT_NAMES)):
                row += ["" if math.isnan(v) else f"{v:.6f}" for v in arr[i, k]]
                row.append("" if methods is None else str(methods[i][k]))
            w.writerow(row)
    return p


def read_points_csv(path: PathLike) -> tuple[list[int], Array]:
    """Read a points CSV (:func:`write_points_csv`, a run folder's ``points3d.csv``; the
    ``_method`` columns may be absent): (frame numbers, points (N, 6, 3) metres). Columns are
    found by name, so their order does not matter."""
    with Path(path).open(newline="") as fh:
        rows = list(csv.reader(fh))
    need = ["frame"] + [f"{n}_{a}" for n in POINT_NAMES for a in "xyz"]
    header = rows[0] if rows else []
    missing = [c for c in need if c not in header]
    if missing:
        raise ValueError(f"{path}: expected a points CSV with the columns "
                         f"{','.join(_csv_header())}; missing {','.join(missing)}")
    cols = [header.index(c) for c in need[1:]]
    at = header.index("frame")
    numbers, values = [], []
    for line, r in enumerate(rows[1:], start=2):
        if not r:
            continue
        try:
            numbers.append(int(r[at]))
            values.append([float(r[c]) if r[c] else np.nan for c in cols])
        except (ValueError, IndexError) as exc:
            raise ValueError(f"{path}:{line}: {exc}") from None
    pts = np.array(values, dtype=np.float64).reshape(len(numbers), len(POINT_NAMES), 3)
    return numbers, pts


def write_trc(
    path: PathLike,
    points: Array,
    frame_rate: float,
    frames: Sequence[int] | None = None,
    *,
    units: str = "mm",
    y_up: bool = True,
) -> Path:
    """Write points (N, 6, 3) metres as a TRC marker file (OpenSim / biomechanics tools):
    tab-separated, frame numbers from 1, in ``units`` ("mm" or "m"), Y up by default."""
    arr = _as_points(points)
    numbers = _frame_numbers(len(arr), frames)
    if units not in ("mm", "m"):
        raise ValueError(f"units: expected 'mm' or 'm', got {units!r}")
    k = 1000.0 if units == "mm" else 1.0
    axes = _TO_Y_UP if y_up else np.eye(3)
    data = k * np.einsum("ij,nkj->nki", axes, arr)
    n, m = len(arr), len(POINT_NAMES)
    p = Path(path)
    lines = [
        f"PathFileType\t4\t(X/Y/Z)\t{p.name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
        f"{frame_rate:.2f}\t{frame_rate:.2f}\t{n}\t{m}\t{units}\t{frame_rate:.2f}\t{numbers[0] + 1 if n else 1}\t{n}",
        "Frame#\tTime\t" + "\t".join(f"{name}\t\t" for name in POINT_NAMES).rstrip("\t"),
        "\t\t" + "\t".join(f"X{i}\tY{i}\tZ{i}" for i in range(1, m + 1)),
        "",
    ]
    for i in range(n):
        vals = ["" if math.isnan(v) else f"{v:.5f}" for v in data[i].reshape(-1)]
        lines.append(f"{i + 1}\t{(numbers[i] - numbers[0]) / frame_rate:.5f}\t" + "\t".join(vals))
    p.write_text("\n".join(lines) + "\n")
    return p
