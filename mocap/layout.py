"""The six tracked points and the arrays that carry them between the nodes: one source.

Points (:data:`POINT_NAMES`, in this order everywhere in mocap, docs/ARCHITECTURE.md):
``torso`` (centroid), ``head``, ``left_hand``, ``right_hand``, ``left_foot``,
``right_foot``; :data:`TORSO` ... :data:`RIGHT_FOOT` are their row indices and
:data:`N_POINTS` their count.

The arrays that cross a node boundary (shapes fixed in the configs), each with an encoder
and a decoder that check shape and dtype and say what is wrong:

``blobs`` (camera -> integration), ``(6, 6) float32``, one row per point: ``u, v`` (pixels,
NaN = not found), ``visible`` (0/1), ``occluded`` (0/1, predicted occluded: position from
the initial ellipse), ``confidence`` (0-1), ``area`` (pixels). :func:`encode_blobs`,
:func:`decode_blob_rows`; :func:`decode_blobs` gives the integration node's view of them.

``predicted`` (integration -> cameras, async) ``(6, 3) float32``: the predicted world points
of the next frame (metres, NaN = unknown). ``visibility`` (async) ``(C, 6) uint8``: 1 where
point k is predicted visible in camera c (Z-buffer, :func:`mocap.fusion.predict_views`).
:func:`encode_predicted` / :func:`decode_predicted`, :func:`encode_visibility` /
:func:`decode_visibility`.

``views`` (async) ``(C, 6, 6) float64``: per camera and point the predicted image position
``u, v`` (pixels, NaN = unknown), ``visible`` (0/1), the image motion ``du, dv`` (pixels
per frame, NaN = unknown) and the frame number the prediction is for (the same in every
row): the same prediction as ``predicted`` and ``visibility``, projected once by the
integration node (:func:`encode_views`). A camera extrapolates it to its own frame
(:func:`decode_views`, :func:`mocap.pipeline.aged_prediction`): frames the integration
node skipped, or took longer over, do not make it stale.

``pose`` (integration -> output) ``(6, 8) float32``: per point ``x, y, z`` reconstructed
(metres), ``sx, sy, sz`` smoothed (metres), ``method`` (:class:`mocap.fusion.Method`),
``n_views``. :func:`encode_pose` / :func:`decode_pose`.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "BLOB_AREA", "BLOB_COLUMNS", "BLOB_CONFIDENCE", "BLOB_DTYPE", "BLOB_OCCLUDED", "BLOB_U",
    "BLOB_UV", "BLOB_V", "BLOB_VISIBLE", "FEET", "HANDS", "HEAD", "LEFT_FOOT", "LEFT_HAND",
    "N_POINTS", "POINT_INDEX", "POINT_NAMES", "POSE_COLUMNS", "POSE_DTYPE", "POSE_METHOD",
    "POSE_N_VIEWS", "POSE_POINTS", "POSE_SMOOTHED", "PREDICTED_DTYPE", "RIGHT_FOOT",
    "RIGHT_HAND", "TORSO", "VIEWS_DTYPE", "VIEW_COLUMNS", "VIEW_FRAME", "VIEW_MOTION",
    "VIEW_UV", "VIEW_VISIBLE", "VISIBILITY_DTYPE", "BlobRows", "PoseRows", "ViewRows",
    "decode_blob_rows", "decode_blobs", "decode_pose", "decode_predicted", "decode_views",
    "decode_visibility", "encode_blobs", "encode_pose", "encode_predicted", "encode_views",
    "encode_visibility",
]

# --- the points ------------------------------------------------------------------------

POINT_NAMES: tuple[str, ...] = ("torso", "head", "left_hand", "right_hand", "left_foot",
                                "right_foot")
N_POINTS = len(POINT_NAMES)
TORSO, HEAD, LEFT_HAND, RIGHT_HAND, LEFT_FOOT, RIGHT_FOOT = range(N_POINTS)
POINT_INDEX: dict[str, int] = {name: k for k, name in enumerate(POINT_NAMES)}
HANDS = (LEFT_HAND, RIGHT_HAND)
FEET = (LEFT_FOOT, RIGHT_FOOT)

# --- column layouts ----------------------------------------------------------------------

BLOB_COLUMNS = ("u", "v", "visible", "occluded", "confidence", "area")
BLOB_U, BLOB_V, BLOB_VISIBLE, BLOB_OCCLUDED, BLOB_CONFIDENCE, BLOB_AREA = range(
    len(BLOB_COLUMNS))
BLOB_UV = slice(BLOB_U, BLOB_V + 1)
BLOB_DTYPE = np.dtype(np.float32)

VIEW_COLUMNS = ("u", "v", "visible", "du", "dv", "frame")
VIEW_UV, VIEW_VISIBLE, VIEW_MOTION, VIEW_FRAME = slice(0, 2), 2, slice(3, 5), 5
VIEWS_DTYPE = np.dtype(np.float64)

POSE_COLUMNS = ("x", "y", "z", "sx", "sy", "sz", "method", "n_views")
POSE_POINTS, POSE_SMOOTHED, POSE_METHOD, POSE_N_VIEWS = slice(0, 3), slice(3, 6), 6, 7
POSE_DTYPE = np.dtype(np.float32)

PREDICTED_DTYPE = np.dtype(np.float32)
VISIBILITY_DTYPE = np.dtype(np.uint8)


class BlobRows(NamedTuple):
    """A ``blobs`` array decoded; field names as ``mocap.track2d.Observation2D``'s, so
    :func:`encode_blobs` takes either."""

    positions: NDArray[np.float64]  # (6, 2) px, NaN = not found
    visible: NDArray[np.bool_]  # (6,)
    occluded: NDArray[np.bool_]  # (6,)
    confidence: NDArray[np.float64]  # (6,)
    areas: NDArray[np.float64]  # (6,) px


class ViewRows(NamedTuple):
    """One camera's part of a ``views`` array decoded."""

    uv: NDArray[np.float64]  # (6, 2) px, NaN = unknown
    visible: NDArray[np.bool_]  # (6,)
    motion: NDArray[np.float64]  # (6, 2) px per frame, NaN = unknown
    frame: int  # the frame the prediction is for


