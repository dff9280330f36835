"""How one process runs its node, apart from the connection file: :class:`RuntimeOptions`.

``rpv-node`` builds them once from its command line (:func:`rpv_async.cli.node.main`) and
hands them to the :class:`~rpv_async.node.Node`, which prints them in its summary
(``options``); nothing in the runtime reads the environment for them. A program using
:func:`~rpv_async.invoke` or :class:`~rpv_async.node.Node` directly gets the defaults.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

__all__ = ["RuntimeOptions"]


@dataclass(frozen=True)
class RuntimeOptions:
    """Per-process switches of a node.

    Attributes:
        restart_lost: the launcher restarts every lost optional node (``rpv-sim
            --restart-lost``, passed on as ``rpv-node --restart-lost``): this node re-opens
            its links to such a peer when it is lost, as for one marked ``restart: true``.
        realtime: the process asked for ``SCHED_FIFO`` (``--realtime``; whether it got it
            is logged by ``rpv-node``).
        profile_dir: ``rpv-node`` profiles the event-loop thread (cProfile) into
            ``DIR/pc<N>.prof`` (``--profile-dir``, default ``$RPV_PROFILE_DIR``).
    """

    restart_lost: bool = False
    realtime: bool = False
    profile_dir: str | None = None

    def summary(self) -> dict[str, Any]:
        """The options as a JSON-able dict (the node summary's ``options``)."""
        return asdict(self)
