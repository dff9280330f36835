"""Helpers shared by the benchmark scripts in this folder.

The scripts run as ``python scripts/bench_x.py``, which puts this folder first on
``sys.path``, so they import this module as plain ``_benchlib``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

__all__ = ["save_json"]


def save_json(path: str | Path, doc: Any) -> Path:
    """Write ``doc`` as indented JSON to ``path`` (parent folders made) and say where."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=2))
    print(f"wrote {out}")
    return out
