#!/usr/bin/env python
"""Benchmark of the motion capture against issue 10's targets; prints a table, saves JSON.

Accuracy (always): the in-process pipeline (``mocap.pipeline``, the same code the cluster
nodes wrap) on the synthetic studio, every motion script, against ground truth:

- 3-D error per point over all motions: median <= 15 mm and p95 <= 40 mm (reconstructed
  points, i.e. triangulated this frame; also the filtered estimate);
- the turning motion tracked through a full 360 degrees: the true body pan split into 8
  sectors of 45 degrees, and in every sector at least 90 % of the frames have all six
  points reconstructed with a mean error <= 40 mm.

Cluster (``--cluster``): ``rpv-sim`` on ``configs/mocap_6cam.yaml`` (8 local processes),
reading the run folder's ``report.json``: dropped frames <= 1 %, capture-to-pose latency
p99 <= 100 ms. With ``--stop-camera PC --stop-at 300``, that camera goes dark at frame 300
(the node stays up and sends nothing; a *killed* node process currently makes ``rpv-sim``
stop the whole cluster) and the share of later frames with a full pose is checked (>= 95 %).

    .venv/bin/python scripts/bench_mocap.py                 # accuracy, 6 cameras
    .venv/bin/python scripts/bench_mocap.py --frames 90 --cameras 2
    .venv/bin/python scripts/bench_mocap.py --cluster --cluster-frames 300
    .venv/bin/python scripts/bench_mocap.py --skip-accuracy --cluster --stop-camera 3

Figures are from one run on whatever machine runs it (the project's 2-core box is shared;
timings are noisy). JSON goes to ``--json`` (default ``runs/bench/mocap.json``).
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from mocap.fusion import Method
from mocap.pipeline import make_studio, run_offline, studio_pipeline
from mocap.report import POINT_NAMES, TARGET_MEDIAN_MM, TARGET_P95_MM, point_errors

MOTIONS = ("wave", "walk", "turn", "cross", "reach")
SECTORS = 8
SECTOR_MIN_SHARE = 0.9
TURN_MAX_MEAN_MM = 40.0


def run_motion(motion: str, cameras: int, frames: int, seed: int, mode: str) -> dict[str, Any]:
    studio = make_studio(cameras, motion, seed, frames)
    pipe = studio_pipeline(studio, mode=mode)
    truth = {f: studio.ground_truth(f).points for f in range(frames)}
    start = time.perf_counter()
    run = run_offline(pipe, range(frames), lambda c, f: studio.render(c, f).yuyv,
                      fps=studio.fps, ground_truth=lambda f: truth[f])
    wall = time.perf_counter() - start
    raw = point_errors(run.results, truth)
    smooth = point_errors(run.results, truth, smoothed=True, reconstructed_only=False)
    pans = np.array([studio.pose(f).pan for f in range(frames)])
    return {"motion": motion, "raw": raw, "smooth": smooth, "pans": pans,
            "results": run.results, "wall_s": wall, "summary": run.summary}


def table(errors: np.ndarray) -> dict[str, dict[str, float | None]]:
    out: dict[str, dict[str, float | None]] = {}
    for k, name in enumerate(POINT_NAMES):
        col = errors[:, k]
        col = col[np.isfinite(col)] * 1e3
        out[name] = {
            "median_mm": round(float(np.median(col)), 2) if col.size else None,
            "p95_mm": round(float(np.percentile(col, 95)), 2) if col.size else None,
            "coverage": round(col.size / max(len(errors), 1), 3),
        }
    return out


def meets(t: dict[str, dict[str, float | None]]) -> bool:
    return all(
        e["median_mm"] is not None and e["p95_mm"] is not None
        and e["median_mm"] <= TARGET_MEDIAN_MM and e["p95_mm"] <= TARGET_P95_MM
        for e in t.values()
    )


def turn_check(run: dict[str, Any]) -> dict[str, Any]:
    """Per 45-degree sector of the true pan: share of frames fully reconstructed and
    accurate (mean error over the six points <= 40 mm)."""
    pans = np.mod(run["pans"] - run["pans"][0], 2 * math.pi)
    sectors = (pans / (2 * math.pi / SECTORS)).astype(int) % SECTORS
    full = np.array([(r.method >= Method.PAIR).all() for r in run["results"]])
    mean_err = np.nanmean(run["raw"], axis=1) * 1e3
    good = full & (mean_err <= TURN_MAX_MEAN_MM)
    shares = []
    for s in range(SECTORS):
        mask = sectors == s
        shares.append(round(float(good[mask].mean()), 3) if mask.any() else None)
    covered = float(np.ptp(np.unwrap(run["pans"]))) if len(pans) else 0.0
    ok = all(v is not None and v >= SECTOR_MIN_SHARE for v in shares)
    return {"sector_good_share": shares, "pan_range_deg": round(math.degrees(covered), 1),
            "tracked_360": bool(ok and math.degrees(covered) >= 359.0)}


def bench_accuracy(args: argparse.Namespace) -> dict[str, Any]:
    runs = []
    for motion in args.motions:
        frames = args.turn_frames if motion == "turn" else args.frames
        print(f"  {motion}: {frames} frames, {args.cameras} cameras ...", file=sys.stderr,
              flush=True)
        runs.append(run_motion(motion, args.cameras, frames, args.seed, args.mode))
    raw = np.concatenate([r["raw"] for r in runs])
    smooth = np.concatenate([r["smooth"] for r in runs])
    per_motion = {r["motion"]: table(r["raw"]) for r in runs}
    result: dict[str, Any] = {
        "cameras": args.cameras,
        "mode": args.mode,
        "seed": args.seed,
        "frames": {r["motion"]: len(r["results"]) for r in runs},
        "offline_fps": {r["motion"]: round(len(r["results"]) / r["wall_s"], 1) for r in runs},
        "all_motions": {"reconstructed": table(raw), "smoothed": table(smooth)},
        "per_motion": per_motion,
        "targets": {"median_mm": TARGET_MEDIAN_MM, "p95_mm": TARGET_P95_MM},
    }
    result["meets_error_targets"] = meets(result["all_motions"]["reconstructed"])
    turn = next((r for r in runs if r["motion"] == "turn"), None)
    if turn is not None:
        result["turn"] = turn_check(turn)
    return result


def cluster_config(args: argparse.Namespace, out: Path) -> Path:
    """configs/mocap_6cam.yaml with the run folder moved under runs/bench and, for the
    camera-loss run, one camera going dark at a frame (``stop_at``, see mocap.nodes)."""
    text = Path("configs/mocap_6cam.yaml").read_text()
    text = text.replace("out: runs/mocap_6cam", f"out: {out}")
    if args.stop_camera is not None:
        anchor = f"  {args.stop_camera}: *camera\n"
        if anchor not in text:
            raise SystemExit(f"--stop-camera {args.stop_camera}: not a camera PC of the config")
        text = text.replace(anchor, (
            f"  {args.stop_camera}:\n    <<: *camera\n    args:\n      <<: *studio\n"
            f"      stop_at: {args.stop_at}\n"))
    path = Path("runs/bench/mocap_6cam_bench.yaml")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def bench_cluster(args: argparse.Namespace) -> dict[str, Any]:
    out = Path("runs/bench/mocap_cluster")
    config = cluster_config(args, out)
    cmd = [sys.executable, "-m", "rpv_async.cli.sim", str(config), "--frames",
           str(args.cluster_frames), "--quiet", "--summary-json", "runs/bench/mocap_sim.json"]
    print(f"  cluster: {' '.join(cmd[2:])}", file=sys.stderr, flush=True)
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=args.cluster_timeout)
    report_path = out / "report.json"
    if proc.returncode != 0 or not report_path.is_file():
        return {"ok": False, "returncode": proc.returncode, "stderr": proc.stderr[-2000:]}
    report = json.loads(report_path.read_text())
    expected = report["frames"]["expected"]
    delivered = report["frames"]["delivered"]
    dropped = max(expected - delivered, 0)
    result: dict[str, Any] = {
        "ok": True,
        "frames_expected": expected,
        "frames_delivered": delivered,
        "dropped_share": round(dropped / expected, 4) if expected else None,
        "latency_ms": report["latency_ms"],
        "drops": report["drops"],
        "frames_by_contributing_cameras": report["frames_by_contributing_cameras"],
        "meets_drop_target": bool(expected and dropped / expected <= 0.01),
        "meets_latency_target": bool((report["latency_ms"]["p99"] or 1e9) <= 100.0),
    }
    if args.stop_camera is not None:
        doc = json.loads((out / "points3d.json").read_text())
        posed = {f["frame"] for f in doc["frames"]
                 if all(f[name] is not None for name in POINT_NAMES)}
        after = range(args.stop_at, expected)
        before = range(0, min(args.stop_at, expected))
        result["camera_stopped"] = {
            "pc": args.stop_camera,
            "at_frame": args.stop_at,
            "pose_share_after": round(sum(f in posed for f in after) / max(len(after), 1), 3),
            "pose_share_before": round(sum(f in posed for f in before) / max(len(before), 1), 3),
        }
        result["meets_camera_loss_target"] = result["camera_stopped"]["pose_share_after"] >= 0.95
    return result


def print_accuracy(res: dict[str, Any]) -> None:
    print(f"\n3-D error, {res['cameras']} cameras, mode {res['mode']}, all motions "
          f"(targets: median <= {TARGET_MEDIAN_MM:g} mm, p95 <= {TARGET_P95_MM:g} mm)")
    print(f"{'point':<12}{'median':>9}{'p95':>9}{'cover':>7}   {'smoothed med':>12}{'p95':>8}")
    rec, smo = res["all_motions"]["reconstructed"], res["all_motions"]["smoothed"]
    for name in POINT_NAMES:
        a, b = rec[name], smo[name]
        print(f"{name:<12}{a['median_mm']!s:>9}{a['p95_mm']!s:>9}{a['coverage']:>7}   "
              f"{b['median_mm']!s:>12}{b['p95_mm']!s:>8}")
    print(f"error targets met: {res['meets_error_targets']}")
    print("\nper motion, median mm (reconstructed):")
    print(f"{'motion':<8}" + "".join(f"{n[:10]:>11}" for n in POINT_NAMES))
    for motion, t in res["per_motion"].items():
        print(f"{motion:<8}" + "".join(f"{t[n]['median_mm']!s:>11}" for n in POINT_NAMES))
    if "turn" in res:
        turn = res["turn"]
        print(f"\nturn: pan range {turn['pan_range_deg']} deg, good share per 45-deg sector "
              f"{turn['sector_good_share']}, tracked through 360: {turn['tracked_360']}")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--cameras", type=int, default=6)
    p.add_argument("--frames", type=int, default=150, help="frames per motion (not turn)")
    p.add_argument("--turn-frames", type=int, default=300, help="frames of the 360-degree turn")
    p.add_argument("--motions", nargs="+", default=list(MOTIONS), choices=MOTIONS)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--mode", choices=("nview", "pair"), default="nview")
    p.add_argument("--cluster", action="store_true", help="also run the 6-camera cluster")
    p.add_argument("--cluster-frames", type=int, default=900)
    p.add_argument("--cluster-timeout", type=float, default=600.0)
    p.add_argument("--stop-camera", type=int, default=None, metavar="PC",
                   help="cluster run: this camera PC goes dark at --stop-at")
    p.add_argument("--stop-at", type=int, default=300, metavar="FRAME")
    p.add_argument("--skip-accuracy", action="store_true", help="only the cluster run")
    p.add_argument("--json", default="runs/bench/mocap.json")
    args = p.parse_args()
    result: dict[str, Any] = {}
    if not args.skip_accuracy:
        print("bench_mocap: accuracy (offline pipeline on the studio)", file=sys.stderr)
        result["accuracy"] = bench_accuracy(args)
        print_accuracy(result["accuracy"])
    if args.cluster:
        result["cluster"] = bench_cluster(args)
        c = result["cluster"]
        print("\ncluster (rpv-sim configs/mocap_6cam.yaml):")
        if c["ok"]:
            print(f"  frames {c['frames_delivered']}/{c['frames_expected']} delivered, dropped "
                  f"{c['dropped_share']:.1%} (target <= 1%: {c['meets_drop_target']}); latency "
                  f"p50 {c['latency_ms']['p50']} ms p99 {c['latency_ms']['p99']} ms "
                  f"(target p99 <= 100 ms: {c['meets_latency_target']})")
            print(f"  frames by contributing cameras: {c['frames_by_contributing_cameras']}")
            if "camera_stopped" in c:
                s = c["camera_stopped"]
                print(f"  camera PC {s['pc']} dark from frame {s['at_frame']}: full poses for "
                      f"{s['pose_share_after']:.1%} of the later frames (before: "
                      f"{s['pose_share_before']:.1%}; target >= 95%: "
                      f"{c['meets_camera_loss_target']})")
        else:
            print(f"  failed: rc={c['returncode']}\n{c['stderr']}")
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"\nsaved {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
