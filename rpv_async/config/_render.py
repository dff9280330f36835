"""Text views of a connection and its plan: YAML, the plan table, DOT, Mermaid, JSON schema.

Pure functions returning strings; the ``rpv-conn`` command prints them.

The JSON schema (:func:`connection_schema`) is generated from the models;
``configs/connection.schema.json`` is :func:`schema_text` (a test keeps it fresh; regenerate
with ``rpv-conn schema -o configs/connection.schema.json``). Editors use it to validate and
complete connection files (``# yaml-language-server: $schema=connection.schema.json``). The
models accept more shapes than pydantic's generated schema shows (``from: 1.out`` as a
string, a single producer without a list, ``pc`` taken from the node's key), so the schema
is adjusted to the file's real syntax.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import yaml

from rpv_async.config._models import Connection
from rpv_async.config._plan import EdgePlan, NodePlan, Plan

__all__ = ["SCHEMA_ID", "connection_schema", "plan_table", "schema_text", "to_dot",
           "to_mermaid", "to_yaml"]


def to_yaml(conn: Connection, *, header: str | None = None) -> str:
    """The connection as a YAML connection file that loads back to an equal connection.

    Defaults are left out (except the cluster's ``frame_rate``, ``sync`` and ``frames``,
    which a reader wants to see); a single producer is written ``from: 1.out``.
    ``header`` becomes a leading ``#`` comment.
    """
    cluster = conn.cluster.model_dump(mode="json", exclude_defaults=True)
    cluster = {"frame_rate": conn.cluster.frame_rate, "sync": conn.cluster.sync,
               "frames": conn.cluster.frames, **cluster}
    nodes: dict[int, Any] = {}
    for pc in sorted(conn.nodes):
        node = conn.nodes[pc].model_dump(mode="json", by_alias=True, exclude_defaults=True)
        node.pop("pc", None)
        for group in ("inputs", "async_inputs"):
            for spec in node.get(group, {}).values():
                if len(spec["from"]) == 1:
                    spec["from"] = spec["from"][0]
        # Buffers equal to the cluster default are implied by it.
        for group in ("inputs", "outputs"):
            for spec in node.get(group, {}).values():
                if spec.get("buffers") == conn.cluster.buffers:
                    spec.pop("buffers")
        nodes[pc] = node
    body = yaml.safe_dump({"cluster": cluster, "nodes": nodes}, sort_keys=False,
                          default_flow_style=None, width=100)
    if header:
        body = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines()) + body
    return body


def _table(rows: Sequence[Sequence[str]]) -> list[str]:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return ["  ".join(cell.ljust(w) for cell, w in zip(r, widths, strict=True)).rstrip()
            for r in rows]


def _pcs(pcs: Sequence[int]) -> str:
    return ",".join(map(str, pcs)) if pcs else "-"


def _frames_of(edge: EdgePlan) -> str:
    if edge.residue is None:
        return "every frame"
    return f"t%{edge.modulus}=={edge.residue}"


def _inputs(node: NodePlan) -> str:
    # name:form, plus the window when the task sees several frames (the paper's i_num).
    parts = [f"{i.name}:{i.form}" + (f"[{i.frames}]" if i.frames > 1 else "")
             for i in node.inputs.values()]
    return ",".join(parts) if parts else "-"


def plan_table(plan: Plan) -> str:
    """A human-readable table of the plan: nodes, edges, paths (what ``rpv-conn check``
    prints)."""
    conn = plan.connection
    c = conn.cluster
    frames = "until stopped" if c.frames == 0 else str(c.frames)
    lines = [
        f"cluster {c.name!r}: {c.frame_rate:g} Hz ({1000.0 / c.frame_rate:.1f} ms/frame), "
        f"sync PC {c.sync}, frames {frames}, error mode {c.error_mode.value}",
        "",
    ]
    rows = [["PC", "keyword", "host", "error_mode", "overlap", "lag", "deadline", "fss_from",
             "fss_to", "preds", "succs", "async_in", "inputs"]]
    for pc in plan.order:
        n = plan.nodes[pc]
        rows.append([str(pc), n.keyword, n.host or "-", n.error_mode.value,
                     "yes" if n.overlap else "-", str(n.lag), str(n.deadline),
                     _pcs(n.fss_from), _pcs(n.fss_to), _pcs(n.predecessors),
                     _pcs(n.successors), _pcs(n.async_predecessors), _inputs(n)])
    lines += _table(rows)
    if plan.edges:
        lines += ["", "edges:"]
        erows = [["edge", "kind", "transport", "bytes", "frames"]]
        for e in plan.edges:
            erows.append([e.name, "async" if e.is_async else "sync", e.transport,
                          str(e.nbytes), "latest values" if e.is_async else _frames_of(e)])
        lines += ["  " + line for line in _table(erows)]
    if plan.paths:
        lines += ["", "paths (latency = capture to the sink's result):"]
        prows = [["path", "frames", "ms"]]
        for p in plan.paths:
            prows.append([" -> ".join(map(str, p.pcs)), str(p.frames), f"{p.ms:.1f}"])
        lines += ["  " + line for line in _table(prows)]
    if plan.forms:
        lines += ["", "parallel forms:"] + [f"  {f.kind:<14} {f.text}" for f in plan.forms]
    if plan.warnings:
        lines += ["", "warnings:"] + [f"  {w}" for w in plan.warnings]
    return "\n".join(lines) + "\n"


def _label(plan: Plan, pc: int) -> str:
    n = plan.nodes[pc]
    extra = f"\\nlag {n.lag}" + (" overlap" if n.overlap else "")
    host = f"\\n@{n.host}" if n.host else ""
    return f"{pc}: {n.keyword}{host}{extra}"


def to_dot(plan: Plan) -> str:
    """Graphviz DOT: solid sync edges, dashed async edges, dotted FSS from the sync PC."""
    out = [f'digraph "{plan.connection.cluster.name}" {{', "  rankdir=LR;",
           '  node [shape=box, fontname="Helvetica"];']
    for pc in plan.order:
        shape = ", shape=ellipse" if plan.nodes[pc].is_sync else ""
        out.append(f'  n{pc} [label="{_label(plan, pc)}"{shape}];')
    sync = plan.connection.cluster.sync
    for pc in plan.nodes[sync].fss_to:
        out.append(f'  n{sync} -> n{pc} [style=dotted, label="FSS"];')
    for e in plan.edges:
        attrs = [f'label="{e.producer.output}->{e.input}'
                 + (f" t%{e.modulus}={e.residue}" if e.residue is not None else "") + '"']
        if e.is_async:
            attrs.append("style=dashed")
        if e.transport == "tcp":
            attrs.append("color=blue")
        out.append(f"  n{e.producer.pc} -> n{e.consumer} [{', '.join(attrs)}];")
    out.append("}")
    return "\n".join(out) + "\n"


def to_mermaid(plan: Plan) -> str:
    """Mermaid flowchart: ``-->`` sync, ``-.->`` async, ``==>`` FSS from the sync PC."""
    out = ["flowchart LR"]
    for pc in plan.order:
        label = _label(plan, pc).replace("\\n", "<br/>")
        out.append(f'  n{pc}["{label}"]')
    sync = plan.connection.cluster.sync
    for pc in plan.nodes[sync].fss_to:
        out.append(f"  n{sync} ==>|FSS| n{pc}")
    for e in plan.edges:
        arrow = "-.->" if e.is_async else "-->"
        rr = f" t%{e.modulus}={e.residue}" if e.residue is not None else ""
        out.append(f"  n{e.producer.pc} {arrow}|\"{e.producer.output} to {e.input}{rr}\"| "
                   f"n{e.consumer}")
    return "\n".join(out) + "\n"

SCHEMA_ID = "https://rpv-async.invalid/connection.schema.json"
_REF_PATTERN = r"^\s*\d+\s*\.\s*[A-Za-z_][A-Za-z0-9_]*\s*$"


def connection_schema() -> dict[str, Any]:
    """The JSON schema (draft 2020-12) of a YAML connection file."""
    schema = Connection.model_json_schema(by_alias=True, mode="validation")
    defs = schema["$defs"]
    ref_obj = defs["OutputRef"]
    defs["OutputRef"] = {
        "title": "OutputRef",
        "description": "a producer as 'PC.output', e.g. '1.out'",
        "anyOf": [{"type": "string", "pattern": _REF_PATTERN}, ref_obj],
    }
    one_or_many = {
        "anyOf": [
            {"$ref": "#/$defs/OutputRef"},
            {"type": "array", "items": {"$ref": "#/$defs/OutputRef"}, "minItems": 1},
        ],
    }
    for name in ("InputSpec", "AsyncInputSpec"):
        prop = defs[name]["properties"]["from"]
        prop.pop("items", None)
        prop.pop("type", None)
        prop.pop("minItems", None)
        prop.update(one_or_many)
    node = defs["NodeSpec"]
    node["required"] = [r for r in node.get("required", []) if r != "pc"]
    schema["properties"]["nodes"]["propertyNames"] = {"pattern": r"^[0-9]+$"}
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "$id": SCHEMA_ID,
            **schema}


def schema_text() -> str:
    """:func:`connection_schema` as stable, indented JSON text ending in a newline."""
    return json.dumps(connection_schema(), indent=2, sort_keys=True) + "\n"
