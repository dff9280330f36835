"""The connection file: one file describes a whole RPV cluster (paper 2.1.3).

``load_connection(path)`` reads YAML or the paper's one-line-per-PC table into a frozen
:class:`Connection`; every problem is a :class:`~rpv_async.ConfigError` reading
``FILE:LINE:COL: field.path: message`` with a stable ``kind``. ``build_plan(conn)`` derives
what the runtime needs per node (predecessors, FSS routing, lag, deadlines, consumers,
transports, path latencies). See ``docs/connection-file.md``.

This layer imports nothing of the node runtime: a plan never needs a task to be importable.
"""

from __future__ import annotations

from rpv_async.config._forms import (
    FormPlan,
    TileLayout,
    merge_layout,
    split_layout,
    tile_name,
)
from rpv_async.config._load import load_connection, loads_connection
from rpv_async.config._models import (
    AsyncInputSpec,
    ClusterSpec,
    Connection,
    DelaySpec,
    ErrorMode,
    Fallback,
    InputSpec,
    NodeSpec,
    OutputRef,
    OutputSpec,
)
from rpv_async.config._plan import (
    ConsumerPlan,
    EdgePlan,
    InputPlan,
    NodePlan,
    OutputPlan,
    PathPlan,
    Plan,
    TransportKind,
    build_plan,
)

__all__ = [
    "AsyncInputSpec",
    "ClusterSpec",
    "Connection",
    "ConsumerPlan",
    "DelaySpec",
    "EdgePlan",
    "ErrorMode",
    "Fallback",
    "FormPlan",
    "InputPlan",
    "InputSpec",
    "NodePlan",
    "NodeSpec",
    "OutputPlan",
    "OutputRef",
    "OutputSpec",
    "PathPlan",
    "Plan",
    "TileLayout",
    "TransportKind",
    "build_plan",
    "load_connection",
    "loads_connection",
    "merge_layout",
    "split_layout",
    "tile_name",
]
