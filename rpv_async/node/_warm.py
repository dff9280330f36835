"""CPU warmers: keep this host's CPUs out of deep idle around each FSS (``rpv-node``).

Why: a node sleeping in epoll between frames is woken by each FSS; when the kernel places it
on an idle CPU, that CPU has to come out of idle first. On this 2-vCPU VM a halted vCPU took
~150 us to wake (64-byte ping-pong after 33 ms of idle: p50 154 us; after 1 ms: 39 us), most
of each FSS hop at 30 fps. Spinning in the nodes themselves does not help: five spinning
nodes on two cores delay each other and the sync PC (measured: 3-deep arrival p50 0.8 ->
2.3 ms).

A warmer is a tiny process per CPU under ``SCHED_IDLE``: it busy-waits only in a window
around each FSS due time (``LEAD_S`` before to ``SPAN_S`` after; none at or above 200 fps,
where traffic keeps the CPUs awake), and sleeps otherwise. A CPU running only ``SCHED_IDLE``
tasks counts as idle for wake-up placement, and any normal task waking there preempts the
warmer at once, so the warmer never takes CPU time from real work — it only keeps the vCPU
running (no halt exit) when an FSS arrives. It dies with its node (``PR_SET_PDEATHSIG``, and
it checks its parent) and after the last tick.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys

__all__ = ["LEAD_S", "SPAN_S", "start_warmers", "stop_warmers"]

LEAD_S = 0.0003
SPAN_S = 0.002

_CHILD = r"""
import ctypes, os, signal, sys, time
epoch, rate, count, cpu, parent, lead, span = sys.argv[1:8]
epoch, rate, count, lead, span = float(epoch), float(rate), int(count), float(lead), float(span)
parent = int(parent)
try:
    ctypes.CDLL(None).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
except Exception:
    pass
if os.getppid() != parent:
    sys.exit(0)
try:
    os.sched_setaffinity(0, {int(cpu)})
except OSError:
    pass
os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
mono = time.monotonic
t = max(0, int((mono() - epoch) * rate) + 1)
checked = mono()
while count <= 0 or t < count:
    due = epoch + t / rate
    wait = due - lead - mono()
    if wait > 0:
        time.sleep(wait)
    end = due + span
    while mono() < end:
        pass
    now = mono()
    if now - checked > 0.2:
        if os.getppid() != parent:
            break
        checked = now
    t = max(t + 1, int((now - epoch) * rate) + 1)
"""


def start_warmers(epoch: float, rate: float, count: int) -> list[subprocess.Popen[bytes]]:
    """Start one warmer per CPU this process may run on, for ticks ``epoch + t / rate``
    (t < ``count``; 0: until the node ends). None at 200 fps or more, or where
    ``SCHED_IDLE`` is missing (not Linux)."""
    if rate >= 200 or not hasattr(os, "SCHED_IDLE") or not hasattr(os, "sched_getaffinity"):
        return []
    procs = []
    for cpu in sorted(os.sched_getaffinity(0)):
        args = [sys.executable, "-S", "-c", _CHILD, repr(epoch), repr(rate), str(count),
                str(cpu), str(os.getpid()), repr(LEAD_S), repr(SPAN_S)]
        with contextlib.suppress(OSError):
            procs.append(subprocess.Popen(args, stdin=subprocess.DEVNULL,
                                          stdout=subprocess.DEVNULL, close_fds=True))
    return procs


def stop_warmers(procs: list[subprocess.Popen[bytes]]) -> None:
    """Kill and reap the warmers (idempotent)."""
    for proc in procs:
        with contextlib.suppress(OSError):
            proc.kill()
    for proc in procs:
        with contextlib.suppress(Exception):
            proc.wait(timeout=2.0)
    procs.clear()
