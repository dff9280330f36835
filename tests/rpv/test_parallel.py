"""Parallel forms (issue 5): each layout in ``configs/examples`` does the same work as its
single-node version, frame by frame and in order; temporal parallelism removes the drops of
a slow stage; spatial parallelism scales on two cores; the schema rejects impossible layouts.

The equivalence runs use ``complete_queuing`` (every frame arrives, in order), so the records
must be equal exactly — ``rpv.record`` keeps a digest of every frame's bytes. Clusters run in
one event loop over real Unix sockets (``run_cluster``), 30 frames at 30 fps; the scaling test
runs real processes (``rpv-sim``), since the per-tile work must use both cores.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rpv_async import ConfigError
from rpv_async.config import build_plan, load_connection, loads_connection
from rpv_async.config._render import plan_table
from rpv_async.launcher import simulate
from rpv_async.tasks.examples import box3, gradient, heavy, noise
from rpv_async.testing import run_cluster
from rpv_async.testing.layouts import spatial_yaml, temporal_burn_yaml

EXAMPLES = Path(__file__).resolve().parents[2] / "configs" / "examples"
FRAMES = 30


async def _record(path: Path, *, queuing: bool = True, text: str | None = None
                  ) -> dict[str, Any]:
    """Run a connection file; the post of its ``rpv.record`` sink."""
    body = path.read_text() if text is None else text
    if queuing:
        body = body.replace("error_mode: data_missing", "error_mode: complete_queuing")
    conn = loads_connection(body, file=str(path))
    results = await run_cluster(conn, frames=FRAMES, timeout=40)
    (sink,) = [pc for pc, n in conn.nodes.items() if n.keyword == "rpv.record"]
    post: dict[str, Any] = results[sink].summary["post"]
    return post


def _truth(form: str, f: int) -> np.ndarray[Any, Any]:
    """What each example computes for frame ``f``, from the same functions, here."""
    x = noise(1, f, (96, 128))
    return {
        "pipeline": lambda: gradient(box3(x)),
        "gather": lambda: np.stack([noise(s, f, (96, 128)) for s in (1, 2, 3)]),
        "spatial": lambda: box3(x),
        "temporal": lambda: gradient(x),
        "function": lambda: np.stack([box3(x), gradient(x)]),
    }[form]()


def _digest(name: str, arr: np.ndarray[Any, Any]) -> str:
    # rpv.record's digest of one input (see rpv_async.tasks._parallel).
    h = hashlib.blake2b(digest_size=8)
    h.update(name.encode())
    h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()


@pytest.mark.parametrize("form", ["pipeline", "gather", "spatial", "temporal", "function"])
async def test_each_form_matches_its_single_node_version(form: str) -> None:
    parallel = await _record(EXAMPLES / f"{form}.yaml")
    single = await _record(EXAMPLES / f"{form}_single.yaml")
    # complete_queuing delivers every frame the cameras captured, in order. On a quiet
    # machine that is all of them; when other work starves the cluster, consumers fall
    # behind and a camera cannot capture into full buffers (counted not_captured) — seen
    # with a quarter of a core free. So: in order, at most 20 % not captured, and equal
    # digests on every frame both runs have.
    for rec in (parallel, single):
        assert rec["frames"] == sorted(set(rec["frames"])), rec["frames"]
        assert len(rec["frames"]) >= 0.8 * FRAMES, rec["frames"]
    common = sorted(set(parallel["frames"]) & set(single["frames"]))
    assert len(common) >= 0.6 * FRAMES
    for f in common:
        assert parallel["digests"][str(f)] == single["digests"][str(f)], f
        # ... and both are right: ground truth computed here from the same functions.
        assert single["digests"][str(f)] == _digest("in", _truth(form, f)), f
    assert len({single["digests"][str(f)] for f in common}) == len(common)  # not vacuous


async def test_a_late_camera_is_left_out_and_user_sees_which() -> None:
    # Camera 2's frame 20 arrives 200 ms (6 frame times) late: with min_sources 2 the
    # gathering node (rpv.join, PC 4) proceeds with the cameras that are there, user sees
    # 2.out in inputs.missing (join's post lists it), and join leaves zeros in its place.
    text = (EXAMPLES / "gather.yaml").read_text().replace(
        "inputs: {in: {from: [1.out, 2.out, 3.out]}}",
        "inputs: {in: {from: [1.out, 2.out, 3.out], delay: {frames: [20], ms: 200, "
        "source: 2.out}}}")
    assert "delay:" in text
    conn = loads_connection(text, file="gather.yaml")
    results = await run_cluster(conn, frames=FRAMES, timeout=40)
    missing = results[4].summary["post"]["missing"]
    post = results[5].summary["post"]
    assert "2.out" in missing["20"]["in"] and 20 in post["frames"]
    # Frame by frame, what the recorder got is the cameras' images with zeros exactly for
    # the sources user was told are missing (a stalled machine may add some elsewhere).
    for f in post["frames"]:
        absent = set(missing.get(str(f), {}).get("in", []))
        x = [np.zeros((96, 128), np.uint8) if f"{s}.out" in absent else noise(s, f, (96, 128))
             for s in (1, 2, 3)]
        assert post["digests"][str(f)] == _digest("in", np.stack(x)), (f, absent)
    assert post["frames"] == sorted(post["frames"])
    assert len(missing) <= 1 + 3, missing  # frame 20, and a few stalls at most


@pytest.mark.parametrize(("workers", "max_drops"), [(1, None), (2, 2), (3, 1)])
async def test_temporal_workers_remove_the_drops_of_a_slow_stage(
        workers: int, max_drops: int | None) -> None:
    # Each frame costs 1.6 frame times (a sleeping rpv.burn, so cores do not matter). One
    # worker: the next FSS finds it busy about every other frame. k workers: each has k
    # frame times, slack 0.4 (13 ms) for k = 2 and 1.4 (47 ms) for k = 3; the source has
    # k + 2 buffers, so a buffer is free when a worker still holds its frame. Only a machine
    # stall longer than the slack can cost a frame. Under one CPU hog no run lost a frame
    # (10 runs each); with two suites and a benchmark on the 2 cores (a quarter of a core
    # free) k = 2 lost 3, so the allowances are 2 and 1. One worker loses >= 30 % by
    # arithmetic alone, so the contrast stays.
    # When the machine leaves this suite less than one core (two suites and a realtime
    # benchmark at once gave 0.2: k = 3 lost 8), the runtime itself misses FSSs; then only
    # "well under one worker's >= 30 %" (at most a fifth) is asserted. Measured first.
    starved = workers > 1 and _free_cores() < 1.0
    conn = loads_connection(temporal_burn_yaml(workers), file=f"temporal-{workers}")
    results = await run_cluster(conn, timeout=40)
    drops = sum(sum(results[2 + i].summary["dropped"].values()) for i in range(workers))
    post = results[2 + workers].summary["post"]
    assert post["frames"] == sorted(post["frames"]) and post["pattern_errors"] == 0
    if max_drops is None:
        assert drops >= 0.3 * 45, drops
    else:
        allowed = 45 // 5 if starved else max_drops
        assert drops <= allowed, (drops, "starved" if starved else "")
        assert len(post["frames"]) >= 45 - 2 * allowed


def test_check_shows_who_gets_which_frames() -> None:
    text = plan_table(build_plan(load_connection(EXAMPLES / "temporal.yaml")))
    assert "t%3==0 -> 2, t%3==1 -> 3, t%3==2 -> 4" in text
    assert "deadline 3 frames (100.0 ms)" in text and "merge 5.in" in text
    text = plan_table(build_plan(load_connection(EXAMPLES / "spatial.yaml")))
    assert "2x2 tiles of [50, 66] (margin 1)" in text and "t3 -> 6" in text
    text = plan_table(build_plan(load_connection(EXAMPLES / "function.yaml")))
    assert "every frame to 2, 3; joined per frame at 4" in text
    text = plan_table(build_plan(load_connection(EXAMPLES / "gather.yaml")))
    assert "needs min_sources 2 (data_missing)" in text


_SPLIT = """\
cluster: {{sync: 0, frames: 10}}
nodes:
  0: {{keyword: rpv.sync}}
  1: {{keyword: rpv.source, outputs: {{out: {{shape: [96, 128]}}}}}}
  2:
    keyword: rpv.split
    args: {{grid: {grid}, margin: 1}}
    inputs: {{in: {{from: 1.out}}}}
    outputs: {{t0: {{shape: {t0}}}, t1: {{shape: [50, 130]}}}}
  3: {{keyword: rpv.apply, args: {{fn: box3}}, inputs: {{in: {{from: 2.t0}}}}, outputs: {{out: {{shape: {w}}}}}}}
  4: {{keyword: rpv.apply, args: {{fn: box3}}, inputs: {{in: {{from: 2.t1}}}}, outputs: {{out: {{shape: [50, 130]}}}}}}
  5: {{keyword: rpv.merge, inputs: {{in: {{from: [3.out, 4.out]}}}}, outputs: {{out: {{shape: [96, 128]}}}}}}
