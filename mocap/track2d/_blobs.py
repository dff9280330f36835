"""Skin blobs: initial labelling and the deformable ellipse (paper 3.3.2-3.3.3, eqs. 3-4).

A blob starts as a Gaussian ``e = (mu, Sigma)`` and is refined by a local deformation ``d(s)``
of its ellipse, ``p(s) = e(s) + d(s)`` (eq. 3):

1. *Initial labelling*: every skin pixel in the bounding box goes to the blob whose predicted
   2-D position is nearest (within a gate); the pixels of each blob give ``(mu', Sigma')``.
2. *Boundary search*: ``n_points`` points are placed on the ellipse ``mu' + 2 sqrt(Sigma')``
   (the rim of a uniformly filled ellipse lies at two standard deviations). At each point a
   window ``W`` of ``2 * half_window`` samples along the outward normal (three lines wide)
   slides over offsets ``d`` in ``[-search, search]``; the separability of eq. 4,

       J = 1 / | N_W / 2 - sum_W p(skin) + eps |,

   is largest where half the window is skin, i.e. on the skin boundary. Eq. 4's side
   condition (``sum n > 0``: the skin lies on the side toward ``mu'``) is enforced by
   requiring the inner half to hold clearly more skin than the outer half; where no offset
   qualifies, the point stays on the initial ellipse. A circular 3-point median removes
   single outliers.
3. *Position*: the centroid (and covariance, area) of the skin pixels inside the deformed
   contour.

All coordinates here are ROI-local OpenCV pixels ``(x, y)`` as float.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "BlobEstimate",
    "deform_ellipse",
    "deform_ellipses",
    "ellipse_points",
    "initial_labelling",
    "moments_in_contour",
]

_SUB = 16  # sub-pixel factor for cv2.fillPoly (shift=4)
_FLIP_X = np.array([-1.0, 1.0])  # (a, b) * _FLIP_X = (-a, b)
_PIXEL_VAR = np.eye(2) / 12.0  # variance of a unit square pixel


@dataclass(frozen=True)
class BlobEstimate:
    """One blob's result: ``mean`` ``(2,)``, ``cov`` ``(2, 2)`` px^2, ``area`` px, ``contour``
    ``(M, 2)`` px, ``edge_fraction`` (share of contour points that found a boundary)."""

    mean: NDArray[np.float64]
    cov: NDArray[np.float64]
    area: float
    contour: NDArray[np.float32]
    edge_fraction: float


def initial_labelling(
    xy: NDArray[np.floating],
    predicted: NDArray[np.floating],
    gate: NDArray[np.floating],
    covariances: NDArray[np.floating] | None = None,
) -> NDArray[np.intp]:
    """Label points ``xy`` ``(N, 2)`` with the index of the nearest ``predicted`` ``(K, 2)``.

    Nearness is Euclidean, or, with ``covariances`` ``(K, 2, 2)`` (the blobs' last shapes),
    the Gaussian cost ``(x - mu)^T Sigma^-1 (x - mu) + log det Sigma`` so that a small blob
    (a hand) in front of a large one (the face) keeps about its own size instead of half the
    skin between them. A point farther than ``gate[k]`` (px, Euclidean) from the chosen
    prediction, or whose predictions are all NaN, gets ``-1``. Returns ``(N,)`` labels.
    """
    if len(xy) == 0 or len(predicted) == 0:
        return np.full(len(xy), -1, np.intp)
    pred = np.asarray(predicted, np.float64)
    dx = xy[:, 0:1] - pred[None, :, 0]
    dy = xy[:, 1:2] - pred[None, :, 1]
    d2 = dx * dx + dy * dy
    d2[np.isnan(d2)] = np.inf
    if covariances is None:
        cost = d2
    else:
        # Closed-form 2x2 inverse and determinant (no LAPACK calls, no einsum).
        cov = np.asarray(covariances, np.float64)
        a, b, c = cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1]
        det = a * c - b * b
        maha = (c * dx * dx - 2.0 * b * dx * dy + a * dy * dy) / det
        cost = np.where(np.isfinite(d2), maha + np.log(det)[None, :], np.inf)
    labels = np.argmin(cost, axis=1)
    rows = np.arange(len(xy))
    labels[~np.isfinite(cost[rows, labels])] = -1
    best = d2[rows, np.maximum(labels, 0)]
    labels[best > np.asarray(gate)[np.maximum(labels, 0)] ** 2] = -1
    return labels


def ellipse_points(
    mean: NDArray[np.floating], cov: NDArray[np.floating], n: int, scale: float = 2.0
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``n`` points on the ellipse ``scale``-sigma of ``(mean, cov)`` and their outward normals.

    Returns ``(points (n, 2), normals (n, 2) unit, axes (2,))``; semi-axes (major first)
    are at least 1.5 px.
    """
    mx, my, a0, a1, cp, sp = _ellipse_frame(mean, cov, scale)
    circle = _circle(n)  # (n, 2) cos, sin
    # On (n, 2) arrays, in the same order of operations as per coordinate (same values,
    # half the numpy calls): x = mean_x + cp lx - sp ly, y = mean_y + sp lx + cp ly.
    axes = np.array([a0, a1])
    local = circle * axes
    points = (np.array([mx, my]) + local[:, :1] * (cp, sp)
              + local[:, 1:] * (-sp, cp))
    grad = circle / axes
    norm = np.sqrt((grad * grad).sum(axis=1))[:, None]
    normals = (grad[:, :1] * (cp, sp) + grad[:, 1:] * (-sp, cp)) / norm
    return points, normals, axes


@functools.lru_cache(maxsize=8)
def _circle(n: int) -> NDArray[np.float64]:
    theta = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    return np.stack([np.cos(theta), np.sin(theta)], axis=1)


class _Window(NamedTuple):
    """The constant arrays of :func:`deform_ellipses` for one (points, search, half-window)."""

    u: NDArray[np.float64]  # (1, 1, k, 1) sample offsets along the normal
    lines: NDArray[np.float64]  # (1, 3, 1) the three lines across it
    offsets: NDArray[np.int64]  # (2 d + 1,) candidate boundary offsets
    tie: NDArray[np.float64]  # the tie-break toward the initial ellipse
    ends: NDArray[np.int64]  # (3 m,) each window's start, middle and end in the profile
    trio: NDArray[np.intp]  # (n_points, 3) previous, own and next contour point


@functools.lru_cache(maxsize=64)
def _window_geometry(n_points: int, d_max: int, h: int) -> _Window:
    k = 2 * (d_max + h)
    offsets = np.arange(-d_max, d_max + 1)
    return _Window(
        u=(np.arange(k, dtype=np.float64) - (d_max + h) + 0.5)[None, None, :, None],
        lines=np.array([-1.0, 0.0, 1.0])[None, :, None],
        offsets=offsets,
        tie=1e-3 * np.abs(offsets),
        ends=np.concatenate([offsets + d_max, offsets + d_max + h, offsets + d_max + 2 * h]),
        trio=np.stack([(np.arange(n_points) - 1) % n_points, np.arange(n_points),
                       (np.arange(n_points) + 1) % n_points], axis=1),
    )


@functools.lru_cache(maxsize=256)
def _reach_masks(searches: tuple[int, ...], d_max: int, h: int
                 ) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """For blobs searching ``searches`` px within a common ``d_max``: ``(B, 1, 2 (d_max +
    h))`` 1 on the samples each blob's own search takes, 0 elsewhere, and ``(B, 1,
    2 d_max + 1)`` the offsets it would not try."""
    k = 2 * (d_max + h)
    own = np.array([[d_max - d <= j < d_max + d + 2 * h for j in range(k)] for d in searches])
    tried = np.array([[abs(o) <= d for o in range(-d_max, d_max + 1)] for d in searches])
    return own[:, None, :].astype(np.float32), ~tried[:, None, :]


def deform_ellipse(
    likelihood: NDArray[np.float32],
    mean: NDArray[np.floating],
    cov: NDArray[np.floating],
    *,
    n_points: int = 24,
    half_window: int = 3,
    search: int | None = None,
    min_contrast: float = 0.35,
    eps: float = 0.05,
) -> tuple[NDArray[np.float32], float]:
    """Deformed contour of the blob ``(mean, cov)`` on ``likelihood`` (eq. 4).

    Args:
        likelihood: ``(H, W)`` float32 skin likelihood in ``[0, 1]`` (ROI).
        mean, cov: the initial ellipse (ROI px).
        n_points: contour points.
        half_window: samples on each side of the candidate boundary (``N_W / 2``).
        search: largest offset tried along each normal (px); default from the ellipse size.
        min_contrast: the inner half must hold at least this much more skin (mean
            likelihood) than the outer half for a boundary to count.
        eps: eq. 4's epsilon, in window-mean units.

    Returns ``(contour (n_points, 2) float32, fraction of points that found a boundary)``.
    """
    return deform_ellipses([likelihood], [mean], [cov], n_points=n_points,
                           half_window=half_window, search=search,
                           min_contrast=min_contrast, eps=eps)[0]


def deform_ellipses(
    likelihoods: Sequence[NDArray[np.float32]],
    means: Sequence[NDArray[np.floating]],
    covs: Sequence[NDArray[np.floating]],
    *,
    n_points: int = 24,
    half_window: int = 3,
    search: int | None = None,
    min_contrast: float = 0.35,
    eps: float = 0.05,
) -> list[tuple[NDArray[np.float32], float]]:
    """:func:`deform_ellipse` of several blobs at once (blob ``b`` on ``likelihoods[b]``):
    the same contours to the bit, in one pass of array operations for all of them instead
    of one each (a blob's work is a few dozen operations on arrays of a few hundred
    elements, so their count is the cost).

    Every blob is searched to the largest blob's reach; the samples beyond a blob's own
    reach are zeroed before the running sums (so its sums are those of its own samples)
    and the offsets beyond it are not candidates.
    """
    h = int(half_window)
    n_blobs = len(means)
    # ellipse_points of every blob at once, on (B, n) x and y planes in its order of
    # operations (the same values): the eigen decomposition per blob in Python scalars,
    # then x = mean_x + lx cp - ly sp, y = mean_y + lx sp + ly cp and the normals.
    scal = np.array([_ellipse_frame(mean, cov) for mean, cov in zip(means, covs, strict=True)])  # (B, 6)
    mx, my, a0, a1, cp, sp = (scal[:, c : c + 1] for c in range(6))
    circle = _circle(n_points)
    cos, sin = circle[:, 0], circle[:, 1]
    lx, ly = cos * a0, sin * a1
    px = mx + lx * cp + ly * -sp
    py = my + lx * sp + ly * cp
    gx, gy = cos / a0, sin / a1
    norm = np.sqrt(gx * gx + gy * gy)
    nx = (gx * cp + gy * -sp) / norm
    ny = (gx * sp + gy * cp) / norm
    if search is None:
        # Python scalars: np.clip on a scalar costs more than the rest of this line.
        searches = tuple(min(max(round(0.6 * ((e[2] + e[3]) / 2) + 2), 4), 12)
                         for e in scal.tolist())
    else:
        searches = (int(search),) * n_blobs
    d_max = max(searches)
    k = 2 * (d_max + h)
    g = _window_geometry(n_points, d_max, h)
    # Sample positions (B, n_points, 3 lines, k) along each normal, three lines wide, as
    # x and y maps: the line through point p at l px across its normal n is
    # p + l (-n_y, n_x), sampled at p + l (-n_y, n_x) + u n.
    lines, u = g.lines[..., 0], g.u[0, 0, :, 0]  # (1, 3), (k,)
    base_x = px[:, :, None] + lines * (ny * -1.0)[:, :, None]  # (B, n, 3)
    base_y = py[:, :, None] + lines * nx[:, :, None]
    map_x = (base_x[..., None] + u * nx[:, :, None, None]).astype(np.float32)
    map_y = (base_y[..., None] + u * ny[:, :, None, None]).astype(np.float32)
    samples = np.empty((n_blobs, n_points * 3, k), np.float32)
    for b, lik in enumerate(likelihoods):
        cv2.remap(lik, map_x[b].reshape(n_points * 3, k), map_y[b].reshape(n_points * 3, k),
                  cv2.INTER_LINEAR, dst=samples[b], borderMode=cv2.BORDER_CONSTANT,
                  borderValue=0.0)
    prof = samples.reshape(n_blobs, n_points, 3, k).sum(axis=2) * (1.0 / 3.0)
    if len(set(searches)) > 1:
        keep, untried = _reach_masks(searches, d_max, h)
        np.multiply(prof, keep, out=prof)  # (likelihoods are finite and >= 0: exact zeros)
    csum = np.zeros((n_blobs, n_points, k + 1))
    np.cumsum(prof, axis=2, out=csum[:, :, 1:])
    # The window's start, middle and end in one gather: (B, n, 3 m) -> three (B, n, m).
    ends = csum[:, :, g.ends]
    m = len(g.offsets)
    mid = ends[:, :, m : 2 * m]
    inner = mid - ends[:, :, :m]
    outer = ends[:, :, 2 * m :] - mid
    j = 1.0 / (np.abs(h - (inner + outer)) / h + eps)
    # Among equally good offsets prefer the one nearest the initial ellipse.
    valid = (inner - outer) > min_contrast * h
    if len(set(searches)) > 1:
        valid &= ~untried
    score = np.where(valid, j - g.tie, -np.inf)
    best = np.argmax(score, axis=2)
    found = valid.any(axis=2)  # where one qualifies, the best one does
    d = np.where(found, g.offsets[best], 0).astype(np.float64)
    if n_points >= 3:
        # Circular 3-point median (of whole-pixel offsets: exact).
        d = np.sort(d[:, g.trio], axis=2)[:, :, 1]
    contours = np.stack([px + d * nx, py + d * ny], axis=2).astype(np.float32)
    edges = found.sum(axis=1) / n_points
    return [(contours[b], float(edges[b])) for b in range(n_blobs)]


def _ellipse_frame(mean: NDArray[np.floating], cov: NDArray[np.floating],
                   scale: float = 2.0) -> tuple[float, float, float, float, float, float]:
    """``(mean x, mean y, semi-axes a0 >= a1 (at least 1.5 px), cos phi, sin phi)`` of the
    ``scale``-sigma ellipse of ``(mean, cov)`` (closed-form eigen decomposition of the
    symmetric 2x2, no LAPACK call)."""
    a, b, c = float(cov[0][0]), float(cov[0][1]), float(cov[1][1])
    half_tr, diff = 0.5 * (a + c), 0.5 * (a - c)
    root = math.sqrt(diff * diff + b * b)
    phi = 0.5 * math.atan2(2.0 * b, a - c)
    a0 = max(scale * math.sqrt(max(half_tr + root, 0.0)), 1.5)
    a1 = max(scale * math.sqrt(max(half_tr - root, 0.0)), 1.5)
    return float(mean[0]), float(mean[1]), a0, a1, math.cos(phi), math.sin(phi)


def moments_in_contour(
    skin: NDArray[np.uint8], contour: NDArray[np.floating]
) -> tuple[NDArray[np.float64], NDArray[np.float64], float] | None:
    """Centroid ``(2,)``, covariance ``(2, 2)`` and area of the non-zero ``skin`` pixels
    inside the closed polygon ``contour`` ``(M, 2)``; ``None`` when there are none.

    ``skin`` is an ``(H, W)`` uint8 mask (0 or 255) in the same ROI coordinates.
    """
    hgt, wid = skin.shape
    lo, hi = contour.min(axis=0), contour.max(axis=0)
    x0, y0 = max(math.floor(lo[0]), 0), max(math.floor(lo[1]), 0)
    x1, y1 = min(math.ceil(hi[0]) + 1, wid), min(math.ceil(hi[1]) + 1, hgt)
    if x1 <= x0 or y1 <= y0:
        return None
    canvas = np.zeros((y1 - y0, x1 - x0), np.uint8)
    poly = np.round((contour - (x0, y0)) * _SUB).astype(np.int32)
    cv2.fillPoly(canvas, [poly], 255, cv2.LINE_8, 4)
    inside = cv2.bitwise_and(canvas, skin[y0:y1, x0:x1])
    m = cv2.moments(inside, binaryImage=True)
    if m["m00"] <= 0:
        return None
    mean = np.array([m["m10"] / m["m00"] + x0, m["m01"] / m["m00"] + y0])
    cov = np.array([[m["mu20"], m["mu11"]], [m["mu11"], m["mu02"]]]) / m["m00"]
    # A pixel is a unit square: add its own variance so one-pixel blobs are not singular.
    cov += _PIXEL_VAR
    return mean, cov, float(m["m00"])


def sleeve_offset(
    mean: NDArray[np.floating],
    cov: NDArray[np.floating],
    silhouette: NDArray[np.uint8],
    skin: NDArray[np.uint8],
    *,
    min_elongation: float = 1.4,
    factor: float = 0.75,
) -> NDArray[np.float64]:
    """Shift ``(2,)`` from a hand's skin centroid to the centre of the hand itself.

    A sleeve covers the wrist end of the hand by about one hand radius, so the centroid of
    the skin that shows sits about one radius beyond the hand's centre, along the hand.
    The hand's axis is the major axis of ``cov``; its wrist end is the end where the
    silhouette continues without skin (the sleeve). The shift is ``factor * r`` toward the
    wrist, with ``r = sqrt(3 * minor variance)`` (a uniform band of half-width ``r`` has
    variance ``r^2 / 3``); ``factor`` < 1 because the rounded, anti-aliased rim makes ``r``
    come out large (0.75 measured on the synthetic studio). No shift when the blob is not elongated (a hand seen end-on), or when
    neither or both ends continue into the sleeve. ROI pixel coordinates.
    """
    # Closed-form eigen decomposition of the symmetric 2x2 (no LAPACK call); the major
    # axis' sign does not matter (both ends are tried).
    a, b, c = float(cov[0][0]), float(cov[0][1]), float(cov[1][1])
    half_tr, root = 0.5 * (a + c), math.hypot(0.5 * (a - c), b)
    minor, major = half_tr - root, half_tr + root
    if minor <= 0 or major < min_elongation**2 * minor:
        return np.zeros(2)
    phi = 0.5 * math.atan2(2.0 * b, a - c)
    axis = np.array([math.cos(phi), math.sin(phi)])
    half_len = math.sqrt(3.0 * major)
    radius = math.sqrt(3.0 * minor)
    h, w = silhouette.shape
    sleeve = []
    mx, my = float(mean[0]), float(mean[1])
    for sign in (1.0, -1.0):
        hits = 0
        for step in (1.5, 3.0):
            reach = sign * (half_len + step)
            xi, yi = round(mx + reach * axis[0]), round(my + reach * axis[1])
            if 0 <= xi < w and 0 <= yi < h and silhouette[yi, xi] and not skin[yi, xi]:
                hits += 1
        sleeve.append(hits == 2)
    if sleeve[0] == sleeve[1]:
        return np.zeros(2)
    toward_wrist = axis if sleeve[0] else -axis
    return factor * radius * toward_wrist  # type: ignore[no-any-return]
