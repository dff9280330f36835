#!/usr/bin/env python
"""Whole-cluster benchmark: FSS rate, FSS lateness, and FSS arrival through a pipeline.

Every run is a real ``rpv-sim`` cluster (one OS process per node, shared-memory channels)
on a connection file this script writes to a temporary directory. Sections:

* ``rate``     the highest FSS rate a 2-node source → sink cluster (plus the sync PC)
  sustains with <= 0.1 % loss, 153,600-byte frames (320x240 YUV422); rates tried in
  ascending order, each for ``--seconds`` of frames. Target: 1,000 fps.
* ``latency``  a 4-stage pipeline (source → relay → relay → sink) at 30 fps: FSS emission
  lateness on the sync PC (target p99 <= 0.5 ms on an idle machine) and FSS arrival lateness
  (arrival minus due time) per node, the sink being 4 hops and the second relay 3 stages
  deep (target p99 < 1 ms).

Every run also prints, per node, CPU ms per frame of the whole process and of its event-loop
thread (the node summary's ``cpu``: getrusage / thread_time from the epoch to its last
verdict), so the runtime's own cost is visible; the latency section prints the 3-deep
arrival (PC 3) on its own line. (The runtime's A/B switches -- inline built-ins, the yield
after forwarding an FSS, the timerfd clock -- are settled and gone: docs/runtime.md.)

Figures come from one run; this 2-core machine is shared, so expect noise and compare the
load average printed with them. Usage::

    python scripts/bench_cluster.py [--json runs/bench/cluster.json] [--quick]
        [--only rate|latency] [--rates 250,500,1000,1500,2000] [--seconds 2] [--realtime]
        [--buffers 4]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from _benchlib import save_json

from mocap._progress import Progress
from rpv_async.config import load_connection
from rpv_async.launcher import simulate
from rpv_async.node._invoke import run_loop

ROOT = Path(__file__).resolve().parent.parent

TWO_NODE = """\
cluster: {{name: bench-rate, frame_rate: {rate}, sync: 0, frames: {frames}, buffers: {buffers}}}
nodes:
  0: {{keyword: rpv.sync}}
  1:
    keyword: rpv.source
    outputs: {{out: {{shape: [240, 320, 2], dtype: uint8}}}}
  2:
    keyword: rpv.sink
    inputs: {{in: {{from: 1.out}}}}
"""

FOUR_STAGE = """\
cluster: {{name: bench-fss, frame_rate: 30, sync: 0, frames: {frames}}}
nodes:
  0: {{keyword: rpv.sync}}
  1:
    keyword: rpv.source
    outputs: {{out: {{shape: [240, 320, 2], dtype: uint8}}}}
  2:
    keyword: rpv.relay
    inputs: {{in: {{from: 1.out}}}}
    outputs: {{out: {{shape: [240, 320, 2], dtype: uint8}}}}
  3:
    keyword: rpv.relay
    inputs: {{in: {{from: 2.out}}}}
    outputs: {{out: {{shape: [240, 320, 2], dtype: uint8}}}}
  4:
    keyword: rpv.sink
    inputs: {{in: {{from: 3.out}}}}
