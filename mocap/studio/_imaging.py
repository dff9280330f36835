"""Pixel formats and the camera's imaging chain: exposure, white balance, sensor noise.

Everything here works on 8-bit OpenCV images: BGR ``(H, W, 3) uint8`` and packed YUV 4:2:2
``(H, W, 2) uint8`` in YUYV byte order (``Y0 U Y1 V`` for each pair of pixels, i.e.
channel 0 is luma for every pixel, channel 1 alternates U on even columns and V on odd
columns). That is the 320x240 format of the paper's cameras and what ``cv2`` calls
``COLOR_BGR2YUV_YUYV`` (BT.601, limited range).

The per-camera look (:class:`CameraLook`) is applied *once* to the background and to each
body-part colour, never per pixel per frame; only the noise is added per frame, and it comes
from a precomputed table (:class:`NoiseTable`) so a frame costs two saturating adds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "CameraLook",
    "NoiseTable",
    "bgr_to_yuyv",
    "check_bgr",
    "check_yuyv",
    "random_look",
    "yuyv_to_bgr",
]


def _check_channels(image: NDArray[np.uint8], channels: int, kind: str, name: str) -> None:
    """Raise ``ValueError`` unless ``image`` is an ``(H, W, channels) uint8`` array."""
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim != 3 or (
        image.shape[2] != channels
    ):
        shape = getattr(image, "shape", None)
        dtype = getattr(image, "dtype", type(image).__name__)
        raise ValueError(f"{name}: expected (H, W, {channels}) uint8 {kind}, got {shape} {dtype}")


def check_bgr(image: NDArray[np.uint8], name: str = "image") -> None:
    """Raise ``ValueError`` unless ``image`` is an ``(H, W, 3) uint8`` array."""
    _check_channels(image, 3, "BGR", name)


def check_yuyv(image: NDArray[np.uint8], name: str = "image") -> None:
    """Raise ``ValueError`` unless ``image`` is an ``(H, W, 2) uint8`` array with even W."""
    _check_channels(image, 2, "YUYV", name)
    if image.shape[1] % 2:
        raise ValueError(f"{name}: YUYV needs an even width, got {image.shape[1]}")


def bgr_to_yuyv(bgr: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """Convert BGR ``(H, W, 3) uint8`` to packed YUYV ``(H, W, 2) uint8`` (BT.601).

    Chroma is shared by each horizontal pixel pair, so ``W`` must be even.
    """
    check_bgr(bgr, "bgr")
    if bgr.shape[1] % 2:
        raise ValueError(f"bgr: YUYV needs an even width, got {bgr.shape[1]}")
    out: Any = cv2.cvtColor(bgr, cv2.COLOR_BGR2YUV_YUYV)
    return out  # type: ignore[no-any-return]


def yuyv_to_bgr(yuyv: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """Convert packed YUYV ``(H, W, 2) uint8`` back to BGR ``(H, W, 3) uint8``."""
    check_yuyv(yuyv, "yuyv")
    out: Any = cv2.cvtColor(np.ascontiguousarray(yuyv), cv2.COLOR_YUV2BGR_YUYV)
    return out  # type: ignore[no-any-return]


@dataclass(frozen=True)
class CameraLook:
    """How one camera renders colour: exposure, white balance and noise.

    ``gain`` multiplies all channels (exposure/brightness); ``white_balance`` multiplies
    (B, G, R) on top of it; ``offset`` is a black level added after the gains (grey levels);
    ``noise_sigma`` is the standard deviation of the additive Gaussian sensor noise in grey
    levels (0 disables it).
    """

    gain: float = 1.0
    white_balance: tuple[float, float, float] = (1.0, 1.0, 1.0)
    offset: float = 0.0
    noise_sigma: float = 2.0

    def apply_color(self, bgr: tuple[float, float, float]) -> tuple[float, float, float]:
        """The colour a surface of linear colour ``bgr`` (0-255 scale) has in this camera."""
        wb = self.white_balance
        return tuple(  # type: ignore[return-value]
            float(np.clip(c * self.gain * w + self.offset, 0.0, 255.0))
            for c, w in zip(bgr, wb, strict=True)
        )

    def apply_image(self, bgr: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """Apply gains and offset to a whole BGR image (used once, for the background)."""
        check_bgr(bgr, "bgr")
        scale = np.asarray(self.white_balance, np.float32) * np.float32(self.gain)
        out = bgr.astype(np.float32) * scale + np.float32(self.offset)
        result: NDArray[np.uint8] = np.clip(np.rint(out), 0, 255).astype(np.uint8)
        return result


def random_look(rng: np.random.Generator, *, noise_sigma: float = 2.0) -> CameraLook:
    """A plausible camera-to-camera variation: +-15 % exposure, +-8 % per-channel balance."""
    gain = float(rng.uniform(0.85, 1.15))
    wb = rng.uniform(0.92, 1.08, size=3)
    wb = wb / wb[1]  # keep green as the reference channel, as camera AWB does
    return CameraLook(
        gain=gain,
        white_balance=(float(wb[0]), float(wb[1]), float(wb[2])),
        offset=float(rng.uniform(-4.0, 4.0)),
        noise_sigma=noise_sigma,
    )


class NoiseTable:
    """Precomputed Gaussian sensor noise, cheap to add to a frame.

    The table holds ``extra_rows`` more rows than the frame; frame ``t`` uses the window
    starting at a row chosen by a hash of ``t``, so consecutive frames get different noise
    without drawing random numbers per frame. Positive and negative parts are stored
    separately as ``uint8`` so adding is two saturating ``cv2`` operations.

    The noise is a deterministic function of ``(seed, frame)``.
    """

    def __init__(
        self,
        size: tuple[int, int],
        sigma: float,
        seed: int,
        *,
        extra_rows: int = 97,
    ) -> None:
        width, height = size
        self.size = (int(width), int(height))
        self.sigma = float(sigma)
        self._extra = int(extra_rows)
        rng = np.random.default_rng(seed)
        noise = rng.normal(0.0, self.sigma, size=(height + self._extra, width, 3))
        noise = np.clip(np.rint(noise), -255, 255)
        self._pos = np.ascontiguousarray(np.clip(noise, 0, 255).astype(np.uint8))
        self._neg = np.ascontiguousarray(np.clip(-noise, 0, 255).astype(np.uint8))
        self._seed = int(seed)

    def offset(self, frame: int) -> int:
        """Row offset of frame ``frame``'s noise window (a cheap integer hash)."""
        return ((int(frame) * 2654435761 + self._seed * 40503) >> 7) % self._extra

    def add(self, image: NDArray[np.uint8], frame: int) -> None:
        """Add this frame's noise to ``image`` (``(H, W, 3) uint8``) in place."""
        if self.sigma <= 0:
            return
        height = self.size[1]
        row = self.offset(frame)
        cv2.add(image, self._pos[row : row + height], dst=image)
        cv2.subtract(image, self._neg[row : row + height], dst=image)
