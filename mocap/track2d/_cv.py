"""Thin typed wrappers over the few OpenCV calls whose stubs are narrower than OpenCV, and
``np.median`` by one partition.

OpenCV accepts a Python scalar as the second operand of ``cv2.compare`` and returns plain
numpy arrays; its type stubs say otherwise. Keeping the casts here keeps the rest typed.
``np.median`` checks for NaN and goes through several layers of Python before its one
partition; on the 2-core EPYC that is ~40 us of a ~15 us job, several times a frame.
"""

from __future__ import annotations

from typing import Any, cast

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = ["column_medians", "compare", "components", "median", "nonzero_xy", "u8"]

# Subscripting NDArray at runtime is slow (typing checks); do it once.
_U8 = NDArray[np.uint8]
_I32 = NDArray[np.int32]
_F64 = NDArray[np.float64]


def compare(a: NDArray[Any], b: float | NDArray[Any], op: int) -> NDArray[np.uint8]:
    """``cv2.compare``: 255 where ``a op b`` holds, else 0 (same shape as ``a``)."""
    return cast(_U8, cv2.compare(a, b, op))  # type: ignore[call-overload, arg-type]


def components(
    mask: NDArray[np.uint8], connectivity: int = 8
) -> tuple[int, NDArray[np.int32], NDArray[np.int32], NDArray[np.float64]]:
    """``cv2.connectedComponentsWithStats(mask, connectivity=...)``: the same labels, stats
    and centroids (the labelling algorithms number the components alike, in raster order),
    8-connected by Grana's block-based algorithm. OpenCV 5.1's default for 32-bit labels
    (Spaghetti) takes ~100 us on a 160x120 mask with a person in it on the 2-core EPYC,
    Grana's ~35 us: the difference is in the statistics pass over the background."""
    algorithm = cv2.CCL_GRANA if connectivity == 8 else cv2.CCL_DEFAULT
    n, labels, stats, centroids = cv2.connectedComponentsWithStatsWithAlgorithm(
        mask, connectivity, cv2.CV_32S, algorithm)
    return int(n), cast(_I32, labels), cast(_I32, stats), cast(_F64, centroids)


def nonzero_xy(mask: NDArray[np.uint8]) -> NDArray[np.int32]:
    """``(N, 2)`` int32 ``(x, y)`` of the non-zero pixels of a 2-D uint8 ``mask`` in raster
    order: ``np.stack(np.nonzero(mask)[::-1], axis=1)``, by ``cv2.findNonZero`` (~6 us for
    4,500 pixels of a 130x70 mask on the 2-core EPYC, against ~30 us for ``np.nonzero``)."""
    found = cv2.findNonZero(mask)
    if found is None:
        return np.zeros((0, 2), np.int32)
    return cast(_I32, found.reshape(-1, 2))


def u8(a: Any) -> NDArray[np.uint8]:
    """An OpenCV result known to be uint8, typed as such (no copy)."""
    return cast(_U8, a)


def median(values: NDArray[Any]) -> float:
    """``float(np.median(values))`` of a non-empty 1-D array without NaN (the same value:
    the middle one, or the mean of the two middle ones)."""
    n = len(values)
    hi = n // 2
    if n % 2:
        return float(np.partition(values, hi)[hi])
    part = np.partition(values, (hi - 1, hi))
    return float((part[hi - 1] + part[hi]) / 2)


def column_medians(values: NDArray[Any]) -> NDArray[Any]:
    """``np.median(values, axis=0)`` of an ``(N, K)`` array, N >= 1, without NaN (the same
    values, in the array's dtype)."""
    rows = np.ascontiguousarray(values.T)
    n = rows.shape[1]
    hi = n // 2
    if n % 2:
        return np.partition(rows, hi, axis=1)[:, hi]  # type: ignore[no-any-return]
    part = np.partition(rows, (hi - 1, hi), axis=1)
    return (part[:, hi - 1] + part[:, hi]) / rows.dtype.type(2)  # type: ignore[no-any-return]
