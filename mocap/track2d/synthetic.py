"""A small 2-D stand-in for the studio: a figure of ellipses on a textured background.

Used by the track2d tests and benchmark so they run without :mod:`mocap.studio`. The figure
has a skin-coloured head and hands, clothed torso and limbs, dark shoes, on a seeded
textured background, with sensor noise and an optional white-balance gain. Parts are drawn
anti-aliased at sub-pixel positions in depth order, so a hand in front of the face really
hides it. Ground truth: the six points (``mocap.body.POINT_NAMES`` order) as the centres of
the drawn ellipses, per-point visibility (the part itself is seen at its centre and at least
40 % of its pixels are unhidden),
and the skin and silhouette masks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from mocap.layout import N_POINTS, POINT_INDEX, POINT_NAMES

from ._frames import bgr_to_yuyv

__all__ = ["SceneFrame", "SyntheticScene"]

_SUB = 16  # cv2 drawing sub-pixel factor (shift=4)


@dataclass(frozen=True)
class SceneFrame:
    """One rendered frame and its ground truth.

    Attributes:
        bgr: ``(H, W, 3)`` uint8.
        yuyv: ``(H, W, 2)`` uint8.
        points: ``(6, 2)`` float pixel positions of the six points.
        visible: ``(6,)`` bool.
        skin: ``(H, W)`` bool, pixels mostly covered by skin.
        silhouette: ``(H, W)`` bool, pixels mostly covered by the figure.
        axes: ``(6, 2)`` semi-axes (pixels) of each point's ellipse.
    """

    bgr: NDArray[np.uint8]
    yuyv: NDArray[np.uint8]
    points: NDArray[np.float64]
    visible: NDArray[np.bool_]
    skin: NDArray[np.bool_]
    silhouette: NDArray[np.bool_]
    axes: NDArray[np.float64]


class SyntheticScene:
    """A seeded scene; :meth:`render` draws frame ``t`` of a simple periodic motion.

    Args:
        seed: randomness of background, colours and noise.
        size: ``(width, height)``.
        noise: sensor noise standard deviation (grey levels).
        gain: per-channel (B, G, R) white balance / brightness gain.
        motion: ``"wave"`` (hands circle beside the body) or ``"cross"`` (the right hand
            passes in front of the face, the hands cross).
    """

    def __init__(
        self,
        seed: int = 0,
        size: tuple[int, int] = (320, 240),
        *,
        noise: float = 2.0,
        gain: tuple[float, float, float] = (1.0, 1.0, 1.0),
        motion: str = "wave",
    ) -> None:
        self.size = size
        self.noise = noise
        self.gain = gain
        self.motion = motion
        self._rng = np.random.default_rng(seed)
        w, h = size
        rng = np.random.default_rng(seed + 1000)
        tex = rng.normal(0, 1, (h // 8 + 1, w // 8 + 1, 3)).astype(np.float32)
        tex_big = np.asarray(cv2.resize(tex, (w, h), interpolation=cv2.INTER_CUBIC), np.float32)
        base = rng.uniform(70, 150, 3)
        bg = np.asarray(base + 25 * tex_big, np.float32)
        for _ in range(6):  # some furniture: boxes of grey-green-blue colours
            x0, y0 = int(rng.integers(0, w - 40)), int(rng.integers(0, h - 40))
            colour = [float(v) for v in rng.uniform([60, 60, 30], [200, 170, 120])]
            cv2.rectangle(bg, (x0, y0), (x0 + int(rng.integers(20, 80)), y0 + 30), colour, -1)
        self.background = np.clip(bg, 0, 255).astype(np.float32)
        tone = rng.uniform(0.8, 1.1)
        self.skin_bgr = np.array([115, 145, 205]) * tone
        self.cloth_bgr = rng.uniform([90, 30, 20], [200, 90, 70])
        self.leg_bgr = rng.uniform([40, 40, 40], [90, 80, 60])
        self.shoe_bgr = np.array([30.0, 30.0, 35.0])

    def empty(self) -> NDArray[np.uint8]:
        """An empty frame (background plus noise), BGR."""
        return self._finish(self.background.copy())

    def _finish(self, img: NDArray[np.float32]) -> NDArray[np.uint8]:
        img = img * np.asarray(self.gain, np.float32)
        img = img + self._rng.normal(0, self.noise, img.shape).astype(np.float32)
        return np.clip(img + 0.5, 0, 255).astype(np.uint8)

    def pose(self, t: int) -> dict[str, tuple[float, float, float, float, float]]:
        """Ellipses ``(cx, cy, ax, ay, angle_deg)`` per part at frame ``t``."""
        w, h = self.size
        ph = 2 * math.pi * t / 60.0
        cx = w / 2 + 20 * math.sin(ph / 3)
        cy = h / 2 + 8
        torso = (cx, cy, 20.0, 34.0, 0.0)
        head = (cx + 2 * math.sin(ph), cy - 52, 11.0, 13.0, 0.0)
        if self.motion == "cross":
            # The right hand sweeps across the face (twice a cycle), the left across the body.
            rh = (cx + 34 * math.sin(ph), cy - 51 + 10 * (1 - math.cos(2 * ph)), 5.5, 6.5, 20.0)
            lh = (cx - 30 * math.sin(ph), cy + 5 - 10 * math.cos(ph), 5.5, 6.5, -20.0)
        else:
            rh = (cx - 42 - 8 * math.cos(ph), cy - 10 + 28 * math.sin(ph), 5.5, 6.5, 20.0)
            lh = (cx + 42 + 8 * math.cos(ph * 1.3), cy - 5 - 24 * math.sin(ph * 1.3), 5.5, 6.5, -20.0)
        step = 6 * math.sin(ph)
        lf = (cx + 12 + step, cy + 92 - max(0.0, 5 * math.sin(ph)), 8.0, 4.0, 0.0)
        rf = (cx - 12 - step, cy + 92 - max(0.0, -5 * math.sin(ph)), 8.0, 4.0, 0.0)
        return {"torso": torso, "head": head, "left_hand": lh, "right_hand": rh,
                "left_foot": lf, "right_foot": rf}

    def points(self, t: int) -> NDArray[np.float64]:
        """The six ground-truth points ``(6, 2)`` at frame ``t`` (no rendering)."""
        p = self.pose(t)
        return np.array([p[n][:2] for n in _NAMES], np.float64)

    def render(self, t: int) -> SceneFrame:
        """Frame ``t`` with its ground truth."""
        w, h = self.size
        p = self.pose(t)
        img = self.background.copy()
        owner = np.full((h, w), -1, np.int16)  # which point's part covers the pixel
        silhouette = np.zeros((h, w), np.float32)
        skin = np.zeros((h, w), np.float32)
        tcx, tcy = p["torso"][:2]
        shoulders = {"left_hand": (tcx + 17, tcy - 26), "right_hand": (tcx - 17, tcy - 26)}
        hips = {"left_foot": (tcx + 10, tcy + 28), "right_foot": (tcx - 10, tcy + 28)}
        parts: list[tuple[str, int, NDArray[np.float64], Any]] = []
        # Draw order = depth order, back to front.
        for name in ("left_foot", "right_foot"):
            parts.append(("line", -1, self.leg_bgr, (hips[name], p[name][:2], 11)))
            parts.append(("ellipse", _idx(name), self.shoe_bgr, p[name]))
        parts.append(("ellipse", 0, self.cloth_bgr, p["torso"]))
        parts.append(("ellipse", 1, self.skin_bgr, p["head"]))
        for name in ("left_hand", "right_hand"):
            parts.append(("line", -1, self.cloth_bgr * 0.85, (shoulders[name], p[name][:2], 8)))
            parts.append(("ellipse", _idx(name), self.skin_bgr, p[name]))
        for kind, idx, colour, geom in parts:
            cov = np.zeros((h, w), np.uint8)
            if kind == "ellipse":
                ex, ey, ax, ay, ang = geom
                cv2.ellipse(cov, (round(ex * _SUB), round(ey * _SUB)),
                            (round(ax * _SUB), round(ay * _SUB)), ang, 0, 360, 255, -1,
                            cv2.LINE_AA, 4)
                shade = 1.0 - 0.25 * np.clip((np.arange(h) - ey) / (ay + 1e-6), -1, 1)
            else:
                (x0, y0), (x1, y1), thick = geom
                cv2.line(cov, (round(x0 * _SUB), round(y0 * _SUB)),
                         (round(x1 * _SUB), round(y1 * _SUB)), 255, thick, cv2.LINE_AA, 4)
                shade = np.ones(h)
            a = cov.astype(np.float32)[:, :, None] / 255.0
            colour_img = (np.asarray(colour, np.float32)[None, None, :]
                          * shade.astype(np.float32)[:, None, None])
            img = img * (1 - a) + colour_img * a
            a2 = a[:, :, 0]
            silhouette = silhouette * (1 - a2) + a2
            is_skin = idx in (1, 2, 3)
            skin = skin * (1 - a2) + (a2 if is_skin else 0)
            owner[a2 >= 0.5] = idx
        points = np.array([p[n][:2] for n in _NAMES], np.float64)
        axes = np.array([p[n][2:4] for n in _NAMES], np.float64)
        visible = np.zeros(N_POINTS, bool)
        for i, n in enumerate(_NAMES):
            ex, ey, ax, ay, _ = p[n]
            full = math.pi * ax * ay
            cx_i = min(max(int(round(ex)), 0), w - 1)
            cy_i = min(max(int(round(ey)), 0), h - 1)
            visible[i] = owner[cy_i, cx_i] == i and np.count_nonzero(owner == i) >= 0.4 * full
        bgr = self._finish(img)
        return SceneFrame(bgr, bgr_to_yuyv(bgr), points, visible, skin >= 0.5,
                          silhouette >= 0.5, axes)


_NAMES = POINT_NAMES


def _idx(name: str) -> int:
    return POINT_INDEX[name]
