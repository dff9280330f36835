"""The plan: graph relations, FSS routing, lags, deadlines, round robin, transports, latency."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from rpv_async.config import OutputRef, build_plan, load_connection, loads_connection

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def plan_of(name: str):  # type: ignore[no-untyped-def]
    return build_plan(load_connection(CONFIGS / name))


def test_four_stage_pipeline_lags_one_frame_per_stage() -> None:
    plan = plan_of("pipeline_4stage.yaml")
    assert [plan.nodes[pc].lag for pc in (0, 1, 2, 3, 4)] == [0, 0, 1, 2, 3]
    assert plan.order == (0, 1, 2, 3, 4)
    (path,) = plan.paths
    assert path.pcs == (1, 2, 3, 4) and path.frames == 4
    assert path.ms == pytest.approx(4 * 1000 / 30)


def test_overlap_adds_one_frame_per_overlapping_stage() -> None:
    plan = plan_of("pipeline_4stage_overlap.yaml")
    assert [plan.nodes[pc].lag for pc in (1, 2, 3, 4)] == [0, 1, 3, 5]
    assert plan.nodes[2].overlap and not plan.nodes[1].overlap
    assert plan.paths[0].frames == 6 and plan.paths[0].ms == pytest.approx(200.0)


def test_predecessors_successors_and_fss_routing() -> None:
    plan = plan_of("pipeline_4stage.yaml")
    sync, src, relay, sink = plan.nodes[0], plan.nodes[1], plan.nodes[2], plan.nodes[4]
    assert sync.is_sync and sync.fss_from == () and sync.fss_to == (1,)
    assert src.is_source and src.fss_from == (0,) and src.predecessors == ()
    assert src.successors == (2,) and src.fss_to == (2,)
    assert relay.predecessors == (1,) and relay.fss_from == (1,) and relay.successors == (3,)
    assert sink.is_sink and sink.fss_to == () and sink.successors == ()


def test_fig15_gather_and_feedback() -> None:
    plan = plan_of("paper_fig15.yaml")
    cams = (1, 2, 3, 4, 5, 6)
    assert plan.nodes[0].fss_to == cams
    integ = plan.nodes[7]
    assert integ.predecessors == cams and integ.fss_from == cams and integ.lag == 1
    assert integ.inputs["cams"].form == "gather"
    assert integ.async_successors == cams
    for pc in cams:
        assert plan.nodes[pc].async_predecessors == (7,)
        assert plan.nodes[pc].lag == 0 and plan.nodes[pc].fss_from == (0,)
    # Async edges do not count as sync predecessors: the feedback loop is no cycle.
    assert plan.nodes[1].predecessors == ()
    assert len(plan.edges_into(7, is_async=False)) == 6
    assert len(plan.edges_from(7, is_async=True)) == 6
    assert {p.frames for p in plan.paths} == {2} and len(plan.paths) == 6


def test_plan_never_imports_the_tasks() -> None:
    # mocap.* keywords must plan without the mocap package (or any task) being importable.
    text = (CONFIGS / "paper_fig15.yaml").read_text().replace(
        "keyword: rpv.source", "keyword: mocap.capture").replace(
        "keyword: rpv.sink", "keyword: mocap.integrate")
    before = set(sys.modules)
    plan = build_plan(loads_connection(text))
    assert plan.nodes[1].keyword == "mocap.capture"
    new = {m for m in set(sys.modules) - before if m.startswith(("mocap", "rpv_async.node",
                                                                  "rpv_async.tasks"))}
    assert not new


ROUND_ROBIN = """\
cluster: {sync: 0, frame_rate: 30}
nodes:
  0: {keyword: rpv.sync}
  1:
    keyword: rpv.source
    outputs: {out: {shape: [8], distribute: round_robin}}
  4: &worker
    keyword: rpv.burn
    inputs: {in: {from: 1.out}}
    outputs: {out: {shape: [8]}}
  2: *worker
  3: *worker
  5:
    keyword: rpv.sink
    inputs: {in: {from: [2.out, 3.out, 4.out]}}
