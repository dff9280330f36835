"""The paper's one-line-per-PC table: parsing, mapping to the model, errors naming lines."""

from __future__ import annotations

from pathlib import Path

import pytest

from rpv_async import ConfigError
from rpv_async.config import OutputRef, build_plan, load_connection, loads_connection
from rpv_async.config._render import to_yaml

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
DATA = Path(__file__).resolve().parent / "data" / "config"

TABLE = """\
# PCno keyword    i_PC i_size i_num o_PC o_size ai_PC ai_size ai_num
0      rpv.sync   -    -      -     -    -      -     -       -
1      rpv.source -    -      -     2    100    3     8       1
2      rpv.relay  1    100    2     3    50     -     -       -     host=10.0.0.2 overlap=true
3      rpv.sink   2    50     1     1    8      -     -       -
"""


def load(text: str, **kw: object) -> object:
    return loads_connection(text, file="t.txt", format="table", **kw)  # type: ignore[arg-type]


def fail(text: str, **kw: object) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        loads_connection(text, file="t.txt", format="table", **kw)  # type: ignore[arg-type]
    assert str(info.value).startswith("t.txt:")
    return info.value


def cell(text: str, lineno: int, word: int) -> tuple[int, int]:
    """(line, column) of the word-th (1-based) whitespace-separated word of line lineno."""
    line = text.splitlines()[lineno - 1]
    col = 0
    for _ in range(word):
        col = line.index(line[col:].split()[0], col)
        if _ < word - 1:
            col += len(line[col:].split()[0])
    return lineno, col + 1


def test_table_maps_to_the_model() -> None:
    conn = loads_connection(TABLE, file="t.txt")  # sniffed: no `cluster:` line
    assert conn.cluster.sync == 0                   # the one rpv.sync line
    assert conn.cluster.frame_rate == 30.0 and conn.cluster.frames == 0
    src, relay, sink = conn.node(1), conn.node(2), conn.node(3)
    assert src.outputs["out"].shape == (100,) and src.outputs["out"].dtype == "uint8"
    assert relay.inputs["in"].sources == (OutputRef(pc=1, output="out"),)
    assert relay.inputs["in"].frames == 2
    assert relay.host == "10.0.0.2" and relay.overlap is True
    assert relay.outputs["out"].nbytes == 50
    # PC 3 sends 8 bytes to PC 1, which reads it as async data (ai_PC).
    assert sink.outputs["aout"].is_async and sink.outputs["aout"].nbytes == 8
    assert src.async_inputs["ain"].sources == (OutputRef(pc=3, output="aout"),)
    plan = build_plan(conn)
    assert [plan.nodes[pc].lag for pc in (1, 2, 3)] == [0, 1, 3]


def test_overrides_fill_what_the_table_cannot_hold() -> None:
    conn = loads_connection(TABLE.replace("rpv.sync", "my.clock"), file="t.txt",
                            frame_rate=25, sync=0, frames=50)
    assert (conn.cluster.frame_rate, conn.cluster.sync, conn.cluster.frames) == (25.0, 0, 50)


def test_without_a_sync_line_sync_must_be_given() -> None:
    err = fail(TABLE.replace("rpv.sync", "my.clock"))
    assert (err.kind, err.path) == ("missing_field", "cluster.sync")
    assert "--sync" in err.reason


def test_example_table_matches_the_yaml_pipeline() -> None:
    table = load_connection(CONFIGS / "pipeline_4stage.table.txt")
    yaml_ = load_connection(CONFIGS / "pipeline_4stage.yaml")
    tp, yp = build_plan(table), build_plan(yaml_)
    assert {pc: n.lag for pc, n in tp.nodes.items()} == {pc: n.lag for pc, n in yp.nodes.items()}
    assert [p.frames for p in tp.paths] == [p.frames for p in yp.paths] == [4]
    assert table.node(1).args == {"pattern": "counter"}
    for pc in (1, 2, 3):
        assert table.node(pc).outputs["out"].nbytes == yaml_.node(pc).outputs["out"].nbytes


def test_converted_yaml_loads_back_equal() -> None:
    conn = loads_connection(TABLE, file="t.txt")
    again = loads_connection(to_yaml(conn), file="again.yaml")
    assert again == conn and again.file != conn.file


