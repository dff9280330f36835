"""What a task may know about the node it runs on: :class:`TaskContext`.

The node hands it to the task in its args, as ``args["_context"]`` (next to the paper's
``_pc``, ``_frames`` and ``_frame_rate``, which stay for tasks written against them), so
``pre``, an ``inline`` decider and :func:`~rpv_async.invoke`'s args wrapper all get it the
same way; :func:`task_context` reads it back typed. A task called outside a node (a unit
test calling ``pre`` by hand) gets ``None`` and picks its own defaults.

The context is read-only data plus two live views (:meth:`TaskContext.dropped`, the
logger); it does not give a task the node itself.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from rpv_async.config import Connection, OutputSpec

__all__ = ["CONTEXT_KEY", "TaskContext", "task_args", "task_context"]

#: The key of the :class:`TaskContext` in a task's args.
CONTEXT_KEY = "_context"


def _no_drops() -> dict[str, int]:
    return {}


@dataclass(frozen=True)
class TaskContext:
    """The node a task runs on, as the task may see it.

    Attributes:
        pc: the node's PC number; ``keyword``: its task keyword.
        frame_rate: the cluster's frame rate (Hz); ``frames``: frames of the run (0: until
            stopped).
        lag: frames this node runs behind the sources (the plan's; at FSS t it processes
            frame ``t - lag``).
        outputs: every output the connection file declares for this node (name → spec);
            :attr:`sync_outputs` and :attr:`async_outputs` split them.
        connection: the validated connection (a task whose work depends on the graph,
            e.g. ``rpv.split``'s tile layout); ``None`` outside a cluster.
        log: a logger named for this node's task (``rpv_async.task.<keyword>``).
        profile_dir: where a task may write profiles of its own work (``rpv-node
            --profile-dir``, :class:`~rpv_async.node.RuntimeOptions`); ``None``: no
            profiling. The node's own event-loop profile is ``DIR/pc<N>.prof``.
    """

    pc: int
    keyword: str
    frame_rate: float
    frames: int = 0
    lag: int = 0
    outputs: Mapping[str, OutputSpec] = field(default_factory=dict)
    connection: Connection | None = field(default=None, repr=False, compare=False)
    log: logging.Logger = field(default_factory=lambda: logging.getLogger("rpv_async.task"),
                                repr=False, compare=False)
    drop_counts: Callable[[], dict[str, int]] = field(default=_no_drops, repr=False,
                                                      compare=False)
    profile_dir: str | None = None

    @classmethod
    def of_node(cls, conn: Connection, pc: int, *, lag: int, frames: int | None = None,
                drop_counts: Callable[[], dict[str, int]] = _no_drops,
                profile_dir: str | None = None) -> TaskContext:
        """The context of node ``pc`` of ``conn`` (``frames``: an override of
        ``cluster.frames``; ``drop_counts``: the node's live drop counters;
        ``profile_dir``: the node's ``--profile-dir``)."""
        spec = conn.node(pc)
        return cls(pc=pc, keyword=spec.keyword, frame_rate=conn.cluster.frame_rate,
                   frames=conn.cluster.frames if frames is None else frames, lag=lag,
                   outputs=dict(spec.outputs), connection=conn,
                   log=logging.getLogger(f"rpv_async.task.{spec.keyword}"),
                   drop_counts=drop_counts, profile_dir=profile_dir)

    @property
    def sync_outputs(self) -> dict[str, OutputSpec]:
        """The per-frame outputs (``user``'s ``outputs`` has exactly these)."""
        return {n: o for n, o in self.outputs.items() if not o.is_async}

    @property
    def async_outputs(self) -> frozenset[str]:
        """Names of the async outputs (``outputs.send_async`` accepts exactly these)."""
        return frozenset(n for n, o in self.outputs.items() if o.is_async)

    def dropped(self) -> dict[str, int]:
        """This node's dropped frames so far, reason → count (``dropped:*`` verdicts)."""
        return dict(self.drop_counts())


def task_args(args: Mapping[str, Any], context: TaskContext) -> dict[str, Any]:
    """What ``pre`` gets: the connection file's ``args`` plus ``_pc``, ``_frames``,
    ``_frame_rate`` and ``_context``."""
    return {**args, "_pc": context.pc, "_frames": context.frames,
            "_frame_rate": context.frame_rate, CONTEXT_KEY: context}


def task_context(args: Mapping[str, Any]) -> TaskContext | None:
    """The :class:`TaskContext` in a task's ``args`` (``None`` outside a node)."""
    found = args.get(CONTEXT_KEY)
    return found if isinstance(found, TaskContext) else None
