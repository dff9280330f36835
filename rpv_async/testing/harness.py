"""A node harness: run a whole cluster (or some of its nodes) inside one event loop.

``await run_cluster(conn)`` starts every node of the connection as a task of one
``asyncio.TaskGroup`` in this process, over real Unix sockets in a short temporary directory
(removed afterwards), and returns each node's :class:`~rpv_async.node.NodeResult`. Tests use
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
    ``run_dir`` of every node is ``nodes[pc].links.run_dir``. Raises the first node's :class:`~rpv_async.NodeFailed` (inside an ``ExceptionGroup``)
    when a node fails, and ``TimeoutError`` after ``timeout`` seconds.
    """
    own_dir = run_dir is None
    run_dir = run_dir or short_tmpdir()
    results: dict[int, NodeResult] = {}
    try:
        nodes = [Node(conn, pc, secret=secret, run_dir=run_dir, frames=frames,
                      task=(tasks or {}).get(pc), on_verdict=on_verdict)
                 for pc in (pcs or sorted(conn.nodes))]

        async def one(node: Node) -> None:
            results[node.pc] = await node.run()

        async with asyncio.timeout(timeout):
            async with asyncio.TaskGroup() as tg:
                for node in nodes:
                    tg.create_task(one(node), name=f"node-{node.pc}")
                if on_nodes is not None:
                    tg.create_task(on_nodes({n.pc: n for n in nodes}), name="on_nodes")
    finally:
        if own_dir:
            shutil.rmtree(run_dir, ignore_errors=True)
    return results


def summary_of(results: Mapping[int, NodeResult]) -> dict[int, dict[str, Any]]:
    """PC → summary dict, for assertions."""
    return {pc: r.summary for pc, r in results.items()}
