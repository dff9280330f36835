"""3-D positions from 2-D observations (paper section 3.3.4, eq. 5; SPEC Part 2 step 5).

Two methods:

- :func:`nearest_point_on_ray` is the paper's eq. 5 as written: with each ray as a line in
  normalised Plücker form ``m_j = d_j / sqrt(1 + |o_j x d_j|²)``,
  ``n_j = (o_j x d_j) / sqrt(1 + |o_j x d_j|²)``, the point on ray 1 nearest ray 2 is::

      T = o_1 - ((d_1 x m_2) · (o_1 x m_2 - n_2)) / |d_1 x m_2|² · d_1          (5)

  (A point X lies on line 2 iff ``X x m_2 = n_2``; eq. 5 is the least-squares ``t_1`` of
  that condition along ray 1, and the normalisation cancels out of the ratio.) The distance
  between the two rays comes with it as a quality measure.
- :func:`triangulate_views` is N-view linear least squares (DLT) on undistorted normalised
  coordinates that skips NaN views, reports each view's reprojection error in pixels, and can
  drop the worst view when its error is far above the rest.

Degenerate input gives NaN points with a flag saying why, never a far-away "solution":
parallel rays (``parallel``), a solution at infinity (``at_infinity``), and a solution
behind a camera that saw it (``behind``). Everything is vectorised over points.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mocap.geometry.camera import Camera, CameraGroup

__all__ = [
    "RayPair",
    "Triangulation",
    "nearest_point_on_ray",
    "ray_distance",
    "triangulate_dlt",
    "triangulate_pair",
    "triangulate_views",
]

F64 = NDArray[np.float64]
Bool = NDArray[np.bool_]

# |sin(angle)| between two rays below which they count as parallel (~0.006 degrees).
_PARALLEL_SIN = 1e-4


def _as_rays(value: ArrayLike, name: str) -> F64:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name}: expected shape (N, 3), got {arr.shape}")
    return arr


def _cross(a: F64, b: F64) -> F64:
    """Row-wise cross product of (N, 3) arrays (np.cross costs ~10x more on small arrays)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def _plucker(o: F64, d: F64) -> tuple[F64, F64]:
    """The paper's normalised line coordinates (m_j, n_j) of rays o + t d, each (N, 3)."""
    moment = _cross(o, d)
    scale = np.sqrt(1.0 + np.sum(moment * moment, axis=1, keepdims=True))
    return d / scale, moment / scale


@dataclasses.dataclass(frozen=True)
class RayPair:
    """Result of :func:`nearest_point_on_ray` for N ray pairs.

    Attributes:
        points: (N, 3) eq. 5's point on ray 1 nearest ray 2 (metres); NaN where ``parallel``
            or ``behind`` (or the input was NaN).
        distance: (N,) shortest distance between the two rays (metres); finite for parallel
            rays too (the distance between the lines), NaN for NaN input.
        t1, t2: (N,) ray parameters of the nearest points (metres along the unit directions;
            negative means behind that ray's origin, i.e. behind the camera).
        parallel: (N,) the rays are (nearly) parallel, so no unique nearest point exists.
        behind: (N,) the nearest points lie behind either ray's origin.
    """

    points: F64
    distance: F64
    t1: F64
    t2: F64
    parallel: Bool
    behind: Bool

    @property
    def ok(self) -> Bool:
        """(N,) a usable point was found."""
        return np.all(np.isfinite(self.points), axis=1)


