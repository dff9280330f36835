#!/usr/bin/env python
"""Benchmark of the 2-D stages on hard studio sessions (issue 14): prints a table, saves JSON.

For each motion, ``mocap synth --hard`` writes a session folder -- 4 portrait 240x426
cameras at 60 fps in lossy mp4v, a subject with bare torso, arms, lower legs and feet, a
bystander standing behind in two views, drifting light, no empty-room frame and no skin
model or masks -- and the offline pipeline replays it as a user's folder would be: each
camera's background estimated with the person excluded, the skin model self-trained from
the footage (``mocap.offline.session_pipeline``). The 3-D error per point of the
reconstructed points against the studio's exact truth, over all motions:

- targets: ``blobs`` median <= 30 mm, p95 <= 80 mm; ``keypoints`` (``--detector
  keypoints``, the learned stage) <= 25 / <= 60 mm; both >= 95 % of points detected
  (reconstructed this frame, of all frames and points after the first 5 frames of each
  motion, where the trackers acquire).

    python scripts/bench_hard.py                          # 5 motions x 120 frames (~5 min)
    python scripts/bench_hard.py --motions wave walk --frames 60
    python scripts/bench_hard.py --detector keypoints --motions walk turn

Also in the JSON: per motion the figures, the background and skin-model quality figures
and their warnings, and the seconds the estimates took. Figures are from one run on the
shared machine (timings noisy; the accuracy is deterministic per seed).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from _benchlib import cpu_model, save_json

from mocap._progress import Progress
from mocap.cli import main as mocap_main
from mocap.offline import open_input, run_offline
from mocap.report import POINT_NAMES, point_errors

MOTIONS = ("wave", "walk", "turn", "cross", "reach")
TARGETS_MM = {"blobs": (30.0, 80.0), "keypoints": (25.0, 60.0)}  # median, p95
TARGET_DETECTED = 0.95
SKIP = 5  # frames of acquisition left out of the figures


def run_motion(motion: str, frames: int, seed: int, work: Path,
               detector: str = "blobs") -> dict[str, Any]:
    folder = work / f"hard_{motion}"
    assert mocap_main(["synth", "--hard", "--motion", motion, "--frames", str(frames),
                       "--seed", str(seed), "-q", "-o", str(folder)]) == 0
    t0 = time.perf_counter()
    source = open_input(session=folder, detector=detector)
    try:
        # The models are made when the trackers first need them: the first frame.
        run = run_offline(source.pipeline, range(frames), source.read, fps=source.fps,
                          ground_truth=source.ground_truth, extra={"models": source.models})
    finally:
        source.close()
    wall = time.perf_counter() - t0
    assert source.ground_truth is not None
    truth = {f: source.ground_truth(f) for f in range(frames)}
    err = point_errors(run.results, truth)[SKIP:]
    return {"errors": err, "wall_s": round(wall, 1), "models": source.models,
            "warnings": run.summary.get("model_warnings", []),
            "detector_figures": run.summary.get("detector_figures")}


def _figures(err: np.ndarray) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, name in enumerate(POINT_NAMES):
        col = err[:, k]
        ok = col[np.isfinite(col)] * 1e3
        out[name] = {"median_mm": round(float(np.median(ok)), 1) if ok.size else None,
                     "p95_mm": round(float(np.percentile(ok, 95)), 1) if ok.size else None,
                     "detected": round(float(np.isfinite(col).mean()), 4)}
    ok = err[np.isfinite(err)] * 1e3
    out["all"] = {"median_mm": round(float(np.median(ok)), 1),
                  "p95_mm": round(float(np.percentile(ok, 95)), 1),
                  "detected": round(float(np.isfinite(err).mean()), 4)}
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--motions", nargs="+", default=list(MOTIONS), choices=MOTIONS)
    p.add_argument("--frames", type=int, default=120)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--detector", choices=tuple(TARGETS_MM), default="blobs")
    p.add_argument("--json", default=None, help="default runs/bench/hard[_keypoints].json")
    args = p.parse_args()
    target_median, target_p95 = TARGETS_MM[args.detector]
    if args.json is None:
        args.json = ("runs/bench/hard.json" if args.detector == "blobs"
                     else f"runs/bench/hard_{args.detector}.json")
    per_motion: dict[str, Any] = {}
    errors = []
    with (tempfile.TemporaryDirectory() as tmp,
          Progress(len(args.motions), "bench_hard", unit="motions", every_s=0.0) as bar):
        for motion in args.motions:
            print(f"  {motion}: {args.frames} frames, 4 cameras 240x426 @ 60 fps ...",
                  file=sys.stderr, flush=True)
            res = run_motion(motion, args.frames, args.seed, Path(tmp), args.detector)
            errors.append(res["errors"])
            per_motion[motion] = {**_figures(res["errors"]), "wall_s": res["wall_s"],
                                  "models": res["models"], "model_warnings": res["warnings"]}
            if res["detector_figures"]:
                per_motion[motion]["detector_figures"] = res["detector_figures"]
            bar.update(motion=motion)
    overall = _figures(np.concatenate(errors))
    a = overall["all"]
    met = {"median": a["median_mm"] <= target_median, "p95": a["p95_mm"] <= target_p95,
           "detected": a["detected"] >= TARGET_DETECTED}
    print(f"\n{args.detector}: 3-D error on --hard sessions, all motions (targets: median <= "
          f"{target_median:g} mm, p95 <= {target_p95:g} mm, >= "
          f"{100 * TARGET_DETECTED:g} % detected)")
    print(f"{'point':<12}{'median':>9}{'p95':>9}{'detected':>10}")
    for name, e in overall.items():
        print(f"{name:<12}{e['median_mm']!s:>9}{e['p95_mm']!s:>9}"
              f"{100 * e['detected']:>9.1f}%")
    print("\nper motion (all points): " + ", ".join(
        f"{m} {v['all']['median_mm']}/{v['all']['p95_mm']} mm {100 * v['all']['detected']:.0f} %"
        for m, v in per_motion.items()))
    print(f"targets met: {met}")
    cpu = cpu_model()
    save_json(args.json, {
        "benchmark": "bench_hard", "detector": args.detector, "cpu": cpu,
        "load": list(os.getloadavg()),
        "frames": args.frames, "seed": args.seed, "skip_frames": SKIP,
        "targets": {"median_mm": target_median, "p95_mm": target_p95,
                    "detected": TARGET_DETECTED, "met": met},
        "overall": overall, "per_motion": per_motion,
    })
    return 0


if __name__ == "__main__":
    sys.exit(main())
