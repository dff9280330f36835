"""Built-in tasks to try a cluster out: ``rpv.sync``, ``rpv.source``, ``rpv.relay``,
``rpv.sink`` and ``rpv.burn``.

The test pattern (:func:`fill_pattern`): the first 8 bytes of a frame hold its frame number
(little-endian int64), byte ``i >= 8`` is ``(i + frame) mod 256``. A sink can therefore tell
which frame it got, whether its bytes survived, and which kind of fallback an INCOMPLETE frame
carries (``partial``: the first half is this frame's, ``previous``: an earlier frame's,
``value``: all bytes equal).

Task arguments (``args:`` in the connection file):

* ``rpv.source``: ``pattern: counter`` (default) or ``noise`` (uint8 noise seeded by
  ``(seed, frame)``, :func:`rpv_async.tasks.examples.noise`; ``seed: [a, b, ..]`` fills
  ``out[i]`` with camera ``seed[i]``'s noise).
* ``rpv.sink``: ``feedback: NAME`` sends ``{"frame": f}`` on async output NAME every frame.
* ``rpv.burn``: ``ms`` per frame, ``frames: [..]`` (default all) or ``first``/``last``,
  ``mode: sleep | spin``, ``cooperative: true`` (stop when ``outputs.cancelled``). It relays
  its input (or, without inputs, makes the source pattern), writing the first half of each
  output before burning and the second half after.
* A source with an async input records, per frame, how many frames old the latest async value
  is (``async_age_frames`` in its summary).
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rpv_async.node._context import TaskContext, task_context
from rpv_async.node._task import AsyncInputs, Inputs, Outputs, TaskDef, register
from rpv_async.node._verdict import percentiles
from rpv_async.tasks.examples import noise
from rpv_async.wire import FLAG_INCOMPLETE

__all__ = ["check_pattern", "classify", "fill_pattern"]

_BASES: dict[int, NDArray[np.uint8]] = {}


def _base(n: int) -> NDArray[np.uint8]:
    base = _BASES.get(n)
    if base is None:
        base = (np.arange(n, dtype=np.int64) % 256).astype(np.uint8)
        _BASES[n] = base
    return base


def _bytes(arr: NDArray[Any]) -> NDArray[np.uint8]:
    return arr.reshape(-1).view(np.uint8)


def fill_pattern(arr: NDArray[Any], frame: int, *, part: slice | None = None) -> None:
    """Write frame ``frame``'s test pattern into ``arr`` (C-contiguous), or only ``part`` of
    its bytes."""
    b = _bytes(arr)
    n = b.size
    if part is None:
        part = slice(0, n)
    lo, hi, _ = part.indices(n)
    head = np.frombuffer(np.int64(frame).tobytes(), np.uint8)[: min(8, n)]
    if lo < 8:
        b[lo : min(8, hi)] = head[lo : min(8, hi)]
    start = max(lo, 8)
    if hi > start:
        np.add(_base(n)[start:hi], np.uint8(frame & 255), out=b[start:hi])


def frame_of(arr: NDArray[Any]) -> int | None:
    """The frame number in a pattern's header (None for frames under 8 bytes)."""
    b = _bytes(arr)
    if b.size < 8:
        return None
    return int(np.frombuffer(b[:8].tobytes(), np.int64)[0])


def check_pattern(arr: NDArray[Any], frame: int, *, part: slice | None = None) -> bool:
    """True when ``arr`` (or ``part`` of its bytes) holds frame ``frame``'s pattern."""
    b = _bytes(arr)
    n = b.size
    lo, hi = (0, n) if part is None else part.indices(n)[:2]
    if lo < 8:
        end = min(8, hi)
        head = np.int64(frame).tobytes()  # native order, as fill_pattern writes it
        if end > lo and b[lo:end].tobytes() != head[lo:end]:
            return False
    start = max(lo, 8)
    if hi <= start:
        return True
    # body - base must be frame mod 256 everywhere: one subtraction into a cached scratch
    # buffer, then the comparison 8 bytes at a time (a uint64 view against the byte
    # repeated), no per-call allocation of a reference frame (150 KB: 19 -> 13 us).
    scratch = _scratch(n)[start:hi]
    np.subtract(b[start:hi], _base(n)[start:hi], out=scratch)
    value = frame & 255
    words = scratch.size // 8 if start % 8 == 0 else 0  # the scratch buffer is 8-aligned
    if words and np.count_nonzero(scratch[: 8 * words].view(np.uint64)
                                  != np.uint64(value * 0x0101010101010101)):
        return False
    tail = scratch[8 * words:]
    return not tail.size or bool(np.all(tail == np.uint8(value)))


