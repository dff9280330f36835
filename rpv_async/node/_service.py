"""The node service: DRM, DPM, DSM and FSM of one PC (paper 2.2.1), as asyncio coroutines.

One :class:`Node` runs one PC of a connection file. Its loops are children of one
``asyncio.TaskGroup``; the first that fails cancels the others and its exception becomes the
node's :class:`~rpv_async.NodeFailed` reason. The node wires its rooms together:

* **FSM** (:mod:`rpv_async.node._fsm`): receives FSS t, forwards it to its successors at
  once, then tells the DPM. On the sync PC the FSS comes from the vertical-sync clock.
* **DRM** (:mod:`rpv_async.node._channel_links`, :mod:`rpv_async.node._book`): frames arrive on
  the shared-memory channels and are filed by frame number as their descriptor is decoded;
  stale ones are released at once (credit).
* **DPM and DSM**: the frame policy (:mod:`rpv_async.node._policy`, sans-I/O: events in,
  actions out) decides; the driver (:mod:`rpv_async.node._dpm`) runs ``user`` in a worker
  thread (or inline), publishes the send buffers ``user`` wrote (no copy) and keeps the
  deadlines.
* **Control** (:mod:`rpv_async.node._control`): start-up, completion and failure messages,
  one handler per :class:`~rpv_async.wire.ControlKind`; async values.

Start-up: every node connects to its peers and reports ``ready`` to the sync PC; when all have,
the sync PC broadcasts an ``epoch`` a little in the future and FSS 0 is due then, so frame 0
loses nothing. Completion: after its last due frame a node runs ``post`` and reports ``done``;
when every node has, the sync PC broadcasts ``finish``. A node failure is broadcast as
``abort`` and fails every node with that node's reason — except the loss of a node marked
``optional``, which its peers survive (:mod:`rpv_async.node._peer_loss`: consumers stop
waiting for it, the FSS is re-routed around it, a restarted one rejoins).
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import gc
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from rpv_async._exceptions import NodeFailed, RpvError, TaskError
from rpv_async.clock import Clock, monotonic_clock
from rpv_async.config import Connection, ErrorMode, Plan, build_plan
from rpv_async.node._book import DueFrames, FrameBook
from rpv_async.node._channel_links import ChannelLinks
from rpv_async.node._context import TaskContext, task_args
from rpv_async.node._control import ControlRoom
from rpv_async.node._dpm import DpmDriver
from rpv_async.node._fsm import FrameSync
from rpv_async.node._judge import Judge
from rpv_async.node._liveness import Liveness
from rpv_async.node._options import RuntimeOptions
from rpv_async.node._peer_loss import PeerLoss
from rpv_async.node._policy import PolicySettings, make_policy
from rpv_async.node._report import NodeReport
from rpv_async.node._task import (
    Inputs,
    Outputs,
    TaskDef,
    check_args,
    resolve_task,
)
from rpv_async.node._verdict import CpuMeter, NodeCounters, Verdict
from rpv_async.wire import ControlKind

__all__ = ["Node", "NodeResult"]

log = logging.getLogger(__name__)

@dataclass
class NodeResult:
    """How a node ended. ``summary`` is :meth:`NodeCounters.summary` plus ``post`` output."""

    pc: int
    keyword: str
    ok: bool
    reason: str | None = None
    summary: dict[str, Any] = field(default_factory=dict)
    cluster: dict[int, dict[str, Any]] = field(default_factory=dict)


class Node:
    """One PC of a cluster. ``await node.run()`` returns a :class:`NodeResult` or raises
    :class:`~rpv_async.NodeFailed`.

    Args:
        conn: the validated connection; ``pc``: which node this is.
        task: the task to run (default: resolved from the node's keyword).
        secret: the cluster secret (bytes). ``run_dir``: where Unix sockets live.
        frames: override of ``cluster.frames`` (0 = until :meth:`stop`).
        clock: time source for the sync PC's vertical-sync clock.
        on_verdict: called with every :class:`Verdict` (``--trace``).
        on_progress: called about twice a second with :meth:`snapshot`.
        options: the process's :class:`RuntimeOptions` (``rpv-node`` builds them).
    """

    START_MARGIN_S = 0.15

    def __init__(self, conn: Connection, pc: int, *, secret: bytes, run_dir: str | None,
                 task: TaskDef | None = None, frames: int | None = None,
                 clock: Clock = monotonic_clock, plan: Plan | None = None,
                 mode: ErrorMode | None = None,
                 on_verdict: Callable[[Verdict], None] | None = None,
                 on_progress: Callable[[dict[str, Any]], None] | None = None,
                 options: RuntimeOptions | None = None) -> None:
        self.conn = conn
        self.options = options or RuntimeOptions()
        self.pc = pc
        # The plan decides every link's transport; without a run directory there are no
        # Unix sockets, so it plans TCP for every link.
        self.plan = plan or build_plan(conn, local_sockets=run_dir is not None)
        self.me = self.plan.node(pc)
        self.spec = conn.node(pc)
        self.mode = mode or self.me.error_mode
        # Losses of optional peers (killed camera nodes): degrade instead of failing.
        self.peer_loss = PeerLoss(self)
        self.task = self.peer_loss.wrap(task or resolve_task(self.spec.keyword))
        self.frames = conn.cluster.frames if frames is None else frames
        self.rate = conn.cluster.frame_rate
        self.period = 1.0 / self.rate
        self.clock = clock
        self.on_verdict = on_verdict
        self.on_progress = on_progress
        self.counters = NodeCounters(pc)
        # A pure sync PC emits the FSS and is due no frame.
        idle = self.me.is_sync and self.task.user is None and not self.spec.outputs
        self.due = DueFrames(self.plan, pc, frames=self.frames, idle=idle)
        self.book = FrameBook(self.spec, self.due)  # DRM: frames received, frames skipped
        self.control = ControlRoom(self)
        self.fsm = FrameSync(self)
        self.links = ChannelLinks(
            conn, self.plan, pc, secret, run_dir, on_control=self.control.on_control,
            on_async=self.control.on_async, on_frame=self._on_frame, on_lost=self._on_lost,
            on_fss=self.fsm.on_fss)
        self._fatal: asyncio.Future[None] | None = None
        self.stopping = False
        self.executor = concurrent.futures.ThreadPoolExecutor(
            max_workers=1, thread_name_prefix=f"rpv-user-{pc}")
        self.state: Any = None
        self.inline = False  # decided at start-up (see _inline)
        self.cpu = CpuMeter()  # CPU seconds from the epoch to the last verdict
        self.post_result: dict[str, Any] | None = None
        self.epoch: float | None = None
        self._stop_requested = asyncio.Event()
        self.finished_at: float | None = None
        # Frozen peers (no FSS, data or heartbeat for N frame times): _liveness.
        self.liveness = Liveness(self)
        self.judge = Judge(pc, self.counters, self.due, lag=self.me.lag, period=self.period,
                           on_verdict=on_verdict, outcome=self.liveness.outcome)
        # DPM and DSM: the frame policy decides, the driver carries it out (_policy, _dpm).
        policy = make_policy(self.mode, PolicySettings.of(self.me, self.spec, self.period),
                             self.book)
        self.dpm = DpmDriver(
            policy, self.book, self.links.outputs, pc=pc, spec=self.spec, period=self.period,
            executor=self.executor, clock=clock, verdict=self.judge.verdict,
            skip_downstream=self.control.skip_downstream, call_user=self.call_user,
            send_async=self.control.send_async)
        self.links.on_frame = self.dpm.on_frame  # the DRM files frames straight to the DPM
        self.report = NodeReport(self)

    @property
    def max_lag(self) -> int:
        return max(n.lag + int(n.overlap) for n in self.plan.nodes.values())

    @property
    def last_fss(self) -> int:
        return self.fsm.last_fss

    def _on_frame(self, input_name: str, frame: Any) -> None:
        self.dpm.on_frame(input_name, frame)  # (links call dpm.on_frame itself once it exists)

    def rejoin_at(self, join_fss: int) -> None:
        """We restarted after a loss: due from the join FSS's frame on."""
        self.judge.rejoin_at(max(0, join_fss - self.me.lag))
        log.warning("node.rejoining pc=%d frame=%d", self.pc, self.due.join_frame)

    # -- failures -----------------------------------------------------------------------
    def fail(self, reason: str) -> None:
        if self._fatal is not None and not self._fatal.done():
            self._fatal.set_exception(NodeFailed(reason, node=self.pc))

    def fail_with(self, exc: BaseException) -> None:
        self.fail(_reason(exc))

    def fail_stalled(self, reason: str, *, since: float) -> None:
        """A required peer stalled (``_liveness``): frames due since ``since`` (monotonic s)
        are judged ``peer_stalled`` when the node fails, and the node fails."""
        self.judge.stall_since = since
        self.fail(reason)

    def _on_lost(self, pc: int, why: str) -> None:
        if self.stopping or self.control.finished:
            return
        if self.judge.finished and pc != self.conn.cluster.sync and not self.me.is_sync:
            return  # a peer that finished before us; the sync PC decides the outcome
        if self.peer_loss.on_lost(pc, why):
            self.control.check_done()  # an optional peer: degrade, do not wait for its done
            return
        if self.judge.finished and pc != self.conn.cluster.sync:
            return
        self.fail(why)

    # -- what the rest of the node calls ------------------------------------------------
    def summary(self) -> dict[str, Any]:
        return self.report.summary()

    def statistics(self) -> dict[str, Any]:
        """Counters by reason, queue depths and link statistics (see :meth:`summary`)."""
        return self.report.statistics()

    # -- running ------------------------------------------------------------------------
    async def run_in_worker(self, fn: Callable[..., Any], *args: Any) -> Any:
        return await self.loop.run_in_executor(self.executor, fn, *args)

    def stop(self) -> None:
        """Ask the node to stop (Ctrl-C).

        With ``frames: 0`` (run until stopped) the first stop is the normal end: the DPM
        stops, ``post`` runs, the node reports done and the run ends when every node has.
        With a frame count, or on a second stop, the node ends with
        ``NodeFailed("interrupted")``.
        """
        if not self.frames and not self._stop_requested.is_set():
            self._stop_requested.set()
            self.judge.finished = True  # peers stopping before us are not failures
            return
        self.fail("interrupted")

    async def run(self) -> NodeResult:
        self.loop = asyncio.get_running_loop()
        self.control.begin(self.loop)
        self._fatal = self.loop.create_future()
        tg_clock: list[asyncio.Task[None]] = []
        self.judge.check_finished()
        log.info("node.starting pc=%d keyword=%s mode=%s lag=%d", self.pc, self.spec.keyword,
                 self.mode, self.me.lag)
        try:
            async with asyncio.TaskGroup() as tg:
                watcher = tg.create_task(self._watch_fatal(), name="fatal")
                await self._race(self.links.start())
                drm = tg.create_task(self.links.run_drm(), name="DRM")
                args = task_args(self.spec.args, TaskContext.of_node(
                    self.conn, self.pc, lag=self.me.lag, frames=self.frames,
                    drop_counts=self.counters.dropped,
                    profile_dir=self.options.profile_dir))
                args = check_args(self.task, args, pc=self.pc)
                self.inline = self._inline(args)
                self.dpm.set_inline(self.inline)
                if self.task.pre is not None:
                    self.state = await self._race(self.run_in_worker(self._call, "pre",
                                                                    self.task.pre, args))
                else:
                    self.state = args
                await self._race(self.run_in_worker(self._warm_up))
                # Everything allocated so far (modules, config, buffers) lives for the whole
                # run: move it out of the collector's sight so a full collection during the
                # run scans only new objects (a full scan of ~10^5 objects stalls ~5 ms).
                gc.collect()
                gc.freeze()
                control = self.control
                control.report_to_sync(ControlKind.READY,
                                       {"pc": self.pc, "t0": time.monotonic()})
                if self.me.is_sync:
                    await self._race(control.all_ready.wait())
                    epoch = time.monotonic() + max(self.START_MARGIN_S, 3 * self.period)
                    control.broadcast(ControlKind.EPOCH, {"epoch": epoch})
                    assert control.epoch is not None
                    control.epoch.set_result(epoch)
                    self.epoch = epoch
                    self.liveness.start(epoch)
                    self.cpu.start()
                    tg_clock.append(tg.create_task(self.fsm.clock_loop(), name="FSM-clock"))
                else:
                    self.epoch = await self._race(control.epoch)
                    self.liveness.start(self.epoch)
                    self.cpu.start()
                    self.judge.check_finished()  # rejoined after our last frame?
                progress = tg.create_task(self.report.progress_loop(), name="progress")
                dpm = tg.create_task(self.dpm.run(), name="DPM")
                if self.frames:
                    await self._race(self.judge.all_judged.wait())
                    await self._race(self.dpm.drain())
                    dpm.cancel()
                else:
                    await self._race(self._stop_requested.wait())
                    dpm.cancel()
                    for child in tg_clock:
                        child.cancel()
                if self.judge.due_frames:
                    self.cpu.stop()
                if self.task.post is not None:
                    self.post_result = await self._race(self.run_in_worker(
                        self._call, "post", self.task.post, self.state))
                control.report_to_sync(ControlKind.DONE, self.summary())
                await self._race(control.finish)
                self.finished_at = time.monotonic()
                if not self.judge.due_frames:  # the sync PC: its work ends with the cluster's
                    self.cpu.stop()
                self.stopping = True
                for child in (progress, watcher, drm):
                    child.cancel()
        except BaseExceptionGroup as group:
            exc = _first_cause(group)
            reason = _reason(exc)
            self.stopping = True
            self.liveness.stop()
            with contextlib.suppress(Exception):
                self.judge.judge_rest(self.epoch)
            with contextlib.suppress(Exception):
                self.control.report_to_sync(ControlKind.FAILED,
                                            {"pc": self.pc, "reason": reason})
                await asyncio.sleep(0.05)  # let the report leave before the links close
            raise NodeFailed(reason, node=self.pc) from exc
        finally:
            self.stopping = True
            self.liveness.stop()
            await self.links.close()
            self.executor.shutdown(wait=False, cancel_futures=True)
        cluster = ({int(pc): d for pc, d in self.control.done.items()} if self.me.is_sync
                   else {})
        if self.on_progress is not None:
            self.on_progress(self.report.snapshot())
        return NodeResult(self.pc, self.spec.keyword, True, None, self.summary(), cluster)

    async def _watch_fatal(self) -> None:
        assert self._fatal is not None
        await self._fatal

    async def _race(self, aw: Any) -> Any:
        """Await ``aw`` but raise at once if the node is failing meanwhile."""
        assert self._fatal is not None
        task = asyncio.ensure_future(aw)
        done, _ = await asyncio.wait({task, self._fatal}, return_when=asyncio.FIRST_COMPLETED)
        if task in done:
            return task.result()
        task.cancel()
        with contextlib.suppress(BaseException):
            await task
        self._fatal.result()  # raises NodeFailed
        raise AssertionError("unreachable")

    def _inline(self, args: dict[str, Any]) -> bool:
        """Whether ``user`` runs on the loop thread (:attr:`TaskDef.inline`)."""
        if self.task.user is None:
            return False
        inline = self.task.inline
        return bool(inline(args)) if callable(inline) else bool(inline)

    def call_user(self, inputs: Inputs, outputs: Outputs) -> None:
        """Run the task's ``user`` on one frame (worker or loop thread; DriverHost)."""
        user = self.task.user
        if user is not None:
            self._call("user", user, inputs, outputs, self.control.async_snapshot(), self.state,
                       frame=inputs.frame)

    def _warm_up(self) -> None:
        """Before the epoch: start the worker thread and fault in every send buffer's pages,
        so frame 0 does not pay for them."""
        for port in self.links.outputs.values():
            port.warm()

    def _call(self, phase: str, fn: Callable[..., Any], *args: Any, frame: int | None = None
              ) -> Any:
        try:
            return fn(*args)
        except Exception as exc:
            raise TaskError(f"{type(exc).__name__}: {exc}", node=self.pc, phase=phase,
                            frame=frame) from exc


def _first_cause(group: BaseExceptionGroup[Any]) -> BaseException:
    for exc in group.exceptions:
        if isinstance(exc, BaseExceptionGroup):
            return _first_cause(exc)
        if not isinstance(exc, asyncio.CancelledError):
            return exc
    return group.exceptions[0]


def _reason(exc: BaseException) -> str:
    if isinstance(exc, NodeFailed):
        return exc.reason
    if isinstance(exc, RpvError):
        return str(exc)
    return f"{type(exc).__name__}: {exc}"
