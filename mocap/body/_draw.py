"""Drawing the fitted body into an image through any camera (paper Fig. 17).

The camera is duck-typed: anything with ``project(X (N, 3)) -> (N, 2)`` OpenCV pixels
(``mocap.geometry.Camera`` among others). If it also has ``in_front(X) -> (N,) bool`` (and
``depth(X) -> (N,)``), parts behind it are skipped (and parts are painted far to near).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol

import cv2
import numpy as np
from numpy.typing import NDArray

from ._model import JOINT_INDEX, JOINT_NAMES, SEGMENTS, Joints, Segment

__all__ = ["Projector", "draw_body"]

Array = NDArray[np.float64]
Color = tuple[int, int, int]

# BGR: the subject's left in blue, right in red, head and torso in green (OpenCV order).
_SIDE_COLORS: dict[str, Color] = {"left": (230, 140, 40), "right": (40, 60, 230), "mid": (60, 200, 60)}
_SHIFT = 4  # sub-pixel bits for OpenCV drawing
_ONE = 1 << _SHIFT


class Projector(Protocol):
    """What :func:`draw_body` needs of a camera."""

    def project(self, X: Array) -> Array: ...


def _side(name: str) -> str:
    return "left" if name.startswith("left") else ("right" if name.startswith("right") else "mid")


def _fixed(p: Array) -> tuple[int, int]:
    return int(round(float(p[0]) * _ONE)), int(round(float(p[1]) * _ONE))


def _pixel_radius(camera: Projector, centres: Array, axis: Array, radius: float, uv: Array) -> Array:
    """Projected radius (pixels) of a sphere of ``radius`` metres at each of ``centres``
    (K, 3): the longest projection of four radii perpendicular to ``axis`` (within 8% of
    the true value whatever the view; needs nothing of the camera but ``project``)."""
    a = axis / (np.linalg.norm(axis) or 1.0)
    helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(a, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    dirs = [e1, e2, (e1 + e2) / math.sqrt(2), (e1 - e2) / math.sqrt(2)]
    probes = np.concatenate([centres + radius * d for d in dirs])
    px = np.asarray(camera.project(probes), dtype=np.float64).reshape(len(dirs), len(centres), 2)
    return np.nanmax(np.linalg.norm(px - uv[None], axis=2), axis=0)


def draw_body(
    image: NDArray[np.uint8],
    camera: Projector,
    joints: Joints | Array,
    *,
    segments: Sequence[Segment] = SEGMENTS,
    style: str = "capsules",
    color: Color | None = None,
    thickness: int = 2,
    joint_radius: int = 3,
    points: Array | None = None,
    point_color: Color = (0, 255, 255),
) -> NDArray[np.uint8]:
    """Draw the body ``joints`` (a :class:`Joints` or positions (J, 3) world metres) into
    ``image`` (H, W, 3) uint8 BGR, in place, and return it.

    ``style``: ``"capsules"`` (filled capsules/ellipsoids with the segments' radii, outlined)
    or ``"lines"`` (a line per segment). Joints are dots of ``joint_radius`` pixels (0 =
    none). ``color``: one BGR colour for everything (default: left blue, right red, centre
    green). ``points`` (6, 3): observed points to mark with crosses (NaN rows skipped).
    Parts with a NaN joint or behind the camera are skipped.
    """
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"image: expected (H, W, 3) uint8, got {image.shape} {image.dtype}")
    if style not in ("capsules", "lines"):
        raise ValueError(f"style: expected 'capsules' or 'lines', got {style!r}")
    pos = np.asarray(joints.positions if isinstance(joints, Joints) else joints, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3 or pos.shape[0] != len(JOINT_INDEX):
        raise ValueError(f"joints: expected positions ({len(JOINT_INDEX)}, 3), got {pos.shape}")
    visible = np.asarray(np.isfinite(pos).all(axis=1), dtype=bool)
    in_front = getattr(camera, "in_front", None)
    if in_front is not None and visible.any():
        visible[visible] &= np.asarray(in_front(pos[visible]), dtype=bool)
    uv = np.full((len(pos), 2), np.nan)
    if visible.any():
        uv[visible] = np.asarray(camera.project(pos[visible]), dtype=np.float64)
    visible &= np.isfinite(uv).all(axis=1)

    depth_of = getattr(camera, "depth", None)
    order = list(segments)
    if depth_of is not None and visible.any():
        depth = np.full(len(pos), np.nan)
        depth[visible] = np.asarray(depth_of(pos[visible]), dtype=np.float64)
        # Painter's algorithm: farthest part first (mean depth of its two joints).
        order.sort(key=lambda s: -float(np.nan_to_num(depth[s.ia] + depth[s.ib], nan=-np.inf)))

    for seg in order:
        ia, ib = JOINT_INDEX[seg.a], JOINT_INDEX[seg.b]
        if not (visible[ia] and visible[ib]):
            continue
        fill = color if color is not None else _SIDE_COLORS[_side(seg.name)]
        if style == "lines":
            cv2.line(image, _fixed(uv[ia]), _fixed(uv[ib]), fill, thickness, cv2.LINE_AA, _SHIFT)
            continue
        edge = tuple(int(0.5 * c) for c in fill)
        ends = pos[[ia, ib]]
        r_px = _pixel_radius(camera, ends, ends[1] - ends[0], seg.radius, uv[[ia, ib]])
        if not np.isfinite(r_px).all():
            continue
        if seg.shape == "ellipsoid":
            centre = 0.5 * (uv[ia] + uv[ib])
            half = 0.5 * float(np.linalg.norm(uv[ib] - uv[ia]))
            across = float(np.mean(r_px))
            d = uv[ib] - uv[ia]
            angle = math.degrees(math.atan2(float(d[1]), float(d[0])))
            axes = (int(round(max(half, across) * _ONE)), int(round(across * _ONE)))
            if half < across:  # seen end-on: the long axis is foreshortened below the radius
                axes = (int(round(across * _ONE)), int(round(across * _ONE)))
            cv2.ellipse(image, _fixed(centre), axes, angle, 0, 360, fill, -1, cv2.LINE_AA, _SHIFT)
            cv2.ellipse(image, _fixed(centre), axes, angle, 0, 360, edge, 1, cv2.LINE_AA, _SHIFT)
            continue
        _capsule(image, uv[ia], uv[ib], float(r_px[0]), float(r_px[1]), fill, edge)

    if joint_radius > 0:
        for i in np.flatnonzero(visible):
            name = JOINT_NAMES[i]
            fill = color if color is not None else _SIDE_COLORS[_side(name)]
            cv2.circle(image, _fixed(uv[i]), joint_radius * _ONE, (255, 255, 255), -1, cv2.LINE_AA, _SHIFT)
            cv2.circle(image, _fixed(uv[i]), max(1, joint_radius - 1) * _ONE, fill, -1, cv2.LINE_AA, _SHIFT)

    if points is not None:
        obs = np.asarray(points, dtype=np.float64)
        ok = np.asarray(np.isfinite(obs).all(axis=1), dtype=bool)
        if in_front is not None and ok.any():
            ok[ok] &= np.asarray(in_front(obs[ok]), dtype=bool)
        if ok.any():
            for p in np.asarray(camera.project(obs[ok]), dtype=np.float64):
                if np.isfinite(p).all():
                    cv2.drawMarker(image, (int(round(p[0])), int(round(p[1]))), point_color,
                                   cv2.MARKER_CROSS, 10, 2)
    return image


def _capsule(image: NDArray[np.uint8], a: Array, b: Array, ra: float, rb: float,
             fill: Color, edge: tuple[int, ...]) -> None:
    """A tapered capsule from pixel ``a`` (radius ``ra``) to ``b`` (radius ``rb``)."""
    d = b - a
    length = float(np.linalg.norm(d))
    for p, r in ((a, ra), (b, rb)):
        cv2.circle(image, _fixed(p), max(1, int(round(r * _ONE))), fill, -1, cv2.LINE_AA, _SHIFT)
    if length > 1e-9:
        n = np.array([-d[1], d[0]]) / length
        quad = np.array([a + ra * n, b + rb * n, b - rb * n, a - ra * n])
        cv2.fillConvexPoly(image, np.round(quad * _ONE).astype(np.int32), fill, cv2.LINE_AA, _SHIFT)
        for s in (1.0, -1.0):
            cv2.line(image, _fixed(a + s * ra * n), _fixed(b + s * rb * n), edge, 1, cv2.LINE_AA, _SHIFT)
