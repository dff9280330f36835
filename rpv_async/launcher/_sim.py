"""``rpv-sim``'s engine: run every node of a connection file as a local OS process.

:func:`simulate` starts one ``rpv-node --status`` child per PC, with a fresh per-run cluster
secret (``RPV_SECRET``) and a short per-run Unix-socket directory (``RPV_RUN_DIR``), shows live
progress per node from the children's ``RPV-STATUS`` lines, and gathers their ``RPV-RESULT``
lines into a :class:`SimResult`. It forwards Ctrl-C (SIGINT) to the children, and on any exit
path — success, a failed or SIGKILLed node, Ctrl-C, an exception here — kills what is left
and removes the run directory, so no process, socket or segment outlives the run. Children
also get ``PR_SET_PDEATHSIG`` so they die with the launcher even if it is SIGKILLed.
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import json
import os
import secrets
import shutil
import signal
import sys
import tempfile
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from rpv_async.config import Connection, build_plan

__all__ = ["NodeProcess", "SimResult", "simulate"]

GRACE_S = 3.0  # after a failure, how long the others get to stop on their own
KILL_S = 2.0  # after SIGTERM, how long before SIGKILL


@dataclass
class NodeProcess:
    """One child process and what it reported."""

    pc: int
    keyword: str
    proc: asyncio.subprocess.Process | None = None
    status: dict[str, Any] = field(default_factory=dict)
    result: dict[str, Any] | None = None
    stderr: deque[str] = field(default_factory=lambda: deque(maxlen=40))
    returncode: int | None = None
    exited_at: float | None = None
    is_sink: bool = False

    def reason(self) -> str | None:
        """Why this node failed (``None`` when it did not)."""
        if self.returncode in (0, None):
            return None
        if self.returncode < 0:
            return f"killed by signal {signal.Signals(-self.returncode).name}"
        if self.result is not None and self.result.get("reason"):
            return str(self.result["reason"])
        for line in reversed(self.stderr):
            if line.startswith("rpv-node:"):
                return line.removeprefix("rpv-node:").strip()
        return f"exit code {self.returncode}" + (f": {self.stderr[-1]}" if self.stderr else "")


@dataclass
class SimResult:
    """The outcome of a simulated run; :meth:`summary` is the ``--summary-json`` document."""

    ok: bool
    frames: int
    nodes: dict[int, NodeProcess]
    failed_pc: int | None = None
    reason: str | None = None
    interrupted: bool = False
    wall_s: float = 0.0
    run_dir: str = ""

    @property
    def exit_code(self) -> int:
        return 0 if self.ok else 130 if self.interrupted else 1

    def summary(self) -> dict[str, Any]:
        nodes: dict[str, Any] = {}
        sink_lat: dict[str, Any] = {}
        run_s = None
        fss: dict[str, Any] = {}
        for pc, np_ in sorted(self.nodes.items()):
            s = (np_.result or {}).get("summary") or {}
            nodes[str(pc)] = {
                "keyword": np_.keyword, "due": s.get("due", 0),
                "processed": s.get("processed", 0), "incomplete": s.get("incomplete", 0),
                "dropped": s.get("dropped", {}), "queued": s.get("queued", 0),
                "balanced": s.get("balanced"), "lag": s.get("lag"),
                "latency_ms": {k: v for k, v in (s.get("latency_ms") or {}).items()
                               if k in ("p50", "p99", "max")},
                "stale_frames": s.get("stale_frames", 0),
                "exit_code": np_.returncode,
            }
            for key in ("fss_arrival_late_ms", "clock_offset_ms", "clock_rtt_ms"):
                if key in s:
                    nodes[str(pc)][key] = s[key]
            if s.get("post"):
                nodes[str(pc)]["task"] = s["post"]
            if "run_s" in s:
                run_s = s["run_s"]
            if "fss_lateness_ms" in s:
                fss = {"ticks": s.get("fss_ticks"), "lateness_ms": s["fss_lateness_ms"]}
            lat = (s.get("post") or {}).get("latency_ms") or s.get("latency_ms")
            if np_.is_sink and lat:
                # Several sinks: the worst of each statistic.
                sink_lat = dict(lat) if not sink_lat else {
                    k: max(v or 0, sink_lat.get(k) or 0) for k, v in lat.items()}
        return {
            "ok": self.ok, "frames": self.frames, "interrupted": self.interrupted,
            "failed": None if self.failed_pc is None else {"pc": self.failed_pc,
                                                            "reason": self.reason},
            "wall_s": round(self.wall_s, 3), "run_s": run_s, "fss": fss, "nodes": nodes,
            "end_to_end_latency_ms": sink_lat or {"p50": None, "p99": None, "max": None},
        }


def _child_setup() -> None:  # runs in the child between fork and exec
    os.setsid()  # own process group: a terminal's Ctrl-C reaches only us; we forward it
    with contextlib.suppress(Exception):
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG: die with the launcher


def _fmt_row(np_: NodeProcess) -> str:
    s = np_.status
    dropped = sum((s.get("dropped") or {}).values())
    lat = s.get("latency_ms")
    state = "ok" if np_.returncode == 0 else ("running" if np_.returncode is None
                                                else f"exit {np_.returncode}")
    return (f"  {np_.pc:>3} {np_.keyword[:18]:<18} {s.get('processed', 0):>7} "
            f"{s.get('fps', 0):>7.1f} {dropped:>6} {s.get('incomplete', 0):>6} "
            f"{'' if lat is None else f'{lat:.1f}':>8}  {state}")


HEADER = "   PC keyword            frames     fps  drops  incmp  lat(ms)  state"


async def simulate(conn: Connection, file: str, *, frames: int | None = None,
                   trace: str | None = None, live: bool | None = None,
                   out: IO[str] | None = None, python: str | None = None,
                   extra_args: dict[int, list[str]] | None = None,
                   node_args: list[str] | None = None,
                   on_started: Callable[[dict[int, NodeProcess]], Any] | None = None,
                   timeout: float | None = None) -> SimResult:
    """Run every node of ``conn`` (loaded from ``file``) as a child process; see module doc.

    ``live``: redraw a progress table on ``out`` (default stderr) — default when it is a
    terminal; otherwise a compact line every 2 s. ``on_started`` is called with the processes
    once all are spawned (tests use it to kill one). ``node_args`` are passed to every
    ``rpv-node`` (e.g. ``["--realtime"]``), ``extra_args[pc]`` to one. ``timeout`` fails the run after that many
    seconds.
    """
    out = out or sys.stderr
    live = out.isatty() if live is None else live
    n_frames = conn.cluster.frames if frames is None else frames
    run_dir = tempfile.mkdtemp(prefix="rpv-", dir="/tmp")
    env = {**os.environ, "RPV_SECRET": secrets.token_hex(16), "RPV_RUN_DIR": run_dir,
           "PYTHONUNBUFFERED": "1"}
    plan = build_plan(conn)
    procs = {pc: NodeProcess(pc, plan.node(pc).keyword, is_sink=plan.node(pc).is_sink)
             for pc in sorted(conn.nodes)}
    interrupted = False
    first_failure: list[int] = []
    started = time.monotonic()
    loop = asyncio.get_running_loop()
    done = asyncio.Event()

    def forward_sigint() -> None:
        nonlocal interrupted
        interrupted = True
        for np_ in procs.values():
            _signal(np_, signal.SIGINT)

    async def read_stdout(np_: NodeProcess) -> None:
        assert np_.proc is not None and np_.proc.stdout is not None
        async for raw in np_.proc.stdout:
            line = raw.decode(errors="replace").rstrip("\n")
            tag, _, payload = line.partition(" ")
            try:
                if tag == "RPV-STATUS":
                    np_.status = json.loads(payload)
                elif tag == "RPV-RESULT":
                    np_.result = json.loads(payload)
                    if np_.result.get("summary"):
                        np_.status = {**np_.status, **np_.result["summary"]}
            except json.JSONDecodeError:
                pass

    async def read_stderr(np_: NodeProcess) -> None:
        assert np_.proc is not None and np_.proc.stderr is not None
        async for raw in np_.proc.stderr:
            np_.stderr.append(raw.decode(errors="replace").rstrip("\n"))

    async def watch(np_: NodeProcess) -> None:
        assert np_.proc is not None
        readers = [asyncio.ensure_future(read_stdout(np_)),
                   asyncio.ensure_future(read_stderr(np_))]
        np_.returncode = await np_.proc.wait()
        np_.exited_at = time.monotonic()
        with contextlib.suppress(Exception):
            await asyncio.wait_for(asyncio.gather(*readers), 2.0)
        if np_.returncode != 0 and not first_failure:
            first_failure.append(np_.pc)
            loop.call_later(GRACE_S, _terminate_all, procs)
        if all(p.returncode is not None for p in procs.values()):
            done.set()

    async def show() -> None:
        last = 0.0
        while True:
            await asyncio.sleep(0.5)
            now = time.monotonic()
            if live:
                rows = [HEADER, *(_fmt_row(p) for p in procs.values())]
                out.write("\x1b[2J\x1b[H" + "\n".join(rows) + "\n")
                out.flush()
            elif now - last >= 2.0:
                last = now
                parts = [f"{p.pc}:{p.status.get('processed', 0)}f/"
                         f"{sum((p.status.get('dropped') or {}).values())}d"
                         for p in procs.values()]
                out.write(f"rpv-sim t={now - started:5.1f}s " + " ".join(parts) + "\n")
                out.flush()

    with contextlib.suppress(NotImplementedError, RuntimeError):
        loop.add_signal_handler(signal.SIGINT, forward_sigint)
    watchers: list[asyncio.Task[None]] = []
    shower = asyncio.ensure_future(show())
    try:
        for pc, np_ in procs.items():
            cmd = [python or sys.executable, "-m", "rpv_async.cli.node", "--pc", str(pc), file,
                   "--status"]
            if frames is not None:
                cmd += ["--frames", str(frames)]
            if trace is not None:
                cmd += ["--trace", os.path.join(run_dir, f"trace-{pc}.jsonl")]
            cmd += [*(node_args or []), *(extra_args or {}).get(pc, [])]
            np_.proc = await asyncio.create_subprocess_exec(
                *cmd, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE, env=env,
                preexec_fn=_child_setup)
            watchers.append(asyncio.ensure_future(watch(np_)))
        if on_started is not None:
            maybe = on_started(procs)
            if asyncio.iscoroutine(maybe):
                await maybe
        try:
            async with asyncio.timeout(timeout):
                await done.wait()
        except TimeoutError:
            first_failure.append(-1)
            _terminate_all(procs)
            await done.wait()
        await asyncio.gather(*watchers, return_exceptions=True)
    finally:
        shower.cancel()
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.remove_signal_handler(signal.SIGINT)
        for np_ in procs.values():
            _signal(np_, signal.SIGKILL)
        for np_ in procs.values():
            if np_.proc is not None and np_.returncode is None:
                with contextlib.suppress(Exception):
                    np_.returncode = await asyncio.wait_for(np_.proc.wait(), 5.0)
        if trace is not None:
            _merge_traces(run_dir, trace, sorted(procs))
        shutil.rmtree(run_dir, ignore_errors=True)
    wall = time.monotonic() - started
    if live:
        out.write("\n".join([HEADER, *(_fmt_row(p) for p in procs.values())]) + "\n")
    ok = all(p.returncode == 0 for p in procs.values()) and not first_failure
    failed_pc, reason = _root_cause(procs, first_failure)
    if first_failure == [-1] or (first_failure and first_failure[0] == -1):
        reason = f"timed out after {timeout} s"
    return SimResult(ok, n_frames, procs, failed_pc, reason, interrupted, wall, run_dir)


def _signal(np_: NodeProcess, sig: int) -> None:
    if np_.proc is None or np_.proc.returncode is not None:
        return
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(np_.proc.pid, sig)


def _terminate_all(procs: dict[int, NodeProcess]) -> None:
    for np_ in procs.values():
        _signal(np_, signal.SIGTERM)

    def kill() -> None:
        for np_ in procs.values():
            _signal(np_, signal.SIGKILL)

    asyncio.get_running_loop().call_later(KILL_S, kill)


def _root_cause(procs: dict[int, NodeProcess], order: list[int]) -> tuple[int | None, str | None]:
    """The node whose failure caused the others': a killed one, else one whose reason is not
    an echo of another node's failure or a lost link, else the first to exit."""
    failed = [p for p in procs.values() if p.returncode not in (0, None)]
    if not failed:
        return None, None
    failed.sort(key=lambda p: p.exited_at or 0.0)
    for p in failed:
        if p.returncode is not None and p.returncode < 0:
            return p.pc, p.reason()
    for p in failed:
        why = p.reason() or ""
        if not why.startswith("node ") and "lost" not in why and why != "interrupted":
            return p.pc, why
    return failed[0].pc, failed[0].reason()


def _merge_traces(run_dir: str, trace: str, pcs: list[int]) -> None:
    with open(trace, "w") as dst:
        for pc in pcs:
            path = Path(run_dir) / f"trace-{pc}.jsonl"
            if path.exists():
                dst.write(path.read_text())


def summary_lines(result: SimResult) -> list[str]:
    """A short human summary of a run."""
    lines = []
    s = result.summary()
    for pc, n in s["nodes"].items():
        lines.append(f"  PC {pc:>3} {n['keyword']:<18} processed={n['processed']} "
                     f"incomplete={n['incomplete']} dropped={n['dropped']} "
                     f"latency_ms(p50/p99)={n['latency_ms'].get('p50')}/"
                     f"{n['latency_ms'].get('p99')}")
    e2e = s["end_to_end_latency_ms"]
    lines.append(f"  end-to-end latency ms p50={e2e.get('p50')} p99={e2e.get('p99')} "
                 f"max={e2e.get('max')}; run {s['run_s']} s")
    return lines

