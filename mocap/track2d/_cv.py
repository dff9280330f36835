"""Thin typed wrappers over the few OpenCV calls whose stubs are narrower than OpenCV.

OpenCV accepts a Python scalar as the second operand of ``cv2.compare`` and returns plain
numpy arrays; its type stubs say otherwise. Keeping the casts here keeps the rest typed.
"""

from __future__ import annotations

from typing import Any, cast

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = ["compare", "u8"]

# Subscripting NDArray at runtime is slow (typing checks); do it once.
_U8 = NDArray[np.uint8]


def compare(a: NDArray[Any], b: float | NDArray[Any], op: int) -> NDArray[np.uint8]:
    """``cv2.compare``: 255 where ``a op b`` holds, else 0 (same shape as ``a``)."""
    return cast(_U8, cv2.compare(a, b, op))  # type: ignore[call-overload, arg-type]


def u8(a: Any) -> NDArray[np.uint8]:
    """An OpenCV result known to be uint8, typed as such (no copy)."""
    return cast(_U8, a)
