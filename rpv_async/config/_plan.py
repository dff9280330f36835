"""The plan: what a validated connection means for each node, derived once.

:func:`build_plan` turns a :class:`Connection` into a :class:`Plan` — per node its sync
predecessors and successors, who forwards it the FSS (frame sync signal), its lag behind the
sources, its deadline, the consumers of each output, per edge the transport, and each
source→sink path's expected latency. The node runtime and the launcher read the plan; they
never re-derive the graph. Pure data, no I/O, and no import of the node runtime.

Transport: the plan is the one place that decides how two nodes talk (:meth:`Plan.transport`,
frame edges and control links alike); the node only carries it out. ``"local"`` (Unix socket
and shared memory) when both nodes have the same ``host`` (both unset included) and the
nodes have a directory for their sockets (``build_plan(conn, local_sockets=...)``; without
one every link is TCP, on 127.0.0.1 within a host); ``"tcp"`` otherwise.

Timing model (units: frame times, ``1 / cluster.frame_rate`` seconds):

* A *source* node has no sync inputs; the sync PC drives it and it processes frame t on
  FSS t, so its lag is 0. The sync PC itself has lag 0.
* A node's *deadline* ``d`` is how many frame times one ``user`` call may take: ``k`` for a
  worker fed round robin by a producer with ``k`` consumers (it gets every k-th frame), else 1.
* Frame t leaves a producer ``d`` frame times after it started, one more with
  ``overlap: true`` (its DSM sends t while the DPM works on t+1). So a node's lag is
  ``max over sync inputs of (lag(producer) + d(producer) + overlap(producer))``: at FSS t it
  processes frame ``t - lag``.
* Which frames flow where: a round-robin output of k consumers sends frame t only to the
  consumer with residue ``t mod k``; a node fed that way processes only those frames, and so
  do its outputs. An input whose sources carry disjoint residues of one modulus is a
  *merge* (frame t comes from exactly one source); an input with several sources that all
  carry frame t is a *gather*.
* A path's latency (capture to the sink's result) is ``lag(sink) + d(sink)`` frame times —
  every path into a node shares the node's lag, because inputs are matched by frame number.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal

from rpv_async.config._checks import sync_edges
from rpv_async.config._forms import FormPlan, describe_forms
from rpv_async.config._models import Connection, ErrorMode, NodeSpec, OutputRef

__all__ = ["ConsumerPlan", "EdgePlan", "InputPlan", "NodePlan", "OutputPlan", "PathPlan",
           "Plan", "TransportKind", "build_plan"]

TransportKind = Literal["local", "tcp"]


def _in_share(frame: int, residue: int | None, modulus: int) -> bool:
    """Whether ``frame`` falls in a round-robin share: all frames when ``residue`` is None."""
    return residue is None or frame % modulus == residue


@dataclass(frozen=True)
class ConsumerPlan:
    """One consumer of an output: node ``pc``'s input ``input``.

    For a round-robin output of ``modulus`` k consumers, this one gets the frames with
    ``t % modulus == residue``; for broadcast, ``residue`` is ``None`` and ``modulus`` 1.
    """

    pc: int
    input: str
    residue: int | None = None
    modulus: int = 1

    def gets(self, frame: int) -> bool:
        """Whether frame number ``frame`` is delivered to this consumer."""
        return _in_share(frame, self.residue, self.modulus)


@dataclass(frozen=True)
class OutputPlan:
    """Where one output goes: sync consumers in ``(pc, input)`` order, async readers."""

    ref: OutputRef
    distribute: str
    is_async: bool
    nbytes: int
    consumers: tuple[ConsumerPlan, ...]

    @property
    def consumer_pairs(self) -> tuple[tuple[int, str], ...]:
        """``((pc, input_name), ...)`` of the consumers."""
        return tuple((c.pc, c.input) for c in self.consumers)


@dataclass(frozen=True)
class EdgePlan:
    """One producer→consumer link. ``transport``: :meth:`Plan.transport` of its two nodes
    (``"local"`` = Unix socket + shared memory, ``"tcp"``).

    ``residue``/``modulus``: the edge carries only frames with ``t % modulus == residue``
    (round robin, or a producer that itself gets only those frames); ``None``/1 = all.
    """

    producer: OutputRef
    consumer: int
    input: str
    is_async: bool
    transport: TransportKind
    nbytes: int
    residue: int | None = None
    modulus: int = 1

    @property
    def name(self) -> str:
        """``"1.out->2.in"``: the edge's name in logs and errors."""
        return f"{self.producer}->{self.consumer}.{self.input}"

    def carries(self, frame: int) -> bool:
        """Whether frame number ``frame`` travels on this edge."""
        return self.residue is None or frame % self.modulus == self.residue


