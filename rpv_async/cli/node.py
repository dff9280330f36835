"""``rpv-node``: run one node (PC) of a connection file.

::

    rpv-node --pc N FILE [--frames N] [--mode MODE] [--trace PATH] [--perfetto PATH]
             [--status] [--run-dir DIR] [--secret-file PATH] [--realtime] [--restart-lost]
             [--profile-dir DIR] [-v]

The node reads FILE, finds PC N, runs the task registered under its keyword, and returns when
the whole cluster has finished (or failed). The cluster secret comes from ``--secret-file``,
``cluster.secret_file`` or ``$RPV_SECRET``; same-host Unix sockets go to ``--run-dir``,
``cluster.run_dir`` or ``$RPV_RUN_DIR`` (else TCP on 127.0.0.1).

``--perfetto PATH`` writes the node's run as Chrome Trace Event JSON for ui.perfetto.dev or
chrome://tracing (see :mod:`rpv_async.trace`; ``rpv-trace merge`` joins the files of a
cluster started by hand). ``--status`` prints machine-readable lines on stdout for ``rpv-sim``:
``RPV-STATUS {json}`` about twice a second and ``RPV-RESULT {json}`` at the end.
The process switches (``--realtime``, ``--restart-lost``, ``--profile-dir``) become one
:class:`~rpv_async.node.RuntimeOptions`, read here once and printed in the node summary
(``options``). The environment it reads: ``$RPV_SECRET`` and ``$RPV_RUN_DIR`` (what
``rpv-sim`` hands its children, see above) and ``$RPV_PROFILE_DIR`` (the default of
``--profile-dir``); the table of every variable is in ``docs/runtime.md``.
Exit status: 0 ok, 2 bad connection file (message, no traceback), 1 runtime failure,
130 interrupted (SIGINT/SIGTERM).
"""

from __future__ import annotations

import argparse
import asyncio
import cProfile
import json
import logging
import os
import signal
import sys
import time
from collections.abc import Mapping, Sequence
from typing import IO, Any

from rpv_async import wire
from rpv_async._exceptions import ConfigError, HandshakeError, NodeFailed
from rpv_async.config import load_connection
from rpv_async.config._load import check_host
from rpv_async.node._invoke import resolve_run_dir, resolve_secret, run_loop
from rpv_async.node._options import RuntimeOptions
from rpv_async.node._service import Node, NodeResult
from rpv_async.node._verdict import Verdict
from rpv_async.trace import TraceCollector, save

__all__ = ["main"]

EXIT_OK, EXIT_FAILED, EXIT_CONFIG, EXIT_INTERRUPTED = 0, 1, 2, 130


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rpv-node", description="Run one node of an RPV cluster.")
    p.add_argument("file", help="connection file (YAML or the paper's table)")
    p.add_argument("--pc", type=int, required=True, help="PC number of this node")
    p.add_argument("--frames", type=int, default=None, help="override cluster.frames")
    p.add_argument("--frame-rate", type=float, default=None, help="override cluster.frame_rate")
    p.add_argument("--mode", default=None,
                   choices=["data_missing", "incomplete_data", "complete_queuing"],
                   help="override this node's error mode")
    p.add_argument("--trace", default=None, metavar="PATH",
                   help="write every verdict of this node as JSON lines")
    p.add_argument("--perfetto", default=None, metavar="PATH",
                   help="write this node's run as Chrome Trace Event JSON (ui.perfetto.dev)")
    p.add_argument("--status", action="store_true",
                   help="print RPV-STATUS / RPV-RESULT JSON lines on stdout (for rpv-sim)")
    p.add_argument("--run-dir", default=None, help="directory for Unix sockets")
    p.add_argument("--secret-file", default=None, help="file holding the cluster secret")
    p.add_argument("--realtime", action="store_true",
                   help="run under SCHED_FIFO (needs CAP_SYS_NICE; a task that spins can "
                        "then starve the machine, up to the kernel's RT throttling)")
    p.add_argument("--restart-lost", action="store_true",
                   help="the launcher restarts lost optional nodes: re-open the links to a "
                        "restarted peer (rpv-sim --restart-lost passes it on)")
    p.add_argument("--profile-dir", default=None, metavar="DIR",
                   help="profile the event-loop thread (cProfile) into DIR/pc<N>.prof; "
                        "slows the node (default: $RPV_PROFILE_DIR)")
    p.add_argument("-v", "--verbose", action="count", default=0, help="more logging")
    return p