def nearest_point_on_ray(o1: ArrayLike, d1: ArrayLike, o2: ArrayLike, d2: ArrayLike) -> RayPair:
    """The paper's eq. 5: for each pair of rays, the point on ray 1 nearest ray 2.

    All inputs are (N, 3) (a single (3,) is accepted), origins in metres, directions unit
    vectors (they are normalised here anyway). See :class:`RayPair` for the outputs.
    """
    o1a, o2a = _as_rays(o1, "o1"), _as_rays(o2, "o2")
    d1a, d2a = _as_rays(d1, "d1"), _as_rays(d2, "d2")
    d1a = d1a / np.linalg.norm(d1a, axis=1, keepdims=True)
    d2a = d2a / np.linalg.norm(d2a, axis=1, keepdims=True)
    m1, n1 = _plucker(o1a, d1a)
    m2, n2 = _plucker(o2a, d2a)

    def t_on_first(o: F64, d: F64, m: F64, n: F64) -> tuple[F64, F64]:
        c = _cross(d, m)
        den = np.sum(c * c, axis=1)
        num = np.sum(c * (_cross(o, m) - n), axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            return -num / den, den

    t1, den1 = t_on_first(o1a, d1a, m2, n2)
    t2, _ = t_on_first(o2a, d2a, m1, n1)
    # |d1 x m2|² = sin² / (1 + |o2 x d2|²): undo the normalisation to test the angle itself.
    sin2 = den1 * (1.0 + np.sum(_cross(o2a, d2a) ** 2, axis=1))
    parallel = sin2 < _PARALLEL_SIN**2
    p1 = o1a + t1[:, None] * d1a
    p2 = o2a + t2[:, None] * d2a
    distance = np.linalg.norm(p1 - p2, axis=1)
    # Parallel lines: the distance from o1 to line 2 is the same everywhere along them.
    w = o1a - o2a
    dist_par = np.linalg.norm(w - np.sum(w * d2a, axis=1, keepdims=True) * d2a, axis=1)
    distance = np.where(parallel, dist_par, distance)
    behind = ~parallel & ((t1 <= 0.0) | (t2 <= 0.0))
    points = np.where((parallel | behind)[:, None], np.nan, p1)
    t1 = np.where(parallel, np.nan, t1)
    t2 = np.where(parallel, np.nan, t2)
    return RayPair(points, distance, t1, t2, parallel, behind)


def ray_distance(o1: ArrayLike, d1: ArrayLike, o2: ArrayLike, d2: ArrayLike) -> F64:
    """(N,) shortest distance between rays (lines) 1 and 2, metres (see :class:`RayPair`)."""
    return nearest_point_on_ray(o1, d1, o2, d2).distance


def triangulate_pair(cam1: Camera, cam2: Camera, uv1: ArrayLike, uv2: ArrayLike) -> RayPair:
    """Eq. 5 from pixels: back-project (N, 2) pixels of two cameras and intersect the rays."""
    o1, d1 = cam1.rays(uv1)
    o2, d2 = cam2.rays(uv2)
    return nearest_point_on_ray(o1, d1, o2, d2)


_BASIS: dict[int, tuple[F64, F64, F64]] = {}


def _outer_basis(P: F64) -> F64:
    """``(4C, 16)`` per camera of ``P`` (C, 3, 4) the four 4x4s of :func:`triangulate_dlt`'s
    normal matrix (flattened): ``P3 P3^T``, ``P3 P1^T + P1 P3^T``, ``P3 P2^T + P2 P3^T``,
    ``P1 P1^T + P2 P2^T``. Cached per array (the integrator's group passes the same one
    every frame); a changed array is recomputed."""
    cached = _BASIS.get(id(P))
    # A read-only array owning its data (a CameraGroup's) cannot have changed unnoticed.
    frozen = not P.flags.writeable and P.base is None
    if cached is not None and cached[0] is P and (frozen or np.array_equal(cached[1], P)):
        return cached[2]
    p1, p2, p3 = P[:, 0], P[:, 1], P[:, 2]

    def outer(u: F64, v: F64) -> F64:
        return u[:, :, None] * v[:, None, :]

    basis = np.stack([outer(p3, p3), outer(p3, p1) + outer(p1, p3),
                      outer(p3, p2) + outer(p2, p3), outer(p1, p1) + outer(p2, p2)], axis=1)
    basis = basis.reshape(-1, 16)
    if len(_BASIS) > 16:
        _BASIS.clear()
    _BASIS[id(P)] = (P, P.copy(), basis)
    return basis


# The adjugate of a 4x4 by Laplace expansion over the 2x2 minors of rows (0, 1) and of rows
# (2, 3), each over the column pairs below: adj[r, c] = sum of three sign * m[i, j] * minor.
_PAIRS = ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))
_MINOR_A = np.array([4 * r0 + i for r0 in (0, 2) for i, _ in _PAIRS])
_MINOR_B = np.array([4 * (r0 + 1) + j for r0 in (0, 2) for _, j in _PAIRS])
_MINOR_C = np.array([4 * (r0 + 1) + i for r0 in (0, 2) for i, _ in _PAIRS])
_MINOR_D = np.array([4 * r0 + j for r0 in (0, 2) for _, j in _PAIRS])