@dataclass(frozen=True)
class InputPlan:
    """One sync input of a node as the runtime must treat it.

    ``form``: ``"single"`` (one source), ``"gather"`` (several sources, each sends frame t;
    matched by frame number), or ``"merge"`` (the k workers of a round-robin output: frame
    t comes only from the source whose edge has residue ``t mod k``). ``frames`` is the
    window (i_num), ``buffers`` the receive buffers.
    """

    name: str
    sources: tuple[OutputRef, ...]
    form: Literal["single", "gather", "merge"]
    frames: int
    buffers: int


@dataclass(frozen=True)
class NodePlan:
    """Everything derived about one node.

    ``predecessors``/``successors``: PCs linked by sync edges (sorted). ``fss_from``: who
    forwards it the FSS (the sync PC for a source node, else its sync predecessors);
    ``fss_to``: whom it forwards the FSS to. ``lag``: frames behind the sources (at FSS t it
    processes frame ``t - lag``). ``deadline``: frame times one ``user`` call may take.
    ``residue``/``modulus``: it processes only frames with ``t % modulus == residue``
    (``None``/1: every frame). ``is_source``: not the sync PC, and no sync inputs other than
    from the sync PC (so the sync PC sends it the FSS); ``is_sink``: no sync successors.
    ``inputs``/``outputs``: per sync input its form, per output its consumers.
    """

    pc: int
    keyword: str
    host: str | None
    port: int
    error_mode: ErrorMode
    overlap: bool
    predecessors: tuple[int, ...]
    successors: tuple[int, ...]
    async_predecessors: tuple[int, ...]
    async_successors: tuple[int, ...]
    fss_from: tuple[int, ...]
    fss_to: tuple[int, ...]
    lag: int
    deadline: int
    is_sync: bool
    is_source: bool
    is_sink: bool
    outputs: Mapping[str, OutputPlan] = field(default_factory=dict)
    inputs: Mapping[str, InputPlan] = field(default_factory=dict)
    residue: int | None = None
    modulus: int = 1

    def processes(self, frame: int) -> bool:
        """Whether this node gets frame number ``frame`` (round-robin workers get 1 in k)."""
        return _in_share(frame, self.residue, self.modulus)


@dataclass(frozen=True)
class PathPlan:
    """A source→sink chain of PCs and its expected latency (capture to the sink's result)."""

    pcs: tuple[int, ...]
    frames: int
    ms: float


@dataclass(frozen=True)
class Plan:
    """The derived view of a connection: nodes by PC, all edges, paths, topological order.

    ``local_sockets``: same-host links may use Unix sockets (the nodes have a run
    directory); see :meth:`transport`. ``warnings``: legal but probably unintended things (an output nobody reads, a window
    with no spare buffer), one sentence each; ``rpv-conn check`` prints them. ``forms``: the
    parallel forms found (gather, temporal round robin and merge, spatial split and merge,
    function fan-out and join; :mod:`rpv_async.config._forms`).
    """

    connection: Connection
    nodes: Mapping[int, NodePlan]
    edges: tuple[EdgePlan, ...]
    paths: tuple[PathPlan, ...]
    order: tuple[int, ...]
    warnings: tuple[str, ...] = ()
    forms: tuple[FormPlan, ...] = ()
    local_sockets: bool = True

    def node(self, pc: int) -> NodePlan:
        """The plan of node ``pc`` (``ConfigError`` ``unknown_pc`` when absent)."""
        self.connection.node(pc)
        return self.nodes[pc]

    def transport(self, a: int, b: int) -> TransportKind:
        """How nodes ``a`` and ``b`` talk, frames and control alike (the module docstring)."""
        nodes = self.connection.nodes
        return _transport(nodes[a], nodes[b], local_sockets=self.local_sockets)

    def edges_into(self, pc: int, *, is_async: bool | None = None) -> tuple[EdgePlan, ...]:
        """Edges consumed by ``pc`` (sync, async or both)."""
        return tuple(e for e in self.edges if e.consumer == pc
                     and (is_async is None or e.is_async == is_async))

    def edges_from(self, pc: int, *, is_async: bool | None = None) -> tuple[EdgePlan, ...]:
        """Edges produced by ``pc`` (sync, async or both)."""
        return tuple(e for e in self.edges if e.producer.pc == pc
                     and (is_async is None or e.is_async == is_async))


def _transport(a: NodeSpec, b: NodeSpec, *, local_sockets: bool) -> TransportKind:
    return "local" if local_sockets and a.host == b.host else "tcp"


