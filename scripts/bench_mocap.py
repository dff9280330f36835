#!/usr/bin/env python
"""Benchmark of the motion capture against issues 10 and 15; prints a table, saves JSON.

Accuracy (always): the in-process pipeline (``mocap.pipeline``, the same code the cluster
nodes wrap) on the synthetic studio, every motion script, against ground truth:

- 3-D error per point over all motions: median <= 15 mm and p95 <= 40 mm (reconstructed
  points, i.e. triangulated this frame; also the filtered estimate);
- the turning motion tracked through a full 360 degrees: the true body pan split into 8
  sectors of 45 degrees, and in every sector at least 90 % of the frames have all six
  points reconstructed with a mean error <= 40 mm.

Live cluster (unless ``--no-cluster``; issue 15): ``rpv-sim`` runs, 900 frames at 30 fps
by default, each measured from the cluster's own run folder (``report.json``: the live
points against the studio's ground truth), in one go:

- ``idle``: configs/mocap_6cam.yaml as it is (targets: <= 0.5 % dropped, capture-to-pose
  p99 <= 67 ms, every point's live median <= 15 mm and p95 <= 40 mm, the whole cluster
  <= 50 % of the machine's CPU);
- ``busy``: the same with one core kept busy by another process for the whole run
  (<= 2 % lost, p99 <= 100 ms, median <= 20 mm);
- ``drops``: 10 % of the frames dropped at random at the integration node (its
  ``drop_share`` fault injection; median <= 20 mm, no smoothed point ever > 0.3 m off);
- ``60fps``: configs/mocap_6cam_60.yaml for the same seconds (<= 1 % dropped, p99 <= 50 ms);
- ``kill``: camera PC 3 killed at frame 300 (``fail_at``; ``optional: true, restart: true``
  keep the cluster going) and the share of later frames with a full pose (>= 95 %);
- ``slow``: the idle run on a slower machine, emulated: every process of the cluster in a
  CPU cgroup whose CFS quota is ``--slow-share`` (0.5) of the machine, refilled every
  10 ms (``CpuCap``), so the cluster gets the CPU time of a machine that much slower
  (not its cache or memory speed). Judged by the idle targets without the CPU share; the
  cgroup's throttling counts go into the JSON. Skipped, with the reason, where no CPU
  cgroup can be made (needs root and the cgroup-v1 ``cpu`` or the v2 ``cpu.max``
  controller).

Each gives dropped %, p50/p99, every point's live median/p95, the largest smoothed-point
error, the cluster's share of the machine's CPU and other tenants' share over the run
(scripts/_benchlib.py, which also records the CPU model and the load before and after).
``--only`` runs a subset; ``--realtime`` adds every run under SCHED_FIFO.

Everything goes into one JSON (``--json``, default ``runs/bench/mocap.json``) whose
``targets`` block holds every target figure and whether it was met.

    .venv/bin/python scripts/bench_mocap.py --realtime        # everything (~6 min)
    .venv/bin/python scripts/bench_mocap.py --quick           # every figure, short runs
    .venv/bin/python scripts/bench_mocap.py --no-cluster --frames 90 --cameras 2
    .venv/bin/python scripts/bench_mocap.py --no-cluster --no-foot-model --no-doubtful-views
    .venv/bin/python scripts/bench_mocap.py --skip-accuracy --cluster-frames 300
    .venv/bin/python scripts/bench_mocap.py --skip-accuracy --only drops 60fps --cluster-frames 150

Figures are from one run on whatever machine runs it (the project's 2-core box is shared;
timings are noisy).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from mocap._progress import Progress
from mocap.fusion import Method
from mocap.offline import make_studio, run_offline, studio_pipeline
from mocap.report import POINT_NAMES, TARGET_MEDIAN_MM, TARGET_P95_MM, point_errors

sys.path.insert(0, str(Path(__file__).resolve().parent))  # _benchlib, also when imported
from _benchlib import CpuWindow, save_json

MOTIONS = ("wave", "walk", "turn", "cross", "reach")
SECTORS = 8
SECTOR_MIN_SHARE = 0.9
TURN_MAX_MEAN_MM = 40.0


def run_motion(motion: str, cameras: int, frames: int, seed: int, mode: str,
               **integrator: Any) -> dict[str, Any]:
    studio = make_studio(cameras, motion, seed, frames)
    pipe = studio_pipeline(studio, mode=mode, **integrator)
    truth = {f: studio.ground_truth(f).points for f in range(frames)}
    start = time.perf_counter()
    run = run_offline(pipe, range(frames), lambda c, f: studio.render(c, f).yuyv,
                      fps=studio.fps, ground_truth=lambda f: truth[f])
    wall = time.perf_counter() - start
    raw = point_errors(run.results, truth)
    smooth = point_errors(run.results, truth, smoothed=True, reconstructed_only=False)
    pans = np.array([studio.pose(f).pan for f in range(frames)])
    return {"motion": motion, "raw": raw, "smooth": smooth, "pans": pans,
            "results": run.results, "wall_s": wall, "summary": run.summary,
            "stage_cpu_s": stage_seconds(pipe), "frames": frames}


def stage_seconds(pipe: Any) -> dict[str, dict[str, float]]:
    """Thread-CPU seconds per stage summed over the run: the integrator's (fuse, foot model,
    filter/IK, predicted views) and the trackers' (per camera-frame, all cameras summed)."""
    trackers: dict[str, float] = {}
    for tracker in pipe.trackers:
        times = getattr(tracker, "stage_cpu", None)
        for name, sec in (times.seconds if times is not None else {}).items():
            trackers[name] = trackers.get(name, 0.0) + sec
    return {"integrator": dict(pipe.integrator.stage_cpu.seconds), "tracker": trackers}


