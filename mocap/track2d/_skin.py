"""Parametric skin colour model (paper 3.3.1, eqs. 1-2).

Eq. 1 models the colour of skin as a function of its intensity ``i``: each channel is a
quadratic in ``i`` without constant term,

    R = R2 i^2 + R1 i,   G = G2 i^2 + G1 i,   B = B2 i^2 + B1 i,

with ``i = (r + g + b) / 3`` (grey levels 0-255) of the observed pixel ``(r, g, b)``. The six
coefficients are fitted by least squares to labelled skin pixels. Eq. 2 compares the
observed colour with the model colour at the same intensity in normalised rg,

    error = (r^ - R^)^2 + (g^ - G^)^2,   r^ = r / (r + g + b),   R^ = R / (R + G + B), ...

and a pixel is skin when ``error < threshold``. The *skin likelihood* used by the
separability of eq. 4 is ``p(skin) = 2 ** (-error / threshold)``: 1 on the model curve,
exactly 0.5 at the threshold, so "likelihood > 0.5" is the eq. 2 test. Pixels darker than
``min_intensity`` (their chromaticity is noise) have likelihood 0.

For speed the likelihood of every colour is tabulated once (7 bits per channel, 2 MiB,
evaluated at bin centres), so classifying a region is one table look-up per pixel.

Files are TOML::

    # mocap skin colour model (eqs. 1-2)
    [skin]
    R = [R2, R1]
    G = [G2, G1]
    B = [B2, B1]
    threshold = 0.0015
    min_intensity = 25.0
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from ._frames import to_bgr

__all__ = ["SkinModel", "SkinReport"]

_BITS = 7
_SHIFT = 8 - _BITS


@dataclass(frozen=True)
class SkinReport:
    """Hit and false-alarm rates of a skin model on labelled images.

    ``hit_rate`` = skin pixels classified as skin / skin pixels (bright enough to be
    classified at all); ``false_alarm_rate`` = non-skin pixels classified as skin /
    non-skin pixels.
    """

    hit_rate: float
    false_alarm_rate: float
    skin_pixels: int
    other_pixels: int

    def __str__(self) -> str:
        return (
            f"hit rate {100 * self.hit_rate:.2f}% of {self.skin_pixels} skin pixels, "
            f"false alarms {100 * self.false_alarm_rate:.3f}% of {self.other_pixels} others"
        )


@dataclass(frozen=True)
class SkinModel:
    """Eq. 1 coefficients and the eq. 2 threshold.

    Attributes:
        coefficients: ``(R2, R1, G2, G1, B2, B1)``; channel values in grey levels for
            intensity ``i`` in grey levels.
        threshold: eq. 2 error threshold (normalised-rg units, squared).
        min_intensity: pixels with ``(r + g + b) / 3`` below this are never skin.
    """

    coefficients: tuple[float, float, float, float, float, float]
    threshold: float = 0.0015
    min_intensity: float = 25.0
    _lut: NDArray[np.uint8] | None = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if len(self.coefficients) != 6:
            raise ValueError(f"coefficients: expected 6 values, got {len(self.coefficients)}")
        if not self.threshold > 0:
            raise ValueError(f"threshold: must be > 0, got {self.threshold}")
        object.__setattr__(self, "coefficients", tuple(float(c) for c in self.coefficients))
        object.__setattr__(self, "_lut", None)  # built on first use (~0.1 s)

    # -- eq. 1 / eq. 2 ----------------------------------------------------------------
    def model_rgb(self, intensity: NDArray[np.floating] | float) -> NDArray[np.float64]:
        """Model colour ``(..., 3)`` as (R, G, B) at ``intensity`` (eq. 1)."""
        i = np.asarray(intensity, dtype=np.float64)[..., None]
        c = np.asarray(self.coefficients).reshape(3, 2)
        return c[:, 0] * i * i + c[:, 1] * i  # type: ignore[no-any-return]

    def error(self, bgr: NDArray[np.number]) -> NDArray[np.float64]:
        """Eq. 2 error of each pixel of ``bgr`` ``(..., 3)`` (B, G, R order), same leading shape."""
        px = np.asarray(bgr, dtype=np.float64)
        r, g, b = px[..., 2], px[..., 1], px[..., 0]
        s = np.maximum(r + g + b, 1e-6)
        model = self.model_rgb(s / 3.0)
        ms = np.maximum(model.sum(axis=-1), 1e-6)
        dr = r / s - model[..., 0] / ms
        dg = g / s - model[..., 1] / ms
        return dr * dr + dg * dg  # type: ignore[no-any-return]

    def _build_lut(self) -> NDArray[np.uint8]:
        n = 1 << _BITS
        centres = np.arange(n, dtype=np.float32) * (1 << _SHIFT) + (1 << _SHIFT) / 2
        # The model chromaticity depends on the intensity only: tabulate it per channel sum.
        sums = centres[:, None, None] + centres[None, :, None] + centres[None, None, :]
        model = self.model_rgb(sums / 3.0).astype(np.float32)
        ms = np.maximum(model.sum(axis=-1), 1e-6)
        mr, mg = model[..., 0] / ms, model[..., 1] / ms  # indexed [r, g, b]
        dr = centres[:, None, None] / sums - mr
        dg = centres[None, :, None] / sums - mg
        lik = np.exp2(-(dr * dr + dg * dg) / np.float32(self.threshold))
        lik[sums / 3.0 < self.min_intensity] = 0.0
        return (lik * 255.0 + 0.5).astype(np.uint8).ravel()

    # -- classification -----------------------------------------------------------------
    def likelihood(self, bgr: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """Skin likelihood of each pixel of ``bgr`` ``(H, W, 3)`` uint8, scaled to 0-255.

        255 is ``p(skin) = 1``; a value above 127 means the pixel passes eq. 2.
        """
        if bgr.dtype != np.uint8 or bgr.ndim != 3 or bgr.shape[2] != 3:
            raise ValueError(f"bgr: expected (H, W, 3) uint8, got {bgr.shape} {bgr.dtype}")
        lut = self._lut
        if lut is None:
            lut = self._build_lut()
            object.__setattr__(self, "_lut", lut)
        q = (bgr >> _SHIFT).astype(np.int32)
        idx = (q[:, :, 2] << (2 * _BITS)) | (q[:, :, 1] << _BITS) | q[:, :, 0]
        return lut[idx]

    def classify(self, bgr: NDArray[np.uint8]) -> NDArray[np.bool_]:
        """Boolean skin mask ``(H, W)`` of ``bgr`` ``(H, W, 3)`` uint8 (eq. 2 test)."""
        return self.likelihood(bgr) > 127  # type: ignore[no-any-return]

    # -- fitting ------------------------------------------------------------------------
    @classmethod
    def fit(
        cls,
        images: Sequence[NDArray[np.uint8]],
        masks: Sequence[NDArray[np.generic]],
        *,
        hit_rate: float = 0.97,
        min_intensity: float = 25.0,
    ) -> SkinModel:
        """Fit eq. 1 by least squares to the pixels where ``masks`` are non-zero.

        ``images`` are YUYV or BGR frames, ``masks`` ``(H, W)`` arrays (non-zero = skin).
        The threshold is the ``hit_rate`` quantile of the eq. 2 error over the training
        skin pixels. Saturated and too dark pixels are left out of the fit.
        """
        # Boundary pixels mix skin with whatever is next to it; leave them out of the fit.
        skin, _ = _labelled_pixels(images, masks, erode=True)
        s = skin.astype(np.float64)
        i = s.sum(axis=1) / 3.0
        ok = (i >= min_intensity) & (s.max(axis=1) < 255)
        if ok.sum() < 20:
            raise ValueError(
                f"masks: need at least 20 usable skin pixels to fit eq. 1, got {int(ok.sum())}"
            )
        s, i = s[ok], i[ok]
        design = np.stack([i * i, i], axis=1)
        coef: list[float] = []
        for channel in (2, 1, 0):  # R, G, B
            sol, *_ = np.linalg.lstsq(design, s[:, channel], rcond=None)
            coef.extend(float(v) for v in sol)
        probe = cls(tuple(coef), 1.0, min_intensity)  # type: ignore[arg-type]
        err = probe.error(s)
        threshold = float(np.quantile(err, hit_rate))
        return cls(tuple(coef), max(threshold, 1e-6), min_intensity)  # type: ignore[arg-type]

    def evaluate(
        self, images: Sequence[NDArray[np.uint8]], masks: Sequence[NDArray[np.generic]]
    ) -> SkinReport:
        """Hit and false-alarm rates against labelled ``images``/``masks`` (see :meth:`fit`)."""
        hits = n_skin = fas = n_other = 0
        for image, mask in zip(images, masks, strict=True):
            bgr = to_bgr(np.asarray(image))
            m = np.asarray(mask) != 0
            if m.shape != bgr.shape[:2]:
                raise ValueError(f"masks: shape {m.shape} does not match image {bgr.shape[:2]}")
            is_skin = self.classify(bgr)
            hits += int(np.count_nonzero(is_skin & m))
            n_skin += int(np.count_nonzero(m))
            fas += int(np.count_nonzero(is_skin & ~m))
            n_other += int(np.count_nonzero(~m))
        return SkinReport(hits / max(n_skin, 1), fas / max(n_other, 1), n_skin, n_other)

    # -- files ----------------------------------------------------------------------------
    def to_toml(self) -> str:
        """The model as TOML text (see the module docstring)."""
        c = self.coefficients
        return (
            "# mocap skin colour model (paper eqs. 1-2): channel = c2 * i^2 + c1 * i,\n"
            "# i = (r + g + b) / 3 in grey levels; skin when the normalised-rg error < threshold\n"
            "[skin]\n"
            f"R = [{c[0]!r}, {c[1]!r}]\n"
            f"G = [{c[2]!r}, {c[3]!r}]\n"
            f"B = [{c[4]!r}, {c[5]!r}]\n"
            f"threshold = {self.threshold!r}\n"
            f"min_intensity = {self.min_intensity!r}\n"
        )

    def save(self, path: str | Path) -> None:
        """Write the model to ``path`` as TOML."""
        Path(path).write_text(self.to_toml())

    @classmethod
    def load(cls, path: str | Path) -> SkinModel:
        """Read a model written by :meth:`save`; ``ValueError`` names a missing/bad field."""
        p = Path(path)
        try:
            data = tomllib.loads(p.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{p}: not valid TOML: {exc}") from exc
        table = data.get("skin")
        if not isinstance(table, dict):
            raise ValueError(f"{p}: missing [skin] table")
        coef: list[float] = []
        for key in ("R", "G", "B"):
            pair = table.get(key)
            if not (isinstance(pair, list) and len(pair) == 2):
                raise ValueError(f"{p}: skin.{key}: expected [c2, c1], got {pair!r}")
            coef.extend(float(v) for v in pair)
        try:
            threshold = float(table["threshold"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{p}: skin.threshold: missing or not a number") from exc
        min_intensity = float(table.get("min_intensity", 25.0))
        if not math.isfinite(threshold) or threshold <= 0:
            raise ValueError(f"{p}: skin.threshold: must be > 0, got {threshold}")
        return cls(tuple(coef), threshold, min_intensity)  # type: ignore[arg-type]


def _labelled_pixels(
    images: Sequence[NDArray[np.uint8]],
    masks: Sequence[NDArray[np.generic]],
    *,
    erode: bool = False,
) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    """BGR pixels ``(N, 3)`` under the masks and ``(M, 3)`` outside them.

    With ``erode`` the masks lose their one-pixel rim first (unless that empties them).
    """
    if len(images) != len(masks):
        raise ValueError(f"masks: got {len(masks)} masks for {len(images)} images")
    if not images:
        raise ValueError("images: need at least one labelled image")
    skin, other = [], []
    for image, mask in zip(images, masks, strict=True):
        bgr = to_bgr(np.asarray(image))
        m = np.asarray(mask)
        if m.ndim == 3:
            m = m[..., 0]
        if m.shape != bgr.shape[:2]:
            raise ValueError(f"masks: shape {m.shape} does not match image {bgr.shape[:2]}")
        inside = m != 0
        if erode:
            core = cv2.erode(inside.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
            if core.any():
                inside = core
        skin.append(bgr[inside])
        other.append(bgr[m == 0])
    return np.concatenate(skin), np.concatenate(other)
