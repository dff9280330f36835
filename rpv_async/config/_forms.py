"""The paper's parallel forms (section 2.1.2, Fig. 2) as the connection file expresses them.

No form needs user code to change: the layout is in the file.

* **pipeline** — one stage per node; each stage costs its deadline (plus one frame with
  ``overlap``) of latency (see :mod:`rpv_async.config._plan`).
* **gather** (multi-camera, Fig. 2c) — an input with several sources that all send frame t,
  matched by frame number; under ``data_missing`` ``min_sources`` lets it proceed without
  late cameras (``inputs.missing`` tells ``user`` which).
* **spatial** — ``rpv.split`` cuts each frame into a grid of tiles (with a margin), k workers
  each process one tile, ``rpv.merge`` puts the tiles' cores back together.
* **temporal** — a ``distribute: round_robin`` output sends frame t to worker ``t mod k``;
  each worker has k frame times; a *merge* input restores frame order.
* **function** — a broadcast output read by several different tasks whose results are joined
  per frame by a node downstream of all of them.

:class:`TileLayout` is the geometry of ``rpv.split``/``rpv.merge`` (shared by the schema
checks here and the tasks, so both agree). :func:`check_forms` rejects layouts that cannot
work (``bad_split``, ``bad_merge``, ``round_robin_same_node``); :func:`describe_forms` lists
the forms a plan contains for ``rpv-conn check``. Pure; imports nothing of the runtime.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from rpv_async._exceptions import ConfigError
from rpv_async.config._positions import Loc, format_path

if TYPE_CHECKING:
    from rpv_async.config._models import Connection, NodeSpec, OutputRef
    from rpv_async.config._plan import NodePlan

__all__ = ["MERGE_KEYWORD", "SPLIT_KEYWORD", "FormPlan", "TileLayout", "check_forms",
           "describe_forms", "merge_layout", "split_layout", "tile_name"]

SPLIT_KEYWORD = "rpv.split"
MERGE_KEYWORD = "rpv.merge"


def tile_name(index: int) -> str:
    """The output name of tile ``index`` of ``rpv.split`` (``t0``, ``t1``, ...; row-major)."""
    return f"t{index}"


@dataclass(frozen=True)
class TileLayout:
    """A frame of ``shape`` (rows, cols, ...) cut into ``grid`` = (R, C) equal tiles.

    Tile ``i`` (row-major: grid row ``i // C``, column ``i % C``) owns the *core*
    ``[r*h:(r+1)*h, c*w:(c+1)*w]`` with ``h = rows / R``, ``w = cols / C``, and is sent with
    ``margin`` extra pixels on each side, so it has :attr:`tile_shape` ``(h + 2m, w + 2m,
    ...)``. Outside the frame the margin repeats the edge pixels (numpy ``pad`` mode
    ``edge``), so every tile has the same shape and a per-pixel operation whose reach is at
    most ``margin`` gives, on the cores, exactly what it gives on the whole frame padded
    the same way.
    """

    shape: tuple[int, ...]
    grid: tuple[int, int]
    margin: int = 0

    @property
    def count(self) -> int:
        """Number of tiles (R * C)."""
        return self.grid[0] * self.grid[1]

    @property
    def core(self) -> tuple[int, int]:
        """(h, w): rows and columns a tile owns."""
        return self.shape[0] // self.grid[0], self.shape[1] // self.grid[1]

    @property
    def tile_shape(self) -> tuple[int, ...]:
        """Shape of each tile as sent, margins included."""
        h, w = self.core
        return (h + 2 * self.margin, w + 2 * self.margin, *self.shape[2:])

    def problem(self) -> str | None:
        """Why this layout is impossible (``None`` when it is fine)."""
        if len(self.shape) < 2:
            return f"a frame of shape {list(self.shape)} has no rows and columns to tile"
        rows, cols = self.grid
        if rows < 1 or cols < 1:
            return f"grid {list(self.grid)} needs at least one row and one column"
        if self.margin < 0:
            return f"margin {self.margin} must be >= 0"
        if self.shape[0] % rows or self.shape[1] % cols:
            return (f"a {self.shape[0]}x{self.shape[1]} frame does not split into a "
                    f"{rows}x{cols} grid of equal tiles; use a grid that divides it")
        return None

    def region(self, index: int) -> tuple[slice, slice]:
        """Tile ``index``'s slice of the frame padded by ``margin`` on each side."""
        h, w = self.core
        r, c = divmod(index, self.grid[1])
        return (slice(r * h, r * h + h + 2 * self.margin),
                slice(c * w, c * w + w + 2 * self.margin))

    def core_of(self, index: int) -> tuple[slice, slice]:
        """Where tile ``index``'s core lies in the (unpadded) frame."""
        h, w = self.core
        r, c = divmod(index, self.grid[1])
        return slice(r * h, (r + 1) * h), slice(c * w, (c + 1) * w)

    def core_in_tile(self) -> tuple[slice, slice]:
        """The core's slice inside a tile (the margin cut off)."""
        h, w = self.core
        m = self.margin
        return slice(m, m + h), slice(m, m + w)


@dataclass(frozen=True)
class FormPlan:
    """One parallel form found in a connection: its kind, the PCs taking part, and one line
    saying who gets which frames, with deadlines and lags (``rpv-conn check`` prints it)."""

    kind: str
    pcs: tuple[int, ...]
    text: str


def _fail(reason: str, loc: Loc, kind: str, **details: Any) -> ConfigError:
    return ConfigError(reason, path=format_path(loc), kind=kind, loc=loc, **details)


def _grid(node: NodeSpec, pc: int) -> tuple[tuple[int, int], int]:
    grid = node.args.get("grid", [2, 1])
    margin = node.args.get("margin", 0)
    if (not isinstance(grid, list | tuple) or len(grid) != 2
            or not all(isinstance(g, int) and not isinstance(g, bool) for g in grid)):
        raise _fail(f"grid must be [rows, cols] of integers, got {grid!r}",
                    ("nodes", pc, "args", "grid"), "bad_split", pc=pc)
    if not isinstance(margin, int) or isinstance(margin, bool):
        raise _fail(f"margin must be an integer number of pixels, got {margin!r}",
                    ("nodes", pc, "args", "margin"), "bad_split", pc=pc)
    return (int(grid[0]), int(grid[1])), int(margin)


def split_layout(conn: Connection, pc: int) -> TileLayout:
    """The layout of ``rpv.split`` node ``pc``: its input's shape, ``args.grid`` (default
    ``[2, 1]``: two horizontal stripes) and ``args.margin`` (default 0)."""
    node = conn.nodes[pc]
    sources = [ref for spec in node.inputs.values() for ref in spec.sources]
    if len(sources) != 1:
        raise _fail(f"{SPLIT_KEYWORD} needs exactly one sync input with one source (the frame "
                    f"to split); node {pc} has {len(sources)}", ("nodes", pc, "inputs"),
                    "bad_split", pc=pc)
    grid, margin = _grid(node, pc)
    return TileLayout(conn.output(sources[0]).shape, grid, margin)


def _trace_tile(conn: Connection, ref: OutputRef) -> tuple[int, int] | None:
    """``(split pc, tile index)`` when output ``ref`` is a tile of a split, directly or through
    one worker with a single input; else ``None``."""
    node = conn.nodes[ref.pc]
    if node.keyword != SPLIT_KEYWORD:
        sources = [r for spec in node.inputs.values() for r in spec.sources]
        if len(sources) != 1:
            return None
        ref = sources[0]
        node = conn.nodes[ref.pc]
        if node.keyword != SPLIT_KEYWORD:
            return None
    name = ref.output
    if not (name.startswith("t") and name[1:].isdigit()):
        return None
    return ref.pc, int(name[1:])


def merge_layout(conn: Connection, pc: int) -> tuple[TileLayout, tuple[int, ...]]:
    """The layout of ``rpv.merge`` node ``pc`` and, per source of its input (``from``
    order), the tile index it carries.

    When every source traces back (directly or through one worker) to the tiles of one
    ``rpv.split``, that split's layout is used; otherwise ``args.grid``/``args.margin`` and the
    node's ``out`` shape define it and sources are tiles 0, 1, ... in ``from`` order.
    """
    node = conn.nodes[pc]
    if len(node.inputs) != 1:
        raise _fail(f"{MERGE_KEYWORD} needs exactly one sync input gathering the tiles; node "
                    f"{pc} has {len(node.inputs)}", ("nodes", pc, "inputs"), "bad_merge", pc=pc)
    (iname, ispec), = node.inputs.items()
    traced = [_trace_tile(conn, ref) for ref in ispec.sources]
    splits = {t[0] for t in traced if t is not None}
    if None not in traced and len(splits) == 1:
        layout = split_layout(conn, next(iter(splits)))
        indices = tuple(t[1] for t in traced if t is not None)
    else:
        outs = [o for o in node.outputs.values() if not o.is_async]
        if len(outs) != 1:
            raise _fail(f"{MERGE_KEYWORD} needs exactly one sync output (the merged frame)",
                        ("nodes", pc, "outputs"), "bad_merge", pc=pc)
        grid, margin = _grid(node, pc)
        layout = TileLayout(outs[0].shape, grid, margin)
        indices = tuple(range(len(ispec.sources)))
    return layout, indices


def check_forms(conn: Connection) -> None:
    """Raise :class:`ConfigError` for a parallel layout that cannot work (see module doc)."""
    for pc in sorted(conn.nodes):
        node = conn.nodes[pc]
        if node.keyword == SPLIT_KEYWORD:
            _check_split(conn, pc, node)
        elif node.keyword == MERGE_KEYWORD:
            _check_merge(conn, pc, node)
    _check_round_robin_nodes(conn)


def _check_split(conn: Connection, pc: int, node: NodeSpec) -> None:
    layout = split_layout(conn, pc)
    why = layout.problem()
    if why:
        raise _fail(why, ("nodes", pc, "args", "grid"), "bad_split", pc=pc)
    (src,) = [ref for spec in node.inputs.values() for ref in spec.sources]
    dtype = conn.output(src).dtype
    want = [tile_name(i) for i in range(layout.count)]
    have = [n for n, o in node.outputs.items() if not o.is_async]
    if sorted(have) != sorted(want):
        raise _fail(f"a {layout.grid[0]}x{layout.grid[1]} split has outputs "
                    f"{', '.join(want)} (one per tile, row-major); node {pc} has "
                    f"{', '.join(have) or 'none'}", ("nodes", pc, "outputs"), "bad_split",
                    pc=pc, expected=want)
    for name in want:
        out = node.outputs[name]
        if out.shape != layout.tile_shape or out.dtype != dtype:
            raise _fail(f"tile {name} of a {layout.grid[0]}x{layout.grid[1]} grid with margin "
                        f"{layout.margin} over {src} ({list(layout.shape)} {dtype}) is "
                        f"{list(layout.tile_shape)} {dtype}; got {list(out.shape)} {out.dtype}",
                        ("nodes", pc, "outputs", name, "shape"), "bad_split", pc=pc,
                        expected=list(layout.tile_shape))
        if out.distribute != "broadcast":
            raise _fail("a tile goes to one worker: use distribute: broadcast",
                        ("nodes", pc, "outputs", name, "distribute"), "bad_split", pc=pc)


def _check_merge(conn: Connection, pc: int, node: NodeSpec) -> None:
    layout, indices = merge_layout(conn, pc)
    why = layout.problem()
    if why:
        raise _fail(why, ("nodes", pc, "args", "grid"), "bad_merge", pc=pc)
    (iname, ispec), = node.inputs.items()
    loc: Loc = ("nodes", pc, "inputs", iname, "from")
    if sorted(indices) != list(range(layout.count)):
        raise _fail(f"the merge needs each of the {layout.count} tiles once; its sources carry "
                    f"tiles {list(indices)}", loc, "bad_merge", pc=pc, tiles=list(indices))
    for ref in ispec.sources:
        got = conn.output(ref)
        if got.shape != layout.tile_shape:
            raise _fail(f"{ref} is {list(got.shape)} but the tiles of this layout are "
                        f"{list(layout.tile_shape)} (grid {list(layout.grid)}, margin "
                        f"{layout.margin}): a per-tile task must keep the tile's shape", loc,
                        "bad_merge", pc=pc, ref=str(ref))
    outs = {n: o for n, o in node.outputs.items() if not o.is_async}
    dtype = conn.output(ispec.sources[0]).dtype
    for name, out in outs.items():
        if out.shape != layout.shape or out.dtype != dtype:
            raise _fail(f"the merged frame is {list(layout.shape)} {dtype} (the split's input); "
                        f"got {list(out.shape)} {out.dtype}", ("nodes", pc, "outputs", name,
                                                                "shape"), "bad_merge", pc=pc)


def _check_round_robin_nodes(conn: Connection) -> None:
    readers: dict[OutputRef, list[tuple[int, str]]] = {}
    for pc in sorted(conn.nodes):
        for name, spec in conn.nodes[pc].inputs.items():
            for ref in spec.sources:
                readers.setdefault(ref, []).append((pc, name))
    for ref, got in readers.items():
        out = conn.output(ref)
        pcs = [pc for pc, _ in got]
        if out.distribute == "round_robin" and len(set(pcs)) != len(pcs):
            twice = sorted({pc for pc in pcs if pcs.count(pc) > 1})
            raise _fail(f"round_robin sends frame t to one consumer; node {twice[0]} reads "
                        f"{ref} on several inputs, so none of them would get every frame. "
                        "Give each worker its own node", ("nodes", ref.pc, "outputs",
                                                          ref.output, "distribute"),
                        "round_robin_same_node", pcs=twice)


def describe_forms(conn: Connection, nodes: Mapping[int, NodePlan]) -> tuple[FormPlan, ...]:
    """The parallel forms in a connection, for ``rpv-conn check`` (see :class:`FormPlan`)."""
    forms: list[FormPlan] = []
    rate = conn.cluster.frame_rate
    ms = 1000.0 / rate
    for pc in sorted(nodes):
        n = nodes[pc]
        for name, ip in n.inputs.items():
            if ip.form == "gather" and n.keyword != MERGE_KEYWORD:
                spec = conn.nodes[pc]
                need = (f"min_sources {spec.min_sources}" if spec.min_sources is not None
                        else "every source")
                forms.append(FormPlan("gather", (*sorted({s.pc for s in ip.sources}), pc),
                                      f"gather {pc}.{name} <- {', '.join(map(str, ip.sources))}:"
                                      f" frame t from each, matched by number; needs {need} "
                                      f"({n.error_mode.value}); lag {n.lag}"))
            elif ip.form == "merge":
                forms.append(FormPlan("temporal-merge", (*sorted({s.pc for s in ip.sources}), pc),
                                      f"merge {pc}.{name} <- {', '.join(map(str, ip.sources))}:"
                                      f" frame t from exactly one worker, restored in order "
                                      f"({n.error_mode.value} for a missing one); lag {n.lag}"))
        for oname, op in n.outputs.items():
            if op.distribute == "round_robin" and op.consumers:
                k = len(op.consumers)
                who = ", ".join(f"t%{k}=={c.residue} -> {c.pc}" for c in op.consumers)
                lags = ", ".join(f"{c.pc}: lag {nodes[c.pc].lag}" for c in op.consumers)
                forms.append(FormPlan("temporal", (pc, *(c.pc for c in op.consumers)),
                                      f"round robin {pc}.{oname}: {who}; each worker's deadline "
                                      f"{k} frames ({k * ms:.1f} ms); {lags}"))
            elif not op.is_async and len({c.pc for c in op.consumers}) >= 2 and (
                    n.keyword != SPLIT_KEYWORD):
                branches = sorted({c.pc for c in op.consumers})
                join = _join_of(branches, nodes)
                if join is not None:
                    forms.append(FormPlan("function", (pc, *branches, join),
                                          f"function {pc}.{oname}: every frame to "
                                          f"{', '.join(map(str, branches))}; joined per frame at "
                                          f"{join} (lag {nodes[join].lag})"))
        if n.keyword == SPLIT_KEYWORD:
            layout = split_layout(conn, pc)
            workers = sorted({c.pc for op in n.outputs.values() for c in op.consumers})
            who = ", ".join(f"{name} -> {','.join(str(c.pc) for c in op.consumers) or '-'}"
                            for name, op in n.outputs.items())
            forms.append(FormPlan("spatial", (pc, *workers),
                                  f"split {pc}: {layout.grid[0]}x{layout.grid[1]} tiles of "
                                  f"{list(layout.tile_shape)} (margin {layout.margin}) over "
                                  f"{list(layout.shape)}, every frame: {who}; workers' lag "
                                  f"{max((nodes[w].lag for w in workers), default=0)}"))
        if n.keyword == MERGE_KEYWORD:
            layout, _ = merge_layout(conn, pc)
            forms.append(FormPlan("spatial-merge", (*n.predecessors, pc),
                                  f"merge {pc}: tile cores of {_pcs(n.predecessors)} back into "
                                  f"{list(layout.shape)}, matched by frame number "
                                  f"({n.error_mode.value}); lag {n.lag}"))
    return tuple(forms)


def _pcs(pcs: tuple[int, ...]) -> str:
    return ", ".join(map(str, pcs))


def _join_of(branches: list[int], nodes: Mapping[int, NodePlan]) -> int | None:
    """The first node (smallest lag, then PC) downstream of every branch, if any."""
    reach: list[set[int]] = []
    for b in branches:
        seen: set[int] = set()
        todo = [b]
        while todo:
            pc = todo.pop()
            for s in nodes[pc].successors:
                if s not in seen:
                    seen.add(s)
                    todo.append(s)
        reach.append(seen)
    common = set.intersection(*reach) if reach else set()
    if not common:
        return None
    return min(common, key=lambda pc: (nodes[pc].lag, pc))
