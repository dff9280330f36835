"""``mocap run``: the motion capture pipeline offline, in one process, into a run folder.

    mocap run                                  # built-in studio: 6 cameras, turning subject
    mocap run --cameras 2 --motion wave --frames 90
    mocap run --session DIR                    # a session folder: calibration.toml + videos
    mocap run --session DIR --detector keypoints   # the learned 2-D stage instead of blobs

Every frame goes through the same stages as on the cluster (per-camera 2-D tracking, 3-D
fusion with viewpoint selection, filter, IK, occlusion prediction for the next frame), but
one after the other in this process, with no frame ever dropped. The run folder gets
``points3d.json``, ``points3d.csv``, ``motion.bvh``, ``mosaic.mp4``, ``report.json`` and
``report.md``; its path is printed at the end, with the report's main figures. Progress
(frames, fps, time left) goes to stderr: one redrawn line on a terminal, a plain line every
5 s otherwise.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from mocap._progress import Progress
from mocap.cli import add_command
from mocap.detectors import DETECTORS
from mocap.offline import open_input, run_offline


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = add_command(subparsers, "run",
                    "run the motion capture offline on the studio or a session folder", __doc__)
    src = p.add_argument_group("input (default: the built-in synthetic studio)")
    src.add_argument("--session", metavar="DIR", help="replay this session folder instead")
    src.add_argument("--cameras", type=int, default=6, help="studio cameras, 2-8 (default 6)")
    src.add_argument("--motion", default="turn",
                     help="studio motion: wave, walk, turn, cross, reach (default turn)")
    src.add_argument("--seed", type=int, default=0, help="studio seed (default 0)")
    src.add_argument("--skin", metavar="TOML", help="skin colour model (mocap train-color)")
    p.add_argument("--detector", choices=DETECTORS, default="blobs",
                   help="2-D stage: blobs, the paper's colour blobs (default), or keypoints, "
                        "the learned keypoint detector (extra: pip install '.[keypoints]')")
    p.add_argument("--frames", type=int, default=None,
                   help="frames to process (default: the whole session; studio: 300)")
    p.add_argument("--mode", choices=("nview", "pair"), default="nview",
                   help="nview: every camera that sees a point (default); pair: the paper's "
                        "frontal camera pair only")
    p.add_argument("-o", "--output", metavar="RUN_DIR",
                   help="run folder (default runs/run-YYYYmmdd-HHMMSS)")
    p.add_argument("--no-mosaic", action="store_true", help="skip mosaic.mp4 (faster)")
    p.add_argument("--bvh-units", choices=("cm", "m"), default="cm",
                   help="units of motion.bvh (default cm, what most BVH tools expect)")
    p.add_argument("--mosaic-every", type=int, default=1, metavar="N",
                   help="put every N-th frame in the mosaic (default 1)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.frames is not None and args.frames <= 0:
        raise ValueError(f"--frames: expected a positive count, got {args.frames}")
    if not 2 <= args.cameras <= 8:
        raise ValueError(f"--cameras: expected 2 to 8, got {args.cameras}")
    studio_frames = args.frames if args.frames is not None else 300
    source = open_input(
        session=args.session, cameras=args.cameras, motion=args.motion, seed=args.seed,
        frames=studio_frames, skin=args.skin, mode=args.mode, detector=args.detector,
    )
    try:
        n = source.frames if args.frames is None else min(args.frames, source.frames)
        out = Path(args.output) if args.output else Path("runs") / time.strftime("run-%Y%m%d-%H%M%S")
        print(f"mocap run: {source.label}, {n} frames, mode {args.mode}, detector "
              f"{args.detector}", file=sys.stderr)
        with Progress(n, "mocap run") as progress:
            result = run_offline(
                source.pipeline, _counted(range(n), progress), source.read, fps=source.fps,
                folder=out,
                ground_truth=source.ground_truth, mosaic=not args.no_mosaic,
                mosaic_every=args.mosaic_every, bvh_units=args.bvh_units,
                extra={"input": source.label, "mode": args.mode, "detector": args.detector,
                       "runner": "mocap run (offline)", "models": source.models},
            )
    finally:
        source.close()
    _print_summary(result.summary)
    print(result.folder)
    return 0


def _counted(frames: Iterable[int], progress: Progress) -> Iterator[int]:
    """``frames``, counting one as done when the run asks for the next (and at the end)."""
    started = False
    for frame in frames:
        if started:
            progress.update()
        started = True
        yield frame
    if started:
        progress.update()


def _print_summary(summary: dict[str, Any]) -> None:
    frames, fps, lat = summary["frames"], summary["fps"], summary["latency_ms"]
    print(f"frames {frames['delivered']}/{frames['expected']}, {fps['achieved']} fps "
          f"(offline), latency p50 {lat['p50']} ms p99 {lat['p99']} ms", file=sys.stderr)
    err = summary.get("error_3d")
    if err:
        print(f"{'point':<12}{'median mm':>10}{'p95 mm':>9}", file=sys.stderr)
        for name, e in err["reconstructed"].items():
            print(f"{name:<12}{e['median_mm']!s:>10}{e['p95_mm']!s:>9}", file=sys.stderr)
        verdict = "met" if err["reconstructed_meets_targets"] else "NOT met"
        print(f"targets (median <= 15 mm, p95 <= 40 mm): {verdict}", file=sys.stderr)