def stage_table(runs: list[dict[str, Any]], cameras: int) -> dict[str, dict[str, float]]:
    """Mean CPU ms per frame of each stage over all runs: the integration node's per frame,
    the 2-D tracker's per camera and frame (issue 15's budget: <= 3 ms and <= 2 ms)."""
    frames = sum(r["frames"] for r in runs)
    out: dict[str, dict[str, float]] = {}
    for part, per in (("integrator", frames), ("tracker", frames * cameras)):
        total: dict[str, float] = {}
        for r in runs:
            for name, sec in r["stage_cpu_s"][part].items():
                total[name] = total.get(name, 0.0) + sec
        out[part] = {k: round(v / max(per, 1) * 1e3, 3) for k, v in total.items()}
        out[part]["total"] = round(sum(out[part].values()), 3)
    return out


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
    # N frames of a full turn sample 360 (N-1)/N degrees of it (the last frame is one step
    # short of the first): that is "through 360".
    full_turn = 360.0 * (len(pans) - 1) / max(len(pans), 1) - 0.5
    return {"sector_good_share": shares, "pan_range_deg": round(math.degrees(covered), 1),
            "tracked_360": bool(ok and math.degrees(covered) >= full_turn)}


def bench_accuracy(args: argparse.Namespace) -> dict[str, Any]:
    runs = []
    bar = Progress(len(args.motions), "bench_mocap accuracy", unit="motions", every_s=0.0)
    for motion in args.motions:
        frames = args.turn_frames if motion == "turn" else args.frames
        print(f"  {motion}: {frames} frames, {args.cameras} cameras ...", file=sys.stderr,
              flush=True)
        runs.append(run_motion(motion, args.cameras, frames, args.seed, args.mode,
                               foot_model=not args.no_foot_model,
                               doubtful_views=not args.no_doubtful_views))
        bar.update(motion=motion)
    bar.close()
    raw = np.concatenate([r["raw"] for r in runs])
    smooth = np.concatenate([r["smooth"] for r in runs])
    per_motion = {r["motion"]: table(r["raw"]) for r in runs}
    result: dict[str, Any] = {
        "cameras": args.cameras,
        "mode": args.mode,
        "foot_model": not args.no_foot_model,
        "doubtful_views": not args.no_doubtful_views,
        "seed": args.seed,
        "frames": {r["motion"]: len(r["results"]) for r in runs},
        "offline_fps": {r["motion"]: round(len(r["results"]) / r["wall_s"], 1) for r in runs},
        "all_motions": {"reconstructed": table(raw), "smoothed": table(smooth)},
        "per_motion": per_motion,
        "targets": {"median_mm": TARGET_MEDIAN_MM, "p95_mm": TARGET_P95_MM},
        "stage_cpu_ms_per_frame": stage_table(runs, args.cameras),
        "load_average": round(os.getloadavg()[0], 2),
    }
    result["meets_error_targets"] = meets(result["all_motions"]["reconstructed"])
    turn = next((r for r in runs if r["motion"] == "turn"), None)
    if turn is not None:
        result["turn"] = turn_check(turn)
    return result


