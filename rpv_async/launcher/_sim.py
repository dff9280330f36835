"""``rpv-sim``'s engine: run every node of a connection file as a local OS process.

:func:`simulate` starts one ``rpv-node --status`` child per PC, with a fresh per-run cluster
secret (``RPV_SECRET``) and a short per-run Unix-socket directory (``RPV_RUN_DIR``), shows live
progress per node from the children's ``RPV-STATUS`` lines, and gathers their ``RPV-RESULT``
lines into a :class:`SimResult`. It forwards Ctrl-C (SIGINT) to the children, and on any exit
path — success, a failed or SIGKILLed node, Ctrl-C, an exception here — kills what is left
and removes the run directory, so no process, socket or segment outlives the run. Children
also get ``PR_SET_PDEATHSIG`` so they die with the launcher even if it is SIGKILLed, and
one BLAS/OpenMP thread each (:func:`node_thread_env`).
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import json
import os
import re
import secrets
import shutil
import signal
import sys
import tempfile
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from rpv_async.config import Connection, build_plan

__all__ = ["NodeProcess", "SimResult", "node_thread_env", "simulate"]

GRACE_S = 3.0  # after a failure, how long the others get to stop on their own
MAX_RESTARTS = 3  # restarts of one lost optional node per run
RESTART_NICE = 10  # nice increment of a restarted node (see _restart_setup)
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
    optional: bool = False  # connection file ``optional: true``: its loss is tolerated
    restart: bool = False  # restart it when lost (``restart: true`` or ``--restart-lost``)
    lost: list[str] = field(default_factory=list)  # why each loss happened
    restarts: int = 0
    terminated: bool = False  # we signalled it to end (not a root cause if it dies of it)

    @property
    def is_lost(self) -> bool:
        """An optional node that is down now (its last run ended in failure)."""
        return bool(self.lost) and self.returncode not in (0, None)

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
    signal: str | None = None  # "SIGINT" / "SIGTERM" when one stopped the run

    @property
    def exit_code(self) -> int:
        if self.ok:
            return 0
        if self.signal == "SIGTERM":
            return 128 + signal.SIGTERM  # 143, as a shell reports a process it terminated
        return 130 if self.interrupted else 1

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
            if np_.optional:
                nodes[str(pc)].update(optional=True, lost=np_.is_lost,
                                      losses=list(np_.lost), restarts=np_.restarts)
            if s.get("peer_loss"):
                nodes[str(pc)]["peer_loss"] = s["peer_loss"]
            for key in ("fss_arrival_late_ms", "clock_offset_ms", "clock_rtt_ms", "cpu", "options"):
                if key in s:
                    nodes[str(pc)][key] = s[key]
            if s.get("post"):
                nodes[str(pc)]["task"] = s["post"]
                nodes[str(pc)]["post"] = s["post"]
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
            "lost": sorted(pc for pc, p in self.nodes.items() if p.lost),
            "end_to_end_latency_ms": sink_lat or {"p50": None, "p99": None, "max": None},
        }


def node_thread_env(environ: Mapping[str, str]) -> dict[str, str]:
    """Thread-pool settings for node processes: one BLAS/OpenMP thread each.

    Every node is its own process with its own worker thread, so the cluster already uses
    the cores; OpenBLAS's threads busy-wait between calls, and N nodes x M spinning BLAS
    threads on a 2-core machine steal the time slices the FSS and the DSM need (a 1-2 frame
    stall per hit). ``OPENBLAS_NUM_THREADS`` is always 1 (OpenBLAS reads it once, when numpy
    is first imported, so it must be in the environment at exec); ``OMP_NUM_THREADS`` is 1
    unless the launcher's own environment sets it (an explicit choice is kept).
    """
    env = {"OPENBLAS_NUM_THREADS": "1"}
    if "OMP_NUM_THREADS" not in environ:
        env["OMP_NUM_THREADS"] = "1"
    return env


def _optional(conn: Connection, pc: int) -> bool:
    """Whether losing ``pc`` is tolerated (never for the sync PC, the cluster's clock)."""
    return bool(getattr(conn.node(pc), "optional", False)) and pc != conn.cluster.sync


def _quorums(conn: Connection) -> list[tuple[int, int, tuple[int, ...]]]:
    """``(consumer, min_sources, source PCs)`` for every node with ``min_sources``: the
    cameras a gather needs alive, the rule :func:`_quorum_broken` checks after a loss."""
    found = []
    for pc in sorted(conn.nodes):
        node = conn.node(pc)
        if node.min_sources is None:
            continue
        sources = sorted({ref.pc for spec in node.inputs.values() for ref in spec.sources})
        found.append((pc, int(node.min_sources), tuple(sources)))
    return found


def _quorum_broken(quorums: list[tuple[int, int, tuple[int, ...]]],
                   procs: dict[int, NodeProcess], gone: Callable[[NodeProcess], bool]
                   ) -> tuple[int, str] | None:
    """The first consumer left with fewer live sources than its ``min_sources``, and why:
    each lost source's own error, so the user sees what every camera said."""
    for consumer, need, sources in quorums:
        lost = [procs[pc] for pc in sources if pc in procs and gone(procs[pc])]
        alive = len(sources) - len(lost)
        if alive < need:
            errors = "; ".join(f"PC {pc}: {why}" for pc in sources if pc in procs
                               and (why := _own_error(procs[pc])))
            return consumer, (f"{alive} of {len(sources)} sources alive, min_sources {need} "
                              f"(PC {consumer}); {errors}")
    return None


def _own_error(np_: NodeProcess) -> str | None:
    """What went wrong on this node first (its first loss, else its failure reason)."""
    if np_.lost:
        return np_.lost[0]
    return np_.reason()


def _failed_in_pre(why: str) -> bool:
    """A task that failed in ``pre`` (bad args, missing file): a restart would fail the same."""
    return re.match(r"node \d+ (pre|args)\b", why) is not None


def _child_setup() -> None:  # runs in the child between fork and exec
    os.setsid()  # own process group: a terminal's Ctrl-C reaches only us; we forward it
    with contextlib.suppress(Exception):
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG: die with the launcher


def _restart_setup(nice: int) -> Callable[[], None]:
    """Child set-up of a restarted node: as :func:`_child_setup`, at ``nice`` lower priority.

    Its start-up (imports, ``pre()``, e.g. pre-rendering a studio) must not take the CPU
    from the nodes still running live; it stays nicer for the rest of the run (an
    unprivileged process cannot undo nice), which costs only its own frames."""
    def setup() -> None:
        _child_setup()
        if nice:
            with contextlib.suppress(OSError):
                os.nice(nice)
    return setup


def _fmt_row(np_: NodeProcess) -> str:
    s = np_.status
    dropped = sum((s.get("dropped") or {}).values())
    lat = s.get("latency_ms")
    if isinstance(lat, dict):  # after RPV-RESULT: the summary's p50/p99/max, not a snapshot
        lat = lat.get("p50")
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
                   timeout: float | None = None, restart_lost: bool = False,
                   restart_nice: int = RESTART_NICE, perfetto: str | None = None) -> SimResult:
    """Run every node of ``conn`` (loaded from ``file``) as a child process; see module doc.

    ``live``: redraw a progress table on ``out`` (default stderr) — default when it is a
    terminal; otherwise a compact line every 2 s. ``on_started`` is called with the processes
    once all are spawned (tests use it to kill one). ``node_args`` are passed to every
    ``rpv-node`` (e.g. ``["--realtime"]``), ``extra_args[pc]`` to one. ``timeout`` fails the run after that many
    seconds.

    A node marked ``optional`` in the connection file may be lost (killed, crashed, failed)
    without failing the run: it is logged, listed in the summary (``lost``, per node
    ``lost``/``losses``) and the others go on; ``ok`` then means "only optional nodes were
    lost". With ``restart: true`` on the node, or ``restart_lost``, a lost optional node is
    started again (at most :data:`MAX_RESTARTS` times, ``restart_nice`` lower priority)
    and rejoins the running cluster.

    ``perfetto``: every node writes its Chrome trace into the run directory; they are merged
    into this file (with transfer arrows) at the end (:mod:`rpv_async.trace`).
    """
    out = out or sys.stderr
    live = out.isatty() if live is None else live
    n_frames = conn.cluster.frames if frames is None else frames
    run_dir = tempfile.mkdtemp(prefix="rpv-", dir="/tmp")
    env = {**os.environ, "RPV_SECRET": secrets.token_hex(16), "RPV_RUN_DIR": run_dir,
           "PYTHONUNBUFFERED": "1", **node_thread_env(os.environ)}
    plan = build_plan(conn)
    procs = {pc: NodeProcess(pc, plan.node(pc).keyword, is_sink=plan.node(pc).is_sink,
                             optional=_optional(conn, pc),
                             restart=_optional(conn, pc) and (
                                 restart_lost or conn.node(pc).restart))
             for pc in sorted(conn.nodes)}
    interrupted = False
    first_failure: list[int] = []
    quorums = _quorums(conn)
    quorum_failure: list[tuple[int, str]] = []
    started = time.monotonic()
    loop = asyncio.get_running_loop()
    done = asyncio.Event()

    received: list[str] = []

    def forward_sigint(sig: int = signal.SIGINT) -> None:
        nonlocal interrupted
        interrupted = True
        received.append(signal.Signals(sig).name)
        for np_ in procs.values():
            _signal(np_, sig)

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
        if (np_.returncode != 0 and np_.optional and not first_failure and not interrupted
                and not finishing):
            why = np_.reason() or f"exit code {np_.returncode}"
            np_.lost.append(why)
            out.write(f"rpv-sim: optional node {np_.pc} lost ({why}); the others go on\n")
            out.flush()
            required_running = any(p.returncode is None for p in procs.values()
                                   if not p.optional)
            if (np_.restart and np_.restarts < MAX_RESTARTS and required_running
                    and not _failed_in_pre(why)):
                np_.restarts += 1
                out.write(f"rpv-sim: restarting node {np_.pc} "
                          f"({np_.restarts}/{MAX_RESTARTS})\n")
                np_.result = None
                np_.returncode = None
                await spawn(np_)
                return
            broken = _quorum_broken(quorums, procs, lambda p: p.is_lost)
            if broken is not None:
                quorum_failure.append(broken)
                first_failure.append(broken[0])
                out.write(f"rpv-sim: failing the run: {broken[1]}\n")
                out.flush()
                # The grace lets the other sources report their own errors first.
                loop.call_later(GRACE_S, _terminate_all, procs)
        elif np_.returncode != 0 and not first_failure:
            first_failure.append(np_.pc)
            loop.call_later(GRACE_S, _terminate_all, procs)
        if all(p.returncode is not None for p in procs.values()):
            done.set()
        elif all(p.returncode == 0 for p in procs.values() if not p.optional):
            # The run is over but an optional node has not ended (frozen: its peers went on
            # without it): it gets GRACE_S, then SIGTERM, then SIGKILL.
            loop.call_later(GRACE_S, _terminate_all, procs)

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

    async def spawn(np_: NodeProcess) -> None:
        pc = np_.pc
        cmd = [python or sys.executable, "-m", "rpv_async.cli.node", "--pc", str(pc), file,
               "--status"]
        if frames is not None:
            cmd += ["--frames", str(frames)]
        if restart_lost:  # the nodes re-open their links to a restarted peer
            cmd.append("--restart-lost")
        if trace is not None:
            suffix = f".{np_.restarts}" if np_.restarts else ""
            cmd += ["--trace", os.path.join(run_dir, f"trace-{pc}{suffix}.jsonl")]
        if perfetto is not None:
            cmd += ["--perfetto", os.path.join(run_dir, f"perfetto-{pc}.{np_.restarts}.json")]
        cmd += [*(node_args or []), *(extra_args or {}).get(pc, [])]
        np_.proc = await asyncio.create_subprocess_exec(
            *cmd, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE, env=env,
            preexec_fn=_restart_setup(restart_nice) if np_.restarts else _child_setup)
        watchers.append(asyncio.ensure_future(watch(np_)))

    finishing = False  # once every node has ended, a late loss is not restarted
    with contextlib.suppress(NotImplementedError, RuntimeError):
        loop.add_signal_handler(signal.SIGINT, forward_sigint)
        # SIGTERM too (it used to kill the launcher at once: exit 143, no message, the
        # run folder left in /tmp): the nodes stop, the folder goes, the CLI says so.
        loop.add_signal_handler(signal.SIGTERM, forward_sigint, signal.SIGTERM)
    watchers: list[asyncio.Task[None]] = []
    shower = asyncio.ensure_future(show())
    try:
        for np_ in procs.values():
            await spawn(np_)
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
        finishing = True
        while not all(w.done() for w in watchers):  # a restart may have added watchers
            await asyncio.gather(*watchers, return_exceptions=True)
    finally:
        shower.cancel()
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.remove_signal_handler(signal.SIGINT)
            loop.remove_signal_handler(signal.SIGTERM)
        for np_ in procs.values():
            _signal(np_, signal.SIGKILL)
        for np_ in procs.values():
            if np_.proc is not None and np_.returncode is None:
                with contextlib.suppress(Exception):
                    np_.returncode = await asyncio.wait_for(np_.proc.wait(), 5.0)
        _fill_missing_summaries(procs, run_dir if trace is not None else None)
        if trace is not None:
            _merge_traces(run_dir, trace, sorted(procs))
        if perfetto is not None:
            _merge_perfetto(run_dir, perfetto, out)
        shutil.rmtree(run_dir, ignore_errors=True)
    wall = time.monotonic() - started
    if live:
        out.write("\n".join([HEADER, *(_fmt_row(p) for p in procs.values())]) + "\n")
    ok = all(p.returncode == 0 or p.is_lost for p in procs.values()) and not first_failure
    failed_pc, reason = _root_cause(procs, first_failure)
    if not quorum_failure and ok:  # sources lost late (a restart that found the run over)
        broken = _quorum_broken(quorums, procs, lambda p: p.is_lost)
        if broken is not None:
            quorum_failure.append(broken)
    if not quorum_failure:  # the sync PC may have seen it first (rpv_async.node._peer_loss)
        for p in procs.values():
            why = p.reason() or ""
            m = re.search(r"\d+ of \d+ sources alive, min_sources \d+ \(PC (\d+)\)", why)
            if m:
                quorum_failure.append((int(m.group(1)), why[m.start():]))
                break
    if quorum_failure:
        ok = False
        # Again at the end: the reason then has every source's own error, not only the
        # ones known when the first loss broke the quorum.
        final = _quorum_broken(quorums, procs, lambda p: p.returncode not in (0, None))
        failed_pc, reason = final if final is not None else quorum_failure[0]
        consumer = procs.get(failed_pc) if failed_pc is not None else None
        if consumer is not None and _is_own_failure(consumer):
            # The consumer failed by itself (its pre, its task): its sources were lost
            # because it went, not the other way round -- its own error is the cause.
            reason = consumer.reason()
    if first_failure == [-1] or (first_failure and first_failure[0] == -1):
        reason = f"timed out after {timeout} s"
    return SimResult(ok, n_frames, procs, failed_pc, reason, interrupted, wall, run_dir,
                     received[0] if received else None)


