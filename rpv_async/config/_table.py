"""The paper's connection table: one line per PC (paper 2.1.3, class ``RPV_Connection``).

::

    # PCno keyword     i_PC i_size i_num o_PC o_size ai_PC ai_size ai_num [key=value ...]
    0      rpv.sync    -    -      -     -    -      -     -       -
    1      rpv.source  -    -      -     2    153600 -     -       -
    2      rpv.sink    1    153600 1     -    -      -     -       -

Columns are whitespace-separated; lists are comma-separated (``3,4``); ``-`` means none;
sizes are bytes (one size, or one per listed PC); ``#`` starts a comment; a line whose first
word is ``PCno`` is a header. Optional ``key=value`` words after the ten columns set node
fields the table has no column for (``host=10.0.0.2 overlap=true error_mode=...``;
``buffers=N`` sets every buffer count of the node; a dotted key sets a nested field:
``args.pattern=counter``). Values are read as YAML scalars.

Mapping to the YAML model (one rule each way, so a table round-trips through ``convert``):

* Sync edge P→C exists when C lists P in ``i_PC``; P must list C in ``o_PC`` and the two
  sizes must agree, else ``table_mismatch`` naming both lines.
* C's sync input is ``in`` gathering every ``i_PC`` when their sizes agree, else one input
  ``in_<P>`` per producer. P's sync output is ``out`` when all its sync destinations take one
  size, else ``out_<C>`` per destination. Arrays are ``uint8`` of shape ``[size]``.
* Async edge P→C exists when C lists P in ``ai_PC`` (P may list C in ``o_PC``; then the sizes
  must agree). Names: async input ``ain`` (or ``ain_<P>``), async output ``aout``
  (or ``aout_<C>``).
* Cluster values come from options; ``sync`` defaults to the one ``rpv.sync`` line.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import yaml

from rpv_async._exceptions import ConfigError
from rpv_async.config._checks import SYNC_KEYWORD
from rpv_async.config._positions import Positions, format_path

__all__ = ["COLUMNS", "parse_table"]

#: The table's columns, in order (the paper's names).
COLUMNS = ("PCno", "keyword", "i_PC", "i_size", "i_num", "o_PC", "o_size", "ai_PC",
           "ai_size", "ai_num")
_WORD = re.compile(r"\S+")
_OPTION = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)*)=(.*)$")


@dataclass
class _Cell:
    text: str
    line: int
    column: int


@dataclass
class _Row:
    line: int
    cells: dict[str, _Cell]
    options: list[tuple[str, _Cell]]
    pc: int
    i_pc: list[int]
    i_size: list[int]
    i_num: int
    o_pc: list[int]
    o_size: list[int]
    ai_pc: list[int]
    ai_size: list[int]
    ai_num: int


def _error(reason: str, cell: _Cell, file: str, column_name: str, kind: str,
           **details: Any) -> ConfigError:
    return ConfigError(reason, file=file, line=cell.line, column=cell.column,
                       path=column_name, kind=kind, **details)


def _ints(cell: _Cell, file: str, name: str) -> list[int]:
    if cell.text == "-":
        return []
    try:
        values = [int(part) for part in cell.text.split(",")]
    except ValueError:
        raise _error(f"expected a number or comma-separated numbers, got {cell.text!r}",
                     cell, file, name, "wrong_type") from None
    if any(v < 0 for v in values):
        raise _error(f"numbers must be >= 0, got {cell.text!r}", cell, file, name, "bad_value")
    return values


def _sizes(cell: _Cell, pcs: list[int], file: str, name: str) -> list[int]:
    sizes = _ints(cell, file, name)
    if not pcs:
        return []
    if len(sizes) == 1:
        sizes = sizes * len(pcs)
    if len(sizes) != len(pcs):
        raise _error(f"{len(pcs)} PCs but {len(sizes)} sizes; give one size, or one per PC",
                     cell, file, name, "table_syntax")
    if any(s < 1 for s in sizes):
        raise _error("sizes are bytes and must be >= 1", cell, file, name, "bad_value")
    return sizes


def _count(cell: _Cell, file: str, name: str) -> int:
    values = _ints(cell, file, name)
    if len(values) > 1:
        raise _error(f"{name} is one number, got {cell.text!r}", cell, file, name, "wrong_type")
    return values[0] if values else 1


def _rows(text: str, file: str) -> list[_Row]:
    rows: list[_Row] = []
    seen: dict[int, int] = {}
    for lineno, raw in enumerate(text.splitlines(), start=1):
        body = re.sub(r"(^|\s)#.*$", "", raw)
        words = [_Cell(m.group(), lineno, m.start() + 1) for m in _WORD.finditer(body)]
        if not words or words[0].text.lower() == "pcno":
            continue
        if len(words) < len(COLUMNS):
            raise ConfigError(
                f"expected {len(COLUMNS)} columns ({' '.join(COLUMNS)}), got {len(words)}",
                file=file, line=lineno, column=words[0].column, kind="table_syntax",
            )
        cells = dict(zip(COLUMNS, words, strict=False))
        options = []
        for word in words[len(COLUMNS):]:
            match = _OPTION.match(word.text)
            if not match:
                raise _error(f"after the {len(COLUMNS)} columns only key=value options may "
                             f"follow, got {word.text!r}", word, file, "options", "table_syntax")
            options.append((match.group(1), _Cell(match.group(2), lineno, word.column)))
        pcs = _ints(cells["PCno"], file, "PCno")
        if len(pcs) != 1:
            raise _error("PCno is one number", cells["PCno"], file, "PCno", "wrong_type")
        pc = pcs[0]
        if pc in seen:
            raise _error(f"PC {pc} is on line {seen[pc]} and again on line {lineno}",
                         cells["PCno"], file, "PCno", "duplicate_pc", pc=pc,
                         lines=[seen[pc], lineno])
        seen[pc] = lineno
        i_pc = _ints(cells["i_PC"], file, "i_PC")
        o_pc = _ints(cells["o_PC"], file, "o_PC")
        ai_pc = _ints(cells["ai_PC"], file, "ai_PC")
        rows.append(_Row(
            line=lineno, cells=cells, options=options, pc=pc,
            i_pc=i_pc, i_size=_sizes(cells["i_size"], i_pc, file, "i_size"),
            i_num=_count(cells["i_num"], file, "i_num"),
            o_pc=o_pc, o_size=_sizes(cells["o_size"], o_pc, file, "o_size"),
            ai_pc=ai_pc, ai_size=_sizes(cells["ai_size"], ai_pc, file, "ai_size"),
            ai_num=_count(cells["ai_num"], file, "ai_num"),
        ))
    return rows


def _mismatch(reason: str, at: _Row, column: str, other: _Row, file: str) -> ConfigError:
    return _error(f"line {at.line} (PC {at.pc}) and line {other.line} (PC {other.pc}): "
                  f"{reason}", at.cells[column], file, column, "table_mismatch",
                  lines=[at.line, other.line], pcs=[at.pc, other.pc])


def _check_edges(rows: dict[int, _Row], file: str) -> None:
    for row in rows.values():
        for p, size in zip(row.i_pc, row.i_size, strict=True):
            prod = rows.get(p)
            if prod is None:
                continue  # an unknown PC is reported by the model check, with its position
            if row.pc not in prod.o_pc:
                raise _mismatch(f"PC {row.pc} lists PC {p} in i_PC, but PC {p}'s o_PC does "
                                f"not list PC {row.pc}", row, "i_PC", prod, file)
            osize = prod.o_size[prod.o_pc.index(row.pc)]
            if osize != size:
                raise _mismatch(f"edge {p}->{row.pc} is {osize} bytes in o_size but {size} "
                                "in i_size", row, "i_size", prod, file)
        for p, size in zip(row.ai_pc, row.ai_size, strict=True):
            prod = rows.get(p)
            if prod is not None and row.pc in prod.o_pc:
                osize = prod.o_size[prod.o_pc.index(row.pc)]
                if osize != size:
                    raise _mismatch(f"async edge {p}->{row.pc} is {osize} bytes in o_size but "
                                    f"{size} in ai_size", row, "ai_size", prod, file)
        for d in row.o_pc:
            dest = rows.get(d)
            if dest is None:
                raise _error(f"PC {d} has no line in this table", row.cells["o_PC"], file,
                             "o_PC", "unknown_pc", pc=d)
            if row.pc not in dest.i_pc and row.pc not in dest.ai_pc:
                raise _mismatch(f"PC {row.pc} sends to PC {d} (o_PC), but PC {d} lists PC "
                                f"{row.pc} in neither i_PC nor ai_PC", row, "o_PC", dest, file)


def _one_or_each(sizes: dict[int, int], single: str, prefix: str) -> dict[int, str]:
    """Name per peer: one shared name when all sizes agree, else ``prefix_<peer>``."""
    if len(set(sizes.values())) <= 1:
        return dict.fromkeys(sizes, single)
    return {peer: f"{prefix}_{peer}" for peer in sizes}


def parse_table(text: str, file: str, *, sync: int | None = None
                ) -> tuple[dict[str, Any], Positions]:
    """Parse a connection table into raw connection data plus source positions.

    The data has the YAML shape and is validated by the same models. ``sync`` names the
    sync PC (default: the single ``rpv.sync`` line). Raises :class:`ConfigError`
    (``table_syntax``, ``wrong_type``, ``duplicate_pc``, ``table_mismatch``, ...).
    """
    rows = {row.pc: row for row in _rows(text, file)}
    if not rows:
        raise ConfigError("the table has no node lines", file=file, kind="table_syntax")
    _check_edges(rows, file)

    # Output names of each producer, per consumer: sync and async separately.
    sync_out: dict[int, dict[int, str]] = {}
    async_out: dict[int, dict[int, str]] = {}
    async_size: dict[int, dict[int, int]] = {}
    for row in rows.values():
        sync_sizes = {d: s for d, s in zip(row.o_pc, row.o_size, strict=True)
                      if row.pc in rows[d].i_pc}
        sync_out[row.pc] = _one_or_each(sync_sizes, "out", "out")
        async_size[row.pc] = {c.pc: c.ai_size[c.ai_pc.index(row.pc)]
                              for c in rows.values() if row.pc in c.ai_pc}
        async_out[row.pc] = _one_or_each(async_size[row.pc], "aout", "aout")

    pos = Positions()
    nodes: dict[int, dict[str, Any]] = {}
    for pc, row in rows.items():
        base = ("nodes", pc)
        cells = row.cells
        pos.keys[base] = pos.values[base] = (row.line, cells["PCno"].column)
        pos.values[(*base, "keyword")] = (row.line, cells["keyword"].column)
        node: dict[str, Any] = {"keyword": cells["keyword"].text}
        known = [p for p in row.i_pc if p in rows]
        in_names = _one_or_each(dict(zip(row.i_pc, row.i_size, strict=True)), "in", "in")
        inputs: dict[str, dict[str, Any]] = {}
        for p in row.i_pc:
            ref = f"{p}.{sync_out[p].get(pc, 'out')}" if p in known else f"{p}.out"
            spec = inputs.setdefault(in_names[p], {"from": [], "frames": row.i_num})
            if row.i_num >= 3:
                # The table has no buffer column: a window of i_num frames needs i_num
                # buffers to hold it plus one to receive into.
                spec["buffers"] = row.i_num + 1
            spec["from"].append(ref)
        for name in inputs:
            pos.values[(*base, "inputs", name, "from")] = (row.line, cells["i_PC"].column)
            pos.values[(*base, "inputs", name, "frames")] = (row.line, cells["i_num"].column)
        if inputs:
            node["inputs"] = inputs
            pos.values[(*base, "inputs")] = (row.line, cells["i_PC"].column)
        outputs: dict[str, dict[str, Any]] = {}
        for d, size in zip(row.o_pc, row.o_size, strict=True):
            if d in sync_out[pc]:
                outputs[sync_out[pc][d]] = {"shape": [size], "dtype": "uint8"}
        for c, name in async_out[pc].items():
            outputs[name] = {"shape": [async_size[pc][c]], "dtype": "uint8", "async": True}
        for name in outputs:
            pos.values[(*base, "outputs", name)] = (row.line, cells["o_PC"].column)
            pos.values[(*base, "outputs", name, "shape")] = (row.line, cells["o_size"].column)
        if outputs:
            node["outputs"] = outputs
            pos.values[(*base, "outputs")] = (row.line, cells["o_PC"].column)
        ain_names = _one_or_each(dict(zip(row.ai_pc, row.ai_size, strict=True)), "ain", "ain")
        ainputs: dict[str, dict[str, Any]] = {}
        for p in row.ai_pc:
            ref = f"{p}.{async_out[p][pc]}" if p in rows else f"{p}.aout"
            ainputs.setdefault(ain_names[p], {"from": [], "num": row.ai_num})["from"].append(ref)
        for name in ainputs:
            pos.values[(*base, "async_inputs", name, "from")] = (row.line, cells["ai_PC"].column)
            pos.values[(*base, "async_inputs", name, "num")] = (row.line, cells["ai_num"].column)
        if ainputs:
            node["async_inputs"] = ainputs
        _apply_options(node, row, pos, file)
        nodes[pc] = node

    if sync is None:
        clocks = [pc for pc, node in nodes.items() if node["keyword"] == SYNC_KEYWORD]
        if len(clocks) != 1:
            raise ConfigError(
                "the table cannot say which PC emits the frame sync signal: pass --sync N "
                f"(or give exactly one line the keyword {SYNC_KEYWORD}; found {len(clocks)})",
                file=file, path="cluster.sync", kind="missing_field",
            )
        sync = clocks[0]
    return {"cluster": {"sync": sync}, "nodes": nodes}, pos


def _apply_options(node: dict[str, Any], row: _Row, pos: Positions, file: str) -> None:
    base = ("nodes", row.pc)
    for key, cell in row.options:
        try:
            value = yaml.safe_load(cell.text) if cell.text else None
        except yaml.YAMLError:
            value = cell.text
        pos.keys[(*base, key)] = pos.values[(*base, key)] = (cell.line, cell.column)
        if key == "buffers":
            for group in ("inputs", "outputs"):
                for spec in node.get(group, {}).values():
                    spec["buffers"] = value
            continue
        if key in ("keyword", "pc", "inputs", "outputs", "async_inputs"):
            raise _error(f"{key} comes from the table's columns, not from an option", cell,
                         file, format_path((*base, key)), "table_syntax")
        head, *rest = key.split(".")
        if rest:
            # `args.pattern=counter`: a dotted key sets a nested field (no spaces in a cell).
            target = node.setdefault(head, {})
            if not isinstance(target, dict):
                raise _error(f"{head} is not a mapping; cannot set {key}", cell, file,
                             format_path((*base, head)), "table_syntax")
            for part in rest[:-1]:
                target = target.setdefault(part, {})
            target[rest[-1]] = value
        else:
            node[key] = value
