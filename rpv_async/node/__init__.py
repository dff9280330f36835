"""The node service (DRM, DPM, DSM, FSM), the task API (``invoke``) and the task registry.

See :mod:`rpv_async.node._service` for the node's life cycle, :mod:`rpv_async.node._policy`
for the sync checks and error modes (a sans-I/O state machine; :mod:`rpv_async.node._dpm`
carries out its actions), :mod:`rpv_async.node._task` for what ``user`` gets,
:mod:`rpv_async.node._context` for what a task knows of its node (:class:`TaskContext`) and
:mod:`rpv_async.node._options` for the per-process :class:`RuntimeOptions`.
"""

from __future__ import annotations

from rpv_async.node._context import TaskContext, task_context
from rpv_async.node._invoke import invoke, run_node
from rpv_async.node._options import RuntimeOptions
from rpv_async.node._service import Node, NodeResult
from rpv_async.node._task import (
    AsyncInputs,
    AsyncValue,
    FrameWindow,
    Inputs,
    Outputs,
    TaskDef,
    check_args,
    register,
    registered_tasks,
    resolve_task,
    task,
)
from rpv_async.node._verdict import NodeCounters, Verdict

__all__ = [
    "AsyncInputs",
    "AsyncValue",
    "FrameWindow",
    "Inputs",
    "Node",
    "NodeCounters",
    "NodeResult",
    "Outputs",
    "RuntimeOptions",
    "TaskContext",
    "TaskDef",
    "Verdict",
    "check_args",
    "invoke",
    "register",
    "registered_tasks",
    "resolve_task",
    "run_node",
    "task",
    "task_context",
]
