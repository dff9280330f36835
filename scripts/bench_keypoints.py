#!/usr/bin/env python
"""Benchmark the learned 2-D stage (mocap.keypoints.KeypointTracker.update) on one core.

Renders studio frames (4 cameras, walk) at each size, then times per camera frame the
tracking step as a camera node runs it (ROI tracking: landmark model only) and, apart, the
detector (acquisition: the whole frame, plus the square tiles of a portrait frame when the
whole frame scores under 0.5), as thread CPU and wall time, median and p90. Also the 2-D
error against the truth (left/right either way, as the fusion fixes labels). One
interpreter thread, OpenCV on one thread. Prints a table and saves JSON (``--json``,
default ``runs/bench/keypoints.json``) with the CPU model and the load.

    .venv/bin/python scripts/bench_keypoints.py [--frames 40] [--sizes 320x240 240x426]
        [--landmark-every 1 2]

``--landmark-every 2``: the landmark model on one frame in two while the track holds
(``KeypointTracker(landmark_every=2)``), the other frames held; the step's median is then
a held frame's, so read the mean (``track_cpu.mean_ms``).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from typing import Any

import cv2
import numpy as np
from _benchlib import cpu_model, save_json

from mocap._progress import Progress
from mocap.keypoints import KeypointTracker, keypoints_available
from mocap.layout import POINT_NAMES
from mocap.offline import make_studio


def _stats(values: list[float]) -> dict[str, float]:
    ms = sorted(v * 1e3 for v in values)
    return {"median_ms": round(statistics.median(ms), 2), "mean_ms": round(statistics.fmean(ms), 2),
            "p90_ms": round(ms[int(0.9 * (len(ms) - 1))], 2), "n": len(ms)}


def bench_size(size: tuple[int, int], frames: int, bar: Progress,
               landmark_every: int = 1) -> dict[str, Any]:
    hard = size[1] > size[0]
    studio = make_studio(cameras=4, motion="walk", seed=0, frames=frames, size=size,
                         **({"barefoot": True, "sleeves": "short", "bare_torso": True,
                             "shorts": True, "bystander": True} if hard else {}))
    cpu: list[float] = []
    wall: list[float] = []
    errors: list[np.ndarray] = []
    detect_cpu: list[float] = []
    lost = 0
    for cam in range(4):
        images = [studio.source(cam).read(f) for f in range(frames)]
        tracker = KeypointTracker(fps=studio.fps, landmark_every=landmark_every)
        tracker.update(images[0])  # acquire (detector) outside the timed steps
        for f in range(1, frames):
            c0, w0 = time.thread_time(), time.perf_counter()
            obs = tracker.update(images[f])
            cpu.append(time.thread_time() - c0)
            wall.append(time.perf_counter() - w0)
            truth = studio.ground_truth(f).uv[cam]
            if not np.isfinite(obs.positions).all():
                lost += 1
                continue
            direct = np.linalg.norm(obs.positions - truth, axis=1)
            swapped = np.linalg.norm(obs.positions[[0, 1, 3, 2, 5, 4]] - truth, axis=1)
            errors.append(np.fmin(direct, swapped))
        rgb = cv2.cvtColor(studio.render(cam, 0).bgr, cv2.COLOR_BGR2RGB)
        for _ in range(5):
            c0 = time.thread_time()
            tracker._detect(rgb)
            detect_cpu.append(time.thread_time() - c0)
        bar.update(size=f"{size[0]}x{size[1]}", cam=cam)  # per camera, after its timings
    err = np.array(errors)
    names = POINT_NAMES
    return {
        "size": f"{size[0]}x{size[1]}",
        "landmark_every": landmark_every,
        "studio": "hard (bare arms, torso, feet; bystander)" if hard else "default",
        "track_cpu": _stats(cpu),
        "track_wall": _stats(wall),
        "detect_cpu": _stats(detect_cpu),
        "frames_without_pose": lost,
        "error_px_median": {n: round(float(np.median(err[:, k])), 2)
                            for k, n in enumerate(names)},
        "error_px_p90": {n: round(float(np.percentile(err[:, k], 90)), 2)
                         for k, n in enumerate(names)},
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--sizes", nargs="+", default=["320x240", "240x426"])
    ap.add_argument("--landmark-every", type=int, nargs="+", default=[1],
                    help="KeypointTracker(landmark_every=...) values to time (default 1)")
    ap.add_argument("--json", default="runs/bench/keypoints.json")
    args = ap.parse_args()
    why = keypoints_available()
    if why is not None:
        raise SystemExit(why)
    cv2.setNumThreads(1)
    load = os.getloadavg()
    runs = [(s, k) for s in args.sizes for k in args.landmark_every]
    with Progress(4 * len(runs), "bench_keypoints", unit="cameras", every_s=0.0) as bar:
        results = [bench_size(tuple(int(v) for v in s.split("x")), args.frames, bar,  # type: ignore[arg-type]
                              landmark_every=k) for s, k in runs]
    doc = {"cpu": cpu_model(), "cores": os.cpu_count(), "load_before": load,
           "load_after": os.getloadavg(), "frames_per_camera": args.frames, "results": results}
    print(f"CPU {doc['cpu']} ({doc['cores']} cores), load {load[0]:.2f} -> "
          f"{doc['load_after'][0]:.2f}")
    print(f"{'size':>9} {'every':>5} {'track cpu ms':>14} {'wall ms':>9} {'detect cpu ms':>14}  "
          "error px median (torso head lh rh lf rf)")
    for r in results:
        e = " ".join(f"{v:.1f}" for v in r["error_px_median"].values())
        print(f"{r['size']:>9} {r['landmark_every']:>5} {r['track_cpu']['median_ms']:>8.1f} p90 {r['track_cpu']['p90_ms']:<5.1f}"
              f" mean {r['track_cpu']['mean_ms']:<5.1f}"
              f"{r['track_wall']['median_ms']:>7.1f} {r['detect_cpu']['median_ms']:>14.1f}  {e}")
    save_json(args.json, doc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