def _signal(np_: NodeProcess, sig: int) -> None:
    if np_.proc is None or np_.proc.returncode is not None:
        return
    np_.terminated = np_.terminated or sig in (signal.SIGTERM, signal.SIGKILL)
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(np_.proc.pid, sig)


def _terminate_all(procs: dict[int, NodeProcess]) -> None:
    for np_ in procs.values():
        _signal(np_, signal.SIGTERM)

    def kill() -> None:
        for np_ in procs.values():
            _signal(np_, signal.SIGKILL)

    asyncio.get_running_loop().call_later(KILL_S, kill)


def _blames(why: str) -> int | None:
    """The PC a failure reason names first (``node 7 pre: ...``, ``node 7 failed: ...``)."""
    m = re.match(r"node (\d+)\b", why)
    return int(m.group(1)) if m else None


def _root_cause(procs: dict[int, NodeProcess], order: list[int]) -> tuple[int | None, str | None]:
    """The node whose failure caused the others': a killed one, else one whose reason is its
    own (names itself, or no node, and is no lost link), else the node the first reason
    blames, else the first to exit. Without the second rule a ``pre`` error on PC 7 came out
    as PC 0's ("node 7 failed: ...", the sync PC's echo, often exits first)."""
    failed = [p for p in procs.values() if p.returncode not in (0, None) and not p.is_lost]
    if not failed:
        return None, None
    failed.sort(key=lambda p: p.exited_at or 0.0)
    for p in failed:  # killed, by someone else than us
        if p.returncode is not None and p.returncode < 0 and not p.terminated:
            return p.pc, p.reason()
    for p in failed:
        if _is_own_failure(p):
            return p.pc, p.reason()
    for p in failed:
        blamed = _blames(p.reason() or "")
        if blamed is not None and blamed in procs and blamed != p.pc:
            culprit = procs[blamed]
            return blamed, culprit.reason() or p.reason()
    return failed[0].pc, failed[0].reason()