"""


@pytest.mark.parametrize(("grid", "t0", "w", "kind", "words"), [
    ("[2, 1]", "[50, 130]", "[50, 130]", None, ""),
    ("[5, 1]", "[50, 130]", "[50, 130]", "bad_split", "does not split into a 5x1 grid"),
    ("[2, 1]", "[48, 128]", "[50, 130]", "bad_split", "is [50, 130] uint8; got [48, 128]"),
    ("[2, 1]", "[50, 130]", "[48, 128]", "gather_shape_mismatch", "one shape and dtype"),
])
def test_the_schema_rejects_impossible_spatial_layouts(grid: str, t0: str, w: str,
                                                       kind: str | None, words: str) -> None:
    text = _SPLIT.format(grid=grid, t0=t0, w=w)
    if kind is None:
        loads_connection(text)
        return
    with pytest.raises(ConfigError) as info:
        loads_connection(text, file="split.yaml")
    assert info.value.kind == kind and words in str(info.value), str(info.value)
    assert str(info.value).startswith("split.yaml:")  # positioned, FILE:LINE:COL


def test_the_schema_rejects_round_robin_to_one_node_twice() -> None:
    text = """\
cluster: {sync: 0}
nodes:
  0: {keyword: rpv.sync}
  1: {keyword: rpv.source, outputs: {out: {shape: [8], distribute: round_robin}}}
  2: {keyword: rpv.sink, inputs: {a: {from: 1.out}, b: {from: 1.out}}}