#: The live scenarios (issue 15) and their targets; ``--only`` picks some.
SCENARIOS = ("idle", "busy", "drops", "60fps", "kill", "slow")
LIVE_TARGETS: dict[str, dict[str, float]] = {
    # dropped share, capture-to-pose p99 (ms), every point's live median / p95 (mm),
    # the largest smoothed-point error (mm), the cluster's share of the machine's CPU.
    "idle": {"dropped": 0.005, "p99_ms": 67.0, "median_mm": 15.0, "p95_mm": 40.0,
             "cpu_share": 0.5},
    "busy": {"dropped": 0.02, "p99_ms": 100.0, "median_mm": 20.0},
    "drops": {"median_mm": 20.0, "smoothed_max_mm": 300.0},
    "60fps": {"dropped": 0.01, "p99_ms": 50.0},
    "kill": {"dropped": 0.01, "p99_ms": 100.0},
    # A machine --slow-share as fast (emulated): the targets must hold with margin.
    "slow": {"dropped": 0.005, "p99_ms": 67.0, "median_mm": 15.0, "p95_mm": 40.0},
}


class CpuCap:
    """A CPU cgroup that gives its processes ``share`` of the machine's CPU time, in CFS
    quota refilled every ``period_us`` (short, so that a frame's work is spread as on a
    slower CPU instead of running at full speed and then stalling for a long period).

    ``preexec`` joins the calling (child) process, whose children inherit the group; the
    group is removed on exit. ``CpuCap.unavailable()`` says why none can be made here."""

    V1 = Path("/sys/fs/cgroup/cpu")
    V2 = Path("/sys/fs/cgroup")

    def __init__(self, share: float, period_us: int = 10_000) -> None:
        if not 0.0 < share <= 1.0:
            raise SystemExit(f"--slow-share: expected a share in (0, 1], got {share}")
        self.share = share
        self.period_us = period_us
        # The CPUs this process may use (a cpuset or container can give fewer than the host).
        cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
        self.quota_us = max(1000, round(share * (cpus or 1) * period_us))
        v2 = (self.V2 / "cgroup.controllers").is_file()
        self.root = self.V2 if v2 else self.V1
        self.v2 = v2
        self.path = self.root / f"rpv-bench-{os.getpid()}"

    @classmethod
    def unavailable(cls) -> str | None:
        v2 = (cls.V2 / "cgroup.controllers").is_file()
        if v2 and "cpu" not in (cls.V2 / "cgroup.controllers").read_text().split():
            return "cgroup v2 without the cpu controller"
        root = cls.V2 if v2 else cls.V1
        if v2 and "cpu" not in (root / "cgroup.subtree_control").read_text().split():
            return "cgroup v2 whose root does not hand the cpu controller to its children"
        if not v2 and not (root / "cpu.cfs_quota_us").is_file():
            return f"no cgroup-v1 cpu controller at {root}"
        if not os.access(root, os.W_OK):
            return f"{root} is not writable (needs root)"
        return None

    def __enter__(self) -> CpuCap:
        self.path.mkdir()
        try:
            if self.v2:
                (self.path / "cpu.max").write_text(f"{self.quota_us} {self.period_us}\n")
            else:
                (self.path / "cpu.cfs_period_us").write_text(f"{self.period_us}\n")
                (self.path / "cpu.cfs_quota_us").write_text(f"{self.quota_us}\n")
        except OSError:
            self.path.rmdir()
            raise
        return self

    def preexec(self) -> None:
        (self.path / "cgroup.procs").write_text(f"{os.getpid()}\n")

    def stat(self) -> dict[str, int]:
        """The group's throttling counts (cpu.stat)."""
        text = (self.path / "cpu.stat").read_text()
        return {k: int(v) for k, v in (line.split() for line in text.splitlines() if line)}

    def __exit__(self, *exc: object) -> None:
        # Whatever is still in the group (rpv-sim's nodes after a timeout killed rpv-sim
        # alone) is killed: the group cannot be removed with processes in it.
        for pid in (self.path / "cgroup.procs").read_text().split():
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(int(pid), signal.SIGKILL)
        for _ in range(100):  # the last processes may still be exiting
            try:
                self.path.rmdir()
                return
            except OSError:
                time.sleep(0.05)
        print(f"bench_mocap: could not remove the cgroup {self.path}", file=sys.stderr)


