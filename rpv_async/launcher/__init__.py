"""``rpv-sim``: run a whole connection file as local processes (the multi-process simulation)."""

from __future__ import annotations

from rpv_async.launcher._sim import NodeProcess, SimResult, simulate

__all__ = ["NodeProcess", "SimResult", "simulate"]
