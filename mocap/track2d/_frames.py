"""Camera frame formats: YUV422 (YUYV) as the cameras deliver it, and BGR.

A camera frame is either

* YUYV (YUV 4:2:2, packed): shape ``(H, W, 2)`` uint8, as OpenCV's ``COLOR_YUV2BGR_YUYV``
  expects it (``Y0 U Y1 V`` for each pair of pixels), or
* BGR: shape ``(H, W, 3)`` uint8, OpenCV's channel order.

Everything in :mod:`mocap.track2d` works on BGR internally; :func:`to_bgr` converts once per
frame (about 0.1 ms for 320x240).
"""

from __future__ import annotations

from typing import cast

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = ["bgr_to_yuyv", "to_bgr"]

_U8 = NDArray[np.uint8]  # subscripted once: at runtime each subscription costs ~10 us


def to_bgr(frame: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """Return ``frame`` as a BGR image ``(H, W, 3)`` uint8.

    ``frame`` is YUYV ``(H, W, 2)`` (converted) or BGR ``(H, W, 3)`` (returned as is, no
    copy). Raises ``ValueError`` for any other shape or dtype.
    """
    if not isinstance(frame, np.ndarray) or frame.dtype != np.uint8 or frame.ndim != 3:
        raise ValueError(
            "frame: expected (H, W, 2) YUYV or (H, W, 3) BGR uint8, got "
            f"{getattr(frame, 'shape', None)} {getattr(frame, 'dtype', type(frame).__name__)}"
        )
    channels = frame.shape[2]
    if channels == 3:
        return frame
    if channels == 2:
        if frame.shape[1] % 2:
            raise ValueError(f"frame: YUYV width must be even, got shape {frame.shape}")
        return cast(_U8, cv2.cvtColor(frame, cv2.COLOR_YUV2BGR_YUYV))
    raise ValueError(f"frame: expected 2 (YUYV) or 3 (BGR) channels, got shape {frame.shape}")


def bgr_to_yuyv(bgr: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """Convert a BGR image ``(H, W, 3)`` uint8 (even width) to YUYV ``(H, W, 2)`` uint8."""
    if bgr.dtype != np.uint8 or bgr.ndim != 3 or bgr.shape[2] != 3 or bgr.shape[1] % 2:
        raise ValueError(f"bgr: expected (H, W, 3) uint8 with even W, got {bgr.shape} {bgr.dtype}")
    return cast(_U8, cv2.cvtColor(bgr, cv2.COLOR_BGR2YUV_YUYV))
