"""Test doubles shipped for users: a fake clock, a node harness, an in-memory transport.

* :class:`FakeClock` — a :class:`~rpv_async.clock.Clock` whose time moves only when told.
* :func:`run_cluster` — run a whole connection file's nodes in one event loop (real Unix
  sockets in a temporary directory), optionally replacing chosen PCs' tasks (mock nodes).
* :mod:`rpv_async.testing.memory` — the in-memory transport (see its docstring).
"""

from __future__ import annotations

from rpv_async.testing.clock import FakeClock
from rpv_async.testing.harness import run_cluster, short_tmpdir

__all__ = ["FakeClock", "run_cluster", "short_tmpdir"]