def _adjugate_terms() -> tuple[NDArray[np.int64], NDArray[np.int64], F64]:
    """Index tables for :func:`_smallest_eigenvectors`: per adjugate entry (row-major) the
    three matrix entries, minors (0-5 rows 0-1, 6-11 rows 2-3) and signs of its expansion."""
    entries, minors, signs = [], [], []
    for r in range(4):
        for c in range(4):
            # Cofactor of m[c, r]: expand the 3x3 left by deleting row c and column r along
            # the rows of the other half (the 2x2 minors span the remaining two rows).
            rows = [q for q in range(4) if q != c]
            cols = [q for q in range(4) if q != r]
            half = (0, 1) if c >= 2 else (2, 3)  # the two rows the minor covers
            lone = next(q for q in rows if q not in half)
            base = 0 if half == (0, 1) else 6
            sign_rc = -1.0 if (r + c) % 2 else 1.0
            for k, j in enumerate(cols):
                rest = tuple(q for q in cols if q != j)
                # 3x3 expansion along the lone row: (-1)^position * m[lone, j] * minor(rest)
                pos_row = rows.index(lone)
                sign = sign_rc * (-1.0 if (pos_row + k) % 2 else 1.0)
                entries.append(4 * lone + j)
                minors.append(base + _PAIRS.index(rest))
                signs.append(sign)
    return np.array(entries), np.array(minors), np.array(signs)


_ADJ_ENTRY, _ADJ_MINOR, _ADJ_SIGN = _adjugate_terms()


def _smallest_eigenvectors(m: F64) -> F64:
    """``(N, 4)`` unit eigenvectors of the smallest eigenvalue of ``N`` symmetric positive
    semi-definite 4x4s given flattened ``(N, 16)``.

    ``np.linalg.eigh`` costs ~4 us per 4x4 (a LAPACK call each: 0.5 ms for the label
    search's 128 candidates on the 2-core EPYC); here a dozen array operations serve all of
    them. The adjugate of a PSD matrix with eigenpairs ``(l_i, v_i)`` is
    ``sum_i (prod_{j != i} l_j) v_i v_i^T``: dominated by the smallest eigenvalue's
    ``v_1 v_1^T`` by the factor ``l_2 / l_1`` (~1e5 and more for a triangulation), so its
    largest column is ``v_1``, and three power steps with it make that exact to rounding
    (the points agree with ``eigh``'s to ~3e-12 m on the studio). Where the adjugate
    vanishes (rank below 3: fewer than two views) ``eigh`` decides."""
    n = m.shape[0]
    minors = m[:, _MINOR_A] * m[:, _MINOR_B] - m[:, _MINOR_C] * m[:, _MINOR_D]  # (N, 12)
    adj = (m[:, _ADJ_ENTRY] * minors[:, _ADJ_MINOR] * _ADJ_SIGN).reshape(n, 16, 3).sum(axis=2)
    best = np.argmax(adj[:, ::5], axis=1)  # the largest diagonal entry's column
    adj = adj.reshape(n, 4, 4)
    v = adj[np.arange(n), :, best]
    # Unnormalised between the steps: the adjugate's entries are cubes of the eigenvalues
    # (~1e7 for a studio), so even 1e4 of them stay far inside float64's range.
    for _ in range(3):
        v = np.einsum("nij,nj->ni", adj, v)
    with np.errstate(invalid="ignore", divide="ignore"):
        norm = np.sqrt(np.einsum("ni,ni->n", v, v))
        v = v / norm[:, None]
    bad = ~(np.isfinite(norm) & (norm > 0.0))
    if bad.any():
        v[bad] = np.linalg.eigh(m[bad].reshape(-1, 4, 4))[1][:, :, 0]
    return v


