"""The connection file's models: the YAML shape, defaults, aliases, immutability, examples."""

from __future__ import annotations

from pathlib import Path

import pydantic
import pytest

import rpv_async.config as config
from rpv_async import ConfigError
from rpv_async.config import (
    Connection,
    ErrorMode,
    Fallback,
    InputSpec,
    OutputRef,
    OutputSpec,
    load_connection,
    loads_connection,
)
from rpv_async.config._render import to_yaml

CONFIGS = Path(__file__).resolve().parents[2] / "configs"

# The issue's example, verbatim: the shape the connection file must keep.
ISSUE_EXAMPLE = """\
cluster:
  frame_rate: 30             # vertical-sync rate, Hz
  sync: 0                    # PC whose clock emits the FSS
  frames: 300                # the paper's frame_num; 0 = until stopped
  error_mode: data_missing   # default: data_missing | incomplete_data | complete_queuing
nodes:
  0: {keyword: rpv.sync}
  1:
    keyword: rpv.source
    args: {pattern: counter}
    outputs:
      out: {shape: [240, 320, 2], dtype: uint8, buffers: 4}
  2:
    keyword: rpv.relay
    host: 127.0.0.1
    overlap: true
    inputs:
      in: {from: 1.out, frames: 2, buffers: 3}   # frames = the paper's i_num
    async_inputs:
      hint: {from: 3.feedback, num: 1}           # the paper's ai_PC / ai_num
    outputs:
      out: {shape: [240, 320, 2], dtype: uint8}
  3:
    keyword: rpv.sink
    inputs:
      in: {from: 2.out}
    outputs:
      feedback: {shape: [4], dtype: float32, async: true}
"""


def test_public_api_sorted_and_complete() -> None:
    assert list(config.__all__) == sorted(config.__all__)
    for name in config.__all__:
        assert hasattr(config, name), name
    wanted = {"load_connection", "loads_connection", "Connection", "ClusterSpec", "NodeSpec",
              "InputSpec", "AsyncInputSpec", "OutputSpec", "OutputRef", "ErrorMode",
              "Fallback", "build_plan", "Plan", "NodePlan"}
    assert wanted <= set(config.__all__)


def test_issue_example_loads_into_the_documented_fields() -> None:
    conn = loads_connection(ISSUE_EXAMPLE, file="issue.yaml")
    assert conn.file == "issue.yaml"
    c = conn.cluster
    assert (c.name, c.frame_rate, c.sync, c.frames, c.error_mode) == (
        "rpv", 30.0, 0, 300, ErrorMode.DATA_MISSING)
    assert (c.buffers, c.base_port, c.secret_file, c.run_dir) == (3, 47000, None, None)
    assert sorted(conn.nodes) == [0, 1, 2, 3]
    relay = conn.node(2)
    assert relay.pc == 2 and relay.keyword == "rpv.relay" and relay.host == "127.0.0.1"
    assert relay.overlap is True
    assert relay.inputs["in"].sources == (OutputRef(pc=1, output="out"),)
    assert relay.inputs["in"].frames == 2
    assert relay.async_inputs["hint"].sources == (OutputRef(pc=3, output="feedback"),)
    assert relay.async_inputs["hint"].num == 1
    assert conn.node(1).outputs["out"].buffers == 4
    assert conn.node(1).outputs["out"].nbytes == 240 * 320 * 2
    assert conn.node(1).args == {"pattern": "counter"}
    feedback = conn.node(3).outputs["feedback"]
    assert feedback.is_async and feedback.dtype == "float32" and feedback.nbytes == 16
    # Defaults for the options later issues use.
    assert relay.error_mode is None and conn.error_mode(2) is ErrorMode.DATA_MISSING
    assert relay.fallback is Fallback.PREVIOUS and relay.fallback_value is None
    assert relay.on_full == "backpressure" and relay.min_sources is None
    assert relay.outputs["out"].distribute == "broadcast"
    assert relay.inputs["in"].delay is None


def test_buffers_default_to_the_cluster_value() -> None:
    text = ISSUE_EXAMPLE.replace("  frames: 300", "  frames: 300\n  buffers: 5")
    conn = loads_connection(text)
    assert conn.node(3).inputs["in"].buffers == 5       # not given: cluster.buffers
    assert conn.node(2).outputs["out"].buffers == 5
    assert conn.node(2).inputs["in"].buffers == 3       # given: kept
    assert conn.node(1).outputs["out"].buffers == 4


def test_from_accepts_one_ref_or_a_list_and_refs_have_a_text_form() -> None:
    text = ISSUE_EXAMPLE.replace("in: {from: 2.out}", "in: {from: [2.out]}")
    conn = loads_connection(text)
    assert conn.node(3).inputs["in"].sources == (OutputRef(pc=2, output="out"),)
    ref = OutputRef.model_validate("12.left_cam")
    assert (ref.pc, ref.output, str(ref)) == (12, "left_cam", "12.left_cam")
    assert OutputRef.model_validate({"pc": 3, "output": "x"}) == OutputRef(pc=3, output="x")
    dumped: object = ref.model_dump()  # the serializer returns the text form
    assert dumped == "12.left_cam"


