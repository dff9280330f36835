"""mocap.layout: the one source of the point names and of the arrays between the nodes.
Every encoder's output decodes to what went in; a malformed array is refused with a
message that names the array and what is wrong with it."""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from mocap import layout as L


def test_the_points_have_one_source() -> None:
    import mocap.body
    import mocap.fusion._occlusion as occlusion
    import mocap.pipeline
    import mocap.report
    import mocap.track2d

    assert L.POINT_NAMES == ("torso", "head", "left_hand", "right_hand", "left_foot",
                             "right_foot")
    assert L.N_POINTS == len(L.POINT_NAMES) == 6
    named = [L.TORSO, L.HEAD, L.LEFT_HAND, L.RIGHT_HAND, L.LEFT_FOOT, L.RIGHT_FOOT]
    assert [L.POINT_NAMES[k] for k in named] == list(L.POINT_NAMES)
    assert all(L.POINT_INDEX[name] == k for k, name in enumerate(L.POINT_NAMES))
    assert (L.POINT_INDEX["left_hand"], L.POINT_INDEX["right_hand"]) == L.HANDS
    assert (L.POINT_INDEX["left_foot"], L.POINT_INDEX["right_foot"]) == L.FEET
    # The packages that export the names export this very tuple, not a copy of it.
    for names in (mocap.body.POINT_NAMES, mocap.track2d.POINT_NAMES, mocap.report.POINT_NAMES,
                  occlusion._OWN_PARTS):
        assert names is L.POINT_NAMES
    # No module but mocap.layout defines the count or the names again (``is`` on a small int
    # could not tell a copy apart: read the sources).
    root = Path(mocap.__file__).parent
    for path in root.rglob("*.py"):
        if path.name == "layout.py" and path.parent == root:
            continue
        text = path.read_text()
        assert not re.search(r"^\s*N_POINTS\s*(:[^=]*)?=", text, re.M), path
        assert not re.search(r"^\s*POINT_NAMES\s*(:[^=]*)?=", text, re.M), path


def test_the_column_names_match_the_column_indices() -> None:
    cols = L.BLOB_COLUMNS
    assert [cols[i] for i in (L.BLOB_U, L.BLOB_V, L.BLOB_VISIBLE, L.BLOB_OCCLUDED,
                              L.BLOB_CONFIDENCE, L.BLOB_AREA)] == list(cols)
    assert cols[L.BLOB_UV] == ("u", "v")
    assert L.VIEW_COLUMNS[L.VIEW_UV] == ("u", "v")
    assert L.VIEW_COLUMNS[L.VIEW_MOTION] == ("du", "dv")
    assert (L.VIEW_COLUMNS[L.VIEW_VISIBLE], L.VIEW_COLUMNS[L.VIEW_FRAME]) == ("visible", "frame")
    assert L.POSE_COLUMNS[L.POSE_POINTS] == ("x", "y", "z")
    assert L.POSE_COLUMNS[L.POSE_SMOOTHED] == ("sx", "sy", "sz")
    assert (L.POSE_COLUMNS[L.POSE_METHOD], L.POSE_COLUMNS[L.POSE_N_VIEWS]) == ("method",
                                                                               "n_views")


def _observation() -> SimpleNamespace:
    return SimpleNamespace(
        positions=np.array([[10.25, 20.5], [30.0, 40.0], [np.nan, np.nan], [1.0, 2.0],
                            [5.5, 6.5], [7.0, 8.0]]),
        visible=np.array([1, 1, 0, 0, 1, 1], bool),
        occluded=np.array([0, 0, 0, 1, 0, 1], bool),
        confidence=np.array([0.0, 0.25, 0.5, 0.75, 1.0, 0.5]),
        areas=np.array([100.0, 50.0, 0.0, 12.0, 30.0, 31.0]),
    )


def test_blobs_round_trip() -> None:
    obs = _observation()
    buf = np.zeros((6, 6), L.BLOB_DTYPE)
    L.encode_blobs(obs, buf)
    rows = L.decode_blob_rows(buf)
    np.testing.assert_array_equal(rows.positions, obs.positions)  # all exact in float32
    assert rows.visible.tolist() == obs.visible.tolist()
    assert rows.occluded.tolist() == obs.occluded.tolist()
    np.testing.assert_array_equal(rows.confidence, obs.confidence)
    np.testing.assert_array_equal(rows.areas, obs.areas)
    # The decoded rows encode to the same buffer again (BlobRows has Observation2D's fields).
    again = np.zeros_like(buf)
    L.encode_blobs(rows, again)
    np.testing.assert_array_equal(again, buf)
    # The integration node's view: usable = visible, not occluded, finite.
    uv, usable, present = L.decode_blobs(buf)
    assert present and usable.tolist() == [True, True, False, False, True, False]
    np.testing.assert_array_equal(uv, obs.positions)
    uv, usable, present = L.decode_blobs(None)
    assert not present and not usable.any() and np.isnan(uv).all() and uv.shape == (6, 2)


