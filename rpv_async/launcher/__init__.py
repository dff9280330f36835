"""``rpv-sim``: run a whole connection file as local processes (the multi-process simulation)."""

from __future__ import annotations

from rpv_async.launcher._sim import NodeProcess, SimResult, node_thread_env, simulate

__all__ = ["NodeProcess", "SimResult", "node_thread_env", "simulate"]
