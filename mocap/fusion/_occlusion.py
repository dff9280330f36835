"""Occlusion prediction by reprojection with a Z-buffer (paper 3.3.5, "analysis by synthesis").

The predicted 3-D blobs (the six tracked points of the next frame) are modelled as spheres of
a set radius per point. A blob is *predicted visible* in a camera when its centre falls
inside the image and at least a set fraction of its in-image disk shows its own sphere,
i.e. wins the depth test (the Z-buffer comparison of the paper) against every other sphere
covering the same spot.

The depth test is not run on every pixel of a full-size buffer but on a fixed pattern of
sample points spread evenly over each blob's disk (a sunflower spiral, 32 points): the same
per-point nearest-surface rule, vectorised over all cameras and blobs at once, with the
visible fraction resolved to 1/32. Measured on the shared 2-core box for 6 cameras: ~0.7 ms
with the blobs alone (a rasterised 160x120 buffer took ~3.5 ms), ~4 ms with the figure's
56 occluder spheres; against the studio's ground-truth visibility (cross, turn, walk) the
figure raises the recall of occlusions from ~0.1 to ~0.5 at precision ~1.0 (3 instead of 4
spheres per part lose a third of the recall). 16 samples halve the cost with the same
recall, but the coarser fraction let hand labels swap in the ``cross`` motion again (hands
median 12-14 -> 100-130 mm), so 32 it is.
The trackers use the predicted 2-D positions for the initial labelling and keep the initial
ellipse as the boundary of a blob predicted occluded.

Cameras are :class:`mocap.geometry.Camera` objects (anything with ``size``, ``K``, ``R``,
``t`` and ``project``). World metres; image points in OpenCV pixels; depth is the camera-frame
Z in metres.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mocap.geometry import CameraGroup
from mocap.layout import POINT_NAMES

__all__ = ["DEFAULT_BLOB_RADII", "Occluders", "PredictedViews", "body_occluders", "predict_views"]

# Sphere radius (metres) standing in for each tracked point, in POINT_NAMES order:
# torso, head, left_hand, right_hand, left_foot, right_foot. The torso sphere is a rough stand-in
# for the trunk so that a hand behind the body is predicted hidden.
DEFAULT_BLOB_RADII: tuple[float, ...] = (0.16, 0.11, 0.05, 0.05, 0.06, 0.06)

# Spheres nearer than this to the camera plane (metres) are treated as behind the camera.
_MIN_DEPTH = 0.05
# Sample points per disk: a sunflower spiral fills the unit disk evenly.
_SAMPLES = 32
_GOLDEN = np.pi * (3.0 - np.sqrt(5.0))
_K = np.arange(_SAMPLES)
_UNIT_DISK = np.stack(
    [np.sqrt((_K + 0.5) / _SAMPLES) * np.cos(_K * _GOLDEN),
     np.sqrt((_K + 0.5) / _SAMPLES) * np.sin(_K * _GOLDEN)], axis=1,
)


@dataclass(frozen=True, slots=True)
class Occluders:
    """Extra spheres that can hide the blobs: the rest of the body (:func:`body_occluders`).

    Attributes:
        centers: ``(M, 3)`` world metres.
        radii: ``(M,)`` metres.
        owner: ``(M,)`` the tracked point whose own part the sphere belongs to (it never
            hides that point), or -1.
    """

    centers: NDArray[np.float64]
    radii: NDArray[np.float64]
    owner: NDArray[np.int64]


# Body parts that are a tracked point's own part (POINT_NAMES order: each bears its name).
_OWN_PARTS = POINT_NAMES


def body_occluders(model: Any, joints: Any, per_segment: int = 4) -> Occluders:
    """The fitted figure as spheres: ``per_segment`` along each of the model's 14 parts
    (capsules keep their radius; the head and torso ellipsoids taper towards their ends).

    Args:
        model: the ``mocap.body.BodyModel`` (its ``segments``).
        joints: the figure's ``mocap.body.Joints`` (or ``(J, 3)`` positions, metres).
        per_segment: spheres per part.
    """
    pos = np.asarray(getattr(joints, "positions", joints), dtype=np.float64)
    ia, ib, radii, owner = _sphere_table(model, per_segment)
    u = (np.arange(per_segment) + 0.5) / per_segment  # along a -> b
    a, b = pos[ia], pos[ib]  # (S, 3)
    c = (a[:, None, :] + u[None, :, None] * (b - a)[:, None, :]).reshape(-1, 3)
    keep = np.isfinite(c).all(axis=1)
    return Occluders(c[keep], radii[keep], owner[keep])


_SPHERES: dict[tuple[int, int], tuple[Any, tuple[NDArray[np.int64], NDArray[np.int64],
                                                  NDArray[np.float64], NDArray[np.int64]]]] = {}


def _sphere_table(model: Any, per_segment: int) -> tuple[
        NDArray[np.int64], NDArray[np.int64], NDArray[np.float64], NDArray[np.int64]]:
    """Per part of ``model`` its joint indices ``(S,)`` twice, and per sphere (part-major)
    its radius and owner ``(S * per_segment,)``: built once per model object (they depend
    on the model only, and the per-part loop cost ~0.4 ms a frame)."""
    key = (id(model), per_segment)
    cached = _SPHERES.get(key)
    if cached is not None and cached[0] is model:
        return cached[1]
    u = (np.arange(per_segment) + 0.5) / per_segment
    radii, owner = [], []
    for seg in model.segments:
        if seg.shape == "ellipsoid":
            radii.append(seg.radius * np.sqrt(np.maximum(1.0 - (2.0 * u - 1.0) ** 2, 0.1)))
        else:
            radii.append(np.full(per_segment, seg.radius))
        k = _OWN_PARTS.index(seg.name) if seg.name in _OWN_PARTS else -1
        owner.append(np.full(per_segment, k))
    table = (np.array([seg.ia for seg in model.segments], dtype=np.int64),
             np.array([seg.ib for seg in model.segments], dtype=np.int64),
             np.concatenate(radii).astype(np.float64), np.concatenate(owner).astype(np.int64))
    if len(_SPHERES) > 8:
        _SPHERES.clear()
    _SPHERES[key] = (model, table)
    return table


@dataclass(frozen=True, slots=True)
class PredictedViews:
    """What each camera is expected to see next frame.

    Attributes:
        uv: ``(C, P, 2)`` predicted image positions (pixels); NaN where the point is unknown
            or behind the camera.
        visible: ``(C, P)`` bool, True when the blob is predicted visible (not occluded, not
            outside the image).
        visible_fraction: ``(C, P)`` fraction of the blob's in-image disk that is front-most;
            0 where the blob is outside the image or unknown.
        radius_px: ``(C, P)`` projected sphere radius in pixels (NaN where unknown).
        depth: ``(C, P)`` camera-frame depth of the sphere centre in metres (NaN if unknown).
    """

    uv: NDArray[np.float64]
    visible: NDArray[np.bool_]
    visible_fraction: NDArray[np.float64]
    radius_px: NDArray[np.float64]
    depth: NDArray[np.float64]


def predict_views(
    cameras: Sequence[Any] | CameraGroup,
    points: ArrayLike,
    radii: ArrayLike | float = DEFAULT_BLOB_RADII,
    *,
    min_visible_fraction: float = 0.5,
    occluders: Occluders | None = None,
) -> PredictedViews:
    """Reproject predicted 3-D blobs into every camera with a depth test (module docstring).

    Args:
        cameras: the C cameras (``mocap.geometry.Camera``), or a ``CameraGroup`` (then
            projected all at once: the integrator passes its own).
        points: ``(P, 3)`` predicted world positions (metres); NaN rows are unknown.
        radii: sphere radius per point (metres), ``(P,)`` or one value.
        min_visible_fraction: a blob whose front-most share of its in-image disk is below this
            is predicted occluded.
        occluders: more spheres that can hide the blobs (e.g. the predicted figure's limbs
            and trunk, :func:`body_occluders`); without them only the blobs hide each other.

    Returns:
        :class:`PredictedViews`.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points: expected shape (P, 3), got {pts.shape}")
    n = len(pts)
    r_in = np.asarray(radii, dtype=np.float64)
    if r_in.ndim > 1 or (r_in.ndim == 1 and r_in.shape[0] != n):
        raise ValueError(f"radii: expected one value or shape ({n},), got {r_in.shape}")
    radius = np.broadcast_to(r_in, (n,)).astype(np.float64)
    if not 0.0 <= min_visible_fraction <= 1.0:
        raise ValueError(f"min_visible_fraction: expected in [0, 1], got {min_visible_fraction}")
    c = len(cameras)
    known = np.asarray(np.isfinite(pts).all(axis=1), dtype=bool)
    uv = np.full((c, n, 2), np.nan)
    depth = np.full((c, n), np.nan)
    focal = np.ones(c)
    size = np.zeros((c, 2))
    safe = np.where(known[:, None], pts, 0.0)
    if isinstance(cameras, CameraGroup):
        # All cameras at once (the same model per camera: one projection call, not six).
        z_all = cameras.depth(safe)
        front_all = known[None, :] & (z_all > _MIN_DEPTH)
        depth[front_all] = z_all[front_all]
        uv[front_all] = cameras.project(safe)[front_all]
        _, focal, size = _group_constants(cameras)
    else:
        for ci, cam in enumerate(cameras):
            K = np.asarray(cam.K, dtype=np.float64).reshape(3, 3)
            z = np.asarray(cam.depth(safe), dtype=np.float64)
            front = known & (z > _MIN_DEPTH)
            depth[ci, front] = z[front]
            if front.any():
                # The camera's own model (distortion included) for the centres; the radius
                # and the depth test use the pinhole focal length, fine for small
                # near-centre blobs.
                uv[ci, front] = np.asarray(cam.project(pts[front]),
                                           dtype=np.float64).reshape(-1, 2)
            focal[ci] = 0.5 * (K[0, 0] + K[1, 1])
            size[ci] = [float(v) for v in cam.size]
    ok = np.isfinite(depth) & np.isfinite(uv).all(axis=2)  # (C, P)
    with np.errstate(invalid="ignore", divide="ignore"):
        radius_px = np.where(ok, focal[:, None] * radius[None, :] / depth, np.nan)
    # Every sphere of the depth test: the blobs (own = themselves), then the occluders.
    s_uv, s_depth, s_rad, s_rad_px, s_own = uv, depth, radius, radius_px, np.arange(n)
    if occluders is not None and len(occluders.centers):
        o_uv, o_depth = _project_spheres(cameras, np.asarray(occluders.centers, np.float64))
        o_rad = np.asarray(occluders.radii, dtype=np.float64)
        with np.errstate(invalid="ignore", divide="ignore"):
            o_rad_px = focal[:, None] * o_rad[None, :] / o_depth
        s_uv = np.concatenate([uv, o_uv], axis=1)
        s_depth = np.concatenate([depth, o_depth], axis=1)
        s_rad = np.concatenate([radius, o_rad])
        s_rad_px = np.concatenate([radius_px, o_rad_px], axis=1)
        s_own = np.concatenate([s_own, np.asarray(occluders.owner, dtype=np.int64)])
    s_ok = np.isfinite(s_depth) & np.isfinite(s_uv).all(axis=2)  # (C, Q)
    # Sample points of every blob's disk: (C, P, S, 2) pixels.
    samples = uv[:, :, None, :] + radius_px[:, :, None, None] * _UNIT_DISK[None, None]
    w, h = size[:, 0][:, None, None], size[:, 1][:, None, None]
    in_image = ((samples[..., 0] >= -0.5) & (samples[..., 0] <= w - 0.5)
                & (samples[..., 1] >= -0.5) & (samples[..., 1] <= h - 0.5))  # (C, P, S)
    # For each sample of blob j and each sphere q: does q cover it, and how near is q there?
    # Only spheres whose image disk overlaps blob j's can cover one of its samples, and few
    # of the ~60 do: the test runs on those (camera, blob, sphere) triples alone (~10x less
    # work than every sample against every sphere).
    s_rpx = np.nan_to_num(s_rad_px, nan=-1.0)
    s_uv0 = np.nan_to_num(s_uv)
    between = np.nan_to_num(uv)[:, :, None, :] - s_uv0[:, None, :, :]
    # x*x + y*y, not a sum over the last axis of 2 (numpy's slowest reduction shape).
    gap = np.sqrt(between[..., 0] ** 2 + between[..., 1] ** 2)
    reach = np.nan_to_num(radius_px)[:, :, None] + s_rpx[:, None, :]
    kc, kj, kq = np.nonzero(ok[:, :, None] & s_ok[:, None, :] & (gap <= reach))
    offset = samples[kc, kj] - s_uv0[kc, kq][:, None, :]  # (K, S, 2)
    dist_px = np.sqrt(offset[..., 0] ** 2 + offset[..., 1] ** 2)  # (K, S)
    covers = dist_px <= s_rpx[kc, kq][:, None]
    d = np.nan_to_num(s_depth)[kc, kq][:, None]
    rho = dist_px * d / focal[kc][:, None]
    surface = d - np.sqrt(np.maximum(s_rad[kq][:, None] ** 2 - rho**2, 0.0))
    surface = np.where(covers, surface, np.inf)
    # Front-most surface per sample among blob j's own spheres and among the others; the
    # sample is j's when its own surface is in front (the own blob covers all its samples).
    mine = s_own[kq] == kj
    n_samples = samples.shape[2]
    front_own = np.full((c, n, n_samples), np.inf)
    front_other = np.full((c, n, n_samples), np.inf)
    if len(kc):
        # np.nonzero lists the triples sorted by (camera, blob): each blob's spheres are one
        # run, so the minima over them are one reduceat per kind (np.minimum.at, unbuffered
        # per element, cost ~3x as much); the same minima exactly.
        starts = np.flatnonzero(np.r_[True, (kc[1:] != kc[:-1]) | (kj[1:] != kj[:-1])])
        gc, gj = kc[starts], kj[starts]
        front_own[gc, gj] = np.minimum.reduceat(
            np.where(mine[:, None], surface, np.inf), starts, axis=0)
        front_other[gc, gj] = np.minimum.reduceat(
            np.where(mine[:, None], np.inf, surface), starts, axis=0)
    own = front_own <= front_other
    counted = in_image & ok[:, :, None]
    total = counted.sum(axis=-1)
    fraction = np.where(total > 0, (own & counted).sum(axis=-1) / np.maximum(total, 1), 0.0)
    centre_inside = ok & (uv[..., 0] >= -0.5) & (uv[..., 0] <= size[:, None, 0] - 0.5) & (
        uv[..., 1] >= -0.5) & (uv[..., 1] <= size[:, None, 1] - 0.5)
    visible = centre_inside & (fraction >= min_visible_fraction) & (fraction > 0)
    return PredictedViews(uv, np.asarray(visible, dtype=bool), fraction, radius_px, depth)