def _emit(stream: IO[str], tag: str, data: dict[str, Any]) -> None:
    stream.write(f"{tag} {json.dumps(data, default=str)}\n")
    stream.flush()


async def _run(node: Node) -> NodeResult:
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, node.stop)
    return await node.run()


def runtime_options(args: argparse.Namespace, environ: Mapping[str, str]) -> RuntimeOptions:
    """The node's :class:`RuntimeOptions` from the command line (and ``$RPV_PROFILE_DIR``
    as the default of ``--profile-dir``): the one place they are read."""
    return RuntimeOptions(restart_lost=args.restart_lost, realtime=args.realtime,
                          profile_dir=args.profile_dir or environ.get("RPV_PROFILE_DIR") or None)


def _profiler(options: RuntimeOptions) -> cProfile.Profile | None:
    """``--profile-dir``: profile the event-loop thread (cProfile) into ``DIR/pc<N>.prof``
    — to find the runtime's per-frame overhead; it slows the node."""
    if options.profile_dir is None:
        return None
    profiler = cProfile.Profile()
    profiler.enable()
    return profiler


def _write_perfetto(collector: TraceCollector, node: Node, path: str) -> None:
    try:
        save(collector.document(node), path)
    except OSError as exc:
        print(f"rpv-node: --perfetto: cannot write {path}: {exc.strerror or exc}",
              file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    options = runtime_options(args, os.environ)
    if options.realtime:
        # Before any thread starts: the worker and clock threads inherit the policy.
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        except (OSError, AttributeError) as exc:
            print(f"rpv-node: --realtime: cannot use SCHED_FIFO ({exc}); running normally",
                  file=sys.stderr)
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose, 2),
        format=f"%(asctime)s pc={args.pc} %(levelname)s %(name)s: %(message)s")
    try:
        conn = load_connection(args.file, frames=args.frames, frame_rate=args.frame_rate)
        conn.node(args.pc)
        check_host(conn, args.file)
    except ConfigError as exc:
        print(f"rpv-node: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    try:
        # load_secret refuses an empty or unreadable file with a message (it raised a
        # ValueError traceback from the Endpoint before).
        secret = (wire.load_secret(args.secret_file) if args.secret_file
                  else resolve_secret(conn, None))
    except (HandshakeError, OSError) as exc:
        print(f"rpv-node: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    trace: IO[str] | None = open(args.trace, "w") if args.trace else None  # noqa: SIM115
    collector = TraceCollector() if args.perfetto else None

    def on_verdict(v: Verdict) -> None:
        if trace is not None:
            trace.write(json.dumps(v.to_json()) + "\n")
        if collector is not None:
            collector.add(v)

    def on_progress(snap: dict[str, Any]) -> None:
        if args.status:
            _emit(sys.stdout, "RPV-STATUS", snap)

    try:
        node = Node(conn, args.pc, secret=secret, run_dir=resolve_run_dir(conn, args.run_dir),
                    mode=None if args.mode is None else args.mode,  # type: ignore[arg-type]
                    on_verdict=on_verdict, on_progress=on_progress, options=options)
    except (ConfigError, LookupError) as exc:
        print(f"rpv-node: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    started = time.monotonic()
    profiler = _profiler(options)
    try:
        result = run_loop(_run(node))
    except NodeFailed as exc:
        if args.status:
            _emit(sys.stdout, "RPV-RESULT", {"pc": args.pc, "ok": False, "reason": exc.reason,
                                             "summary": node.summary()})
        print(f"rpv-node: {exc}", file=sys.stderr)
        return EXIT_INTERRUPTED if exc.reason == "interrupted" else EXIT_FAILED
    finally:
        if trace is not None:
            trace.close()
        if collector is not None:
            _write_perfetto(collector, node, args.perfetto)
        if profiler is not None and options.profile_dir is not None:
            profiler.disable()
            profiler.dump_stats(os.path.join(options.profile_dir, f"pc{args.pc}.prof"))
    if args.status:
        _emit(sys.stdout, "RPV-RESULT", {"pc": result.pc, "ok": True,
                                         "summary": result.summary,
                                         "cluster": result.cluster,
                                         "wall_s": round(time.monotonic() - started, 3)})
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