class PoseRows(NamedTuple):
    """A ``pose`` array decoded; field names as ``mocap.pipeline.FrameResult``'s, so
    :func:`encode_pose` takes either."""

    points: NDArray[np.float64]  # (6, 3) m, reconstructed
    smoothed: NDArray[np.float64]  # (6, 3) m
    method: NDArray[np.int8]  # (6,) mocap.fusion.Method
    n_views: NDArray[np.int64]  # (6,)


def _checked(name: str, value: Any, shape: tuple[int | None, ...], kinds: str) -> NDArray[Any]:
    """``value`` as an array of ``shape`` (None = any length) and a dtype of one of
    ``kinds`` (numpy kind letters), else a ValueError that names the array and the fault."""
    arr = np.asarray(value)
    if arr.ndim != len(shape) or any(
            n is not None and n != m for n, m in zip(shape, arr.shape, strict=True)):
        want = ", ".join("C" if n is None else str(n) for n in shape)
        raise ValueError(f"{name}: expected shape ({want}), got {arr.shape}")
    if arr.dtype.kind not in kinds:
        raise ValueError(f"{name}: expected a {'/'.join(_KIND_NAMES[k] for k in kinds)} "
                         f"array, got dtype {arr.dtype}")
    return arr


_KIND_NAMES = {"f": "float", "u": "unsigned int", "i": "int", "b": "bool"}
_REAL = "fiub"


def _buffer(name: str, out: NDArray[Any], shape: tuple[int, ...], dtype: np.dtype[Any]) -> None:
    """Refuse an output buffer of the wrong shape or dtype (the config declares both)."""
    if out.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {out.shape}")
    if out.dtype != dtype:
        raise ValueError(f"{name}: expected dtype {dtype}, got {out.dtype}")


# --- blobs -------------------------------------------------------------------------------

def encode_blobs(observation: Any, out: NDArray[np.float32]) -> None:
    """Write a tracker's ``Observation2D`` (or :class:`BlobRows`) into a ``(6, 6)`` float32
    blobs buffer, in place."""
    _buffer("blobs", out, (N_POINTS, len(BLOB_COLUMNS)), BLOB_DTYPE)
    out[:, BLOB_UV] = np.asarray(observation.positions, dtype=np.float32)
    out[:, BLOB_VISIBLE] = np.asarray(observation.visible, dtype=np.float32)
    out[:, BLOB_OCCLUDED] = np.asarray(observation.occluded, dtype=np.float32)
    out[:, BLOB_CONFIDENCE] = np.asarray(observation.confidence, dtype=np.float32)
    out[:, BLOB_AREA] = np.asarray(observation.areas, dtype=np.float32)


def decode_blob_rows(blobs: NDArray[Any]) -> BlobRows:
    """A ``(6, 6)`` blobs array as :class:`BlobRows` (the inverse of :func:`encode_blobs`)."""
    arr = _checked("blobs", blobs, (N_POINTS, len(BLOB_COLUMNS)), _REAL).astype(np.float64)
    return BlobRows(arr[:, BLOB_UV].copy(), arr[:, BLOB_VISIBLE] > 0.5,
                    arr[:, BLOB_OCCLUDED] > 0.5, arr[:, BLOB_CONFIDENCE].copy(),
                    arr[:, BLOB_AREA].copy())


