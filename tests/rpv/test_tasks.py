"""Built-in tasks' test pattern, and the task registry (decorator and module:function)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from rpv_async.node import TaskDef, resolve_task, task
from rpv_async.tasks import check_pattern, classify, fill_pattern

DATA = Path(__file__).parent / "data" / "node"


@pytest.mark.parametrize("shape,dtype", [((240, 320, 2), "uint8"), ((7,), "uint8"),
                                         ((16, 3), "float32")])
def test_pattern_round_trip(shape: tuple[int, ...], dtype: str) -> None:
    arr = np.zeros(shape, dtype=dtype)
    fill_pattern(arr, 1234)
    assert check_pattern(arr, 1234)
    assert not check_pattern(arr, 1235)


def test_pattern_detects_a_single_flipped_byte() -> None:
    arr = np.zeros((120, 160, 2), np.uint8)
    fill_pattern(arr, 9)
    arr.reshape(-1)[12345] ^= 1
    assert not check_pattern(arr, 9)


@pytest.mark.parametrize("n", [9, 15, 16, 17, 1001])
def test_pattern_check_sees_every_byte_of_odd_sizes_and_parts(n: int) -> None:
    # The body is compared 8 bytes at a time plus a tail: a flip in the header, the first
    # word, the last word or the tail is seen, for whole frames and for byte ranges.
    arr = np.zeros(n, np.uint8)
    fill_pattern(arr, 300)
    assert check_pattern(arr, 300)
    for i in sorted({0, 7, 8, 15, n // 2, n - 9, n - 1} & set(range(n))):
        bad = arr.copy()
        bad[i] ^= 0x10
        assert not check_pattern(bad, 300), i
        assert check_pattern(bad, 300, part=slice(i + 1, n))  # the range after the flip
        assert not check_pattern(bad, 300, part=slice(i, n)), i
        assert check_pattern(bad, 300, part=slice(0, i))


def test_classify_tells_the_three_fallbacks_apart() -> None:
    n = 1000
    partial = np.zeros(n, np.uint8)
    fill_pattern(partial, 20, part=slice(0, n // 2))  # first half written, then aborted
    previous = np.zeros(n, np.uint8)
    fill_pattern(previous, 17)
    value = np.full(n, 7, np.uint8)
    complete = np.zeros(n, np.uint8)
    fill_pattern(complete, 20)
    assert classify(partial, 20) == "partial"
    assert classify(previous, 20) == "previous"
    assert classify(value, 20) == "value"
    assert classify(complete, 20) == "complete"
    assert classify(np.arange(n, dtype=np.uint8)[::-1].copy(), 20) == "other"


def test_builtin_keywords_resolve() -> None:
    for keyword in ("rpv.sync", "rpv.source", "rpv.relay", "rpv.sink", "rpv.burn"):
        assert resolve_task(keyword).keyword == keyword
    assert resolve_task("rpv.sync").user is None  # the sync PC only emits the FSS


def test_decorator_registers_and_refuses_a_second_function() -> None:
    @task("test.tasks.noop")
    def noop(inputs: object, outputs: object, async_inputs: object, state: object) -> None:
        """Does nothing."""

    found = resolve_task("test.tasks.noop")
    assert found.user is noop and found.doc == "Does nothing."
    with pytest.raises(ValueError, match="already registered"):
        @task("test.tasks.noop")
        def other(inputs: object, outputs: object, async_inputs: object, state: object) -> None:
            pass


def test_module_function_keyword(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.syspath_prepend(str(DATA))
    found = resolve_task("user_tasks:double")
    assert isinstance(found, TaskDef) and found.user is not None
    assert found.user.__name__ == "double"
    sys.modules.pop("user_tasks", None)


@pytest.mark.parametrize("keyword,match", [
    ("no.such.task", "no task registered under keyword 'no.such.task'"),
    ("no_such_module_xyz:f", "cannot import 'no_such_module_xyz'"),
    ("rpv_async.tasks:missing", "has no 'missing'"),
])
def test_unknown_keywords_say_what_is_wrong(keyword: str, match: str) -> None:
    with pytest.raises(LookupError, match=match):
        resolve_task(keyword)


async def test_a_task_gets_a_typed_context_not_the_node() -> None:
    # pre sees the node through a read-only TaskContext in args["_context"]; post reads
    # the live drop counters through it (this node skips every 4th frame).
    from rpv_async.config import build_plan, load_connection
    from rpv_async.node import (
        AsyncInputs,
        Inputs,
        Outputs,
        RuntimeOptions,
        TaskContext,
        task_context,
    )
    from rpv_async.testing import run_cluster

    conn = load_connection(DATA / "two_node_small.yaml")
    seen: dict[str, object] = {}

    def pre(args: dict[str, object]) -> TaskContext:
        context = task_context(args)
        assert context is not None and "_node" not in args
        seen.update(args=args, context=context)
        return context

    def user(inputs: Inputs, outputs: Outputs, async_inputs: AsyncInputs,
             context: TaskContext) -> None:
        if inputs.frame % 4 == 0:
            outputs.skip("every_fourth")

    def post(context: TaskContext) -> dict[str, object]:
        return {"dropped": context.dropped()}

    results = await run_cluster(conn, frames=20, tasks={2: TaskDef("rpv.sink", user, pre, post)})
    context = seen["context"]
    assert isinstance(context, TaskContext)
    assert (context.pc, context.keyword, context.frame_rate, context.frames) == (
        2, "rpv.sink", 30.0, 20)
    assert context.lag == build_plan(conn).node(2).lag == 1
    assert context.connection is conn and context.sync_outputs == {}
    assert context.async_outputs == frozenset()
    args = seen["args"]
    assert isinstance(args, dict)
    assert (args["_pc"], args["_frames"], args["_frame_rate"]) == (2, 20, 30.0)
    assert results[2].summary["post"] == {"dropped": {"every_fourth": 5}}
    assert results[2].summary["options"] == RuntimeOptions().summary()  # printed, defaults
    assert task_context({"_pc": 2}) is None  # pre called by hand, outside a node