def cluster_config(out: Path, fault: dict[int, dict[str, int]] | None, tag: str,
                   foot_model: bool = True, base: str = "configs/mocap_6cam.yaml",
                   integrate: dict[str, Any] | None = None) -> Path:
    """``base`` with the run folder moved under the benchmark's folder, extra arguments for
    the integration node (``integrate``: e.g. ``drop_share``; ``foot_model: false``) and,
    for the camera-loss runs, fault-injection arguments on some camera PCs (``fail_at``:
    the process crashes at that frame -- the config's ``optional``/``restart`` let the
    cluster carry on and start it again; ``stop_at``: the camera goes dark, see
    mocap.nodes)."""
    text = Path(base).read_text()
    at = text.index("      out: ")
    end = text.index("\n", at) + 1
    extra = dict(integrate or {})
    if not foot_model:
        extra["foot_model"] = "false"
    # The integration node's args: its `out:` line moved, the extra ones after it, and
    # the config's own lines of those keys dropped (a key twice is a config error).
    rest = text[end:]
    stop = rest.find("\n    inputs:")
    args_block, after = (rest, "") if stop < 0 else (rest[:stop + 1], rest[stop + 1:])
    args_block = "".join(line for line in args_block.splitlines(keepends=True)
                         if not any(line.startswith(f"      {k}:") for k in extra))
    text = (text[:at] + f"      out: {out}\n"
            + "".join(f"      {k}: {v}\n" for k, v in extra.items()) + args_block + after)
    for pc, more in (fault or {}).items():
        anchor = f"  {pc}: *camera\n"
        if anchor not in text:
            raise SystemExit(f"camera PC {pc}: not a camera PC of the config")
        lines = "".join(f"      {k}: {v}\n" for k, v in more.items())
        text = text.replace(anchor, f"  {pc}:\n    <<: *camera\n    args:\n      <<: *studio\n"
                                    f"{lines}")
    path = out.parent / f"mocap_{tag}.yaml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def _busy_core() -> subprocess.Popen[bytes]:
    """Another process keeping one core busy for the whole run (a spinning Python)."""
    return subprocess.Popen([sys.executable, "-c", "while True: pass"])


