"""Helpers shared by the benchmark scripts in this folder.

The scripts run as ``python scripts/bench_x.py``, which puts this folder first on
``sys.path``, so they import this module as plain ``_benchlib``.

Every saved benchmark says what machine and what load its figures come from
(:func:`machine_record`, added by :func:`save_json` under ``"environment"``): the CPU model
(``lscpu``), the load average when this module was imported (the script's start) and at
the save, and how the machine's CPU time was shared meanwhile -- ``/proc/stat``'s busy
time over all CPUs, our own (this process and every child it waited for: the benchmark's
clusters and their nodes), and the rest, other tenants' share. A figure measured while
others used half the machine is not an idle-machine figure.
"""

from __future__ import annotations

import json
import os
import subprocess
import time
from pathlib import Path
from typing import Any

__all__ = ["CpuWindow", "cpu_model", "machine_record", "save_json"]


def cpu_model() -> str:
    """The CPU's model name as ``lscpu`` gives it, with its family and model numbers where
    ``lscpu`` shows them (guests of different generations are all "AMD EPYC": family 23 is
    Zen 1/2, 26 Zen 5); else /proc/cpuinfo's name; "unknown"."""
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=10,
                             env={**os.environ, "LC_ALL": "C"}).stdout
        fields = dict(line.split(":", 1) for line in out.splitlines() if ":" in line)
        name = fields.get("Model name", "").strip()
        family, model = fields.get("CPU family", "").strip(), fields.get("Model", "").strip()
        if name:
            return f"{name} (family {family} model {model})" if family and model else name
    except (OSError, subprocess.SubprocessError):
        pass
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown"


def _proc_stat() -> tuple[float, float]:
    """(busy, total) CPU seconds of the whole machine since boot (``/proc/stat``)."""
    fields = Path("/proc/stat").read_text().splitlines()[0].split()[1:]
    ticks = [int(v) for v in fields[:8]]  # user nice system idle iowait irq softirq steal
    hz = os.sysconf("SC_CLK_TCK")
    idle = ticks[3] + ticks[4]
    total = sum(ticks)
    return (total - idle) / hz, total / hz


def _ours() -> float:
    """CPU seconds of this process and of the children it has waited for."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


class CpuWindow:
    """How the machine's CPU was shared between :meth:`__init__` and :meth:`shares`."""

    def __init__(self) -> None:
        self.wall = time.monotonic()
        self.busy, self.total = _proc_stat()
        self.ours = _ours()
        self.load = os.getloadavg()

    def shares(self) -> dict[str, Any]:
        """Shares of the machine's CPU time (0-1 of all CPUs) since the window opened:
        ``machine_busy``, ``ours`` (this process and its waited-for children) and
        ``other_tenants`` (busy minus ours, floored at 0), with the wall seconds."""
        busy, total = _proc_stat()
        span = max(total - self.total, 1e-9)
        machine = (busy - self.busy) / span
        ours = (_ours() - self.ours) / span
        return {"wall_s": round(time.monotonic() - self.wall, 1),
                "machine_busy_share": round(machine, 3),
                "our_share": round(ours, 3),
                "other_tenants_share": round(max(machine - ours, 0.0), 3)}


_START = CpuWindow()  # the script's start: it imports this module first


def machine_record(window: CpuWindow | None = None) -> dict[str, Any]:
    """The machine and its load over ``window`` (default: since the script started)."""
    window = window or _START
    return {"cpu_model": cpu_model(), "cpus": os.cpu_count(),
            "load_before": [round(v, 2) for v in window.load],
            "load_after": [round(v, 2) for v in os.getloadavg()],
            **window.shares()}


def save_json(path: str | Path, doc: Any) -> Path:
    """Write ``doc`` as indented JSON to ``path`` (parent folders made) and say where; a
    dict gets the :func:`machine_record` under ``"environment"`` (printed too)."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(doc, dict) and "environment" not in doc:
        doc = {**doc, "environment": machine_record()}
    if isinstance(doc, dict):
        m = doc["environment"]
        print(f"machine: {m.get('cpu_model')} x{m.get('cpus')}, load {m.get('load_before')} -> "
              f"{m.get('load_after')}, other tenants {m.get('other_tenants_share')} of the CPU")
    out.write_text(json.dumps(doc, indent=2, default=_plain) + "\n")
    print(f"wrote {out}")
    return out


def _plain(value: Any) -> Any:
    try:
        import numpy as np
    except ImportError:  # pragma: no cover
        np = None  # type: ignore[assignment]
    if np is not None and isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON: {type(value).__name__}")
