"""The static studio background: a round room (tiled floor, panelled wall, ceiling).

The room is one 3-D scene shared by all cameras, so neighbouring views show the same wall
panels and floor tiles from their own viewpoint (background subtraction then has the same
job as in a real lab). Each camera's background is ray-traced once per pixel with numpy when
the studio is built (a few milliseconds per view) and cached; per frame the renderer only
copies it.

Geometry (world frame, metres, Z up): floor ``z = 0`` inside a vertical cylindrical wall of
radius ``room_radius`` centred on the origin, up to ``wall_height``; a flat ceiling above.
Colours are deliberately away from skin chromaticity (greys, blue-greys, greens) with some
texture so the background is not flat. Lens distortion is ignored for the background (it
carries no ground truth).
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from mocap.geometry.camera import Camera

__all__ = ["render_background"]

# Wall panel colours (BGR, linear 0-255): blue-greys, greens, a pale grey, a teal.
_PANEL_COLORS = np.array(
    [
        [150, 140, 125],
        [170, 160, 150],
        [120, 135, 110],
        [165, 150, 110],
        [140, 150, 140],
        [180, 175, 170],
        [130, 120, 100],
        [150, 160, 120],
    ],
    dtype=np.float32,
)
_POSTER_COLORS = np.array(
    [[200, 90, 40], [60, 140, 60], [40, 40, 40], [210, 210, 210], [170, 60, 120]],
    dtype=np.float32,
)


def _hash01(a: NDArray[np.int64], b: NDArray[np.int64], seed: int) -> NDArray[np.float32]:
    """Deterministic pseudo-random value in [0, 1) per integer cell ``(a, b)``."""
    h = (a * 73856093) ^ (b * 19349663) ^ (seed * 83492791)
    h = (h ^ (h >> 13)) * 1274126177
    h = h ^ (h >> 16)
    return ((h & 0xFFFF).astype(np.float32)) / np.float32(65536.0)


def _lowfreq(shape: tuple[int, int], rng: np.random.Generator, cells: int) -> NDArray[np.float32]:
    """Smooth noise in about [-1, 1], ``shape`` = (rows, cols)."""
    small = rng.uniform(-1.0, 1.0, size=(cells, cells)).astype(np.float32)
    out = np.asarray(
        cv2.resize(small, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC), np.float32
    )
    return out


_CACHE: dict[tuple[object, ...], NDArray[np.uint8]] = {}
_CACHE_SIZE = 32  # ~7 MB at 320x240: a few studios' worth of rigs


def render_background(
    camera: Camera,
    *,
    seed: int = 0,
    room_radius: float = 5.0,
    wall_height: float = 3.0,
) -> NDArray[np.uint8]:
    """The empty room as seen by ``camera``: BGR ``(h, w, 3) uint8``, before the camera look.

    ``seed`` picks the wall layout (panel colours, posters) and must be the same for every
    camera of a studio so they all see one room. The camera must be inside the room.
    Results are cached per (camera geometry, seed, room) and returned read-only.
    """
    key = (camera.size, camera.K.tobytes(), camera.R.tobytes(), camera.t.tobytes(), int(seed),
           float(room_radius), float(wall_height))
    cached = _CACHE.get(key)
    if cached is None:
        cached = _render(camera, seed, room_radius, wall_height)
        cached.setflags(write=False)
        if len(_CACHE) >= _CACHE_SIZE:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = cached
    return cached


def _render(
    camera: Camera, seed: int, room_radius: float, wall_height: float
) -> NDArray[np.uint8]:
    w, h = camera.size
    center = camera.center
    if float(np.hypot(center[0], center[1])) >= room_radius:
        raise ValueError(
            f"render_background: camera {camera.name!r} at {center.round(3).tolist()} is "
            f"outside the room (radius {room_radius} m)"
        )
    # Per-pixel world ray directions (pinhole model).
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    Kinv = np.linalg.inv(camera.K)
    pix = np.stack([u, v, np.ones_like(u)], axis=-1)
    d = (pix @ Kinv.T) @ camera.R  # camera ray → world (R.T @ d per pixel)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    cx, cy, cz = center
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]

    # Wall hit: |c_xy + s d_xy| = room_radius, the positive root (camera is inside).
    a = dx * dx + dy * dy
    b = 2.0 * (cx * dx + cy * dy)
    c = cx * cx + cy * cy - room_radius**2
    with np.errstate(divide="ignore", invalid="ignore"):
        s_wall = (-b + np.sqrt(np.maximum(b * b - 4 * a * c, 0.0))) / (2.0 * a)
        s_floor = np.where(dz < 0, -cz / dz, np.inf)
        s_ceil = np.where(dz > 0, (wall_height - cz) / dz, np.inf)
    s_wall = np.where(a > 1e-12, s_wall, np.inf)
    s = np.minimum(np.minimum(s_wall, s_floor), s_ceil)
    px = cx + s * dx
    py = cy + s * dy
    pz = cz + s * dz
    is_floor = s == s_floor
    is_ceil = (s == s_ceil) & ~is_floor
    is_wall = ~is_floor & ~is_ceil

    rng = np.random.default_rng(seed)
    img = np.zeros((h, w, 3), np.float32)

    # Floor: 0.5 m grey tiles with per-tile variation and dark grout lines.
    tx = np.floor(px / 0.5).astype(np.int64)
    ty = np.floor(py / 0.5).astype(np.int64)
    tile = _hash01(tx, ty, seed)
    base = 95.0 + 40.0 * tile
    fx = px / 0.5 - tx
    fy = py / 0.5 - ty
    grout = (np.minimum(np.minimum(fx, 1 - fx), np.minimum(fy, 1 - fy)) < 0.03).astype(np.float32)
    floor = base[..., None] * np.array([1.02, 1.0, 0.96], np.float32)
    floor = floor * (1.0 - 0.45 * grout[..., None])

    # Wall: 24 vertical panels with seeded colours, a dark skirting board, some posters.
    theta = np.arctan2(py, px)
    panel = np.floor((theta + np.pi) / (2 * np.pi) * 24).astype(np.int64) % 24
    panel_color = _PANEL_COLORS[rng.integers(0, len(_PANEL_COLORS), size=24)][panel]
    wall = panel_color * (0.9 + 0.2 * _hash01(panel, np.zeros_like(panel), seed + 1))[..., None]
    frac = (theta + np.pi) / (2 * np.pi) * 24 - np.floor((theta + np.pi) / (2 * np.pi) * 24)
    seam = (np.minimum(frac, 1 - frac) < 0.02).astype(np.float32)
    wall = wall * (1.0 - 0.3 * seam[..., None])
    skirting = pz < 0.12
    wall[skirting] = (60.0, 60.0, 65.0)
    n_posters = 6
    angles = rng.uniform(-np.pi, np.pi, n_posters)
    for i in range(n_posters):
        half_w = rng.uniform(0.08, 0.16)  # radians of arc
        z0 = rng.uniform(1.0, 1.6)
        z1 = z0 + rng.uniform(0.4, 0.8)
        dtheta = np.angle(np.exp(1j * (theta - angles[i])))
        inside = (np.abs(dtheta) < half_w) & (pz > z0) & (pz < z1) & is_wall
        color = _POSTER_COLORS[rng.integers(0, len(_POSTER_COLORS))]
        stripes = 0.85 + 0.15 * (np.floor(pz * 20) % 2)
        wall[inside] = (color * stripes[inside][:, None]).astype(np.float32)

    ceiling = np.full((h, w, 3), (205.0, 205.0, 200.0), np.float32)
    img = np.where(is_floor[..., None], floor, np.where(is_ceil[..., None], ceiling, wall))

    # Gentle light fall-off with distance and a little smooth texture: not a flat colour.
    dist = np.sqrt((px - cx) ** 2 + (py - cy) ** 2 + (pz - cz) ** 2)
    shade = np.clip(1.1 - 0.04 * dist, 0.7, 1.1).astype(np.float32)
    texture = 1.0 + 0.06 * _lowfreq((h, w), rng, 12)
    img = img * (shade * texture)[..., None]
    img = cv2.GaussianBlur(img.astype(np.float32), (3, 3), 0.6)
    out: NDArray[np.uint8] = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    return out
