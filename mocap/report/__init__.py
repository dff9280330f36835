"""Run folders: points, motion, mosaic video and the run's report (issue 10, paper Fig. 17).

- :class:`RunFolder` -- fed frame by frame, writes ``points3d.json``, ``points3d.csv``,
  ``motion.bvh``, ``mosaic.mp4``, ``report.json`` and ``report.md``.
- :func:`summarize` / :func:`write_report` -- the figures: frames, fps, drops by node and
  reason, capture-to-pose latency, 3-D error per point against ground truth, frames by number
  of contributing cameras.
- :func:`compose_mosaic` / :class:`MosaicWriter` -- input images with blobs beside the fitted
  figure seen from the same camera.
"""

from __future__ import annotations

from mocap.report._mosaic import MosaicWriter, compose_mosaic
from mocap.report._points import POINT_NAMES, frame_record, write_points_csv, write_points_json
from mocap.report._run import RunFolder
from mocap.report._summary import (
    TARGET_MEDIAN_MM,
    TARGET_P95_MM,
    RunStats,
    point_errors,
    render_markdown,
    summarize,
    write_report,
)

__all__ = [
    "POINT_NAMES",
    "TARGET_MEDIAN_MM",
    "TARGET_P95_MM",
    "MosaicWriter",
    "RunFolder",
    "RunStats",
    "compose_mosaic",
    "frame_record",
    "point_errors",
    "render_markdown",
    "summarize",
    "write_points_csv",
    "write_points_json",
    "write_report",
]