def build_plan(conn: Connection, *, local_sockets: bool = True) -> Plan:
    """Derive the :class:`Plan` of a validated connection (pure; see the module doc).

    ``local_sockets=False``: the nodes have no directory for Unix sockets, so every link is
    TCP (a node started without a run directory)."""
    nodes = conn.nodes
    sync = conn.cluster.sync
    preds: dict[int, set[int]] = {pc: set() for pc in nodes}
    succs: dict[int, set[int]] = {pc: set() for pc in nodes}
    apreds: dict[int, set[int]] = {pc: set() for pc in nodes}
    asuccs: dict[int, set[int]] = {pc: set() for pc in nodes}
    consumers: dict[OutputRef, list[tuple[int, str]]] = {}
    for ref, pc, name, _ in sync_edges(conn):
        preds[pc].add(ref.pc)
        succs[ref.pc].add(pc)
        consumers.setdefault(ref, []).append((pc, name))
    for pc in sorted(nodes):
        for name, aspec in nodes[pc].async_inputs.items():
            for ref in aspec.sources:
                apreds[pc].add(ref.pc)
                asuccs[ref.pc].add(pc)
                consumers.setdefault(ref, []).append((pc, name))

    outputs: dict[int, dict[str, OutputPlan]] = {pc: {} for pc in nodes}
    residue_of: dict[tuple[OutputRef, int, str], tuple[int | None, int]] = {}
    deadline = dict.fromkeys(nodes, 1)
    for pc in sorted(nodes):
        for oname, out in nodes[pc].outputs.items():
            ref = OutputRef(pc=pc, output=oname)
            pairs = sorted(set(consumers.get(ref, [])))
            rr = out.distribute == "round_robin" and not out.is_async
            k = len(pairs) if rr else 1
            plans = tuple(ConsumerPlan(c, i, residue=(n if rr else None), modulus=k)
                          for n, (c, i) in enumerate(pairs))
            for cp in plans:
                residue_of[(ref, cp.pc, cp.input)] = (cp.residue, cp.modulus)
                deadline[cp.pc] = max(deadline[cp.pc], cp.modulus)
            outputs[pc][oname] = OutputPlan(ref, out.distribute, out.is_async, out.nbytes, plans)

    order = _topological(nodes, preds)
    lag: dict[int, int] = {}
    for pc in order:
        lag[pc] = max((lag[p] + deadline[p] + int(nodes[p].overlap) for p in preds[pc]),
                      default=0)

    # Which frames each node processes, in topological order: (modulus, residues).
    frames_of: dict[int, tuple[int, frozenset[int]]] = {}
    edge_frames: dict[tuple[OutputRef, int, str], tuple[int, frozenset[int]]] = {}
    for pc in order:
        sets = []
        for name, ispec in nodes[pc].inputs.items():
            for ref in ispec.sources:
                residue, modulus = residue_of[(ref, pc, name)]
                carried = ((modulus, frozenset({residue})) if residue is not None
                           else frames_of[ref.pc])
                edge_frames[(ref, pc, name)] = carried
                sets.append(carried)
        frames_of[pc] = _union(sets)
    input_plans: dict[int, dict[str, InputPlan]] = {}
    for pc in nodes:
        input_plans[pc] = {}
        for name, ispec in nodes[pc].inputs.items():
            per_source = [edge_frames[(ref, pc, name)] for ref in ispec.sources]
            form: Literal["single", "gather", "merge"] = "single"
            if len(per_source) > 1:
                moduli = {m for m, _ in per_source}
                disjoint = all(len(r) == 1 for _, r in per_source) and len(
                    {next(iter(r)) for _, r in per_source}) == len(per_source)
                form = "merge" if len(moduli) == 1 and moduli != {1} and disjoint else "gather"
            input_plans[pc][name] = InputPlan(name, ispec.sources, form, ispec.frames,
                                              ispec.buffers)

    sources = {pc for pc in nodes if not preds[pc] - {sync}}
    node_plans: dict[int, NodePlan] = {}
    for pc in order:
        spec = nodes[pc]
        if pc == sync:
            fss_from: tuple[int, ...] = ()
        elif pc in sources:
            fss_from = (sync,)
        else:
            fss_from = tuple(sorted(preds[pc]))
        fss_to = set(succs[pc])
        if pc == sync:
            fss_to |= sources - {sync}
        node_plans[pc] = NodePlan(
            pc=pc, keyword=spec.keyword, host=spec.host, port=conn.tcp_port(pc),
            error_mode=conn.error_mode(pc), overlap=spec.overlap,
            predecessors=tuple(sorted(preds[pc])), successors=tuple(sorted(succs[pc])),
            async_predecessors=tuple(sorted(apreds[pc])),
            async_successors=tuple(sorted(asuccs[pc])),
            fss_from=fss_from, fss_to=tuple(sorted(fss_to)), lag=lag[pc],
            deadline=deadline[pc], is_sync=pc == sync, is_source=pc in sources and pc != sync,
            is_sink=not succs[pc] and pc != sync, outputs=outputs[pc], inputs=input_plans[pc],
            residue=_single(frames_of[pc]), modulus=frames_of[pc][0],
        )

    edges: list[EdgePlan] = []
    for pc in sorted(nodes):
        for name, ispec in nodes[pc].inputs.items():
            for ref in ispec.sources:
                carried = edge_frames[(ref, pc, name)]
                edges.append(EdgePlan(ref, pc, name, False,
                                      _transport(nodes[ref.pc], nodes[pc],
                                                 local_sockets=local_sockets),
                                      conn.output(ref).nbytes, _single(carried), carried[0]))
        for name, aspec in nodes[pc].async_inputs.items():
            for ref in aspec.sources:
                edges.append(EdgePlan(ref, pc, name, True,
                                      _transport(nodes[ref.pc], nodes[pc],
                                                 local_sockets=local_sockets),
                                      conn.output(ref).nbytes))

    paths = []
    frame_ms = 1000.0 / conn.cluster.frame_rate
    # Paths start where data is born: nodes without sync inputs (the sync PC only when it
    # is itself a camera feeding others).
    starts = sorted(pc for pc in nodes if not preds[pc] and (pc != sync or succs[pc]))
    for chain in _paths(starts, succs):
        sink = chain[-1]
        frames = lag[sink] + deadline[sink]
        paths.append(PathPlan(tuple(chain), frames, frames * frame_ms))
    return Plan(conn, node_plans, tuple(edges), tuple(paths), tuple(order),
                _warnings(conn, node_plans), describe_forms(conn, node_plans), local_sockets)