def test_python_names_and_yaml_aliases_both_validate() -> None:
    by_alias = InputSpec.model_validate({"from": "1.out"})
    by_name = InputSpec(sources=(OutputRef(pc=1, output="out"),))
    assert by_alias == by_name
    assert OutputSpec.model_validate({"shape": [2], "async": True}).is_async
    assert OutputSpec(shape=(2,), is_async=True).is_async


def test_models_are_frozen_and_reject_unknown_fields() -> None:
    conn = loads_connection(ISSUE_EXAMPLE)
    with pytest.raises(pydantic.ValidationError):
        conn.cluster.frame_rate = 60  # type: ignore[misc]
    with pytest.raises(pydantic.ValidationError):
        conn.node(1).keyword = "x"  # type: ignore[misc]
    with pytest.raises(pydantic.ValidationError):
        OutputSpec.model_validate({"shape": [2], "colour": "red"})


def test_dtype_is_normalised_and_nbytes_uses_it() -> None:
    out = OutputSpec.model_validate({"shape": [3, 4], "dtype": "f8"})
    assert out.dtype == "float64" and out.nbytes == 96
    assert out.describe() == "3x4 float64"


def test_node_lookup_and_ports() -> None:
    text = ISSUE_EXAMPLE.replace("    overlap: true", "    overlap: true\n    port: 5000")
    conn = loads_connection(text)
    assert conn.tcp_port(1) == 47001
    assert conn.tcp_port(2) == 5000
    with pytest.raises(ConfigError) as info:
        conn.node(9)
    assert info.value.kind == "unknown_pc" and info.value.details["pc"] == 9


def test_overrides_replace_cluster_values() -> None:
    conn = loads_connection(ISSUE_EXAMPLE, frame_rate=60, frames=10, sync=0)
    assert (conn.cluster.frame_rate, conn.cluster.frames) == (60.0, 10)


def test_options_for_the_real_time_issues() -> None:
    text = """\
cluster: {sync: 0, error_mode: complete_queuing}
nodes:
  0: {keyword: rpv.sync}
  1:
    keyword: rpv.source
    outputs: {out: {shape: [4], distribute: round_robin}}
  2: {keyword: rpv.burn, inputs: {in: {from: 1.out}}, outputs: {out: {shape: [4]}}}
  3: {keyword: rpv.burn, inputs: {in: {from: 1.out}}, outputs: {out: {shape: [4]}}}
  4:
    keyword: rpv.sink
    error_mode: incomplete_data
    fallback: value
    fallback_value: -1
    on_full: error
    min_sources: 1
    inputs:
      in: {from: [2.out, 3.out], delay: {frames: [30, 31], ms: 50, source: 3.out}}
"""
    conn = loads_connection(text)
    sink = conn.node(4)
    assert conn.error_mode(4) is ErrorMode.INCOMPLETE_DATA
    assert conn.error_mode(2) is ErrorMode.COMPLETE_QUEUING
    assert sink.fallback is Fallback.VALUE and sink.fallback_value == -1.0
    assert sink.on_full == "error" and sink.min_sources == 1
    delay = sink.inputs["in"].delay
    assert delay is not None
    assert delay.frames == (30, 31) and delay.ms == 50 and delay.source == OutputRef(
        pc=3, output="out")
    assert conn.node(1).outputs["out"].distribute == "round_robin"
    assert loads_connection(to_yaml(conn)) == conn  # every option survives the writer


@pytest.mark.parametrize("name", ["pipeline_2node.yaml", "pipeline_4stage.yaml",
                                  "pipeline_4stage_overlap.yaml", "paper_fig15.yaml",
                                  "pipeline_4stage.table.txt"])
def test_examples_load(name: str) -> None:
    conn = load_connection(CONFIGS / name)
    assert conn.file == str(CONFIGS / name)
    assert conn.node(conn.cluster.sync).keyword == "rpv.sync"


def test_every_yaml_in_configs_loads() -> None:
    # Whatever example lands in configs/ later must stay valid too.
    files = sorted(CONFIGS.glob("*.yaml"))
    assert len(files) >= 4
    for path in files:
        load_connection(path)


def test_fig15_layout_is_the_papers() -> None:
    conn = load_connection(CONFIGS / "paper_fig15.yaml")
    cameras = [pc for pc, n in conn.nodes.items() if n.keyword in ("rpv.source",
                                                                   "mocap.capture")]
    assert len(cameras) == 6
    integration = conn.node(7)
    assert {ref.pc for ref in integration.inputs["cams"].sources} == set(cameras)
    assert all(conn.node(pc).async_inputs["predicted"].sources[0].pc == 7 for pc in cameras)


def test_yaml_round_trip_is_lossless() -> None:
    for text in (ISSUE_EXAMPLE, (CONFIGS / "paper_fig15.yaml").read_text()):
        conn = loads_connection(text)
        again = loads_connection(to_yaml(conn, header="round trip"))
        assert again == conn
        assert isinstance(again, Connection)