"""


REALTIME: list[str] = []


def _run(text: str, tmp: Path, name: str) -> dict[str, Any]:
    path = tmp / f"{name}.yaml"
    path.write_text(text)
    conn = load_connection(path)
    with open(os.devnull, "w") as devnull:
        result = run_loop(simulate(conn, str(path), live=False, out=devnull, timeout=120,
                                   node_args=REALTIME))
    summary = result.summary()
    summary["reason"] = result.reason
    return summary


def bench_rate(tmp: Path, rates: list[float], seconds: float, buffers: int = 4
               ) -> dict[str, Any]:
    rows = []
    best = None
    bar = Progress(len(rates), "bench_cluster rate", unit="runs", every_s=0.0)
    for rate in rates:
        frames = int(rate * seconds)
        s = _run(TWO_NODE.format(rate=rate, frames=frames, buffers=buffers), tmp,
                 f"rate{int(rate)}")
        bar.update(fps=int(rate))  # between runs: each run is its own processes
        sink = s["nodes"]["2"]
        src = s["nodes"]["1"]
        received = sink.get("task", {}).get("received", 0)
        loss = 1.0 - received / frames
        cpu = _cpu(s)
        row = {"fps": rate, "frames": frames, "ok": s["ok"], "received": received,
               "loss_pct": round(100 * loss, 3), "source_dropped": src["dropped"],
               "sink_dropped": sink["dropped"], "run_s": s["run_s"],
               "fss_lateness_ms": s["fss"].get("lateness_ms"),
               "e2e_latency_ms": s["end_to_end_latency_ms"], "cpu_ms_per_frame": cpu,
               "reason": s["reason"]}
        rows.append(row)
        print(f"  {rate:>7.0f} fps  frames={frames:>6} received={received:>6} "
              f"loss={100 * loss:6.3f}%  fss p99={_p(row['fss_lateness_ms'], 'p99')} ms  "
              f"e2e p50={_p(row['e2e_latency_ms'], 'p50')} ms", flush=True)
        print(f"           drops: source {src['dropped']} sink {sink['dropped']}; "
              f"CPU ms/frame (process / loop thread): {_cpu_text(cpu)}", flush=True)
        if s["ok"] and loss <= 0.001:
            best = rate
    bar.close()
    return {"runs": rows, "max_fps_at_0.1pct_loss": best, "target_fps": 1000,
            "frame_bytes": 240 * 320 * 2, "buffers": buffers}


def bench_latency(tmp: Path, frames: int) -> dict[str, Any]:
    s = _run(FOUR_STAGE.format(frames=frames), tmp, "fss")
    per_node = {}
    for pc in ("1", "2", "3", "4"):
        per_node[pc] = s["nodes"][pc].get("fss_arrival_late_ms")
    cpu = _cpu(s)
    deep = per_node["3"]
    out = {"ok": s["ok"], "frames": frames, "fss_emission_lateness_ms": s["fss"].get("lateness_ms"),
           "fss_arrival_late_ms": per_node,
           "fss_arrival_3_deep_ms": deep,
           "stage_depth": {"1": 1, "2": 2, "3": 3, "4": 4},
           "targets": {"emission_p99_ms": 0.5, "arrival_3_deep_p99_ms": 1.0},
           "e2e_latency_ms": s["end_to_end_latency_ms"], "cpu_ms_per_frame": cpu}
    print(f"  FSS emission lateness ms: {s['fss'].get('lateness_ms')}")
    for pc, lat in per_node.items():
        print(f"  FSS arrival late at PC {pc} ({pc} hop(s) from the sync PC): {lat}")
    print(f"  CPU ms/frame (process / loop thread): {_cpu_text(cpu)}")
    print(f"  FSS arrival 3 stages deep (PC 3): p50={_p(deep, 'p50')} p99={_p(deep, 'p99')} ms "
          f"(target p99 < 1 ms)")
    return out


def _cpu(s: dict[str, Any]) -> dict[str, Any]:
    """Per node: CPU ms per frame of the whole process and of its event-loop thread alone
    (from the node summary's ``cpu``: getrusage and thread_time between epoch and end)."""
    out = {}
    for pc, node in s["nodes"].items():
        cpu = node.get("cpu")
        if cpu:
            out[pc] = {"keyword": node["keyword"], "process": cpu["per_frame_ms"],
                       "loop": cpu["loop_per_frame_ms"], "inline_user": cpu["inline_user"]}
    return out


def _cpu_text(cpu: dict[str, Any]) -> str:
    return "  ".join(f"PC {pc} {c['keyword']} {c['process']:.3f}/{c['loop']:.3f}"
                     for pc, c in cpu.items())


def _p(d: dict[str, Any] | None, key: str) -> Any:
    return None if not d else d.get(key)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", default=str(ROOT / "runs" / "bench" / "cluster.json"))
    parser.add_argument("--quick", action="store_true", help="fewer rates, shorter runs")
    parser.add_argument("--only", choices=["rate", "latency"], default=None)
    parser.add_argument("--rates", default="250,500,1000,1500,2000")
    parser.add_argument("--seconds", type=float, default=2.0)
    parser.add_argument("--buffers", type=int, default=4,
                        help="send buffers of the source (rate section): each absorbs one "
                             "frame time of a stalled sink")
    parser.add_argument("--realtime", action="store_true",
                        help="nodes under SCHED_FIFO (rpv-node --realtime)")
    args = parser.parse_args()
    if args.realtime:
        REALTIME.append("--realtime")
    rates = [float(r) for r in args.rates.split(",")]
    seconds = args.seconds
    if args.quick:
        rates, seconds = [500, 1000], 1.0
    report: dict[str, Any] = {
        "realtime": args.realtime,
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                    "loadavg_before": os.getloadavg()},
        "when": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    with tempfile.TemporaryDirectory(prefix="rpv-bench-") as tmpdir:
        tmp = Path(tmpdir)
        if args.only in (None, "latency"):
            print("latency: 4-stage pipeline at 30 fps")
            report["latency"] = bench_latency(tmp, 150 if args.quick else 300)
        if args.only in (None, "rate"):
            print(f"rate: 2-node source -> sink, 153,600-byte frames, {args.buffers} buffers")
            report["rate"] = bench_rate(tmp, rates, seconds, args.buffers)
    report["machine"]["loadavg_after"] = os.getloadavg()
    path = save_json(args.json, report)
    if "rate" in report:
        print(f"max FSS rate with <= 0.1 % loss: {report['rate']['max_fps_at_0.1pct_loss']} fps "
              f"(target 1000)")
    print(f"saved {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