def _warnings(conn: Connection, plans: Mapping[int, NodePlan]) -> tuple[str, ...]:
    found = []
    for pc in sorted(plans):
        for name, out in plans[pc].outputs.items():
            if not out.consumers:
                found.append(f"output {pc}.{name} has no consumer: its frames go nowhere")
            k = len(out.consumers)
            have = conn.nodes[pc].outputs[name].buffers
            if out.distribute == "round_robin" and k >= 2 and have < k + 1:
                # Each worker holds its frame's buffer from arrival until its user call
                # ends (lag + deadline later), so k are in use when frame t+k is captured.
                found.append(f"output {pc}.{name} feeds {k} round-robin workers from {have} "
                             f"buffer(s): every buffer is still held when the next frame is "
                             f"captured, so frames are lost (not_captured) unless the workers "
                             f"are fast; use buffers: {k + 2}")
        for name, ispec in conn.nodes[pc].inputs.items():
            if ispec.buffers == ispec.frames:
                found.append(f"input {pc}.{name} keeps {ispec.frames} frame(s) in "
                             f"{ispec.buffers} buffer(s): none is free to receive the next "
                             f"while user runs; use buffers: {ispec.frames + 1}")
    return tuple(found)


_ALL: tuple[int, frozenset[int]] = (1, frozenset({0}))


def _union(sets: list[tuple[int, frozenset[int]]]) -> tuple[int, frozenset[int]]:
    """Frames a node sees when its inputs carry ``sets`` (all frames unless every input is
    the same single round-robin residue class)."""
    if not sets:
        return _ALL
    moduli = {m for m, _ in sets}
    if len(moduli) != 1:
        return _ALL
    (modulus,) = moduli
    residues: frozenset[int] = frozenset().union(*(r for _, r in sets))
    # Only one residue class is tracked; a node seeing several sees "all" as far as the plan
    # goes (the runtime matches frames by number anyway).
    if len(residues) != 1:
        return _ALL
    return modulus, residues


def _single(carried: tuple[int, frozenset[int]]) -> int | None:
    modulus, residues = carried
    if modulus == 1 or len(residues) != 1:
        return None
    return next(iter(residues))


def _topological(nodes: Mapping[int, NodeSpec], preds: Mapping[int, set[int]]) -> list[int]:
    # Kahn's algorithm, smallest PC first among the ready ones, for a stable order.
    remaining = {pc: set(p) for pc, p in preds.items()}
    order: list[int] = []
    ready = sorted(pc for pc, p in remaining.items() if not p)
    while ready:
        pc = ready.pop(0)
        order.append(pc)
        for other, p in remaining.items():
            if pc in p:
                p.discard(pc)
                if not p and other not in order and other not in ready:
                    ready.append(other)
        ready.sort()
    return order


def _paths(starts: list[int], succs: Mapping[int, set[int]], limit: int = 1000) -> list[list[int]]:
    """Every maximal chain from each start along sync edges (capped: fan-outs multiply)."""
    found: list[list[int]] = []

    def walk(chain: list[int]) -> None:
        if len(found) >= limit:
            return
        nxt = sorted(succs[chain[-1]])
        if not nxt:
            found.append(chain)
        for pc in nxt:
            walk([*chain, pc])

    for pc in starts:
        walk([pc])
    return found