def run_cluster(args: argparse.Namespace, tag: str, *, realtime: bool,
                fault: dict[int, dict[str, int]] | None = None, busy: bool = False,
                base: str = "configs/mocap_6cam.yaml", frames: int | None = None,
                integrate: dict[str, Any] | None = None,
                cap: CpuCap | None = None) -> dict[str, Any]:
    """One ``rpv-sim`` run; its figures from the cluster's own run folder (report.json,
    measured against the studio's ground truth) and the machine's CPU over the run."""
    frames = frames or args.cluster_frames
    out = Path(args.work) / f"run_{tag}"
    config = cluster_config(out, fault, tag, foot_model=not args.no_foot_model, base=base,
                            integrate=integrate)
    sim_json = Path(args.work) / f"sim_{tag}.json"
    cmd = [sys.executable, "-m", "rpv_async.cli.sim", str(config), "--frames", str(frames),
           "--quiet", "--summary-json", str(sim_json)]
    if realtime:
        cmd.append("--realtime")
    extra = (" + one busy core" if busy else "") + (
        f" in a cgroup with {cap.share:.0%} of the machine's CPU" if cap else "")
    print(f"  cluster {tag}: {' '.join(cmd[2:])}{extra}", file=sys.stderr, flush=True)
    hog = _busy_core() if busy else None
    window = CpuWindow()
    start = time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=args.cluster_timeout,
                              preexec_fn=cap.preexec if cap else None)
    except subprocess.TimeoutExpired as exc:
        return {"ok": False, "returncode": None,
                "stderr": f"timed out after {exc.timeout} s: {str(exc.stderr or '')[-2000:]}"}
    finally:
        # The machine's shares before the hog is reaped: our share is the cluster's alone
        # (a child's CPU counts as ours only once it has been waited for).
        shares = window.shares()
        if hog is not None:
            hog.kill()
            hog.wait()
    wall = time.perf_counter() - start
    report_path = out / "report.json"
    if proc.returncode != 0 or not report_path.is_file():
        return {"ok": False, "returncode": proc.returncode, "stderr": proc.stderr[-2000:]}
    report = json.loads(report_path.read_text())
    sim = json.loads(sim_json.read_text()) if sim_json.is_file() else {}
    expected = report["frames"]["expected"]
    delivered = report["frames"]["delivered"]
    dropped = max(expected - delivered, 0)
    cpu: dict[str, dict[str, Any]] = {
        pc: (node.get("task") or {})["cpu"] for pc, node in sim.get("nodes", {}).items()
        if (node.get("task") or {}).get("cpu")}
    err = report.get("error_3d") or {}
    live = {k: {"median": v["median_mm"], "p95": v["p95_mm"]}
            for k, v in err.get("reconstructed", {}).items()}
    smoothed_max = max((v["max_mm"] for v in err.get("smoothed", {}).values()
                        if v.get("max_mm") is not None), default=None)
    result: dict[str, Any] = {
        "ok": True,
        "config": base,
        "realtime": realtime,
        "busy_core": busy,
        "cpu_cap": None if cap is None else {
            "share": cap.share, "period_us": cap.period_us, "quota_us": cap.quota_us,
            "cgroup_stat": cap.stat()},
        "integrate_args": integrate or {},
        "wall_s": round(wall, 1),
        "frames_expected": expected,
        "frames_delivered": delivered,
        "dropped_share": round(dropped / expected, 4) if expected else None,
        "latency_ms": report["latency_ms"],
        "drops": report["drops"],
        "frames_by_contributing_cameras": report["frames_by_contributing_cameras"],
        "error_3d_live_mm": live,
        "smoothed_max_mm": smoothed_max,
        "machine": shares,
        "cluster_cpu_share": shares["our_share"],
        "mosaic": report.get("mosaic"),
        "lost": sim.get("lost"),
        "restarts": {pc: node.get("restarts") for pc, node in sim.get("nodes", {}).items()
                     if node.get("restarts")},
        # Frames the integration node fused without the foot model (late: foot_model_shed).
        "foot_model_shed_frames": {pc: (node.get("task") or {})["foot_model_shed_frames"]
                                   for pc, node in sim.get("nodes", {}).items()
                                   if "foot_model_shed_frames" in (node.get("task") or {})},
        "cpu_ms_per_frame": {pc: c.get("process_cpu_ms_per_frame") for pc, c in cpu.items()},
        "stage_cpu_ms_per_frame": {pc: c.get("stage_cpu_ms_per_frame") for pc, c in cpu.items()},
        # The figures above are per frame the task PROCESSED; a frame the runtime dropped
        # before the task (late, overload skip) still costs its receive path, so they grow
        # with the drops. The runtime's own counters are per due frame (every FSS).
        "runtime_cpu_ms_per_due_frame": {
            pc: {"process": node["cpu"].get("per_frame_ms"),
                 "event_loop": node["cpu"].get("loop_per_frame_ms")}
            for pc, node in sim.get("nodes", {}).items() if node.get("cpu")},
    }
    if fault:
        pc, extra = next(iter(fault.items()))
        at = int(extra.get("fail_at", extra.get("stop_at", 0)))
        doc = json.loads((out / "points3d.json").read_text())
        posed = {f["frame"] for f in doc["frames"]
                 if all(f[name] is not None for name in POINT_NAMES)}
        after = range(at, expected)
        before = range(0, min(at, expected))
        result["camera_loss"] = {
            "pc": pc,
            "how": "killed (os._exit)" if "fail_at" in extra else "dark (stop_at)",
            "at_frame": at,
            "pose_share_after": round(sum(f in posed for f in after) / max(len(after), 1), 3),
            "pose_share_before": round(sum(f in posed for f in before) / max(len(before), 1), 3),
        }
    return result


