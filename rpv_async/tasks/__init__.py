"""Built-in tasks, registered on import: ``rpv.sync``, ``rpv.source``, ``rpv.relay``,
``rpv.sink``, ``rpv.burn`` (see :mod:`rpv_async.tasks._builtin` for their arguments), and for
the parallel forms ``rpv.split``, ``rpv.merge``, ``rpv.apply``, ``rpv.join``, ``rpv.record``
(:mod:`rpv_async.tasks._parallel`; frame functions in :mod:`rpv_async.tasks.examples`)."""

from __future__ import annotations

from rpv_async.tasks import _parallel  # noqa: F401  (registers the parallel-form tasks)
from rpv_async.tasks._builtin import check_pattern, classify, fill_pattern

__all__ = ["check_pattern", "classify", "fill_pattern"]
