"""``invoke`` — the paper's ``RPV_Invoke`` — and ``run_node``, the coroutine behind it.

``invoke(connection, sync_mode, frame_num, pre, user, post, args, pc=N)`` runs node ``N`` of
the connection with the given functions: ``pre`` once, ``user`` per frame signal, ``post``
after ``frame_num`` frames (0: until stopped), and returns when every node of the cluster has
confirmed completion (paper Fig. 4). It blocks; ``run_node`` is the same as a coroutine.
"""

from __future__ import annotations

import asyncio
import os
from collections.abc import Callable
from typing import Any

from rpv_async import wire
from rpv_async._exceptions import HandshakeError
from rpv_async.config import Connection, ErrorMode
from rpv_async.node._options import RuntimeOptions
from rpv_async.node._service import Node, NodeResult
from rpv_async.node._task import PostFunc, PreFunc, TaskDef, UserFunc
from rpv_async.node._verdict import Verdict

__all__ = ["invoke", "resolve_run_dir", "resolve_secret", "run_node"]

RUN_DIR_ENV = "RPV_RUN_DIR"


def resolve_secret(conn: Connection, secret: bytes | str | None = None) -> bytes:
    """The cluster secret: ``secret`` if given, else ``cluster.secret_file``, else
    ``$RPV_SECRET`` (raises :class:`~rpv_async.HandshakeError` when there is none)."""
    if secret is not None:
        value = secret.encode() if isinstance(secret, str) else secret
        if not value.strip():
            raise HandshakeError("the cluster secret is empty")
        return value
    return wire.load_secret(conn.cluster.secret_file)


def resolve_run_dir(conn: Connection, run_dir: str | None = None) -> str | None:
    """Where Unix sockets go: ``run_dir``, ``cluster.run_dir``, ``$RPV_RUN_DIR``, or ``None``
    (then same-host links use TCP on 127.0.0.1)."""
    return run_dir or conn.cluster.run_dir or os.environ.get(RUN_DIR_ENV) or None


async def run_node(conn: Connection, pc: int, *, task: TaskDef | None = None,
                   mode: ErrorMode | str | None = None, frames: int | None = None,
                   secret: bytes | str | None = None, run_dir: str | None = None,
                   on_verdict: Callable[[Verdict], None] | None = None,
                   on_progress: Callable[[dict[str, Any]], None] | None = None,
                   options: RuntimeOptions | None = None) -> NodeResult:
    """Run node ``pc`` until the cluster completes; raises :class:`~rpv_async.NodeFailed`.
    ``options``: the process's :class:`RuntimeOptions` (default: all off)."""
    node = Node(conn, pc, secret=resolve_secret(conn, secret),
                run_dir=resolve_run_dir(conn, run_dir), task=task, frames=frames,
                mode=None if mode is None else ErrorMode(mode), on_verdict=on_verdict,
                on_progress=on_progress, options=options)
    return await node.run()


def invoke(connection: Connection, sync_mode: ErrorMode | str | None, frame_num: int | None,
           pre: PreFunc | None, user: UserFunc | None, post: PostFunc | None,
           args: dict[str, Any] | None = None, *, pc: int, secret: bytes | str | None = None,
           run_dir: str | None = None) -> NodeResult:
    """The paper's ``RPV_Invoke``: run this PC's task until the whole cluster is done.

    ``sync_mode`` overrides the node's error mode (``None``: the connection's);
    ``frame_num`` overrides ``cluster.frames``; ``args`` (if given) replaces the node's
    ``args`` from the connection as what ``pre`` receives. Runs its own event loop (uvloop
    when installed) and blocks; raises :class:`~rpv_async.NodeFailed` when the run fails.
    """
    keyword = connection.node(pc).keyword
    definition = TaskDef(keyword, user, pre, post)
    if args is not None:
        inner_pre = pre

        def with_args(node_args: dict[str, Any]) -> Any:
            merged = {**{k: v for k, v in node_args.items() if k.startswith("_")}, **args}
            return inner_pre(merged) if inner_pre is not None else merged

        definition = TaskDef(keyword, user, with_args, post)
    coro = run_node(connection, pc, task=definition, mode=sync_mode, frames=frame_num,
                    secret=secret, run_dir=run_dir)
    return run_loop(coro)


def run_loop(coro: Any) -> Any:
    """Run ``coro`` on uvloop when installed, else on the default asyncio loop."""
    try:
        import uvloop
    except ImportError:  # pragma: no cover - uvloop is a dependency on Linux
        return asyncio.run(coro)
    return uvloop.run(coro)
