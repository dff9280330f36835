"""``rpv-sim`` and ``rpv-node`` as real OS processes: the examples end to end, failures,
Ctrl-C, and exit codes.

One 300-frame run (10 s at 30 fps) covers both examples at once — the 2-node chain and the
4-stage pipeline share a sync PC, and PC 4's edges are TCP — to keep the suite short.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import random
import re
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from rpv_async.config import load_connection
from rpv_async.launcher import NodeProcess, node_thread_env, simulate

DATA = Path(__file__).parent / "data" / "node"
PERIOD = 1 / 30


def _free_base_port(count: int) -> int:
    """A base port with ``count`` free ports after it (other test runs may share the host)."""
    rng = random.Random(os.getpid())
    for _ in range(200):
        base = rng.randrange(20000, 60000)
        try:
            socks = []
            for i in range(count):
                sock = socket.socket()
                socks.append(sock)
                sock.bind(("127.0.0.1", base + i))
        except OSError:
            continue
        finally:
            for sock in socks:
                sock.close()
        return base
    raise RuntimeError("no free port range")


def _private_copy(name: str, tmp_path: Path) -> Path:
    """The data file under a unique path and with free TCP ports, so concurrent runs of this
    suite (other engineers, CI) neither collide on ports nor see each other's processes."""
    text = (DATA / name).read_text()
    text = text.replace("base_port: 49310", f"base_port: {_free_base_port(8)}")
    path = tmp_path / name
    path.write_text(text)
    return path