"""


def test_round_robin_residues_deadlines_and_merge_lag() -> None:
    plan = build_plan(loads_connection(ROUND_ROBIN))
    out = plan.nodes[1].outputs["out"]
    assert out.consumer_pairs == ((2, "in"), (3, "in"), (4, "in"))  # ascending (pc, input)
    assert [(c.residue, c.modulus) for c in out.consumers] == [(0, 3), (1, 3), (2, 3)]
    # Frame t goes to consumer t mod k, and to no other.
    for t in range(12):
        assert [c.pc for c in out.consumers if c.gets(t)] == [2 + t % 3]
    for pc, r in ((2, 0), (3, 1), (4, 2)):
        worker = plan.nodes[pc]
        assert (worker.deadline, worker.lag, worker.residue, worker.modulus) == (3, 1, r, 3)
        assert worker.processes(r) and not worker.processes(r + 1)
    merger = plan.nodes[5]
    assert merger.inputs["in"].form == "merge" and merger.deadline == 1
    # A worker starts frame t at FSS t+1 and has 3 frame times: the merger runs at t+4.
    assert merger.lag == 4 and merger.residue is None
    carried = {e.producer.pc: (e.residue, e.modulus) for e in plan.edges_into(5)}
    assert carried == {2: (0, 3), 3: (1, 3), 4: (2, 3)}
    assert {p.frames for p in plan.paths} == {5}


def test_round_robin_worker_pipeline_keeps_its_residue() -> None:
    text = ROUND_ROBIN.replace(
        "  5:\n    keyword: rpv.sink\n    inputs: {in: {from: [2.out, 3.out, 4.out]}}\n",
        "  5: {keyword: rpv.relay, inputs: {in: {from: 2.out}}, outputs: {out: {shape: [8]}}}\n"
        "  6:\n    keyword: rpv.sink\n    inputs: {in: {from: [5.out, 3.out, 4.out]}}\n")
    plan = build_plan(loads_connection(text))
    assert (plan.nodes[5].residue, plan.nodes[5].modulus, plan.nodes[5].deadline) == (0, 3, 1)
    assert plan.nodes[5].lag == 4          # behind worker 2 (lag 1, deadline 3)
    assert plan.nodes[6].inputs["in"].form == "merge"
    assert plan.nodes[6].lag == 5


def test_transport_is_local_only_between_equal_hosts() -> None:
    text = """\
cluster: {sync: 0}
nodes:
  0: {keyword: rpv.sync}
  1: {keyword: rpv.source, host: a, outputs: {out: {shape: [1]}}}
  2: {keyword: rpv.relay, host: a, inputs: {in: {from: 1.out}}, outputs: {out: {shape: [1]}}}
  3: {keyword: rpv.relay, host: b, inputs: {in: {from: 2.out}}, outputs: {out: {shape: [1]}}}
  4: {keyword: rpv.sink, inputs: {in: {from: 3.out}}}
  5: {keyword: rpv.sink, inputs: {in: {from: 1.out}}}
"""
    plan = build_plan(loads_connection(text))
    kinds = {e.name: e.transport for e in plan.edges}
    assert kinds == {"1.out->2.in": "local", "2.out->3.in": "tcp", "3.out->4.in": "tcp",
                     "1.out->5.in": "tcp"}
    unset = build_plan(load_connection(CONFIGS / "pipeline_2node.yaml"))
    assert {e.transport for e in unset.edges} == {"local"}
    assert unset.nodes[2].port == 47002
    # One decision for frame edges and control links alike, and none without socket room.
    assert plan.transport(1, 2) == "local" and plan.transport(0, 3) == "tcp"
    assert plan.transport(0, 4) == "local"  # both hosts unset
    no_dir = build_plan(loads_connection(text), local_sockets=False)
    assert {e.transport for e in no_dir.edges} == {"tcp"}
    assert {no_dir.transport(a, b) for a in range(6) for b in range(6)} == {"tcp"}


def test_camera_as_sync_node_drives_its_consumers() -> None:
    # The sync PC may itself be a camera (paper: FSS from the camera's vertical sync).
    text = """\
cluster: {sync: 1}
nodes:
  1: {keyword: rpv.source, outputs: {out: {shape: [2]}}}
  2: {keyword: rpv.sink, inputs: {in: {from: 1.out}}}
  3: {keyword: rpv.source, outputs: {out: {shape: [2]}}}
  4: {keyword: rpv.sink, inputs: {in: {from: 3.out}}}
"""
    plan = build_plan(loads_connection(text))
    assert plan.nodes[1].is_sync and plan.nodes[1].fss_to == (2, 3)
    assert plan.nodes[2].fss_from == (1,) and plan.nodes[2].lag == 1
    assert plan.nodes[3].fss_from == (1,) and plan.nodes[3].is_source
    assert sorted(p.pcs for p in plan.paths) == [(1, 2), (3, 4)]


def test_window_and_edge_bytes() -> None:
    text = """\
cluster: {sync: 0}
nodes:
  0: {keyword: rpv.sync}
  1: {keyword: rpv.source, outputs: {out: {shape: [240, 320, 2]}}}
  2: {keyword: rpv.sink, inputs: {in: {from: 1.out, frames: 3}}}
"""
    plan = build_plan(loads_connection(text))
    (edge,) = plan.edges
    assert edge.nbytes == 153600 and edge.producer == OutputRef(pc=1, output="out")
    assert plan.nodes[2].inputs["in"].frames == 3 and plan.nodes[2].lag == 1
    assert edge.carries(7) and edge.residue is None


def test_warnings_for_legal_but_suspicious_layouts() -> None:
    text = """\
cluster: {sync: 0}
nodes:
  0: {keyword: rpv.sync}
  1: {keyword: rpv.source, outputs: {out: {shape: [2]}, spare: {shape: [2]}}}
  2: {keyword: rpv.sink, inputs: {in: {from: 1.out, frames: 3, buffers: 3}}}
"""
    warnings = build_plan(loads_connection(text)).warnings
    assert len(warnings) == 2
    assert "1.spare has no consumer" in warnings[0]
    assert "use buffers: 4" in warnings[1]
    assert build_plan(load_connection(CONFIGS / "pipeline_4stage.yaml")).warnings == ()