def _is_own_failure(p: NodeProcess) -> bool:
    """``p`` failed of its own error: its reason names itself or no node, and is no lost
    link, no quorum of lost sources, no interruption and no failed connection."""
    why = p.reason() or ""
    return (p.returncode not in (0, None) and bool(why) and _blames(why) in (None, p.pc)
            and "lost" not in why and "sources alive" not in why and why != "interrupted"
            and not why.startswith("cannot connect"))


def _fill_missing_summaries(procs: dict[int, NodeProcess], run_dir: str | None) -> None:
    """A node that died without its RPV-RESULT (SIGKILL) still gets counts in the summary:
    its verdicts from its trace when there is one (exact), else its last status line (up
    to half a second old). It showed processed=0 while its trace had 36 frames."""
    for np_ in procs.values():
        if np_.result is not None and np_.result.get("summary"):
            continue
        counts: dict[str, int] = {}
        path = Path(run_dir) / f"trace-{np_.pc}.jsonl" if run_dir is not None else None
        if path is not None and path.exists():
            for line in path.read_text().splitlines():
                with contextlib.suppress(ValueError, KeyError, TypeError):
                    outcome = json.loads(line)["outcome"]
                    counts[outcome] = counts.get(outcome, 0) + 1
            summary: dict[str, Any] = {
                "due": sum(counts.values()), "processed": counts.get("processed", 0),
                "incomplete": counts.get("incomplete", 0),
                "dropped": {k.split(":", 1)[1]: v for k, v in sorted(counts.items())
                            if k.startswith("dropped:")},
                "source": "trace"}
        elif np_.status:
            summary = {k: np_.status[k] for k in ("due", "processed", "incomplete", "dropped")
                       if k in np_.status}
            summary["source"] = "last status"
        else:
            continue
        summary["partial"] = True  # the node ended before it could report
        np_.result = {**(np_.result or {}), "summary": summary}