"""
    with pytest.raises(ConfigError) as info:
        loads_connection(text)
    assert info.value.kind == "round_robin_same_node" and "node 2" in str(info.value)


def test_heavy_is_proportional_to_pixels_and_tiles_are_exact() -> None:
    # The spatial benchmark's premise: the per-tile work of 2 stripes is half the frame's
    # each, and split+merge of heavy with margin = iterations is exact.
    x = noise(5, 0, (48, 40))
    whole = heavy(np.pad(x, 3, mode="edge"), 3)[3:-3, 3:-3]
    p = np.pad(x, 3, mode="edge")
    top = heavy(p[0:30], 3)[3:27, 3:-3]
    bottom = heavy(p[24:54], 3)[3:27, 3:-3]
    assert np.array_equal(np.vstack([top, bottom]), whole)


_SPIN = "import time\nend = time.process_time() + 0.25\nwhile time.process_time() < end: pass\n"


def _free_cores() -> float:
    """How many cores two CPU-bound processes get right now: 0.25 s of CPU each, divided by
    the wall time both take (2.0 on an idle 2-core machine, ~1 with one core busy)."""
    start = time.monotonic()
    procs = [subprocess.Popen([sys.executable, "-c", _SPIN]) for _ in range(2)]
    for proc in procs:
        proc.wait()
    # Interpreter start-up (~20 ms each, in parallel) is counted as free time: a bias
    # towards running the test, never towards skipping it.
    return min(2.0, 0.5 / max(1e-6, time.monotonic() - start - 0.03))


@pytest.mark.slow
@pytest.mark.timeout(90)
async def test_spatial_workers_scale_on_two_cores(tmp_path: Path) -> None:
    # Real processes, CPU-bound tiles: 1 worker vs 2 on this 2-core machine. The figure
    # itself belongs to scripts/bench_parallel.py; here only a generous ratio is asserted
    # (>= 1.2x where 1.6x was measured on a quiet machine), because the split, merge and
    # source nodes compete for the same cores, and other work may take one of them.
    if (os.cpu_count() or 1) < 2:
        pytest.skip("needs 2 cores")
    busy: list[tuple[dict[int, float], list[float]]] = []
    for _attempt in range(2):
        # Other work may take a core during a run: measure the free cores around both runs
        # and judge only a pair measured on a free machine (seen: a job starting between
        # the runs gave 20 fps for 1 worker and 8 for 2).
        free = [_free_cores()]
        if free[0] < 1.5:  # busy already: do not spend the suite's time measuring it
            busy.append(({}, free))
            continue
        fps = {}
        for k in (1, 2):
            fps[k] = await _spatial_fps(tmp_path, k)
            free.append(_free_cores())
        if min(free) >= 1.5:
            assert fps[2] >= 1.2 * fps[1], (fps, free)
            return
        busy.append((fps, free))
    pytest.skip(f"the cores were not free during the runs: {busy}")


async def _spatial_fps(tmp_path: Path, k: int) -> float:
    path = tmp_path / f"spatial-{k}.yaml"
    path.write_text(spatial_yaml(k, frames=90, name=f"scale-{k}"))
    with open(os.devnull, "w") as devnull:
        result = await simulate(load_connection(path), str(path), live=False, out=devnull,
                                timeout=60)
    assert result.ok, result.reason
    s = result.summary()
    sink = s["nodes"][str(k + 4)]
    assert sink["task"]["frames"] == sorted(sink["task"]["frames"])
    return float(sink["processed"] / s["run_s"])


def test_examples_are_valid_and_each_shows_its_form() -> None:
    kinds = {"gather": "gather", "spatial": "spatial", "temporal": "temporal",
             "function": "function"}
    for form, kind in kinds.items():
        plan = build_plan(load_connection(EXAMPLES / f"{form}.yaml"))
        assert kind in {f.kind for f in plan.forms}, form
    # Pipeline: latency is one frame per stage (documented in docs/parallel-forms.md).
    assert [p.frames for p in build_plan(load_connection(EXAMPLES / "pipeline.yaml")).paths] == [4]

