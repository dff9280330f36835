"""Per-stage CPU accounting and optional profiling of the motion-capture node tasks.

Every node task keeps a :class:`StageClock`: the CPU time (``time.thread_time``, the task's
worker thread only) spent in each named stage of its per-frame work, and the whole
process's CPU time (``time.process_time``: the runtime's event loop, the mosaic thread and
everything else in that process) from the first frame to the end. Its :meth:`summary` goes
into the node's ``post()`` result, so ``rpv-sim --summary-json`` shows where each node's
time went (ms per frame), which is how the live cluster is sized to a 2-core machine.

``rpv-node --profile-dir DIR`` (for ``rpv-sim``'s nodes: ``RPV_PROFILE_DIR=DIR rpv-sim
...``; the task reads it from its :class:`~rpv_async.node.TaskContext`) also runs the task's per-frame
calls under ``cProfile`` and writes ``DIR/pc<N>_task.prof`` at the end, beside the node's
event-loop profile ``DIR/pc<N>.prof`` (``python -m pstats DIR/pc7_task.prof``); the
profiler costs ~2x, so figures from a profiled run are not timings.

:func:`single_threaded` sets OpenCV's own thread pool to one thread: every node is its own
process on a machine with few cores, and a pool per process only adds contention (numpy's
BLAS threads are already limited by ``rpv-sim``'s environment).
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

__all__ = ["StageClock", "at_low_priority", "single_threaded"]

T = TypeVar("T")

#: Nice value of a node's set-up thread: ~10 % of a running node's CPU share when they
#: compete (19 would be ~1.5 %, which starves a restarted camera's set-up on a busy machine).
LOW_PRIORITY_NICE = 10


def single_threaded() -> None:
    """One OpenCV worker thread in this process (module docstring)."""
    import cv2

    cv2.setNumThreads(1)


def at_low_priority(fn: Callable[..., T], *args: Any) -> T:
    """``fn(*args)`` on a thread of its own at a low CPU priority (normal scheduling,
    nice :data:`LOW_PRIORITY_NICE`), returning its result or raising its exception.

    For a node's set-up: a node started while the cluster runs (a restarted camera) then
    uses only the CPU the running nodes leave, instead of taking a fair share from each of
    them for a few seconds. Only that thread is lowered (Linux priorities are per thread),
    so the node's own threads keep theirs; where the priority cannot be changed, ``fn``
    simply runs at the caller's.
    """
    box: dict[str, Any] = {}

    def run() -> None:
        with contextlib.suppress(OSError, AttributeError):
            tid = threading.get_native_id()
            if os.sched_getscheduler(tid) != os.SCHED_OTHER:  # e.g. rpv-sim --realtime
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
            os.setpriority(os.PRIO_PROCESS, tid, LOW_PRIORITY_NICE)
        try:
            box["result"] = fn(*args)
        except BaseException as exc:  # re-raised in the caller's thread
            box["error"] = exc

    worker = threading.Thread(target=run, name="low-priority-setup", daemon=True)
    worker.start()
    worker.join()
    if "error" in box:
        raise box["error"]
    return box["result"]  # type: ignore[no-any-return]


class StageClock:
    """CPU seconds per stage of a node's per-frame work (module docstring).

    Args:
        pc: the node's PC number (names the profile file).
        profile_dir: profile the stages into ``DIR/pc<N>_task.prof`` (``None``: off).
    """

    def __init__(self, pc: Any = None, profile_dir: str | os.PathLike[str] | None = None) -> None:
        self.pc = pc
        self.stages: dict[str, float] = {}
        self.frames = 0
        self._process_start: float | None = None
        self._profile: Any = None
        self._profile_dir = Path(profile_dir) if profile_dir else None
        if self._profile_dir is not None:
            import cProfile

            self._profile = cProfile.Profile()

    def frame(self) -> None:
        """Count one frame; the first call starts the process-CPU clock."""
        if self._process_start is None:
            self._process_start = time.process_time()
        self.frames += 1

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        """Time the body as stage ``name`` (worker-thread CPU; profiled when enabled)."""
        start = time.thread_time()
        if self._profile is not None:
            self._profile.enable()
        try:
            yield
        finally:
            if self._profile is not None:
                self._profile.disable()
            self.stages[name] = self.stages.get(name, 0.0) + time.thread_time() - start

    def summary(self, parts: dict[str, Any] | None = None) -> dict[str, Any]:
        """``{"frames", "stage_cpu_ms_per_frame": {stage: ms}, "process_cpu_ms_per_frame"}``
        (the latter includes the runtime and helper threads); writes the profile if on.

        ``parts``: ``{stage: mocap._cpu.StageTimes}``, the breakdown of a stage by the code
        it ran (the tracker's, the integrator's), added as ``"<stage>/<part>"`` entries."""
        n = max(self.frames, 1)
        process = (None if self._process_start is None
                   else round((time.process_time() - self._process_start) / n * 1e3, 2))
        if self._profile is not None and self._profile_dir is not None:
            self._profile_dir.mkdir(parents=True, exist_ok=True)
            self._profile.dump_stats(str(self._profile_dir / f"pc{self.pc}_task.prof"))
        stages = {k: round(v / n * 1e3, 2) for k, v in self.stages.items()}
        for stage, times in (parts or {}).items():
            stages.update({f"{stage}/{k}": round(v / n * 1e3, 2)
                           for k, v in times.seconds.items()})
        return {
            "frames": self.frames,
            "stage_cpu_ms_per_frame": stages,
            "process_cpu_ms_per_frame": process,
        }