def test_gathering_equal_sizes_is_one_input_and_unequal_sizes_are_separate() -> None:
    text = """\
0 rpv.sync   - -     - -   -   - - -
1 rpv.source - -     - 3   64  - - -
2 rpv.source - -     - 3   64  - - -
3 rpv.sink   1,2 64 1 -   -   - - -
"""
    conn = load(text)
    assert conn.node(3).inputs["in"].sources == (  # type: ignore[attr-defined]
        OutputRef(pc=1, output="out"), OutputRef(pc=2, output="out"))
    text2 = text.replace("2 rpv.source - -     - 3   64", "2 rpv.source - -     - 3   32")
    text2 = text2.replace("1,2 64 1", "1,2 64,32 1")
    conn2 = load(text2)
    assert sorted(conn2.node(3).inputs) == ["in_1", "in_2"]  # type: ignore[attr-defined]


def test_o_pc_without_matching_i_pc_names_both_lines() -> None:
    text = TABLE + "4      rpv.sink   -    -      1     -    -      -     -       -\n"
    text = text.replace("rpv.relay  1    100    2     3    50",
                        "rpv.relay  1    100    2     3,4  50")
    err = fail(text)
    assert err.kind == "table_mismatch"
    assert err.details["lines"] == [4, 6] and err.details["pcs"] == [2, 4]
    assert "line 4 (PC 2)" in err.reason and "line 6 (PC 4)" in err.reason
    assert (err.line, err.column) == cell(text, 4, 6)  # line 4's o_PC cell


def test_i_pc_without_matching_o_pc_names_both_lines() -> None:
    text = TABLE.replace("rpv.relay  1    100    2     3    50",
                         "rpv.relay  1    100    2     -    -")
    err = fail(text)
    assert err.kind == "table_mismatch" and err.details["lines"] == [5, 4]
    assert (err.line, err.column) == cell(text, 5, 3)  # line 5's i_PC cell


def test_size_disagreement_names_both_lines() -> None:
    text = TABLE.replace("rpv.sink   2    50", "rpv.sink   2    51")
    err = fail(text)
    assert err.kind == "table_mismatch" and err.details["lines"] == [5, 4]
    assert "50 bytes in o_size but 51 in i_size" in err.reason
    assert (err.line, err.column) == cell(text, 5, 4)


def test_async_size_disagreement() -> None:
    text = TABLE.replace("3     8       1", "3     9       1")
    err = fail(text)
    assert err.kind == "table_mismatch" and "ai_size" in err.reason


def test_duplicate_pc_line() -> None:
    text = TABLE + "2      rpv.sink   -    -      -     -    -      -     -       -\n"
    err = fail(text)
    assert err.kind == "duplicate_pc" and err.details["lines"] == [4, 6]
    assert (err.line, err.column) == (6, 1)


def test_too_few_columns() -> None:
    err = fail(TABLE + "4 rpv.sink - -\n")
    assert (err.kind, err.line) == ("table_syntax", 6)


def test_bad_number_points_at_the_cell() -> None:
    text = TABLE.replace("rpv.relay  1    100    2", "rpv.relay  1    lots   2")
    err = fail(text)
    assert (err.kind, err.path) == ("wrong_type", "i_size")
    assert (err.line, err.column) == cell(text, 4, 4)


def test_unknown_pc_in_i_pc_points_at_the_cell() -> None:
    text = TABLE.replace("rpv.sink   2    50     1", "rpv.sink   2,7  50     1")
    err = fail(text)
    assert err.kind == "unknown_pc" and err.details["pc"] == 7
    assert (err.line, err.column) == cell(text, 5, 3)


def test_options_are_validated_with_positions() -> None:
    text = TABLE.replace("overlap=true", "overlap=true colour=red")
    err = fail(text)
    assert (err.kind, err.path) == ("unknown_field", "nodes[2].colour")
    assert err.line == 4 and err.column == text.splitlines()[3].index("colour") + 1


def test_buffers_option_sets_every_buffer_of_the_node() -> None:
    conn = load(TABLE.replace("overlap=true", "overlap=true buffers=6"))
    relay = conn.node(2)  # type: ignore[attr-defined]
    assert relay.inputs["in"].buffers == 6 and relay.outputs["out"].buffers == 6


def test_stray_word_after_the_columns() -> None:
    assert fail(TABLE.replace("overlap=true", "overlap=true oops")).kind == "table_syntax"


def test_data_file_with_a_mismatch() -> None:
    with pytest.raises(ConfigError) as info:
        load_connection(DATA / "mismatch.table.txt")
    err = info.value
    assert err.kind == "table_mismatch" and err.file == str(DATA / "mismatch.table.txt")
