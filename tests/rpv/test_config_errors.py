"""Every kind of connection-file error: its stable kind, FILE:LINE:COL, field path, details.

Each case edits a known-good file and asserts the structured attributes of the
:class:`ConfigError` (not just the text), including the exact position of the offending
YAML node, which :func:`where` finds in the edited text.
"""

from __future__ import annotations

import pytest

from rpv_async import ConfigError
from rpv_async.config import OutputRef, OutputSpec, loads_connection

GOOD = """\
cluster:
  frame_rate: 30
  sync: 0
  frames: 10
nodes:
  0: {keyword: rpv.sync}
  1:
    keyword: rpv.source
    outputs:
      out: {shape: [4, 4], dtype: uint8}
      side: {shape: [8, 8], dtype: uint8}
      fb: {shape: [2], dtype: float32, async: true}
  2:
    keyword: rpv.relay
    inputs:
      in: {from: 1.out}
    outputs:
      out: {shape: [4, 4], dtype: uint8}
  3:
    keyword: rpv.sink
    inputs:
      in: {from: 2.out}
"""


def where(text: str, needle: str, nth: int = 1) -> tuple[int, int]:
    """1-based (line, column) of the nth occurrence of ``needle`` in ``text``."""
    index = -1
    for _ in range(nth):
        index = text.index(needle, index + 1)
    line = text.count("\n", 0, index) + 1
    column = index - (text.rfind("\n", 0, index) + 1) + 1
    return line, column


def fail(text: str) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        loads_connection(text, file="conn.yaml")
    err = info.value
    assert err.file == "conn.yaml"
    # The message is always FILE:LINE:COL: path: reason (or FILE: ... without a place).
    prefix = f"conn.yaml:{err.line}:{err.column}:" if err.line else "conn.yaml:"
    assert str(err).startswith(prefix), str(err)
    if err.path:
        assert f" {err.path}: " in str(err)
    return err


def edit(old: str, new: str, count: int = 1) -> str:
    assert old in GOOD, old
    return GOOD.replace(old, new, count)


def test_the_good_file_is_good() -> None:
    assert sorted(loads_connection(GOOD).nodes) == [0, 1, 2, 3]


def test_yaml_syntax() -> None:
    text = edit("  sync: 0\n", "  sync: [0\n")
    err = fail(text)
    assert err.kind == "yaml_syntax"
    assert err.line is not None and err.line >= 3 and err.column is not None


def test_top_level_must_be_a_mapping() -> None:
    assert fail("- 1\n- 2\n").kind == "wrong_type"


def test_unknown_field_points_at_the_key_and_suggests() -> None:
    text = edit("    keyword: rpv.sink\n", "    keyword: rpv.sink\n    inptus: {}\n")
    err = fail(text)
    assert err.kind == "unknown_field"
    assert (err.line, err.column) == where(text, "inptus")
    assert err.path == "nodes[3].inptus"
    assert "did you mean 'inputs'" in err.reason
    assert "inputs" in err.details["allowed"]


def test_unknown_field_in_cluster() -> None:
    text = edit("  frames: 10\n", "  frames: 10\n  fps: 30\n")
    err = fail(text)
    assert (err.kind, err.path) == ("unknown_field", "cluster.fps")
    assert (err.line, err.column) == where(text, "fps")


def test_missing_field() -> None:
    text = edit("    keyword: rpv.sink\n", "")
    err = fail(text)
    assert (err.kind, err.path) == ("missing_field", "nodes[3].keyword")
    assert err.line == where(text, "  3:")[0] + 1  # the node's mapping


def test_missing_sync() -> None:
    err = fail(edit("  sync: 0\n", ""))
    assert (err.kind, err.path) == ("missing_field", "cluster.sync")


def test_wrong_type() -> None:
    text = edit("frames: 10", "frames: lots")
    err = fail(text)
    assert (err.kind, err.path) == ("wrong_type", "cluster.frames")
    assert (err.line, err.column) == where(text, "lots")
    assert err.details["input"] == "lots"


def test_node_keys_must_be_pc_numbers() -> None:
    text = edit("  3:\n", "  cam3:\n")
    err = fail(text)
    assert (err.kind, err.path) == ("wrong_type", "nodes.cam3")
    assert (err.line, err.column) == where(text, "cam3")
    assert len(err.details["errors"]) == 1


def test_wrong_enum_value_lists_the_choices() -> None:
    text = edit("  frames: 10\n", "  frames: 10\n  error_mode: sometimes\n")
    err = fail(text)
    assert (err.kind, err.path) == ("wrong_type", "cluster.error_mode")
    assert "complete_queuing" in err.reason


def test_several_errors_are_all_listed() -> None:
    text = edit("frames: 10", "frames: lots").replace("frame_rate: 30", "frame_rate: fast")
    err = fail(text)
    assert len(err.details["errors"]) == 2
    assert all(line.startswith("conn.yaml:") for line in err.details["errors"])