def test_views_round_trip() -> None:
    rng = np.random.default_rng(3)
    uv = rng.uniform(0, 640, (4, 6, 2))
    uv[1, 2] = np.nan
    visible = rng.random((4, 6)) > 0.3
    motion = rng.normal(0, 3, (4, 6, 2))
    views = SimpleNamespace(uv=uv, visible=visible)
    encoded = L.encode_views(views, 17, motion)
    assert encoded.shape == (4, 6, 6) and encoded.dtype == L.VIEWS_DTYPE
    for cam in range(4):
        got = L.decode_views(encoded, cam)
        np.testing.assert_array_equal(got.uv, uv[cam])
        assert got.visible.tolist() == visible[cam].tolist()
        np.testing.assert_array_equal(got.motion, motion[cam])
        assert got.frame == 17
    # Without an image motion: NaN, i.e. unknown (the camera holds the prediction still).
    assert np.isnan(L.decode_views(L.encode_views(views, 3), 0).motion).all()


def test_predictions_round_trip() -> None:
    points = np.array([[0.1, 0.2, 1.0], [0.1, 0.2, 1.7], [np.nan] * 3, [0.4, -0.1, 1.2],
                       [0.0, 0.1, 0.05], [0.2, 0.1, 0.05]])
    sent = L.encode_predicted(points)
    assert sent.dtype == L.PREDICTED_DTYPE
    np.testing.assert_allclose(L.decode_predicted(sent), points, rtol=1e-6)
    table = np.array([[1, 1, 0, 1, 1, 1], [0, 1, 1, 1, 0, 1]], bool)
    vis = L.encode_visibility(table)
    assert vis.dtype == L.VISIBILITY_DTYPE
    for cam in range(2):
        row = L.decode_visibility(vis, cam)
        assert row is not None and row.tolist() == table[cam].tolist()
    assert L.decode_visibility(vis, 2) is None  # a camera the table does not cover


def test_pose_round_trip() -> None:
    rng = np.random.default_rng(5)
    result = L.PoseRows(points=rng.uniform(-1, 2, (6, 3)), smoothed=rng.uniform(-1, 2, (6, 3)),
                        method=np.array([1, 2, 0, 3, 1, 1], np.int8),
                        n_views=np.array([6, 2, 0, 3, 4, 5], np.int64))
    buf = np.zeros((6, 8), L.POSE_DTYPE)
    L.encode_pose(result, buf)
    got = L.decode_pose(buf)
    np.testing.assert_allclose(got.points, result.points, rtol=1e-6)  # float32 on the wire
    np.testing.assert_allclose(got.smoothed, result.smoothed, rtol=1e-6)
    assert got.method.dtype == np.int8 and got.method.tolist() == result.method.tolist()
    assert got.n_views.dtype == np.int64 and got.n_views.tolist() == result.n_views.tolist()


_VIEWS = SimpleNamespace(uv=np.zeros((2, 6, 2)), visible=np.ones((2, 6), bool))

MALFORMED: list[tuple[str, Callable[[], Any], str]] = [
    ("blobs rows", lambda: L.decode_blob_rows(np.zeros((5, 6))),
     "blobs: expected shape (6, 6), got (5, 6)"),
    ("blobs flat", lambda: L.decode_blobs(np.zeros(36, np.float32)),
     "blobs: expected shape (6, 6), got (36,)"),
    ("blobs of text", lambda: L.decode_blobs(np.full((6, 6), "x")),
     "blobs: expected a float/int/unsigned int/bool array, got dtype <U1"),
    ("blobs buffer shape", lambda: L.encode_blobs(_observation(), np.zeros((6, 5), np.float32)),
     "blobs: expected shape (6, 6), got (6, 5)"),
    ("blobs buffer dtype", lambda: L.encode_blobs(_observation(), np.zeros((6, 6))),
     "blobs: expected dtype float32, got float64"),
    ("views 2-D", lambda: L.decode_views(np.zeros((6, 6)), 0),
     "views: expected shape (C, 6, 6), got (6, 6)"),
    ("views columns", lambda: L.decode_views(np.zeros((2, 6, 3)), 0),
     "views: expected shape (C, 6, 6), got (2, 6, 3)"),
    ("views camera", lambda: L.decode_views(np.zeros((2, 6, 6)), 2),
     "views: no camera 3 in a prediction for 2"),
    ("views motion", lambda: L.encode_views(_VIEWS, 1, np.zeros((3, 6, 2))),
     "motion: expected shape (2, 6, 2), got (3, 6, 2)"),
    ("views visibility", lambda: L.encode_views(
        SimpleNamespace(uv=np.zeros((2, 6, 2)), visible=np.ones((2, 5))), 1),
     "views.visible: expected shape (2, 6), got (2, 5)"),
    ("predicted", lambda: L.decode_predicted(np.zeros((6, 2), np.float32)),
     "predicted: expected shape (6, 3), got (6, 2)"),
    ("predicted objects", lambda: L.encode_predicted(np.full((6, 3), None)),
     "predicted: expected a float/int/unsigned int/bool array, got dtype object"),
    ("visibility", lambda: L.decode_visibility(np.ones((2, 5), np.uint8), 0),
     "visibility: expected shape (C, 6), got (2, 5)"),
    ("pose", lambda: L.decode_pose(np.zeros((6, 7), np.float32)),
     "pose: expected shape (6, 8), got (6, 7)"),
    ("pose buffer dtype", lambda: L.encode_pose(
        L.decode_pose(np.zeros((6, 8))), np.zeros((6, 8), np.int32)),
     "pose: expected dtype float32, got int32"),
]


@pytest.mark.parametrize(("case", "call", "message"), MALFORMED, ids=[m[0] for m in MALFORMED])
def test_a_malformed_array_is_refused_with_a_message(case: str, call: Callable[[], Any],
                                                     message: str) -> None:
    with pytest.raises(ValueError, match=re.escape(message)):
        call()