def judge(scenario: str, c: dict[str, Any]) -> dict[str, bool | None]:
    """Each of the scenario's targets: met, missed, or None (no figure)."""
    t = LIVE_TARGETS[scenario]
    out: dict[str, bool | None] = {}
    if "dropped" in t:
        out["dropped"] = c["dropped_share"] is not None and c["dropped_share"] <= t["dropped"]
    if "p99_ms" in t:
        p99 = c["latency_ms"].get("p99")
        out["p99_ms"] = None if p99 is None else p99 <= t["p99_ms"]
    live = c["error_3d_live_mm"]
    if "median_mm" in t:
        out["median_mm"] = bool(live) and all(
            e["median"] is not None and e["median"] <= t["median_mm"] for e in live.values())
    if "p95_mm" in t:
        out["p95_mm"] = bool(live) and all(
            e["p95"] is not None and e["p95"] <= t["p95_mm"] for e in live.values())
    if "smoothed_max_mm" in t:
        m = c["smoothed_max_mm"]
        out["smoothed_max_mm"] = None if m is None else m <= t["smoothed_max_mm"]
    if "cpu_share" in t:
        out["cpu_share"] = c["cluster_cpu_share"] <= t["cpu_share"]
    if "camera_loss" in c:
        out["pose_share_after_kill"] = c["camera_loss"]["pose_share_after"] >= 0.95
    return out


def bench_cluster(args: argparse.Namespace) -> dict[str, dict[str, Any]]:
    """The live scenarios of ``args.only`` (default all), each plain and, with
    ``--realtime``, also under SCHED_FIFO."""
    modes = [False, True] if args.realtime else [False]
    runs: dict[str, dict[str, Any]] = {}
    bar = Progress(len(modes) * len(args.only), "bench_mocap live", unit="runs", every_s=0.0)
    for realtime in modes:
        suffix = "_realtime" if realtime else ""
        for scenario in args.only:
            kw: dict[str, Any] = {}
            if scenario == "busy":
                kw["busy"] = True
            elif scenario == "drops":
                kw["integrate"] = {"drop_share": args.drop_share, "drop_seed": args.seed}
            elif scenario == "60fps":
                kw["base"] = "configs/mocap_6cam_60.yaml"
                kw["frames"] = 2 * args.cluster_frames  # the same seconds
            elif scenario == "kill":
                kw["fault"] = {args.kill_camera: {"fail_at": args.kill_at}}
            tag = f"{scenario}{suffix}"
            if scenario == "slow":
                why = CpuCap.unavailable()
                if why is not None:
                    print(f"  cluster {tag}: skipped ({why})", file=sys.stderr)
                    runs[tag] = {"ok": False, "skipped": why, "returncode": None, "stderr": ""}
                    bar.update(run=tag)
                    continue
                with CpuCap(args.slow_share) as cap:
                    c = run_cluster(args, tag, realtime=realtime, cap=cap, **kw)
            else:
                c = run_cluster(args, tag, realtime=realtime, **kw)
            if c["ok"]:
                c["targets_met"] = judge(scenario, c)
            runs[tag] = c
            bar.update(run=tag)  # after the run: its CPU window has closed
    bar.close()
    return runs


