"""Async values: what the sender may send and what the receiver takes from a peer.

An array on an async output must be what the connection file declares (the sender's
error names the output and both shapes); a peer's array that is not a plain numeric array
of the declared shape is refused with a reason, never handed to the task.
"""

from __future__ import annotations

import numpy as np
import pytest

from rpv_async.config import OutputSpec
from rpv_async.node._task import check_async_value, decode_value, encode_value

VIEWS = OutputSpec.model_validate({"shape": [2, 6, 6], "dtype": "float64", "async": True})


def test_declared_arrays_round_trip_and_other_values_pass() -> None:
    value = np.arange(72, dtype=np.float64).reshape(2, 6, 6)
    back = decode_value(encode_value(value))
    np.testing.assert_array_equal(back, value)
    assert back.dtype == np.float64 and not back.flags.writeable
    check_async_value(back, VIEWS, "x")  # declared: passes
    check_async_value({"any": "object"}, VIEWS, "x")  # not an array: msgpack-able objects pass


@pytest.mark.parametrize("value, got", [
    (np.zeros((2, 6, 3), np.float32), "got 2x6x3 float32"),
    (np.zeros((2, 6, 6), np.float32), "got 2x6x6 float32"),
    (np.zeros((3, 6, 6), np.float64), "got 3x6x6 float64"),
])
def test_an_undeclared_array_names_the_output_and_both_shapes(value: np.ndarray,
                                                              got: str) -> None:
    with pytest.raises(ValueError) as info:
        check_async_value(value, VIEWS, "node 7 async output 'views'")
    text = str(info.value)
    assert text.startswith("node 7 async output 'views': expected 2x6x6 float64")
    assert text.endswith(got)


@pytest.mark.parametrize("nd, words", [
    ([[2, 2], "|O", b"\0" * 32], "not a plain numeric type"),
    ([[2, 2], "<f8", b"\0" * 31], "31 bytes for a 2x2 float64 array"),
    ([[10**12, 10**12], "<f8", b""], "0 bytes for a"),
    ([[-1], "<f8", b""], "shape is not a list of sizes"),
    ([[2], "<q9", b"\0" * 16], "is not a dtype"),
    ([[2], "<f8" * 10, b"\0" * 16], "not a short dtype string"),
    ([[2], "<f8"], "expected [shape, dtype, bytes]"),
    ([[1.5], "<f8", b"\0" * 8], "shape is not a list of sizes"),
    ([[2], "<f8", "sixteen chars..."], "no bytes for a"),
])
def test_a_hostile_array_from_a_peer_is_refused_with_the_reason(nd: list[object],
                                                                words: str) -> None:
    with pytest.raises(ValueError) as info:
        decode_value({"__nd__": nd})
    assert words in str(info.value)