def _merge_traces(run_dir: str, trace: str, pcs: list[int]) -> None:
    with open(trace, "w") as dst:
        for pc in pcs:
            path = Path(run_dir) / f"trace-{pc}.jsonl"
            if path.exists():
                dst.write(path.read_text())


def _merge_perfetto(run_dir: str, path: str, out: IO[str]) -> None:
    from rpv_async.trace import TraceError, load, merge, save

    docs = []
    for part in sorted(Path(run_dir).glob("perfetto-*.json")):
        try:
            docs.append(load(part))
        except TraceError as exc:  # a node killed while writing: the others still count
            out.write(f"rpv-sim: --perfetto: {exc}\n")
    try:
        save(merge(docs), path)
    except OSError as exc:
        out.write(f"rpv-sim: --perfetto: cannot write {path}: {exc.strerror or exc}\n")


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
    for pc, n in s["nodes"].items():
        if n.get("losses"):
            state = "lost" if n.get("lost") else f"rejoined after {n.get('restarts')} restart(s)"
            lines.append(f"  PC {pc:>3} {state}: {'; '.join(n['losses'])}")
        loss = n.get("peer_loss")
        if loss and (loss.get("degraded") or loss.get("frames_without")):
            lines.append(f"  PC {pc:>3} degraded frames={loss.get('degraded')} "
                         f"frames_without={loss.get('frames_without')}")
    for pc, n in s["nodes"].items():
        if n.get("post"):
            lines.append(f"  PC {pc:>3} post: {post_line(n['post'])}")
    return lines


def post_line(post: dict[str, Any], limit: int = 300) -> str:
    """A task's ``post()`` result on one line: its scalar items (``run_folder`` first),
    lists and mappings summarised by size, cut at ``limit`` characters."""
    keys = sorted(post, key=lambda k: (k != "run_folder", k))
    parts = []
    for key in keys:
        value = post[key]
        if isinstance(value, str | int | float | bool) or value is None:
            parts.append(f"{key}={value}")
        elif isinstance(value, list | tuple | dict):
            parts.append(f"{key}=<{len(value)} items>")
    line = " ".join(parts)
    return line if len(line) <= limit else line[: limit - 3] + "..."

