"""Built-in tasks, registered on import: ``rpv.sync``, ``rpv.source``, ``rpv.relay``,
``rpv.sink``, ``rpv.burn`` (see :mod:`rpv_async.tasks._builtin` for their arguments)."""

from __future__ import annotations

from rpv_async.tasks._builtin import check_pattern, classify, fill_pattern

__all__ = ["check_pattern", "classify", "fill_pattern"]