def decode_blobs(
    blobs: NDArray[Any] | None,
) -> tuple[NDArray[np.float64], NDArray[np.bool_], bool]:
    """A blobs buffer as ``(uv (6, 2), usable (6,), present)``; ``None`` (the camera's frame
    did not arrive) gives NaN, nothing usable, ``present=False``. Usable = visible, not
    occluded, finite -- as :func:`mocap.pipeline.observation_arrays`."""
    if blobs is None:
        return np.full((N_POINTS, 2), np.nan), np.zeros(N_POINTS, dtype=bool), False
    arr = _checked("blobs", blobs, (N_POINTS, len(BLOB_COLUMNS)), _REAL)
    arr = np.asarray(arr, dtype=np.float64)
    uv = arr[:, BLOB_UV].copy()
    usable = ((arr[:, BLOB_VISIBLE] > 0.5) & ~(arr[:, BLOB_OCCLUDED] > 0.5)
              & np.isfinite(uv).all(axis=1))
    return uv, usable, True


# --- predictions ---------------------------------------------------------------------------

def encode_predicted(points: NDArray[Any]) -> NDArray[np.float32]:
    """``(6, 3)`` predicted world points (metres, NaN = unknown) as the float32 ``predicted``
    async value."""
    return _checked("predicted", points, (N_POINTS, 3), _REAL).astype(PREDICTED_DTYPE)


def decode_predicted(value: Any) -> NDArray[np.float64]:
    """A ``predicted`` async value as ``(6, 3)`` float64 world points."""
    return np.asarray(_checked("predicted", value, (N_POINTS, 3), _REAL), dtype=np.float64)


def encode_visibility(visible: NDArray[Any]) -> NDArray[np.uint8]:
    """``(C, 6)`` predicted visibility per camera and point as the uint8 ``visibility``
    async value."""
    return _checked("visibility", visible, (None, N_POINTS), _REAL).astype(VISIBILITY_DTYPE)


def decode_visibility(value: Any, camera: int) -> NDArray[np.bool_] | None:
    """Camera ``camera``'s (0-based) row ``(6,)`` of a ``visibility`` async value; None when
    the table has no such camera (a smaller rig's integration node)."""
    table = _checked("visibility", value, (None, N_POINTS), _REAL)
    if not 0 <= camera < len(table):
        return None
    return table[camera].astype(bool)


# --- views ---------------------------------------------------------------------------------

def encode_views(views: Any, frame: int, motion: NDArray[Any] | None = None
                 ) -> NDArray[np.float64]:
    """A ``mocap.fusion.PredictedViews`` for frame ``frame`` as the ``(C, 6, 6)`` float64
    ``views`` array (``u, v`` px, NaN = unknown; ``visible`` 0/1; ``du, dv`` px per frame,
    from ``motion`` (C, 6, 2), NaN = unknown; the frame number)."""
    uv = _checked("views.uv", views.uv, (None, N_POINTS, 2), _REAL)
    c = uv.shape[0]
    visible = _checked("views.visible", views.visible, (c, N_POINTS), _REAL)
    out = np.empty((c, N_POINTS, len(VIEW_COLUMNS)), dtype=VIEWS_DTYPE)
    out[..., VIEW_UV] = uv
    out[..., VIEW_VISIBLE] = visible
    out[..., VIEW_MOTION] = np.nan if motion is None else _checked(
        "motion", motion, (c, N_POINTS, 2), _REAL)
    out[..., VIEW_FRAME] = float(frame)
    return out


def decode_views(views: NDArray[Any], camera: int) -> ViewRows:
    """Camera ``camera``'s (0-based) part of a ``views`` array as :class:`ViewRows`
    ``(uv (6, 2), visible (6,), motion (6, 2) px per frame, frame the prediction is for)``."""
    arr = _checked("views", views, (None, N_POINTS, len(VIEW_COLUMNS)), _REAL)
    if not 0 <= camera < arr.shape[0]:
        raise ValueError(f"views: no camera {camera + 1} in a prediction for {arr.shape[0]}")
    row = np.asarray(arr[camera], dtype=np.float64)
    return ViewRows(row[:, VIEW_UV].copy(), row[:, VIEW_VISIBLE] > 0.5,
                    row[:, VIEW_MOTION].copy(), int(row[0, VIEW_FRAME]))


# --- pose ----------------------------------------------------------------------------------

def encode_pose(result: Any, out: NDArray[np.float32]) -> None:
    """Write a ``FrameResult`` (or :class:`PoseRows`) into a ``(6, 8)`` float32 pose buffer,
    in place."""
    _buffer("pose", out, (N_POINTS, len(POSE_COLUMNS)), POSE_DTYPE)
    out[:, POSE_POINTS] = result.points
    out[:, POSE_SMOOTHED] = result.smoothed
    out[:, POSE_METHOD] = result.method
    out[:, POSE_N_VIEWS] = result.n_views


def decode_pose(pose: NDArray[Any]) -> PoseRows:
    """A ``(6, 8)`` pose array as :class:`PoseRows` (the inverse of :func:`encode_pose`)."""
    arr = np.asarray(_checked("pose", pose, (N_POINTS, len(POSE_COLUMNS)), _REAL),
                     dtype=np.float64)
    return PoseRows(arr[:, POSE_POINTS].copy(), arr[:, POSE_SMOOTHED].copy(),
                    arr[:, POSE_METHOD].astype(np.int8), arr[:, POSE_N_VIEWS].astype(np.int64))