def print_cluster(runs: dict[str, dict[str, Any]]) -> None:
    print("\nlive cluster (rpv-sim, 8 local processes; errors from the run folder vs truth)")
    for tag, c in runs.items():
        if c.get("skipped"):
            print(f"  {tag}: skipped ({c['skipped']})")
            continue
        if not c["ok"]:
            print(f"  {tag}: failed rc={c['returncode']}\n{c['stderr']}")
            continue
        lat = c["latency_ms"]
        m = c["machine"]
        print(f"  {tag}: {c['frames_delivered']}/{c['frames_expected']} frames, dropped "
              f"{c['dropped_share']:.2%} {c['drops']}; capture-to-pose p50 {lat['p50']} ms "
              f"p99 {lat['p99']} ms; smoothed max {c['smoothed_max_mm']} mm; cluster CPU "
              f"{c['cluster_cpu_share']:.0%} of the machine, other tenants "
              f"{m['other_tenants_share']:.0%}")
        print("      live median / p95 mm: " + ", ".join(
            f"{k} {e['median']}/{e['p95']}" for k, e in c["error_3d_live_mm"].items()))
        for pc, shed in (c.get("foot_model_shed_frames") or {}).items():
            print(f"      PC {pc}: {shed} of {c['frames_delivered']} frames fused without the "
                  f"foot model (started late: foot_model_shed)")
        for pc, stages in sorted((c.get("stage_cpu_ms_per_frame") or {}).items()):
            process = (c.get("cpu_ms_per_frame") or {}).get(pc)
            top = sum(v for k, v in stages.items() if "/" not in k)
            rest = "" if process is None else (
                f"; process {process:.2f}, of which outside the stages {process - top:.2f}")
            due = (c.get("runtime_cpu_ms_per_due_frame") or {}).get(pc) or {}
            if due.get("process") is not None and due.get("event_loop") is not None:
                rest += (f" (per due frame: process {due['process']:.2f}, event loop "
                         f"{due['event_loop']:.2f})")
            print(f"      PC {pc} CPU ms/frame: " + ", ".join(
                f"{k} {v:.2f}" for k, v in stages.items()) + rest)
        if c.get("cpu_cap"):
            cc = c["cpu_cap"]
            st = cc["cgroup_stat"]
            print(f"      CPU cap {cc['share']:.0%} of the machine ({cc['quota_us']} us every "
                  f"{cc['period_us']} us): throttled in {st.get('nr_throttled')} of "
                  f"{st.get('nr_periods')} periods")
        if "camera_loss" in c:
            s = c["camera_loss"]
            print(f"      camera PC {s['pc']} {s['how']} at frame {s['at_frame']}: full poses "
                  f"for {s['pose_share_after']:.1%} of the later frames (before "
                  f"{s['pose_share_before']:.1%}); restarts {c['restarts']}")
        print(f"      targets met: {c.get('targets_met')}")