def _node_processes(marker: str) -> list[int]:
    """PIDs of live processes whose command line mentions ``marker``."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if marker in cmd and "rpv_async.cli.node" in cmd and state != "Z":
            found.append(int(entry.name))
    return found


@pytest.mark.slow
@pytest.mark.timeout(60)
def test_rpv_sim_runs_both_examples_on_time(tmp_path: Path) -> None:
    file = _private_copy("sim_combined.yaml", tmp_path)
    summary_path, trace_path = tmp_path / "summary.json", tmp_path / "trace.jsonl"
    proc = subprocess.run(
        [sys.executable, "-m", "rpv_async.cli.sim", str(file), "--quiet",
         "--summary-json", str(summary_path), "--trace", str(trace_path)],
        capture_output=True, text=True, timeout=50)
    assert proc.returncode == 0, proc.stderr
    s = json.loads(summary_path.read_text())
    assert s["ok"] is True and s["frames"] == 300
    # Seven processes share this 2-core machine with other engineers' work: when the machine
    # stalls a process for most of a frame time (we have seen 26-45 ms, twice in 10 s) that
    # stage misses its consumer's FSS, and data_missing drops the frame there and, announced,
    # downstream — counted by reason, never silent. So allow 3 % counted loss per node and
    # require everything else exactly; an idle machine loses nothing (see the report).
    for pc in ("1", "2", "3", "4", "5", "6"):
        node = s["nodes"][pc]
        assert node["processed"] + sum(node["dropped"].values()) == 300
        assert node["processed"] >= 291, node
        assert node["dropped"].keys() <= {"late_transfer", "late_processing", "upstream"}
    for sink in ("2", "6"):
        task = s["nodes"][sink]["task"]
        # Frame numbers reach each sink once, in order, with their pattern intact, from
        # frame 0 on (start-up loses nothing).
        assert task["frames"][:2] == [0, 1] and task["frames"][-1] == 299
        assert task["frames"] == sorted(set(task["frames"]))
        assert len(task["frames"]) == s["nodes"][sink]["processed"]
        assert task["pattern_errors"] == 0 and task["duplicates"] == 0
    # The FSS clock runs 300 frames + 3 of pipeline lag; the cluster ends when all nodes
    # have reported done. 10 s within 3 % (the bound of issue 3): the schedule is set by the
    # drift-free clock, not by the machine's load.
    assert abs(s["run_s"] - 300 * PERIOD) <= 0.03 * 300 * PERIOD, s["run_s"]
    assert s["fss"]["ticks"] == 303
    # Lag per stage: each stage runs one frame behind its producer, and its result is ready
    # lag frame times after capture (plus a few ms of processing). The median may be up to
    # half a frame time late on a loaded machine (seen: +12.5 ms with two suites and a
    # benchmark sharing the 2 cores): that still tells lag L from L+1, 33 ms apart.
    for pc, lag in {"3": 0, "4": 1, "5": 2, "6": 3, "2": 1}.items():
        node = s["nodes"][pc]
        assert node["lag"] == lag
        p50 = node["latency_ms"]["p50"] / 1000
        assert lag * PERIOD - 0.001 <= p50 <= (lag + 0.5) * PERIOD, (pc, p50)
    e2e = s["end_to_end_latency_ms"]
    assert {"p50", "p99", "max"} <= e2e.keys() and e2e["p50"] >= 3 * PERIOD * 1000 - 1
    lines = [json.loads(line) for line in trace_path.read_text().splitlines()]
    assert len(lines) == 6 * 300  # one verdict per node and frame (the sync PC has none)
    assert sum(line["outcome"] == "processed" for line in lines) == sum(
        s["nodes"][pc]["processed"] for pc in ("1", "2", "3", "4", "5", "6"))
    assert not _node_processes(str(file))


@pytest.mark.timeout(40)
async def test_a_sigkilled_node_fails_the_run_cleanly(tmp_path: Path) -> None:
    file = _private_copy("sim_combined.yaml", tmp_path)
    conn = load_connection(file)

    async def kill_pc5(procs: dict[int, NodeProcess]) -> None:
        while procs[5].status.get("processed", 0) < 10:
            await asyncio.sleep(0.05)
        assert procs[5].proc is not None
        os.kill(procs[5].proc.pid, signal.SIGKILL)

    with open(os.devnull, "w") as devnull:
        result = await simulate(conn, str(file), frames=300, live=False, out=devnull,
                                on_started=kill_pc5, timeout=30)
    assert not result.ok and result.exit_code == 1
    assert result.failed_pc == 5 and result.reason == "killed by signal SIGKILL"
    assert all(p.returncode is not None for p in result.nodes.values())
    assert not os.path.exists(result.run_dir)  # sockets and run directory are gone
    assert not _node_processes(str(file))
    # (The suite's autouse fixture also checks for children and /dev/shm/rpv* segments.)


@pytest.mark.timeout(30)
def test_ctrl_c_stops_every_node(tmp_path: Path) -> None:
    file = _private_copy("two_node_small.yaml", tmp_path)
    proc = subprocess.Popen(
        [sys.executable, "-m", "rpv_async.cli.sim", str(file), "--frames", "0",
         "--summary-json", str(tmp_path / "s.json")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stderr is not None
        # The progress lines ("rpv-sim t= 2.5s 0:0f/0d 1:41f/0d 2:40f/0d") say when the sink
        # has processed frames; then Ctrl-C (readiness by output, not by a sleep).
        for line in proc.stderr:
            match = re.search(r" 2:(\d+)f/", line)
            if match and int(match.group(1)) > 0:
                break
        # The launcher pins numpy's BLAS/OpenMP pools to one thread per node process (their
        # spinning threads starve the FSS on 2 cores): check it in the live children.
        for pid in _node_processes(str(file)):
            with contextlib.suppress(OSError):  # it may have just exited
                env = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
                assert b"OPENBLAS_NUM_THREADS=1" in env, pid
                assert any(e.startswith(b"OMP_NUM_THREADS=") for e in env), pid
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    # frames: 0 runs until stopped: Ctrl-C is its normal end — every node stops, runs
    # post and reports done, and the run succeeds.
    assert proc.returncode == 0, err
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["interrupted"] is True and s["ok"] is True
    assert s["nodes"]["2"]["processed"] > 0
    assert s["nodes"]["2"]["task"]["pattern_errors"] == 0  # the sink's post ran
    assert not _node_processes(str(file))


@pytest.mark.parametrize("command", ["rpv_async.cli.sim", "rpv_async.cli.node"])
def test_a_bad_connection_file_exits_2_without_a_traceback(command: str) -> None:
    args = [sys.executable, "-m", command, str(DATA / "bad_pc.yaml")]
    if command.endswith("node"):
        args += ["--pc", "1"]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2
    assert "bad_pc.yaml:" in proc.stderr and "9" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_node_thread_env_pins_blas_and_keeps_an_explicit_omp_choice() -> None:
    assert node_thread_env({}) == {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    assert node_thread_env({"OMP_NUM_THREADS": "4", "OPENBLAS_NUM_THREADS": "8"}) == {
        "OPENBLAS_NUM_THREADS": "1"}