_SCRATCH = threading.local()  # per thread: several nodes may share a process (tests)


def _scratch(n: int) -> NDArray[np.uint8]:
    bufs: dict[int, NDArray[np.uint8]] = _SCRATCH.__dict__.setdefault("bufs", {})
    buf = bufs.get(n)
    if buf is None:
        buf = np.empty(n, np.uint8)
        bufs[n] = buf
    return buf


def classify(arr: NDArray[Any], frame: int) -> str:
    """What an INCOMPLETE frame carries: ``complete``, ``partial``, ``previous``, ``value``
    or ``other``."""
    b = _bytes(arr)
    if check_pattern(arr, frame):
        return "complete"
    if b.size and bool(np.all(b == b[0])):
        return "value"
    if check_pattern(arr, frame, part=slice(0, b.size // 2)):
        return "partial"
    earlier = frame_of(arr)
    if earlier is not None and 0 <= earlier < frame and check_pattern(arr, earlier):
        return "previous"
    return "other"


def _frame_sizes(context: TaskContext) -> list[tuple[int, int]]:
    """``(bytes of one frame, frames held)`` per sync output and per input source."""
    sizes = [(o.nbytes, 1) for o in context.sync_outputs.values()]
    conn = context.connection
    if conn is not None:
        for ispec in conn.node(context.pc).inputs.values():
            sizes += [(conn.output(ref).nbytes, ispec.frames) for ref in ispec.sources]
    return sizes


def _warm(args: dict[str, Any]) -> None:
    """Build the pattern caches for this node's frame sizes now (``pre`` runs in the user
    thread, before the epoch), so frame 0 does not pay for them."""
    context = task_context(args)
    if context is None:
        return
    for n in {n for n, _ in _frame_sizes(context)}:
        scratch = np.zeros(n, np.uint8)
        fill_pattern(scratch, 0)
        check_pattern(scratch, 0)


#: Frame bytes (inputs + outputs) up to which a built-in task runs inline on the loop: a
#: few vectorised passes over 512 KiB take ~60 us here (fill 9 us, check 19 us, copy 3 us
#: for 150 KB), less than the two thread hand-offs of the worker path.
INLINE_MAX_BYTES = 512 * 1024


def _frame_bytes(args: dict[str, Any]) -> int | None:
    context = task_context(args)
    if context is None:
        return None
    return sum(n * k for n, k in _frame_sizes(context))


def _cheap(args: dict[str, Any]) -> bool:
    """``TaskDef.inline`` of source/relay/sink: bounded numpy passes over small frames (the
    noise pattern, ~115 us per 150 KB, goes to the worker)."""
    size = _frame_bytes(args)
    return size is not None and size <= INLINE_MAX_BYTES and args.get("pattern") != "noise"


# -- rpv.sync ---------------------------------------------------------------------------
register(TaskDef("rpv.sync", None, doc="The sync PC: emits the FSS, processes nothing."))


# -- rpv.source -------------------------------------------------------------------------
@dataclass
class _SourceState:
    args: dict[str, Any]
    async_age: list[int] = field(default_factory=list)


def _source_pre(args: dict[str, Any]) -> _SourceState:
    pattern = args.get("pattern", "counter")
    if pattern not in ("counter", "noise"):
        raise ValueError(f"rpv.source: unknown pattern {pattern!r} (counter or noise)")
    seed = args.get("seed", 0)
    if not isinstance(seed, int | list):
        raise ValueError(f"rpv.source: seed must be an integer or a list, got {seed!r}")
    _warm(args)
    return _SourceState(args)


def _fill_noise(arr: NDArray[Any], frame: int, seed: int | list[int]) -> None:
    """Camera ``seed``'s noise of ``frame``; with a list of seeds, ``arr[i]`` is camera
    ``seed[i]``'s (one array holding what several cameras would send)."""
    if isinstance(seed, list):
        if arr.shape[0] != len(seed):
            raise ValueError(f"rpv.source: {len(seed)} seeds need an output of first "
                             f"dimension {len(seed)}, got {list(arr.shape)}")
        for i, s in enumerate(seed):
            _bytes(arr[i])[...] = noise(s, frame, (arr[i].nbytes,))
    else:
        _bytes(arr)[...] = noise(seed, frame, (arr.nbytes,))


def _note_async(state: Any, frame: int, async_inputs: AsyncInputs) -> None:
    for value in async_inputs.values():
        latest = value[0] if isinstance(value, tuple) and value else value
        if latest is not None and isinstance(latest.value, dict) and "frame" in latest.value:
            state.async_age.append(frame - int(latest.value["frame"]))


def _source_user(inputs: Inputs, outputs: Outputs, async_inputs: AsyncInputs,
                 state: _SourceState) -> None:
    noisy = state.args.get("pattern") == "noise"
    for arr in outputs.values():
        if noisy:
            _fill_noise(arr, outputs.frame, state.args.get("seed", 0))
        else:
            fill_pattern(arr, outputs.frame)
    _note_async(state, outputs.frame, async_inputs)


def _source_post(state: _SourceState) -> dict[str, Any]:
    if not state.async_age:
        return {}
    ages = state.async_age
    return {"async_age_frames": {"min": min(ages), "max": max(ages),
                                 "median": sorted(ages)[len(ages) // 2], "n": len(ages)}}


register(TaskDef("rpv.source", _source_user, _source_pre, _source_post,
                 doc="Fills each output with the test pattern of the frame number.",
                 inline=_cheap))


# -- rpv.relay --------------------------------------------------------------------------
def _relay_user(inputs: Inputs, outputs: Outputs, async_inputs: AsyncInputs, state: Any) -> None:
    src = next(iter(inputs.values()), None)
    if isinstance(src, tuple):  # a window or a gather: relay the newest / first
        src = src[0] if src else None
    for arr in outputs.values():
        if src is not None and src.shape == arr.shape:
            arr[...] = src
        else:
            fill_pattern(arr, outputs.frame)


def _relay_pre(args: dict[str, Any]) -> dict[str, Any]:
    _warm(args)
    return args


register(TaskDef("rpv.relay", _relay_user, _relay_pre,
                 doc="Copies its input to every output.", inline=_cheap))


# -- rpv.sink ---------------------------------------------------------------------------
@dataclass
class _SinkState:
    args: dict[str, Any]
    frames: list[int] = field(default_factory=list)
    out_of_order: int = 0
    duplicates: int = 0
    pattern_errors: int = 0
    incomplete: Counter[str] = field(default_factory=Counter)
    latencies: list[float] = field(default_factory=list)
    windows_ok: int = 0
    windows_bad: int = 0
    window_sizes: Counter[int] = field(default_factory=Counter)
    incomplete_frames: dict[int, str] = field(default_factory=dict)


def _sink_pre(args: dict[str, Any]) -> _SinkState:
    _warm(args)
    return _SinkState(args)


def _sink_user(inputs: Inputs, outputs: Outputs, async_inputs: AsyncInputs,
               state: _SinkState) -> None:
    now = time.monotonic()
    f = inputs.frame
    if state.frames:
        if f == state.frames[-1]:
            state.duplicates += 1
        elif f < state.frames[-1]:
            state.out_of_order += 1
    state.frames.append(f)
    for name, value in inputs.items():
        window = getattr(value, "frames", None)
        if window is not None:
            ok = all(frame_of(a) == n for a, n in zip(value, window, strict=True)) and (
                list(window) == sorted(window, reverse=True)) and window and window[0] == f
            state.windows_ok += bool(ok)
            state.windows_bad += not ok
            state.window_sizes[len(window)] += 1
            value = value[0] if value else None
        arrays = value if isinstance(value, tuple) else (value,)
        meta = inputs.meta.get(name)
        for arr in arrays:
            if arr is None:
                continue
            if meta is not None and meta.flags & FLAG_INCOMPLETE:
                kind = classify(arr, f)
                state.incomplete[kind] += 1
                state.incomplete_frames[f] = kind
            elif not check_pattern(arr, f):
                state.pattern_errors += 1
        if meta is not None and meta.capture_ts:
            state.latencies.append(now - meta.capture_ts)
    feedback = state.args.get("feedback")
    if feedback:
        outputs.send_async(feedback, {"frame": f})


def _sink_post(state: _SinkState) -> dict[str, Any]:
    frames = state.frames
    out: dict[str, Any] = {
        "received": len(frames), "first": frames[0] if frames else None,
        "last": frames[-1] if frames else None, "out_of_order": state.out_of_order,
        "duplicates": state.duplicates, "pattern_errors": state.pattern_errors,
        "incomplete": dict(state.incomplete), "latency_ms": percentiles(state.latencies),
    }
    if state.windows_ok or state.windows_bad:
        out["windows"] = {"ok": state.windows_ok, "bad": state.windows_bad,
                          "sizes": {str(k): v for k, v in sorted(state.window_sizes.items())}}
    if state.incomplete_frames:
        out["incomplete_frames"] = {str(k): v for k, v in state.incomplete_frames.items()}
    if len(frames) <= 5000:
        out["frames"] = frames
    return out


register(TaskDef("rpv.sink", _sink_user, _sink_pre, _sink_post,
                 doc="Verifies the test pattern, order and duplicates; measures latency.",
                 inline=_cheap))


# -- rpv.burn ---------------------------------------------------------------------------
@dataclass
class _BurnState:
    ms: float
    frames: set[int] | None
    first: int | None
    last: int | None
    spin: bool
    cooperative: bool
    aborted: int = 0


def _burn_pre(args: dict[str, Any]) -> _BurnState:
    mode = args.get("mode", "sleep")
    if mode not in ("sleep", "spin"):
        raise ValueError(f"rpv.burn: mode must be 'sleep' or 'spin', got {mode!r}")
    frames = args.get("frames")
    _warm(args)
    return _BurnState(float(args.get("ms", 0.0)), None if frames is None else set(frames),
                      args.get("first"), args.get("last"), mode == "spin",
                      bool(args.get("cooperative", True)))


def _burns(state: _BurnState, f: int) -> bool:
    if state.frames is not None and f not in state.frames:
        return False
    if state.first is not None and f < state.first:
        return False
    return not (state.last is not None and f > state.last)


def _burn_user(inputs: Inputs, outputs: Outputs, async_inputs: AsyncInputs,
               state: _BurnState) -> None:
    f = outputs.frame
    src = next(iter(inputs.values()), None)
    if isinstance(src, tuple):
        src = src[0] if src else None
    halves = []
    for arr in outputs.values():
        b = _bytes(arr)
        half = slice(0, b.size // 2), slice(b.size // 2, b.size)
        halves.append((arr, b, half))
    for arr, b, (first, _) in halves:
        if src is not None and src.shape == arr.shape:
            b[first] = _bytes(src)[first]
        else:
            fill_pattern(arr, f, part=first)
    if _burns(state, f) and state.ms > 0:
        end = time.monotonic() + state.ms / 1000.0
        while True:
            now = time.monotonic()
            if now >= end:
                break
            if state.cooperative and outputs.cancelled:
                state.aborted += 1
                return
            if state.spin:
                continue
            # One timed wait, woken early by a cancel: no 1 ms polling, whose wake-ups
            # compete with the node's event loop for the GIL and the CPU.
            if state.cooperative:
                outputs.wait_cancelled(end - now)
            else:
                time.sleep(end - now)
    for arr, b, (_, second) in halves:
        if src is not None and src.shape == arr.shape:
            b[second] = _bytes(src)[second]
        else:
            fill_pattern(arr, f, part=second)


def _burn_post(state: _BurnState) -> dict[str, Any]:
    return {"aborted": state.aborted}


register(TaskDef("rpv.burn", _burn_user, _burn_pre, _burn_post,
                 doc="Spends args.ms per frame (sleep or spin) on chosen frames; relays."))
