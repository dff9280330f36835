"""Background subtraction: the person's silhouette and bounding box (paper 3.3.1).

The model is a per-pixel background colour (the median of empty frames, or a running median
kept up to date while tracking) and a per-pixel threshold derived from the sensor noise seen
while learning. A pixel is foreground when the sum over B, G, R of ``|frame - background|``
exceeds its threshold.

Robustness:

* *Sensor noise*: the threshold is ``max(min_threshold, k * noise)`` per pixel, where
  ``noise`` is a robust (MAD) estimate of the per-pixel spread of the channel sum; a 3x3
  opening removes isolated false pixels and a closing fills small holes.
* *Mild lighting change* (global brightness or white balance): before differencing, the
  background is scaled by a per-channel gain, the median of ``frame / background`` over a
  sparse grid of pixels; as long as the person covers less than half the frame the median is
  decided by background pixels.

The silhouette is the largest connected foreground component plus nearby smaller ones (a
hand separated from the body by a thin gap), so background clutter far away is ignored
(components are found at half resolution; within the person's box the full-resolution
foreground is kept as is).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from ._cv import column_medians, compare, components, u8
from ._frames import to_bgr

__all__ = ["BackgroundModel", "Silhouette"]

_KERNEL3 = cv2.getStructuringElement(cv2.MORPH_RECT, (3, 3))
_KERNEL5 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
_SQUARE5 = cv2.getStructuringElement(cv2.MORPH_RECT, (5, 5))


def _grid(image: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """The pixels of a 10-px grid from (3, 3), ``(N, 3)`` in raster order."""
    return image[3::10, 3::10].reshape(-1, 3)


@dataclass(frozen=True)
class Silhouette:
    """The foreground of one frame.

    Attributes:
        mask: ``(H, W)`` uint8, 255 on the person, 0 elsewhere.
        bbox: ``(x, y, w, h)`` in pixels (OpenCV convention, ``x`` column, ``y`` row) of the
            person's bounding box, or ``None`` when nothing was found.
        area: number of silhouette pixels.
    """

    mask: NDArray[np.uint8]
    bbox: tuple[int, int, int, int] | None
    area: int


class BackgroundModel:
    """Per-pixel background colour and threshold for one camera.

    Args:
        background: ``(H, W, 3)`` uint8 BGR background image.
        noise: per-pixel noise of the channel sum, ``(H, W)`` float (grey levels), or a
            scalar for all pixels.
        k: threshold in multiples of ``noise``.
        min_threshold: lowest threshold on the channel-sum difference (grey levels), which
            also absorbs compression artefacts and small residual lighting changes.
        min_area: smallest silhouette (pixels) that counts as a person.
        update_every: the running median moves every ``update_every``-th call of
            :meth:`update` (one grey level per step), which amortises its cost.
    """

    def __init__(
        self,
        background: NDArray[np.uint8],
        noise: NDArray[np.floating] | float = 3.0,
        *,
        k: float = 4.0,
        min_threshold: float = 30.0,
        min_area: int = 150,
        update_every: int = 4,
    ) -> None:
        bg = to_bgr(np.ascontiguousarray(background))
        self.background: NDArray[np.uint8] = bg.copy()
        h, w = bg.shape[:2]
        noise_arr = np.broadcast_to(np.asarray(noise, dtype=np.float32), (h, w))
        self.k = float(k)
        self.min_threshold = float(min_threshold)
        self.min_area = int(min_area)
        self.update_every = max(1, int(update_every))
        self._noise = noise_arr.astype(np.float32)
        self.threshold: NDArray[np.uint8] = np.clip(
            np.maximum(self.min_threshold, self.k * self._noise), 0, 255
        ).astype(np.uint8)
        self._calls = 0
        self.last_gain: tuple[float, float, float] = (1.0, 1.0, 1.0)
        # The background's side of the gains on that grid, kept until the background moves.
        self._grid_of: NDArray[np.uint8] | None = None
        self._grid_bg = np.empty((0, 3), np.float32)

    @property
    def size(self) -> tuple[int, int]:
        """Image size ``(width, height)``."""
        return (self.background.shape[1], self.background.shape[0])

    @classmethod
    def learn(cls, frames: Sequence[NDArray[np.uint8]], **kwargs: float) -> BackgroundModel:
        """Learn the model from empty frames (YUYV or BGR, all the same size).

        The background is the per-pixel median; the noise is 1.4826 times the median
        absolute deviation of the channel sum (a robust standard deviation). With a single
        frame the noise defaults to 3 grey levels.
        """
        if len(frames) == 0:
            raise ValueError("frames: need at least one empty frame to learn the background")
        stack = np.stack([to_bgr(np.asarray(f)) for f in frames])
        if stack.shape[0] == 1:
            return cls(stack[0], 3.0, **kwargs)  # type: ignore[arg-type]
        median = np.median(stack, axis=0).astype(np.uint8)
        total = stack.astype(np.int16).sum(axis=3)
        med_total = median.astype(np.int16).sum(axis=2)
        mad = np.median(np.abs(total - med_total), axis=0).astype(np.float32)
        return cls(median, 1.4826 * mad + 0.5, **kwargs)  # type: ignore[arg-type]

    def _gain(self, bgr: NDArray[np.uint8]) -> tuple[float, float, float]:
        # A 10-px grid from (3, 3): about 770 samples for 320x240, plenty for a median of
        # gains (a strided view: no index arrays).
        if self._grid_of is not self.background:
            self._grid_of = self.background
            self._grid_bg = _grid(self.background).astype(np.float32) + 1.0
        f = _grid(bgr).astype(np.float32) + 1.0
        g = column_medians(f / self._grid_bg)
        return (float(g[0]), float(g[1]), float(g[2]))

    def subtract(self, frame: NDArray[np.uint8]) -> Silhouette:
        """Silhouette of ``frame`` (YUYV ``(H, W, 2)`` or BGR ``(H, W, 3)`` uint8)."""
        bgr = to_bgr(frame)
        if bgr.shape != self.background.shape:
            raise ValueError(
                f"frame: expected {self.background.shape[:2]} images, got {bgr.shape[:2]}"
            )
        gain = self._gain(bgr)
        self.last_gain = gain
        if max(abs(g - 1.0) for g in gain) > 0.015:
            bg = cv2.multiply(self.background, (gain[0], gain[1], gain[2], 0.0))
        else:
            bg = self.background
        diff = cv2.split(cv2.absdiff(bgr, bg))
        # The channel sum, saturating at 255: in uint8 (saturating adds of non-negative
        # values saturate like the sum), 6x cheaper than cv2.transform's float pass.
        total = cv2.add(cv2.add(diff[0], diff[1]), diff[2])
        fg = compare(total, self.threshold, cv2.CMP_GT)
        # A 3x3 opening, then a 3x3 closing: erode, dilate, dilate, erode, where the two
        # dilations are one by 5x5 (square kernels add up; the same mask, one pass less).
        fg = u8(cv2.erode(fg, _KERNEL3))
        fg = u8(cv2.dilate(fg, _SQUARE5))
        fg = u8(cv2.erode(fg, _KERNEL3))
        return self._largest(fg)

    def _largest(self, fg: NDArray[np.uint8]) -> Silhouette:
        # Components are found at half resolution (four times cheaper; the person is far
        # larger than a pixel pair), the mask and box are then taken at full resolution.
        small = np.ascontiguousarray(fg[::2, ::2])
        n, _, stats, _ = components(small, 8)
        if n <= 1:
            return Silhouette(np.zeros_like(fg), None, 0)
        areas = stats[1:, cv2.CC_STAT_AREA]
        best = int(np.argmax(areas)) + 1
        if 4 * stats[best, cv2.CC_STAT_AREA] < self.min_area:
            return Silhouette(np.zeros_like(fg), None, 0)
        rows = stats.tolist()  # plain ints: the loop below runs over every speck
        x, y, w, h = rows[best][:4]
        # Keep smaller parts that lie close to the main body (within a tenth of its height).
        margin = max(2, h // 10)
        keep = [rows[best]]
        for i in range(1, n):
            xi, yi, wi, hi, area = rows[i]
            if i == best or area < 3:
                continue
            if (
                xi <= x + w + margin
                and xi + wi >= x - margin
                and yi <= y + h + margin
                and yi + hi >= y - margin
            ):
                keep.append(rows[i])
        img_h, img_w = fg.shape
        x0 = max(2 * min(r[0] for r in keep) - 2, 0)
        y0 = max(2 * min(r[1] for r in keep) - 2, 0)
        x1 = min(2 * max(r[0] + r[2] for r in keep) + 2, img_w)
        y1 = min(2 * max(r[1] + r[3] for r in keep) + 2, img_h)
        mask = np.zeros_like(fg)
        roi = fg[y0:y1, x0:x1]
        mask[y0:y1, x0:x1] = roi
        bx, by, bw, bh = cv2.boundingRect(roi)
        area = int(cv2.countNonZero(roi))
        if area == 0:
            return Silhouette(np.zeros_like(fg), None, 0)
        return Silhouette(mask, (x0 + bx, y0 + by, bw, bh), area)

    def update(self, frame: NDArray[np.uint8], silhouette: Silhouette | None = None) -> None:
        """Move the running median one grey level toward ``frame`` outside the person.

        Pixels under ``silhouette`` (dilated by a few pixels) are left alone so the person
        is not learnt into the background. Only every ``update_every``-th call does work.
        """
        self._calls += 1
        if self._calls % self.update_every:
            return
        bgr = to_bgr(frame)
        bg = self.background
        # One grey level toward the frame, in uint8 throughout (no int16 copies): +1 where
        # the frame is brighter, -1 where darker, nothing under the dilated person.
        up = compare(bgr, bg, cv2.CMP_GT)
        down = compare(bgr, bg, cv2.CMP_LT)
        if silhouette is not None and silhouette.area:
            keep_out = cv2.dilate(silhouette.mask, _KERNEL5, iterations=2)
            free = cv2.cvtColor(cv2.bitwise_not(keep_out), cv2.COLOR_GRAY2BGR)
            up = u8(cv2.bitwise_and(up, free))
            down = u8(cv2.bitwise_and(down, free))
        self.background = u8(cv2.subtract(cv2.add(bg, up & 1), down & 1))