def test_unknown_pc_names_the_reference() -> None:
    text = edit("from: 2.out", "from: 9.out")
    err = fail(text)
    assert err.kind == "unknown_pc" and err.details["pc"] == 9
    assert err.path == "nodes[3].inputs.in.from"
    assert (err.line, err.column) == where(text, "9.out")
    assert "PC 9 is not in this cluster" in err.reason


def test_unknown_pc_in_a_list_points_at_the_item() -> None:
    text = edit("from: 2.out", "from: [2.out, 7.out]")
    err = fail(text)
    assert err.kind == "unknown_pc" and err.path == "nodes[3].inputs.in.from[1]"
    assert (err.line, err.column) == where(text, "7.out")


def test_unknown_sync_pc() -> None:
    text = edit("sync: 0", "sync: 5")
    err = fail(text)
    assert (err.kind, err.path) == ("unknown_pc", "cluster.sync")
    assert (err.line, err.column) == where(text, "5")


def test_unknown_output_suggests_the_close_name() -> None:
    text = edit("from: 1.out", "from: 1.otu")
    err = fail(text)
    assert err.kind == "unknown_output"
    assert err.details["available"] == ["fb", "out", "side"]
    assert "did you mean 1.out" in err.reason
    assert (err.line, err.column) == where(text, "1.otu")


def test_bad_ref_text() -> None:
    text = edit("from: 1.out", "from: one")
    err = fail(text)
    assert (err.kind, err.path) == ("bad_ref", "nodes[2].inputs.in.from")
    assert (err.line, err.column) == where(text, "one")


def test_duplicate_pc_names_both_lines() -> None:
    text = edit("  3:\n", "  2:\n")
    err = fail(text)
    assert err.kind == "duplicate_pc" and err.details["pc"] == 2
    assert err.details["lines"] == [where(text, "  2:")[0], where(text, "  2:", 2)[0]]
    assert (err.line, err.column) == (where(text, "  2:", 2)[0], 3)


def test_duplicate_key_elsewhere() -> None:
    text = edit("  frames: 10\n", "  frames: 10\n  frames: 20\n")
    assert fail(text).kind == "duplicate_key"


def test_sync_cycle_names_the_cycle() -> None:
    text = edit("from: 1.out", "from: 3.out").replace(
        "    keyword: rpv.sink\n", "    keyword: rpv.sink\n    outputs: {out: {shape: [4, 4]}}\n")
    err = fail(text)
    assert err.kind == "sync_cycle"
    cycle = err.details["cycle"]
    assert cycle[0] == cycle[-1] and set(cycle) == {2, 3} and len(cycle) == 3
    assert "2 -> 3 -> 2" in err.reason or "3 -> 2 -> 3" in err.reason
    assert err.line is not None


def test_self_loop_is_a_cycle() -> None:
    err = fail(edit("from: 1.out", "from: 2.out"))
    assert err.kind == "sync_cycle" and err.details["cycle"] == [2, 2]


def test_unreachable_node() -> None:
    text = GOOD + "  4:\n    keyword: rpv.source\n    outputs: {out: {shape: [1]}}\n"
    err = fail(text)
    assert (err.kind, err.path, err.details["pc"]) == ("unreachable", "nodes[4]", 4)
    assert err.line == where(text, "  4:")[0] + 1


def test_async_output_as_sync_input() -> None:
    text = edit("from: 2.out", "from: 1.fb")
    err = fail(text)
    assert err.kind == "async_as_sync" and err.details["ref"] == "1.fb"
    assert (err.line, err.column) == where(text, "1.fb")


def test_sync_output_as_async_input() -> None:
    text = edit("    keyword: rpv.sink\n",
                "    keyword: rpv.sink\n    async_inputs: {hint: {from: 1.side}}\n")
    err = fail(text)
    assert err.kind == "sync_as_async"
    assert (err.line, err.column) == where(text, "1.side")


def test_gather_shape_mismatch_lists_the_shapes() -> None:
    text = edit("from: 2.out", "from: [2.out, 1.side]")
    err = fail(text)
    assert err.kind == "gather_shape_mismatch"
    assert err.details["shapes"] == {"2.out": "4x4 uint8", "1.side": "8x8 uint8"}
    assert err.path == "nodes[3].inputs.in.from"


def test_gather_dtype_mismatch() -> None:
    line = "      out: {shape: [4, 4], dtype: uint8}\n"
    second = GOOD.index(line, GOOD.index(line) + 1)  # node 2's output
    text = GOOD[:second] + line.replace("uint8", "float32") + GOOD[second + len(line):]
    text = text.replace("from: 2.out", "from: [2.out, 1.out]")
    err = fail(text)
    assert err.kind == "gather_shape_mismatch"
    assert err.details["shapes"] == {"2.out": "4x4 float32", "1.out": "4x4 uint8"}


def test_duplicate_source() -> None:
    assert fail(edit("from: 2.out", "from: [2.out, 2.out]")).kind == "duplicate_source"


