"""A node harness: run a whole cluster (or some of its nodes) inside one event loop.

``await run_cluster(conn)`` starts every node of the connection as a task in this process,
over real Unix sockets in a short temporary directory (removed afterwards), and returns each node's :class:`~rpv_async.node.NodeResult`. Tests use
it to exercise tasks and error modes without spawning processes; ``tasks=`` substitutes a
:class:`~rpv_async.node.TaskDef` for chosen PCs (a mock node).
"""

from __future__ import annotations

import asyncio
import shutil
import tempfile
from collections.abc import Callable, Coroutine, Mapping
from typing import Any

from rpv_async.config import Connection
from rpv_async.node import Node, NodeResult, TaskDef, Verdict

__all__ = ["run_cluster", "short_tmpdir"]

GRACE_S = 3.0  # after one node failed, how long the others get to end by themselves


def short_tmpdir(prefix: str = "rpv") -> str:
    """A fresh directory with a short path (Unix socket paths are limited to ~107 bytes)."""
    return tempfile.mkdtemp(prefix=prefix + "-", dir="/tmp")


async def run_cluster(conn: Connection, *, frames: int | None = None,
                      tasks: Mapping[int, TaskDef] | None = None, secret: bytes = b"test-secret",
                      pcs: list[int] | None = None, run_dir: str | None = None,
                      on_verdict: Callable[[Verdict], None] | None = None,
                      on_nodes: Callable[[dict[int, Node]], Coroutine[Any, Any, None]] | None = None,
                      timeout: float | None = 60.0) -> dict[int, NodeResult]:
    """Run the nodes ``pcs`` (default: all) of ``conn`` in this loop; results by PC.

    ``run_dir`` (default: a fresh one, removed after) lets nodes run elsewhere — e.g. one
    PC through :func:`rpv_async.node.invoke` in a thread — join the cluster.
    ``on_nodes(nodes)`` runs beside the cluster (a test can poke the nodes' sockets);
    ``run_dir`` of every node is ``nodes[pc].links.run_dir``. When a node fails, waits (up to ``GRACE_S`` more) for the others
    to fail with its reason and raises every node's :class:`~rpv_async.NodeFailed` in a
    ``BaseExceptionGroup``, the first to fail first; and ``TimeoutError`` after ``timeout`` seconds.
    """
    own_dir = run_dir is None
    run_dir = run_dir or short_tmpdir()
    results: dict[int, NodeResult] = {}
    try:
        nodes = [Node(conn, pc, secret=secret, run_dir=run_dir, frames=frames,
                      task=(tasks or {}).get(pc), on_verdict=on_verdict)
                 for pc in (pcs or sorted(conn.nodes))]

        # Not a TaskGroup: its first failure would cancel the other nodes before they hear
        # the abort, so which NodeFailed reasons a test sees would be a race. Like separate
        # processes, every node ends on its own (abort or lost links); the rest get GRACE_S.
        tasks_ = [asyncio.ensure_future(node.run()) for node in nodes]
        extra: list[asyncio.Future[Any]] = (
            [asyncio.ensure_future(on_nodes({n.pc: n for n in nodes}))] if on_nodes else [])
        failures: list[BaseException] = []
        try:
            async with asyncio.timeout(timeout):
                pending: set[asyncio.Future[Any]] = {*tasks_, *extra}
                while pending:
                    done, pending = await asyncio.wait(
                        pending, timeout=GRACE_S if failures else None,
                        return_when=asyncio.FIRST_EXCEPTION)
                    if not done:  # grace over: the rest do not stop on their own
                        break
                    for fut in done:
                        if fut.cancelled():
                            continue
                        exc = fut.exception()
                        if exc is not None:
                            failures.append(exc)
                    if failures and pending <= set(extra):
                        break  # every node has ended; on_nodes only watches them
        finally:
            for fut in (*tasks_, *extra):
                fut.cancel()
            await asyncio.gather(*tasks_, *extra, return_exceptions=True)
        if failures:
            # Group order is arrival order: the first node to fail comes first.
            raise BaseExceptionGroup("cluster failed", failures)
        for node, fut in zip(nodes, tasks_, strict=True):
            results[node.pc] = fut.result()
    finally:
        if own_dir:
            shutil.rmtree(run_dir, ignore_errors=True)
    return results


def summary_of(results: Mapping[int, NodeResult]) -> dict[int, dict[str, Any]]:
    """PC → summary dict, for assertions."""
    return {pc: r.summary for pc, r in results.items()}
