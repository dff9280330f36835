"""Pinhole cameras with OpenCV distortion, and groups of them.

Conventions (docs/ARCHITECTURE.md): the world is right-handed, in metres, Z up. Extrinsics
are world→camera, ``x_cam = R @ X + t``; the camera frame is OpenCV's (x right, y down,
z forward). Image points are OpenCV pixels: x right, y down, the origin at the *centre* of
the top-left pixel; an image size is ``(width, height)``. NaN means "not observed": NaN in,
NaN out, and a point behind a camera projects to NaN.

Distortion is OpenCV's five-coefficient model ``(k1, k2, p1, p2, k3)`` applied to the
normalised coordinates ``(x, y) = (X_c / Z_c, Y_c / Z_c)``::

    r2 = x² + y²;  radial = 1 + k1 r2 + k2 r2² + k3 r2³
    x' = x radial + 2 p1 x y + p2 (r2 + 2 x²)
    y' = y radial + p1 (r2 + 2 y²) + 2 p2 x y
    u  = fx x' + s y' + cx;   v = fy y' + cy
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Iterator, Mapping, Sequence
from typing import Any, overload

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Camera", "CameraGroup", "distort_normalized", "undistort_normalized"]

F64 = NDArray[np.float64]

# Newton iterations for undistortion stop once every point's last step was below this
# (normalised units). Convergence is quadratic, so the error left is ~step² (~1e-12, i.e.
# ~1e-9 px at a 1000 px focal length) for realistic lenses; at most _UNDISTORT_MAX_ITER steps.
_UNDISTORT_TOL = 1e-6
_UNDISTORT_MAX_ITER = 20


def _as_points(value: ArrayLike, dim: int, name: str) -> F64:
    """``value`` as a float64 (N, dim) array; a single point (dim,) becomes (1, dim)."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 1 and arr.shape[0] == dim:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise ValueError(f"{name}: expected shape (N, {dim}), got {arr.shape}")
    return arr


def _frozen(arr: ArrayLike) -> F64:
    arr = np.array(arr, dtype=np.float64)  # a private copy, so freezing it cannot bite callers
    arr.setflags(write=False)
    return arr


def distort_normalized(xy: F64, dist: F64) -> F64:
    """Apply OpenCV distortion to normalised coordinates.

    ``xy`` is (..., 2); ``dist`` is (5,) or broadcastable (..., 5) as ``k1 k2 p1 p2 k3``.
    Returns the distorted normalised coordinates, same shape as ``xy``.
    """
    x = xy[..., 0]
    y = xy[..., 1]
    k1, k2, p1, p2, k3 = (dist[..., i] for i in range(5))
    xx = x * x
    yy = y * y
    xy2 = 2.0 * x * y
    r2 = xx + yy
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + p1 * xy2 + p2 * (r2 + 2.0 * xx)
    yd = y * radial + p1 * (r2 + 2.0 * yy) + p2 * xy2
    return np.stack([xd, yd], axis=-1)


def undistort_normalized(xy_d: F64, dist: F64) -> F64:
    """Invert :func:`distort_normalized` by Newton's method (vectorised, all points at once).

    ``xy_d`` is (..., 2) distorted normalised coordinates; ``dist`` is (5,) or broadcastable
    (..., 5). Converges to ~1e-12 in two or three steps for realistic lenses (OpenCV's
    ``undistortPoints`` uses 5 fixed-point steps and is less accurate at the image corners).
    NaN stays NaN.
    """
    if not np.any(dist):
        return np.array(xy_d, dtype=np.float64, copy=True)
    x_d = xy_d[..., 0]
    y_d = xy_d[..., 1]
    k1, k2, p1, p2, k3 = (dist[..., i] for i in range(5))
    p1_2, p2_2 = 2.0 * p1, 2.0 * p2
    k2_2, k3_3 = 2.0 * k2, 3.0 * k3
    # Start from dividing out the radial factor at the distorted radius: for realistic lenses
    # two Newton steps from there already reach ~1e-14 (from x_d itself it takes three).
    r2 = x_d * x_d + y_d * y_d
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    x = x_d / radial
    y = y_d / radial
    for _ in range(_UNDISTORT_MAX_ITER):
        xx = x * x
        yy = y * y
        xy = x * y
        r2 = xx + yy
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dradial2 = 2.0 * (k1 + r2 * (k2_2 + r2 * k3_3))  # 2 d(radial)/d(r2)
        fx = x * radial + p1_2 * xy + p2 * (r2 + 2.0 * xx) - x_d
        fy = y * radial + p1 * (r2 + 2.0 * yy) + p2_2 * xy - y_d
        # Jacobian [[a, b], [b, d]] of the distortion map (it is symmetric).
        a = radial + xx * dradial2 + p1_2 * y + 3.0 * p2_2 * x
        b = xy * dradial2 + p1_2 * x + p2_2 * y
        d = radial + yy * dradial2 + 3.0 * p1_2 * y + p2_2 * x
        det = a * d - b * b
        dx = (d * fx - b * fy) / det
        dy = (a * fy - b * fx) / det
        x -= dx
        y -= dy
        if not (np.abs(dx) + np.abs(dy) > _UNDISTORT_TOL).any():  # NaN never blocks
            break
    return np.stack([x, y], axis=-1)