@pytest.mark.parametrize("where_", ["input", "output", "cluster"])
def test_bad_buffers(where_: str) -> None:
    if where_ == "input":
        text = edit("in: {from: 2.out}", "in: {from: 2.out, buffers: 0}")
        path = "nodes[3].inputs.in.buffers"
    elif where_ == "output":
        text = edit("side: {shape: [8, 8], dtype: uint8}",
                    "side: {shape: [8, 8], dtype: uint8, buffers: -1}")
        path = "nodes[1].outputs.side.buffers"
    else:
        text = edit("  frames: 10\n", "  frames: 10\n  buffers: 0\n")
        path = "cluster.buffers"
    err = fail(text)
    assert (err.kind, err.path) == ("bad_buffers", path)
    assert err.line == where(text, "buffers")[0]


def test_window_needs_enough_buffers() -> None:
    text = edit("in: {from: 2.out}", "in: {from: 2.out, frames: 4, buffers: 2}")
    err = fail(text)
    assert (err.kind, err.path) == ("bad_buffers", "nodes[3].inputs.in.buffers")
    assert "buffers: 5" in err.reason


@pytest.mark.parametrize("rate", ["0", "-30", ".nan"])
def test_bad_frame_rate(rate: str) -> None:
    text = edit("frame_rate: 30", f"frame_rate: {rate}")
    err = fail(text)
    assert (err.kind, err.path) == ("bad_frame_rate", "cluster.frame_rate")
    assert (err.line, err.column) == where(text, rate)


def test_round_robin_needs_two_consumers() -> None:
    text = edit("out: {shape: [4, 4], dtype: uint8}\n      side",
                "out: {shape: [4, 4], dtype: uint8, distribute: round_robin}\n      side")
    err = fail(text)
    assert err.kind == "round_robin_single_consumer" and err.details["consumers"] == 1
    assert err.path == "nodes[1].outputs.out.distribute"
    assert err.line == where(text, "round_robin")[0]


def test_bad_dtype_and_shape() -> None:
    err = fail(edit("dtype: float32", "dtype: float33"))
    assert (err.kind, err.path) == ("bad_dtype", "nodes[1].outputs.fb.dtype")
    err = fail(edit("shape: [2]", "shape: [2, 0]"))
    assert (err.kind, err.path) == ("bad_shape", "nodes[1].outputs.fb.shape")


def test_bad_names() -> None:
    err = fail(edit("      side:", "      side.view:"))
    assert err.kind == "bad_name" and err.path == "nodes[1].outputs"


def test_fallback_value_required_for_value_fallback() -> None:
    text = edit("    keyword: rpv.sink\n", "    keyword: rpv.sink\n    fallback: value\n")
    err = fail(text)
    assert (err.kind, err.path) == ("missing_field", "nodes[3].fallback")
    assert (err.line, err.column) == where(text, "value")


def test_min_sources_cannot_exceed_the_sources() -> None:
    text = edit("    keyword: rpv.sink\n", "    keyword: rpv.sink\n    min_sources: 2\n")
    err = fail(text)
    assert (err.kind, err.details["sources"]) == ("bad_min_sources", 1)


def test_delay_source_must_be_a_source_of_the_input() -> None:
    text = edit("in: {from: 2.out}", "in: {from: 2.out, delay: {frames: [3], ms: 5, "
                "source: 1.out}}")
    assert fail(text).kind == "bad_delay"


def test_sync_node_cannot_take_inputs() -> None:
    text = edit("  0: {keyword: rpv.sync}", "  0: {keyword: rpv.sync, inputs: {in: {from: 1.out}}}")
    err = fail(text)
    assert err.kind == "sync_node_io" and err.path == "nodes[0]"


def test_pc_must_match_its_key() -> None:
    err = fail(edit("  0: {keyword: rpv.sync}", "  0: {keyword: rpv.sync, pc: 4}"))
    assert (err.kind, err.path) == ("pc_mismatch", "nodes[0].pc")


def test_duplicate_tcp_port() -> None:
    text = edit("    keyword: rpv.sink\n", "    keyword: rpv.sink\n    port: 47002\n")
    err = fail(text)
    assert err.kind == "duplicate_port" and err.details["pcs"] == [2, 3]


def test_python_construction_raises_config_error_too() -> None:
    # No file, no position — but the same kind and path.
    from rpv_async.config import ClusterSpec, Connection, InputSpec, NodeSpec

    with pytest.raises(ConfigError) as info:
        Connection(
            cluster=ClusterSpec(sync=0),
            nodes={0: NodeSpec(pc=0, keyword="rpv.sync"),
                   1: NodeSpec(pc=1, keyword="rpv.sink", inputs={
                       "in": InputSpec(sources=(OutputRef(pc=5, output="out"),))})},
        )
    assert info.value.kind == "unknown_pc" and info.value.path == "nodes[1].inputs.in.from"
    assert info.value.line is None
    assert OutputSpec(shape=(1,)).nbytes == 1