def triangulate_dlt(P: ArrayLike, x: ArrayLike, min_views: int = 2,
                    weights: ArrayLike | None = None) -> F64:
    """Linear N-view triangulation (homogeneous DLT, smallest singular vector).

    ``P`` is (C, 3, 4) projection matrices, ``x`` (C, N, 2) image points in the same
    coordinates (pixels with ``P = K[R|t]``, or undistorted normalised coordinates with
    ``[R|t]``); NaN rows are skipped. Each view contributes the rows ``x P_3 - P_1`` and
    ``y P_3 - P_2``, as ``cv2.triangulatePoints`` does, so two views give its answer.
    ``weights`` (C, N) >= 0 scale each view's rows (a learned detector's confidence: a
    doubtful view pulls less); None = all alike. Returns (N, 4) homogeneous points (unit
    norm; all NaN where fewer than ``min_views``).
    """
    Pa = np.asarray(P, dtype=np.float64)
    xa = np.asarray(x, dtype=np.float64)
    if Pa.ndim != 3 or Pa.shape[1:] != (3, 4):
        raise ValueError(f"P: expected shape (C, 3, 4), got {Pa.shape}")
    if xa.ndim != 3 or xa.shape[0] != Pa.shape[0] or xa.shape[2] != 2:
        raise ValueError(f"x: expected shape ({Pa.shape[0]}, N, 2), got {xa.shape}")
    seen = np.all(np.isfinite(xa), axis=2)  # (C, N)
    xs = np.where(seen[..., None], xa, 0.0)
    # A^T A without forming A: view c's rows x P_3 - P_1 and y P_3 - P_2 add
    #   (x^2 + y^2) P_3 P_3^T - x (P_3 P_1^T + P_1 P_3^T) - y (P_3 P_2^T + P_2 P_3^T)
    #   + P_1 P_1^T + P_2 P_2^T,
    # so one (N, 4C) @ (4C, 16) product against the cameras' constant outer products gives
    # every point's 4x4 (a weight scales a view's term by its square). Its smallest
    # eigenvector is the smallest right singular vector of A (:func:`_smallest_eigenvectors`;
    # with this product the DLT of 128 candidates of 6 views went 0.72 -> 0.41 ms on the
    # 2-core EPYC, the studio's points moving by ~3e-12 m).
    coef = np.stack([(xs * xs).sum(axis=2), -xs[..., 0], -xs[..., 1], np.ones(seen.shape)],
                    axis=2)  # (C, N, 4)
    scale = seen.astype(np.float64)
    if weights is not None:
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != seen.shape:
            raise ValueError(f"weights: expected shape {seen.shape}, got {w.shape}")
        if not (np.isfinite(w) & (w >= 0)).all():
            raise ValueError("weights: expected finite values >= 0")
        scale = scale * w * w
    coef = coef * scale[..., None]
    n = xa.shape[1]
    ata = coef.transpose(1, 0, 2).reshape(n, -1) @ _outer_basis(Pa)  # (N, 16)
    X = _smallest_eigenvectors(ata)
    enough = seen.sum(axis=0) >= max(2, min_views)
    X[~enough] = np.nan
    return X


@dataclasses.dataclass(frozen=True)
class Triangulation:
    """Result of :func:`triangulate_views` for N points seen by C cameras.

    Attributes:
        points: (N, 3) world points, metres; NaN where fewer than ``min_views`` usable views,
            at infinity, or behind a camera whose view was used.
        errors: (C, N) reprojection error of each used view, pixels; NaN for unused views.
        used: (C, N) the view took part in the final solution.
        n_views: (N,) number of views used.
        dropped: (N,) a view was dropped by the robust mode (it is ``False`` in ``used``).
        behind: (N,) the solution lay behind a camera that saw it (point set to NaN).
        at_infinity: (N,) the rays were (nearly) parallel: no finite solution (NaN).
    """

    points: F64
    errors: F64
    used: Bool
    n_views: NDArray[np.int64]
    dropped: Bool
    behind: Bool
    at_infinity: Bool

    @property
    def mean_error(self) -> F64:
        """(N,) mean reprojection error over the used views, pixels (NaN if none)."""
        ok = self.used & np.isfinite(self.errors)
        total = np.where(ok, self.errors, 0.0).sum(axis=0)
        count = ok.sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(count > 0, total / count, np.nan)


_SCALES: dict[int, tuple[CameraGroup, float]] = {}


def _scene_scale(group: CameraGroup) -> float:
    """``1 + max |camera centre coordinate|`` (metres), once per group object."""
    cached = _SCALES.get(id(group))
    if cached is not None and cached[0] is group:
        return cached[1]
    scale = 1.0 + float(np.max(np.abs(group.centers)))
    if len(_SCALES) > 16:
        _SCALES.clear()
    _SCALES[id(group)] = (group, scale)
    return scale