def _project_spheres(
    cameras: Sequence[Any] | CameraGroup, centers: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Pinhole projections ``(C, M, 2)`` and depths ``(C, M)`` of sphere centres (NaN when
    behind a camera); distortion is ignored for occluders."""
    c, m = len(cameras), len(centers)
    uv = np.full((c, m, 2), np.nan)
    depth = np.full((c, m), np.nan)
    if isinstance(cameras, CameraGroup):
        return _project_spheres_group(cameras, centers, uv, depth)
    for ci, cam in enumerate(cameras):
        K = np.asarray(cam.K, dtype=np.float64).reshape(3, 3)
        xc = np.asarray(cam.to_camera(centers), dtype=np.float64)
        front = xc[:, 2] > _MIN_DEPTH
        pix = xc[front] @ K.T
        uv[ci, front] = pix[:, :2] / pix[:, 2:3]
        depth[ci, front] = xc[front, 2]
    return uv, depth


_GROUPS: dict[int, tuple[CameraGroup, tuple[NDArray[np.float64], ...]]] = {}


def _group_constants(group: CameraGroup) -> tuple[NDArray[np.float64], ...]:
    """``(K (C, 3, 3), focal (C,), size (C, 2))`` of a group's cameras, gathered once per
    group object (the integrator passes the same group every frame)."""
    cached = _GROUPS.get(id(group))
    if cached is not None and cached[0] is group:
        return cached[1]
    K = np.stack([np.asarray(cam.K, dtype=np.float64).reshape(3, 3) for cam in group])
    focal = 0.5 * (K[:, 0, 0] + K[:, 1, 1])
    size = np.array([[float(v) for v in cam.size] for cam in group], dtype=np.float64)
    for arr in (K, focal, size):
        arr.setflags(write=False)
    if len(_GROUPS) > 8:
        _GROUPS.clear()
    _GROUPS[id(group)] = (group, (K, focal, size))
    return K, focal, size


def _project_spheres_group(
    group: CameraGroup, centers: NDArray[np.float64], uv: NDArray[np.float64],
    depth: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`_project_spheres` for all cameras of ``group`` at once (into ``uv``, ``depth``)."""
    Rt = group.extrinsics  # (C, 3, 4)
    K = _group_constants(group)[0]
    xc = np.einsum("cij,nj->cni", Rt[:, :, :3], centers) + Rt[:, None, :, 3]
    front = xc[..., 2] > _MIN_DEPTH
    pix = np.einsum("cij,cnj->cni", K, xc)
    with np.errstate(divide="ignore", invalid="ignore"):
        proj = pix[..., :2] / pix[..., 2:3]
    uv[front] = proj[front]
    depth[front] = xc[..., 2][front]
    return uv, depth
