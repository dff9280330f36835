"""Built-in tasks for the parallel forms: ``rpv.split``, ``rpv.merge``, ``rpv.apply``,
``rpv.join`` and ``rpv.record`` (see ``docs/parallel-forms.md``).

With them a user writes only a frame function (:mod:`rpv_async.tasks.examples` has some);
the layout — one node, k tile workers, round-robin workers, several functions side by side —
is the connection file's business.

* ``rpv.split`` — ``args: {grid: [R, C], margin: m}``; one input (H, W, ...); outputs
  ``t0 .. t{R*C-1}`` (row-major), each a tile of
  :attr:`~rpv_async.config.TileLayout.tile_shape` with ``m`` pixels of its neighbours (edge
  pixels repeated outside the frame). The schema checks the outputs (``bad_split``).
* ``rpv.merge`` — one gathering input of the R*C tiles (processed or not); writes each
  tile's core into its place in ``out`` (H, W, ...). The layout comes from the split it
  traces back to (``bad_merge`` otherwise); a tile missing under ``data_missing`` with
  ``min_sources`` leaves zeros there (``post`` counts them).
* ``rpv.apply`` — ``args: {fn: NAME, params: {...}, margin: m}`` or ``{fns: [A, B, ...]}``;
  ``out = fn(in, **params)`` (with ``fns``: ``out[i] = fns[i](in)``). ``margin`` pads the
  frame by ``m`` edge pixels before and crops after, exactly what a tile worker's output
  core is: the single-node version of a spatial split with that margin.
* ``rpv.join`` — stacks every sync input (declared order; a gather's sources in ``from``
  order; missing ones as zeros) into ``out`` of shape ``(n, *shape)``: the join of function
  parallelism, or a gather of cameras into one array. ``post`` reports ``missing``: per
  frame, the sources ``user`` went without (``inputs.missing``).
* ``rpv.record`` — a sink that keeps, per frame, a digest of its inputs' bytes and which
  sources were missing; ``post`` reports ``frames``, ``digests``, ``missing``,
  ``incomplete``. Two layouts did the same work iff their records agree.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rpv_async.config import Connection, TileLayout, merge_layout, split_layout, tile_name
from rpv_async.node._context import task_context
from rpv_async.node._task import AsyncInputs, Inputs, Outputs, TaskDef, register
from rpv_async.tasks.examples import FrameFunction, resolve_function

__all__: list[str] = []


def _conn_pc(args: dict[str, Any], task: str) -> tuple[Connection, int]:
    context = task_context(args)
    if context is None or context.connection is None:
        raise ValueError(f"{task}: needs to run inside a node (its layout comes from the "
                         "connection file)")
    return context.connection, context.pc


def _one(value: Any) -> Any:
    """The array of a single-source input (the first present item of a gather/window)."""
    if isinstance(value, tuple):
        return next((a for a in value if a is not None), None)
    return value


def _pad(x: NDArray[Any], m: int) -> NDArray[Any]:
    if m == 0:
        return x
    return np.pad(x, [(m, m), (m, m)] + [(0, 0)] * (x.ndim - 2), mode="edge")


# -- rpv.split --------------------------------------------------------------------------
def _split_pre(args: dict[str, Any]) -> TileLayout:
    conn, pc = _conn_pc(args, "rpv.split")
    return split_layout(conn, pc)


def _split_user(inputs: Inputs, outputs: Outputs, async_inputs: AsyncInputs,
                layout: TileLayout) -> None:
    src = _one(next(iter(inputs.values())))
    padded = _pad(src, layout.margin)
    for i in range(layout.count):
        outputs[tile_name(i)][...] = padded[layout.region(i)]


register(TaskDef("rpv.split", _split_user, _split_pre,
                 doc="Cuts each frame into a grid of tiles with margins (outputs t0..)."))


# -- rpv.merge --------------------------------------------------------------------------
@dataclass
class _MergeState:
    layout: TileLayout
    indices: tuple[int, ...]
    missing_tiles: int = 0


def _merge_pre(args: dict[str, Any]) -> _MergeState:
    conn, pc = _conn_pc(args, "rpv.merge")
    layout, indices = merge_layout(conn, pc)
    return _MergeState(layout, indices)


def _merge_user(inputs: Inputs, outputs: Outputs, async_inputs: AsyncInputs,
                state: _MergeState) -> None:
    value = next(iter(inputs.values()))
    tiles = value if isinstance(value, tuple) else (value,)
    inner = state.layout.core_in_tile()
    for out in outputs.values():
        for index, tile in zip(state.indices, tiles, strict=True):
            where = state.layout.core_of(index)
            if tile is None:
                out[where] = 0
                state.missing_tiles += 1
            else:
                out[where] = tile[inner]


def _merge_post(state: _MergeState) -> dict[str, Any]:
    return {"missing_tiles": state.missing_tiles}


register(TaskDef("rpv.merge", _merge_user, _merge_pre, _merge_post,
                 doc="Puts the tiles' cores of rpv.split back into one frame."))


# -- rpv.apply --------------------------------------------------------------------------
@dataclass
class _ApplyState:
    fns: list[tuple[str, FrameFunction]]
    params: dict[str, Any]
    margin: int
    stacked: bool


def _apply_pre(args: dict[str, Any]) -> _ApplyState:
    names = args.get("fns")
    stacked = names is not None
    if names is None:
        if "fn" not in args:
            raise ValueError("rpv.apply: set args.fn (a frame function) or args.fns (a list)")
        names = [args["fn"]]
    if not isinstance(names, list) or not names:
        raise ValueError(f"rpv.apply: args.fns must be a non-empty list, got {names!r}")
    margin = args.get("margin", 0)
    if not isinstance(margin, int) or margin < 0:
        raise ValueError(f"rpv.apply: args.margin must be an integer >= 0, got {margin!r}")
    params = args.get("params") or {}
    if not isinstance(params, dict):
        raise ValueError(f"rpv.apply: args.params must be a mapping, got {params!r}")
    return _ApplyState([(str(n), resolve_function(str(n))) for n in names], params, margin,
                       stacked)


def _apply_user(inputs: Inputs, outputs: Outputs, async_inputs: AsyncInputs,
                state: _ApplyState) -> None:
    x = _one(next(iter(inputs.values())))
    m = state.margin
    padded = _pad(x, m)
    for oname, out in outputs.items():
        targets = [out[i] for i in range(len(state.fns))] if state.stacked else [out]
        if state.stacked and out.shape[0] != len(state.fns):
            raise ValueError(f"rpv.apply: output {oname} stacks {len(state.fns)} functions; "
                             f"its first dimension is {out.shape[0]}")
        for (name, fn), target in zip(state.fns, targets, strict=True):
            y = np.asarray(fn(padded, **state.params))
            if m:
                y = y[m:y.shape[0] - m, m:y.shape[1] - m]
            if y.shape != target.shape:
                raise ValueError(f"rpv.apply: {name} returned shape {list(y.shape)}; output "
                                 f"{oname} needs {list(target.shape)}")
            target[...] = y


register(TaskDef("rpv.apply", _apply_user, _apply_pre,
                 doc="out = fn(in) for a frame function named in args (fn or fns)."))


# -- rpv.join ---------------------------------------------------------------------------
def _join_user(inputs: Inputs, outputs: Outputs, async_inputs: AsyncInputs,
               state: Any) -> None:
    if inputs.missing:  # which cameras user went without, reported by post
        state["missing"][str(inputs.frame)] = {k: list(v) for k, v in inputs.missing.items()}
    parts: list[Any] = []
    for value in inputs.values():
        parts.extend(value if isinstance(value, tuple) else (value,))
    for oname, out in outputs.items():
        if out.shape[0] != len(parts):
            raise ValueError(f"rpv.join: {len(parts)} inputs but output {oname} has first "
                             f"dimension {out.shape[0]}")
        for i, part in enumerate(parts):
            if part is None:
                out[i] = 0
            else:
                out[i] = part.reshape(out.shape[1:])


def _join_pre(args: dict[str, Any]) -> dict[str, Any]:
    return {"missing": {}}


def _join_post(state: dict[str, Any]) -> dict[str, Any]:
    return {"missing": state["missing"]}


register(TaskDef("rpv.join", _join_user, _join_pre, _join_post,
                 doc="Stacks its inputs (a gather's sources too) into out[i]."))


# -- rpv.record -------------------------------------------------------------------------
@dataclass
class _RecordState:
    frames: list[int] = field(default_factory=list)
    digests: dict[str, str] = field(default_factory=dict)
    missing: dict[str, dict[str, list[str]]] = field(default_factory=dict)
    incomplete: list[int] = field(default_factory=list)


def _record_user(inputs: Inputs, outputs: Outputs, async_inputs: AsyncInputs,
                 state: _RecordState) -> None:
    h = hashlib.blake2b(digest_size=8)
    for name, value in inputs.items():
        h.update(name.encode())
        for arr in value if isinstance(value, tuple) else (value,):
            h.update(b"-" if arr is None else np.ascontiguousarray(arr).tobytes())
    f = inputs.frame
    state.frames.append(f)
    state.digests[str(f)] = h.hexdigest()
    if inputs.missing:
        state.missing[str(f)] = {k: list(v) for k, v in inputs.missing.items()}
    if inputs.incomplete:
        state.incomplete.append(f)


def _record_post(state: _RecordState) -> dict[str, Any]:
    return {"received": len(state.frames), "frames": state.frames, "digests": state.digests,
            "missing": state.missing, "incomplete": state.incomplete}


register(TaskDef("rpv.record", _record_user, lambda args: _RecordState(), _record_post,
                 doc="Sink: a digest of its inputs per frame, and which sources were missing."))