def _solve(group: CameraGroup, xy: F64, uv: F64, use: Bool, weights: F64 | None = None
           ) -> tuple[F64, F64, Bool, Bool]:
    """DLT on the views in ``use``; returns points, errors (C,N), behind, at_infinity."""
    xy_masked = np.where(use[..., None], xy, np.nan)
    Xh = triangulate_dlt(group.extrinsics, xy_masked, weights=weights)
    w = Xh[:, 3]
    # Homogeneous w ~ 0: the views' rays meet at infinity (parallel). The scale of the
    # camera centres sets what "small" means: |X| would exceed ~1e6 scene sizes.
    scale = _scene_scale(group)
    at_inf = np.abs(w) * 1e6 * scale < np.linalg.norm(Xh[:, :3], axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        X = Xh[:, :3] / w[:, None]
    X[at_inf] = np.nan
    # The projection is NaN exactly where a finite point is not in front of a camera (depth
    # <= 0), so it also gives "behind" (one pass over the cameras, not two).
    proj = group.project(X)  # (C, N, 2)
    front = np.isfinite(proj[..., 0])
    behind = np.any(use & ~front, axis=0) & ~at_inf & np.all(np.isfinite(X), axis=1)
    X[behind] = np.nan
    proj[:, behind] = np.nan
    diff = proj - uv
    errors = np.sqrt((diff * diff).sum(axis=2))
    errors = np.where(use, errors, np.nan)
    return X, errors, behind, at_inf


def triangulate_views(
    group: CameraGroup,
    uv: ArrayLike,
    min_views: int = 2,
    *,
    robust: bool = False,
    robust_ratio: float = 4.0,
    robust_min_px: float = 2.0,
    undistorted: ArrayLike | None = None,
    weights: ArrayLike | None = None,
) -> Triangulation:
    """Triangulate points seen by the cameras of ``group``.

    ``uv`` is (C, N, 2) distorted pixels, NaN where camera c did not see point n. Pixels are
    undistorted, then solved by DLT in normalised coordinates (each view weighted alike).
    With ``robust=True``, a point seen by at least ``min_views + 1`` (and >= 3) cameras has
    its worst view (largest reprojection error, if above ``robust_min_px``) left out and is
    re-solved; the drop is kept when the left-out view misses the new point by more than
    ``robust_min_px`` and by more than ``robust_ratio`` times the largest error of the views
    kept. One bad view (a mislabelled blob, a reflection) then cannot drag the point away,
    while ordinary noise never triggers a drop.

    ``undistorted``: the (C, N, 2) undistorted normalised coordinates of ``uv``
    (``group.undistort_points(uv)``) when the caller has them, e.g. the same few
    observations rearranged into many candidate points (:mod:`mocap.fusion._labels`).
    ``weights`` (C, N) >= 0 weight each view's DLT rows (:func:`triangulate_dlt`; e.g. a
    keypoint detector's confidence); the normalised coordinates keep a weight's meaning
    the same in every camera.
    """
    uva = np.asarray(uv, dtype=np.float64)
    if uva.ndim != 3 or uva.shape[0] != len(group) or uva.shape[2] != 2:
        raise ValueError(f"uv: expected shape ({len(group)}, N, 2), got {uva.shape}")
    if min_views < 2:
        raise ValueError(f"min_views must be >= 2, got {min_views}")
    if undistorted is None:
        xy = group.undistort_points(uva)
    else:
        xy = np.asarray(undistorted, dtype=np.float64)
        if xy.shape != uva.shape:
            raise ValueError(f"undistorted: expected shape {uva.shape}, got {xy.shape}")
    use = np.all(np.isfinite(xy), axis=2)
    w = None
    if weights is not None:
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != use.shape:
            raise ValueError(f"weights: expected shape {use.shape}, got {w.shape}")
        w = np.where(use, w, 0.0)
    X, errors, behind, at_inf = _solve(group, xy, uva, use, w)
    n_points = uva.shape[1]
    dropped = np.zeros(n_points, dtype=bool)
    if robust:
        n_seen = use.sum(axis=0)
        cols = np.arange(n_points)
        err = np.where(use, errors, -np.inf)
        worst = np.argmax(err, axis=0)  # (N,)
        worst_err = err[worst, cols]
        candidates = (
            np.all(np.isfinite(X), axis=1)
            & (n_seen >= max(3, min_views + 1))
            & (worst_err > robust_min_px)
        )
        if np.any(candidates):
            idx = np.flatnonzero(candidates)
            use2 = use[:, idx].copy()
            use2[worst[idx], np.arange(idx.size)] = False
            X2, e2, b2, i2 = _solve(group, xy[:, idx], uva[:, idx], use2,
                                    None if w is None else w[:, idx])
            # The left-out view's error against the solution without it: an outlier stays
            # far off while the remaining views now agree among themselves.
            held_out = np.linalg.norm(
                group.project(X2)[worst[idx], np.arange(idx.size)] - uva[worst[idx], idx], axis=1
            )
            # -inf where no kept view has an error (the re-solve failed): then held_out is
            # NaN and the drop is refused.
            rest = np.max(np.where(use2 & np.isfinite(e2), e2, -np.inf), axis=0)
            accept = (held_out > robust_min_px) & (held_out > robust_ratio * rest)
            acc = idx[accept]
            X[acc], errors[:, acc], behind[acc], at_inf[acc] = (
                X2[accept], e2[:, accept], b2[accept], i2[accept])
            use = use.copy()
            use[:, acc] = use2[:, accept]
            dropped[acc] = True
    n_views = use.sum(axis=0).astype(np.int64)
    enough = n_views >= min_views
    X[~enough] = np.nan
    return Triangulation(X, errors, use, n_views, dropped, behind, at_inf)