def _unit(v: F64, name: str) -> F64:
    norm = float(np.linalg.norm(v))
    if not np.isfinite(norm) or norm < 1e-12:
        raise ValueError(f"{name}: cannot normalise a zero-length vector {v.tolist()}")
    return v / norm


# One clockwise quarter turn of the image maps camera coordinates by x' = -y, y' = x.
_QUARTER_TURN = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


@dataclasses.dataclass(frozen=True, eq=False)
class Camera:
    """One calibrated camera (immutable; its arrays are read-only).

    Attributes:
        name: identifier, e.g. ``"cam_1"``.
        size: image ``(width, height)`` in pixels.
        K: (3, 3) intrinsic matrix in pixels (``fx, s, cx / 0, fy, cy / 0, 0, 1``).
        dist: (5,) distortion ``k1 k2 p1 p2 k3`` (OpenCV); fewer values are zero-padded.
        R: (3, 3) world→camera rotation.
        t: (3,) world→camera translation in metres (``x_cam = R @ X + t``).
        rvec: (3,) Rodrigues vector of ``R`` (keyword only). ``R`` is always *exactly*
            ``cv2.Rodrigues(rvec)``: when ``rvec`` is omitted it is computed from the given
            ``R`` and ``R`` is re-derived from it (a change of ~1e-16). This is what lets
            TOML files (which store ``rvec``) round-trip bit for bit in both directions.
    """

    name: str
    size: tuple[int, int]
    K: F64
    dist: F64
    R: F64
    t: F64
    rvec: F64 = dataclasses.field(default=None, kw_only=True, repr=False)  # type: ignore[arg-type]

    def __post_init__(self) -> None:
        size = tuple(int(v) for v in self.size)
        if len(size) != 2 or min(size) <= 0:
            raise ValueError(f"camera {self.name!r}: size must be (width, height) > 0, got {self.size}")
        K = np.asarray(self.K, dtype=np.float64)
        if K.shape != (3, 3):
            raise ValueError(f"camera {self.name!r}: K must be (3, 3), got {K.shape}")
        if K[2, 0] != 0 or K[2, 1] != 0 or K[1, 0] != 0 or K[2, 2] != 1:
            raise ValueError(f"camera {self.name!r}: K must be upper triangular with K[2,2] = 1")
        dist = np.asarray(self.dist, dtype=np.float64).ravel()
        if dist.shape[0] > 5 and np.any(dist[5:]):
            raise ValueError(
                f"camera {self.name!r}: only 5 distortion coefficients (k1 k2 p1 p2 k3) are "
                f"supported, got {dist.shape[0]} with non-zero extras"
            )
        dist = np.concatenate([dist[:5], np.zeros(max(0, 5 - dist.shape[0]))])
        t = np.asarray(self.t, dtype=np.float64).reshape(-1)
        if t.shape != (3,):
            raise ValueError(f"camera {self.name!r}: t must be (3,), got {np.shape(self.t)}")
        R_in = np.asarray(self.R, dtype=np.float64)
        if R_in.shape != (3, 3):
            raise ValueError(f"camera {self.name!r}: R must be (3, 3), got {R_in.shape}")
        if self.rvec is None:
            if not np.allclose(R_in @ R_in.T, np.eye(3), atol=1e-6) or np.linalg.det(R_in) < 0:
                raise ValueError(f"camera {self.name!r}: R is not a rotation matrix")
            rvec = cv2.Rodrigues(R_in)[0].reshape(3)
        else:
            rvec = np.asarray(self.rvec, dtype=np.float64).reshape(3)
        R = cv2.Rodrigues(rvec)[0]
        if self.rvec is not None and not np.allclose(R, R_in, atol=1e-9):
            raise ValueError(f"camera {self.name!r}: R and rvec disagree")
        object.__setattr__(self, "size", size)
        values: tuple[tuple[str, Any], ...] = (
            ("K", K), ("dist", dist), ("R", R), ("t", t), ("rvec", rvec))
        for field, value in values:
            object.__setattr__(self, field, _frozen(value))

    # ------------------------------------------------------------------ construction
    @classmethod
    def look_at(
        cls,
        name: str,
        size: tuple[int, int],
        focal_px: float,
        position: ArrayLike,
        target: ArrayLike,
        up: ArrayLike = (0.0, 0.0, 1.0),
        *,
        dist: ArrayLike = (0.0, 0.0, 0.0, 0.0, 0.0),
    ) -> Camera:
        """A camera at ``position`` (metres, world) looking at ``target``, image-up along ``up``.

        The principal point is the image centre ``((w-1)/2, (h-1)/2)``; square pixels; the
        camera's y axis (image down) is the component of ``-up`` perpendicular to the view
        direction. Raises ``ValueError`` when the view direction is parallel to ``up``.
        """
        pos = np.asarray(position, dtype=np.float64).reshape(3)
        forward = _unit(np.asarray(target, dtype=np.float64).reshape(3) - pos, "target - position")
        up_v = np.asarray(up, dtype=np.float64).reshape(3)
        right = np.cross(forward, up_v)
        if np.linalg.norm(right) < 1e-9 * max(1.0, float(np.linalg.norm(up_v))):
            raise ValueError(f"look_at: view direction {forward.tolist()} is parallel to up")
        right = _unit(right, "right")
        down = np.cross(forward, right)
        R = np.stack([right, down, forward])
        w, h = int(size[0]), int(size[1])
        K = np.array([[focal_px, 0.0, (w - 1) / 2.0], [0.0, focal_px, (h - 1) / 2.0], [0, 0, 1]])
        return cls(name, (w, h), K, np.asarray(dist, dtype=np.float64), R, -R @ pos)

    def replace(self, **changes: Any) -> Camera:
        """A copy with some fields changed (``rvec`` is re-derived unless given)."""
        if "R" in changes and "rvec" not in changes:
            changes["rvec"] = None
        elif "rvec" in changes and "R" not in changes:
            changes["R"] = cv2.Rodrigues(np.asarray(changes["rvec"], dtype=np.float64))[0]
        return dataclasses.replace(self, **changes)

    # ------------------------------------------------------------------ properties
    @property
    def width(self) -> int:
        return self.size[0]

    @property
    def height(self) -> int:
        return self.size[1]

    @property
    def center(self) -> F64:
        """(3,) camera centre in world coordinates (metres): ``-R.T @ t``."""
        return -self.R.T @ self.t

    @property
    def P(self) -> F64:
        """(3, 4) projection matrix ``K [R | t]`` (ignores distortion)."""
        return self.K @ np.hstack([self.R, self.t[:, None]])

    @property
    def extrinsics(self) -> F64:
        """(3, 4) ``[R | t]``: projection matrix in normalised (undistorted) coordinates."""
        return np.hstack([self.R, self.t[:, None]])

    # ------------------------------------------------------------------ projection
    def to_camera(self, X: ArrayLike) -> F64:
        """World points (N, 3) → camera-frame points (N, 3), metres."""
        pts = _as_points(X, 3, "X")
        return pts @ self.R.T + self.t

    def depth(self, X: ArrayLike) -> F64:
        """(N,) depth of world points along the optical axis (camera z, metres)."""
        return self.to_camera(X)[:, 2]

    def in_front(self, X: ArrayLike) -> NDArray[np.bool_]:
        """(N,) True where a world point lies in front of the camera (depth > 0, not NaN)."""
        return self.depth(X) > 0.0

    def project(self, X: ArrayLike) -> F64:
        """Project world points (N, 3) metres → pixels (N, 2), with distortion.

        Agrees with ``cv2.projectPoints`` for points in front of the camera. Points at or
        behind the camera plane, and NaN points, give NaN (OpenCV would mirror them).
        """
        xc = self.to_camera(X)
        z = xc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = xc[:, :2] / z[:, None]
        xy[~(z > 0)] = np.nan
        return self._normalized_to_pixels(distort_normalized(xy, self.dist))

    def _normalized_to_pixels(self, xy_d: F64) -> F64:
        K = self.K
        u = K[0, 0] * xy_d[:, 0] + K[0, 1] * xy_d[:, 1] + K[0, 2]
        v = K[1, 1] * xy_d[:, 1] + K[1, 2]
        return np.stack([u, v], axis=-1)

    def undistort_points(self, uv: ArrayLike, *, pixels: bool = False) -> F64:
        """Remove distortion from pixels (N, 2).

        Returns undistorted *normalised* coordinates ``(X_c/Z_c, Y_c/Z_c)`` (N, 2), or with
        ``pixels=True`` the ideal pinhole pixels ``K @ (x, y, 1)``. NaN rows stay NaN.
        """
        pts = _as_points(uv, 2, "uv")
        K = self.K
        y_d = (pts[:, 1] - K[1, 2]) / K[1, 1]
        x_d = (pts[:, 0] - K[0, 2] - K[0, 1] * y_d) / K[0, 0]
        xy = undistort_normalized(np.stack([x_d, y_d], axis=-1), self.dist)
        if pixels:
            return self._normalized_to_pixels(xy)
        return xy

    def rays(self, uv: ArrayLike) -> tuple[F64, F64]:
        """Back-project pixels (N, 2) to world rays.

        Returns ``(origins, directions)``, each (N, 3): every origin is the camera centre
        (metres), every direction a unit world vector pointing out of the camera through the
        pixel. NaN pixels give NaN directions.
        """
        xy = self.undistort_points(uv)
        d_cam = np.concatenate([xy, np.ones((xy.shape[0], 1))], axis=1)
        d = d_cam @ self.R  # R.T @ d for each row
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        origins = np.broadcast_to(self.center, d.shape).copy()
        return origins, d

    def contains(self, uv: ArrayLike) -> NDArray[np.bool_]:
        """(N,) True where pixels lie inside the image (pixel-centre convention)."""
        pts = _as_points(uv, 2, "uv")
        w, h = self.size
        return (pts[:, 0] >= -0.5) & (pts[:, 0] <= w - 0.5) & (pts[:, 1] >= -0.5) & (
            pts[:, 1] <= h - 0.5
        )

    # ------------------------------------------------------------------ image changes
    def resized(self, width: int, height: int) -> Camera:
        """This calibration for the same image resized to ``(width, height)`` pixels.

        Scales x and y independently (a 1080x1920 calibration used at 240x426 has
        sx = 0.2222, sy = 0.2219). Pixel centres map as ``u' = (u + 0.5) sx - 0.5``, so
        ``cx`` and ``cy`` shift by half a pixel accordingly (what ``cv2.resize`` does).
        Distortion acts on normalised coordinates and is unchanged.
        """
        if width <= 0 or height <= 0:
            raise ValueError(f"resized: size must be positive, got {width}x{height}")
        sx = width / self.size[0]
        sy = height / self.size[1]
        K = self.K.copy()
        K[0, :] *= sx
        K[1, :] *= sy
        K[0, 2] = (self.K[0, 2] + 0.5) * sx - 0.5
        K[1, 2] = (self.K[1, 2] + 0.5) * sy - 0.5
        return dataclasses.replace(self, size=(int(width), int(height)), K=K)

    def rotated(self, degrees: int) -> Camera:
        """This calibration for the image rotated *clockwise* by 90, 180 or 270 degrees.

        Matches ``cv2.rotate`` with ``ROTATE_90_CLOCKWISE``, ``ROTATE_180`` and
        ``ROTATE_90_COUNTERCLOCKWISE``. A quarter turn maps pixels ``(u, v) → (h-1-v, u)``,
        which is a rotation of the camera frame about its optical axis (``x' = -y``,
        ``y' = x``): R and t turn with it, fx and fy swap, and the tangential distortion
        becomes ``(p1', p2') = (p2, -p1)``. The world stays put, so ``center`` is unchanged.
        A skewed K (``K[0,1] != 0``) cannot be rotated and raises ``ValueError``.
        """
        if degrees not in (0, 90, 180, 270):
            raise ValueError(f"rotated: degrees must be 0, 90, 180 or 270, got {degrees}")
        if self.K[0, 1] != 0:
            raise ValueError(f"rotated: camera {self.name!r} has skew; cannot rotate")
        cam = self
        for _ in range(degrees // 90):
            w, h = cam.size
            K = cam.K
            K2 = np.array(
                [[K[1, 1], 0.0, (h - 1) - K[1, 2]], [0.0, K[0, 0], K[0, 2]], [0.0, 0.0, 1.0]]
            )
            k1, k2, p1, p2, k3 = cam.dist
            dist = np.array([k1, k2, p2, -p1, k3])
            cam = cam.replace(size=(h, w), K=K2, dist=dist, R=_QUARTER_TURN @ cam.R,
                              t=_QUARTER_TURN @ cam.t)
        return cam

    # ------------------------------------------------------------------ misc
    def with_name(self, name: str) -> Camera:
        return dataclasses.replace(self, name=name)

    def __repr__(self) -> str:
        c = self.center
        return (
            f"Camera({self.name!r}, size={self.size}, f=({self.K[0, 0]:.1f}, {self.K[1, 1]:.1f}),"
            f" center=({c[0]:.3f}, {c[1]:.3f}, {c[2]:.3f}) m)"
        )


class CameraGroup:
    """An ordered set of cameras sharing one world frame.

    Projection and undistortion are vectorised over cameras (the integration node runs
    them for ~6 points x 6 views per frame). Camera names must be unique.
    """

    def __init__(
        self, cameras: Iterable[Camera], metadata: Mapping[str, Any] | None = None
    ) -> None:
        self.cameras: tuple[Camera, ...] = tuple(cameras)
        #: Free-form file metadata (the TOML ``[metadata]`` table), kept across load/save.
        self.metadata: dict[str, Any] = dict(metadata or {})
        if not self.cameras:
            raise ValueError("CameraGroup: needs at least one camera")
        names = [c.name for c in self.cameras]
        if len(set(names)) != len(names):
            raise ValueError(f"CameraGroup: camera names must be unique, got {names}")
        # Stacked parameters for the vectorised paths.
        self._K = np.stack([c.K for c in self.cameras])  # (C, 3, 3)
        self._dist = np.stack([c.dist for c in self.cameras])  # (C, 5)
        self._R = np.stack([c.R for c in self.cameras])  # (C, 3, 3)
        self._t = np.stack([c.t for c in self.cameras])  # (C, 3)
        self._Rt = np.concatenate([self._R, self._t[:, :, None]], axis=2)  # (C, 3, 4)
        self._centers = np.stack([c.center for c in self.cameras])  # (C, 3)
        for arr in (self._K, self._dist, self._R, self._t, self._Rt, self._centers):
            arr.setflags(write=False)
        # Per-frame paths run on a few dozen points, where each numpy call's overhead is
        # the cost: no distortion pass for lenses without distortion (OpenCV's model is
        # then the identity, to the bit), and K's entries as (C, 1) columns, sliced once.
        self._distorted = bool(np.any(self._dist))
        self._fx, self._skew, self._cx, self._fy, self._cy = (
            np.ascontiguousarray(self._K[:, i, j][:, None])
            for i, j in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2)))

    # sequence protocol
    def __len__(self) -> int:
        return len(self.cameras)

    def __iter__(self) -> Iterator[Camera]:
        return iter(self.cameras)

    @overload
    def __getitem__(self, key: int | str) -> Camera: ...
    @overload
    def __getitem__(self, key: slice) -> CameraGroup: ...
    def __getitem__(self, key: int | str | slice) -> Camera | CameraGroup:
        if isinstance(key, slice):
            return CameraGroup(self.cameras[key], self.metadata)
        if isinstance(key, str):
            for cam in self.cameras:
                if cam.name == key:
                    return cam
            raise KeyError(key)
        return self.cameras[key]

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.cameras]

    @property
    def centers(self) -> F64:
        """(C, 3) camera centres, metres."""
        return self._centers

    @property
    def extrinsics(self) -> F64:
        """(C, 3, 4) ``[R | t]`` of every camera."""
        return self._Rt

    def __repr__(self) -> str:
        return f"CameraGroup({list(self.cameras)!r})"

    def _check_uv(self, uv: ArrayLike) -> F64:
        arr = np.asarray(uv, dtype=np.float64)
        if arr.ndim != 3 or arr.shape[0] != len(self) or arr.shape[2] != 2:
            raise ValueError(f"uv: expected shape ({len(self)}, N, 2), got {arr.shape}")
        return arr

    def project(self, X: ArrayLike) -> F64:
        """World points (N, 3) → pixels (C, N, 2) in every camera; NaN where behind one."""
        pts = _as_points(X, 3, "X")
        xc = np.einsum("cij,nj->cni", self._R, pts) + self._t[:, None, :]
        z = xc[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = xc[..., :2] / z[..., None]
        xy[~(z > 0)] = np.nan
        xy_d = distort_normalized(xy, self._dist[:, None, :]) if self._distorted else xy
        return self._normalized_to_pixels(xy_d)

    def _normalized_to_pixels(self, xy_d: F64) -> F64:
        x, y = xy_d[..., 0], xy_d[..., 1]
        out = np.empty(xy_d.shape)
        out[..., 0] = self._fx * x + self._skew * y + self._cx
        out[..., 1] = self._fy * y + self._cy
        return out

    def undistort_points(self, uv: ArrayLike) -> F64:
        """Pixels (C, N, 2) → undistorted normalised coordinates (C, N, 2); NaN stays NaN."""
        arr = self._check_uv(uv)
        out = np.empty(arr.shape)
        y_d = out[..., 1]
        np.divide(arr[..., 1] - self._cy, self._fy, out=y_d)
        out[..., 0] = (arr[..., 0] - self._cx - self._skew * y_d) / self._fx
        if not self._distorted:
            return out
        return undistort_normalized(out, self._dist[:, None, :])

    def rays(self, uv: ArrayLike) -> tuple[F64, F64]:
        """Pixels (C, N, 2) → world rays ``(origins, directions)``, each (C, N, 3)."""
        xy = self.undistort_points(uv)
        d_cam = np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1)
        d = np.einsum("cji,cnj->cni", self._R, d_cam)
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        origins = np.broadcast_to(self._centers[:, None, :], d.shape).copy()
        return origins, d

    def depth(self, X: ArrayLike) -> F64:
        """(C, N) depth of world points in every camera (metres along each optical axis)."""
        pts = _as_points(X, 3, "X")
        return np.einsum("cj,nj->cn", self._R[:, 2, :], pts) + self._t[:, None, 2]

    def triangulate(
        self, uv: ArrayLike, min_views: int = 2, *, robust: bool = False
    ) -> F64:
        """Pixels (C, N, 2) with NaN = not seen → world points (N, 3), metres.

        Linear N-view triangulation (DLT on undistorted coordinates, see
        :func:`mocap.geometry.triangulation.triangulate_views`); NaN where fewer than
        ``min_views`` cameras see a point. ``robust=True`` drops a view whose reprojection
        error is far above the others'.
        """
        from mocap.geometry.triangulation import triangulate_views

        return triangulate_views(self, uv, min_views=min_views, robust=robust).points

    def resized(self, sizes: Sequence[tuple[int, int]] | tuple[int, int]) -> CameraGroup:
        """Every camera resized to one ``(w, h)`` or a per-camera list of sizes."""
        if len(sizes) == 2 and all(isinstance(v, int | np.integer) for v in sizes):
            sizes = [sizes] * len(self)  # type: ignore[list-item]
        if len(sizes) != len(self):
            raise ValueError(f"resized: expected {len(self)} sizes, got {len(sizes)}")
        return CameraGroup(
            (
                c.resized(int(s[0]), int(s[1]))  # type: ignore[index]
                for c, s in zip(self.cameras, sizes, strict=True)
            ),
            self.metadata,
        )

    def rotated(self, degrees: int) -> CameraGroup:
        """Every camera's image rotated clockwise by ``degrees``."""
        return CameraGroup((c.rotated(degrees) for c in self.cameras), self.metadata)