def targets(result: dict[str, Any]) -> dict[str, Any]:
    """The issue's target figures in one place (None where that part did not run)."""
    acc = result.get("accuracy") or {}
    rec = (acc.get("all_motions") or {}).get("reconstructed") or {}
    runs = result.get("cluster") or {}
    out: dict[str, Any] = {
        "error_mm_all_motions": {n: {"median": e["median_mm"], "p95": e["p95_mm"]}
                                 for n, e in rec.items()},
        "error_targets_met": acc.get("meets_error_targets"),
        "turn_tracked_360": (acc.get("turn") or {}).get("tracked_360"),
        "turn_sector_good_share": (acc.get("turn") or {}).get("sector_good_share"),
        "live_targets": LIVE_TARGETS,
    }
    for tag, c in runs.items():
        if not c.get("ok"):
            out[f"cluster_{tag}"] = f"skipped: {c['skipped']}" if c.get("skipped") else "failed"
            continue
        entry = {"dropped_share": c["dropped_share"], "latency_p99_ms": c["latency_ms"]["p99"],
                 "latency_p50_ms": c["latency_ms"]["p50"],
                 "error_3d_live_mm": c["error_3d_live_mm"],
                 "smoothed_max_mm": c["smoothed_max_mm"],
                 "cluster_cpu_share": c["cluster_cpu_share"],
                 "other_tenants_share": c["machine"]["other_tenants_share"],
                 "met": c.get("targets_met")}
        if "camera_loss" in c:
            entry["pose_share_after_kill"] = c["camera_loss"]["pose_share_after"]
        out[f"cluster_{tag}"] = entry
    return out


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
    stages = res["stage_cpu_ms_per_frame"]
    print(f"\nCPU per stage (thread CPU, mean ms per frame, load {res['load_average']}; issue "
          "15: integration <= 3 ms, tracker <= 2 ms per camera; the means include first-call "
          "costs such as the skin table, ~0.1 s once: scripts/bench_track2d.py gives medians):")
    for part, label in (("integrator", "integration node, per frame"),
                        ("tracker", "2-D tracker, per camera and frame")):
        row = stages[part]
        print(f"  {label}: " + ", ".join(f"{k} {v:.2f}" for k, v in row.items()))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true",
                   help="short runs (45 frames a motion, 150 of the turn, 300 live frames, "
                        "kill at 150): a smoke test of every figure, not the targets")
    p.add_argument("--cameras", type=int, default=6)
    p.add_argument("--frames", type=int, default=None, help="frames per motion (not turn; 150)")
    p.add_argument("--turn-frames", type=int, default=None,
                   help="frames of the 360-degree turn (300)")
    p.add_argument("--motions", nargs="+", default=list(MOTIONS), choices=MOTIONS)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--mode", choices=("nview", "pair"), default="nview")
    p.add_argument("--no-foot-model", action="store_true",
                   help="integrator without the silhouette foot model (mocap.fusion.foot_offsets)")
    p.add_argument("--no-doubtful-views", action="store_true",
                   help="integrator without the doubtful-view fallback of fuse_points")
    p.add_argument("--no-cluster", action="store_true", help="skip the live cluster runs")
    p.add_argument("--only", nargs="+", choices=SCENARIOS, default=list(SCENARIOS),
                   help="live scenarios to run (default all): idle, busy (one core kept "
                        "busy by another process), drops (--drop-share injected at the "
                        "integration node), 60fps (configs/mocap_6cam_60.yaml, the same "
                        "seconds), kill (a camera PC killed mid-run), slow (the idle run "
                        "with --slow-share of the CPU: a slower machine, emulated)")
    p.add_argument("--slow-share", type=float, default=0.5,
                   help="share of the machine's CPU the slow scenario gives the cluster "
                        "(0.5: a machine half as fast)")
    p.add_argument("--drop-share", type=float, default=0.1,
                   help="share of frames the drops scenario drops at random (0.1)")
    p.add_argument("--cluster-frames", type=int, default=None, help="live frames (900)")
    p.add_argument("--cluster-timeout", type=float, default=240.0)
    p.add_argument("--kill-camera", type=int, default=3, metavar="PC",
                   help="camera PC killed in the camera-loss run (default 3)")
    p.add_argument("--kill-at", type=int, default=None, metavar="FRAME",
                   help="frame it is killed at (default 300)")
    p.add_argument("--realtime", action="store_true",
                   help="also run the cluster under SCHED_FIFO (rpv-sim --realtime; needs "
                        "CAP_SYS_NICE): figures free of other work on a shared machine")
    p.add_argument("--skip-accuracy", action="store_true", help="only the cluster runs")
    p.add_argument("--json", default="runs/bench/mocap.json")
    p.add_argument("--work", default="runs/bench/mocap_cluster", metavar="DIR",
                   help="folder for the cluster runs' configs, summaries and run folders "
                        "(one per concurrent benchmark)")
    args = p.parse_args()
    quick = args.quick
    args.frames = args.frames or (45 if quick else 150)
    args.turn_frames = args.turn_frames or (150 if quick else 300)
    args.cluster_frames = args.cluster_frames or (300 if quick else 900)
    args.kill_at = args.kill_at if args.kill_at is not None else (150 if quick else 300)
    result: dict[str, Any] = {"quick": quick}
    if not args.skip_accuracy:
        print("bench_mocap: accuracy (offline pipeline on the studio)", file=sys.stderr)
        result["accuracy"] = bench_accuracy(args)
        print_accuracy(result["accuracy"])
    if not args.no_cluster:
        result["cluster"] = bench_cluster(args)
        print_cluster(result["cluster"])
    result["targets"] = targets(result)
    save_json(args.json, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
