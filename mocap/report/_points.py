"""Per-frame 3-D points as JSON and CSV (``points3d.json``, ``points3d.csv``).

``points3d.json``::

    {"fps": 30.0, "units": "m", "up": "z", "points": ["torso", ...], "cameras": ["cam01", ...],
     "frames": [
        {"frame": 0, "time": 0.0,
         "torso": [x, y, z] | null, ... (the six points, world metres),
         "method": {"torso": "nview" | "pair" | "predicted" | "none", ...},
         "n_views": {"torso": 6, ...},
         "pair": ["cam01", "cam02"],
         "cameras": {"cam01": {"torso": [u, v] | null, ...}, ...}   (2-D positions used, px)
        }, ...]}

A point is ``null`` when it was neither reconstructed nor predicted (``method`` "none"). The
CSV has one row per frame: ``frame, time``, then ``<point>_x, _y, _z`` (metres, empty when
unknown) and ``<point>_method`` for each point.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mocap.fusion import Method
from mocap.layout import POINT_NAMES
from mocap.pipeline import FrameResult

__all__ = ["POINT_NAMES", "csv_header", "csv_row", "frame_record", "write_points_csv",
           "write_points_json"]


_METHOD_NAMES = {int(m): m.name.lower() for m in Method}


def _vec(values: Any, digits: int) -> list[float] | None:
    arr = np.asarray(values, dtype=np.float64)
    if not np.isfinite(arr).all():
        return None
    return [round(float(v), digits) for v in arr]


def frame_record(result: FrameResult, camera_names: Sequence[str]) -> dict[str, Any]:
    """One frame's entry of ``points3d.json`` (module docstring)."""
    if result.uv_used.shape[0] != len(camera_names):
        raise ValueError(
            f"camera_names: {len(camera_names)} names for {result.uv_used.shape[0]} cameras"
        )
    rec: dict[str, Any] = {"frame": result.frame, "time": round(result.time, 6)}
    for k, name in enumerate(POINT_NAMES):
        rec[name] = _vec(result.points[k], 6)
    rec["method"] = {
        name: _METHOD_NAMES[int(result.method[k])] for k, name in enumerate(POINT_NAMES)
    }
    rec["n_views"] = {name: int(result.n_views[k]) for k, name in enumerate(POINT_NAMES)}
    rec["pair"] = [camera_names[result.pair[0]], camera_names[result.pair[1]]]
    rec["cameras"] = {
        cam: {name: _vec(result.uv_used[c, k], 3) for k, name in enumerate(POINT_NAMES)}
        for c, cam in enumerate(camera_names)
    }
    return rec


def write_points_json(
    path: str | Path,
    results: Sequence[FrameResult],
    camera_names: Sequence[str],
    *,
    fps: float,
) -> Path:
    """Write ``points3d.json`` for ``results`` (in frame order); returns the path."""
    doc = {
        "fps": float(fps),
        "units": "m",
        "up": "z",
        "points": list(POINT_NAMES),
        "cameras": list(camera_names),
        "frames": [frame_record(r, camera_names) for r in results],
    }
    out = Path(path)
    out.write_text(json.dumps(doc, separators=(",", ":")) + "\n")
    return out


def csv_header() -> list[str]:
    """The header row of ``points3d.csv``."""
    header = ["frame", "time"]
    for name in POINT_NAMES:
        header += [f"{name}_x", f"{name}_y", f"{name}_z", f"{name}_method"]
    return header


def csv_row(r: FrameResult) -> list[Any]:
    """One frame's row of ``points3d.csv``."""
    row: list[Any] = [r.frame, f"{r.time:.6f}"]
    for k in range(len(POINT_NAMES)):
        xyz = r.points[k]
        row += ["" if not math.isfinite(v) else f"{v:.6f}" for v in xyz]
        row.append(_METHOD_NAMES[int(r.method[k])])
    return row


def write_points_csv(path: str | Path, results: Sequence[FrameResult]) -> Path:
    """Write ``points3d.csv``: one row per frame (module docstring); returns the path."""
    out = Path(path)
    with out.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(csv_header())
        for r in results:
            writer.writerow(csv_row(r))
    return out
