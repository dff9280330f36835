"""Calibration from images of a checkerboard or ChArUco board (issue 6, step 3).

Intrinsics come from ``cv2.calibrateCamera`` on every image of a camera in which the board is
found; extrinsics from one image per camera (the *world view*) of the board lying on the floor
at the world origin. That view takes part in the intrinsic fit, so its pose is refined jointly
with K and the distortion.

World frame from the board (metres, Z up, floor z = 0): the origin is the board's first inner
corner, +X runs along the board's first row of corners, +Y from the first row *away* from the
second (``-y`` of OpenCV's board frame), +Z up out of the printed face. A camera that sees the
printed face of a board lying face-up is thus above the floor. A checkerboard's first corner is
the one next to its black top-left square; its square counts must differ in parity (e.g. 7x10)
so that a half-turned board is told apart. A ChArUco board's corners carry ids and need no such
rule (corners ordered as OpenCV's ``CharucoBoard``).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from mocap.geometry.camera import Camera, CameraGroup

__all__ = [
    "Board",
    "CalibrationResult",
    "CameraReport",
    "calibrate_cameras",
    "detect_board",
    "render_board_view",
]

F64 = NDArray[np.float64]
Image = NDArray[np.uint8]
ImageSource = NDArray[np.uint8] | str | Path
#: progress(camera, done, total): called after each image is examined.
Progress = Callable[[str, int, int], None]

# World = board frame turned half a turn about its x axis (see the module docstring).
_BOARD_TO_WORLD = np.diag([1.0, -1.0, -1.0])
_SB_FLAGS = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_ACCURACY
# Below this corner spacing (px) a checkerboard is re-detected on a 2x upsampled image.
_SMALL_SQUARE_PX = 40.0


@dataclasses.dataclass(frozen=True)
class Board:
    """A planar calibration target.

    Attributes:
        squares: ``(columns, rows)`` of squares.
        square_size: side of a square, metres.
        kind: ``"checkerboard"`` or ``"charuco"``.
        marker_size: ArUco marker side, metres (ChArUco only).
        dictionary: OpenCV ArUco dictionary name (ChArUco only), e.g. ``"DICT_4X4_50"``.
    """

    squares: tuple[int, int]
    square_size: float
    kind: Literal["checkerboard", "charuco"] = "checkerboard"
    marker_size: float = 0.0
    dictionary: str = "DICT_4X4_50"

    def __post_init__(self) -> None:
        cols, rows = self.squares
        if cols < 3 or rows < 3:
            raise ValueError(f"board: needs at least 3x3 squares, got {cols}x{rows}")
        if self.square_size <= 0:
            raise ValueError(f"board: square_size must be > 0 m, got {self.square_size}")
        if self.kind == "checkerboard":
            if (cols + rows) % 2 == 0:
                raise ValueError(
                    f"board: a {cols}x{rows} checkerboard looks the same turned half a turn; "
                    "use square counts of different parity (e.g. 7x10) or a ChArUco board"
                )
        elif self.kind == "charuco":
            if not 0 < self.marker_size < self.square_size:
                raise ValueError("board: ChArUco marker_size must be in (0, square_size)")
            if not hasattr(cv2, "aruco") or not hasattr(cv2.aruco, "CharucoDetector"):
                raise ValueError("board: this OpenCV build has no ChArUco support")
            if not hasattr(cv2.aruco, self.dictionary):
                raise ValueError(f"board: unknown ArUco dictionary {self.dictionary!r}")
        else:
            raise ValueError(f"board: kind must be 'checkerboard' or 'charuco', got {self.kind!r}")

    @property
    def inner_corners(self) -> tuple[int, int]:
        """``(columns, rows)`` of inner corners (OpenCV's ``patternSize``)."""
        return self.squares[0] - 1, self.squares[1] - 1

    @property
    def n_corners(self) -> int:
        c, r = self.inner_corners
        return c * r

    def board_points(self) -> F64:
        """(M, 3) inner corners in OpenCV's board frame (x right, y down the board), metres,
        relative to the first inner corner; row by row."""
        c, r = self.inner_corners
        jj, ii = np.mgrid[0:r, 0:c]
        s = self.square_size
        return np.stack([ii.ravel() * s, jj.ravel() * s, np.zeros(c * r)], axis=1)

    def world_points(self) -> F64:
        """(M, 3) inner corners in the world frame of a board lying at the origin, metres."""
        return self.board_points() @ _BOARD_TO_WORLD.T

    def _charuco(self) -> cv2.aruco.CharucoBoard:
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard(self.squares, self.square_size, self.marker_size, dictionary)

    def image(self, px_per_square: int = 40, margin: int = 0) -> Image:
        """The board drawn top-down (uint8, white margin), ``px_per_square`` per square.

        Board point ``(x, y)`` (metres from the board's outer top-left corner) is at pixel
        ``(margin + x / s * px_per_square - 0.5, ...)`` in OpenCV's pixel-centre convention.
        """
        cols, rows = self.squares
        w, h = cols * px_per_square + 2 * margin, rows * px_per_square + 2 * margin
        if self.kind == "charuco":
            return np.asarray(self._charuco().generateImage((w, h), marginSize=margin), np.uint8)
        jj, ii = np.mgrid[0:rows, 0:cols]
        cells = np.where((ii + jj) % 2 == 0, 0, 255).astype(np.uint8)
        img = np.full((h, w), 255, np.uint8)
        img[margin:h - margin, margin:w - margin] = np.kron(
            cells, np.ones((px_per_square, px_per_square), np.uint8))
        return img


def render_board_view(
    board: Board,
    camera: Camera,
    R_board: ArrayLike,
    t_board: ArrayLike,
    *,
    px_per_square: int = 48,
    blur_sigma: float = 0.7,
) -> Image:
    """Render what ``camera`` sees of ``board`` (grey uint8, ``camera.size``), distortion included.

    The board pose is board→camera (``x_cam = R_board @ x_board + t_board``, OpenCV's board
    frame, metres, origin at the first inner corner). Every output pixel is undistorted, cast
    as a ray onto the board plane and sampled there (``cv2.remap``); off-board pixels are mid
    grey. ``blur_sigma`` px of Gaussian blur mimics a lens's point spread.
    """
    w, h = camera.size
    Rb = np.asarray(R_board, dtype=np.float64)
    tb = np.asarray(t_board, dtype=np.float64).reshape(3)
    if Rb.shape != (3, 3):
        raise ValueError(f"R_board: expected shape (3, 3), got {Rb.shape}")
    xy = _pixel_rays(camera)
    # Homography board plane (x, y, 1) → normalised camera coordinates: [r1 r2 t].
    H = np.column_stack([Rb[:, 0], Rb[:, 1], tb])
    bxy = np.column_stack([xy, np.ones(len(xy))]) @ np.linalg.inv(H).T
    with np.errstate(divide="ignore", invalid="ignore"):
        bx, by = bxy[:, 0] / bxy[:, 2], bxy[:, 1] / bxy[:, 2]
    # Pixels whose ray meets the plane behind the camera see nothing of the board.
    behind = (np.column_stack([bx, by, np.ones_like(bx)]) @ H.T)[:, 2] * np.sign(bxy[:, 2]) < 0
    margin = px_per_square
    tex = board.image(px_per_square, margin)
    scale = px_per_square / board.square_size
    # Board point (0, 0) is the first inner corner: one square in from the outer corner.
    map_x = (bx + board.square_size) * scale + margin - 0.5
    map_y = (by + board.square_size) * scale + margin - 0.5
    map_x[behind | ~np.isfinite(map_x)] = -1e4
    map_y[behind | ~np.isfinite(map_y)] = -1e4
    img = cv2.remap(tex, map_x.reshape(h, w).astype(np.float32),
                    map_y.reshape(h, w).astype(np.float32), cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_CONSTANT, borderValue=128)
    if blur_sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_sigma)
    return np.asarray(img, np.uint8)


@functools.lru_cache(maxsize=8)
def _pixel_rays(camera: Camera) -> F64:
    """(H*W, 2) undistorted normalised coordinates of every pixel (cached per camera)."""
    w, h = camera.size
    uu, vv = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    xy = camera.undistort_points(np.stack([uu.ravel(), vv.ravel()], axis=1))
    xy.setflags(write=False)
    return xy


def _load_gray(src: ImageSource) -> Image:
    if isinstance(src, str | Path):
        img = cv2.imread(str(src), cv2.IMREAD_GRAYSCALE)
        if img is None:
            if not Path(src).is_file():
                raise FileNotFoundError(f"{src}: no such image")
            raise ValueError(f"{src}: cannot read image")
        return np.asarray(img, np.uint8)
    arr = np.asarray(src)
    if arr.ndim == 3:
        arr = np.asarray(cv2.cvtColor(arr, cv2.COLOR_BGR2GRAY), np.uint8)
    if arr.ndim != 2:
        raise ValueError(f"image: expected (H, W) or (H, W, 3), got {arr.shape}")
    return np.asarray(arr, np.uint8)


def detect_board(board: Board, image: ImageSource) -> tuple[F64, NDArray[np.int64]] | None:
    """Find ``board`` in an image.

    Returns ``(corners (K, 2) px, ids (K,))`` — ids index :meth:`Board.board_points` — or
    ``None`` when the board is not found. A checkerboard is found whole or not at all, in the
    canonical order (first corner next to the black top-left square); a ChArUco board may be
    partly visible (at least 6 corners).
    """
    gray = _load_gray(image)
    if board.kind == "charuco":
        detector = cv2.aruco.CharucoDetector(board._charuco())
        corners, ids, _, _ = detector.detectBoard(gray)
        if ids is None or len(ids) < 6:
            return None
        return (np.asarray(corners, np.float64).reshape(-1, 2),
                np.asarray(ids, np.int64).ravel())
    pattern = board.inner_corners
    found, corners = cv2.findChessboardCornersSB(gray, pattern, flags=_SB_FLAGS)
    if not found:
        return None
    pts = np.asarray(corners, np.float64).reshape(-1, 2)
    spacing = float(np.median(np.linalg.norm(np.diff(pts.reshape(pattern[1], pattern[0], 2),
                                                      axis=1), axis=2)))
    if spacing < _SMALL_SQUARE_PX:
        # Small (far or oblique) squares: the detector's corner model is more accurate on a
        # 2x upsampled image (e.g. 0.18 → 0.04 px RMS on a rendered 17 px-square board).
        big = cv2.resize(gray, None, fx=2.0, fy=2.0, interpolation=cv2.INTER_CUBIC)
        found2, corners2 = cv2.findChessboardCornersSB(big, pattern, flags=_SB_FLAGS)
        if found2:
            # Pixel centres: u_small = (u_big + 0.5) / 2 - 0.5.
            pts = (np.asarray(corners2, np.float64).reshape(-1, 2) + 0.5) / 2.0 - 0.5
    # The detector may start from either end of the board. The square between the first two
    # rows and columns of corners is black in canonical order, white when turned half a turn.
    cols = pattern[0]
    quad = pts[[0, 1, cols, cols + 1]].mean(axis=0)
    x, y = int(round(quad[0])), int(round(quad[1]))
    y0, y1, x0, x1 = max(0, y - 1), y + 2, max(0, x - 1), x + 2
    first = float(gray[y0:y1, x0:x1].mean())
    last_quad = pts[[-1, -2, -cols - 1, -cols - 2]].mean(axis=0)
    xl, yl = int(round(last_quad[0])), int(round(last_quad[1]))
    last = float(gray[max(0, yl - 1):yl + 2, max(0, xl - 1):xl + 2].mean())
    if first > last:
        pts = pts[::-1].copy()
    return pts, np.arange(board.n_corners, dtype=np.int64)


@dataclasses.dataclass(frozen=True)
class CameraReport:
    """How one camera's calibration went (errors in pixels)."""

    name: str
    images: int
    used: int
    rms_px: float
    per_image_px: tuple[float, ...]
    world_px: float
    focal_px: tuple[float, float]
    center_m: tuple[float, float, float]

    def line(self) -> str:
        c = self.center_m
        return (f"{self.name:>10}  {self.used:>3}/{self.images:<3}  rms {self.rms_px:6.3f} px  "
                f"max {max(self.per_image_px):6.3f} px  world view {self.world_px:6.3f} px  "
                f"f=({self.focal_px[0]:.1f}, {self.focal_px[1]:.1f})  "
                f"centre=({c[0]:+.3f}, {c[1]:+.3f}, {c[2]:+.3f}) m")


@dataclasses.dataclass(frozen=True)
class CalibrationResult:
    cameras: CameraGroup
    reports: tuple[CameraReport, ...]

    def report(self) -> str:
        """The per-camera reprojection report, one line per camera."""
        head = f"{'camera':>10}  used/imgs  reprojection error, focal length, centre"
        return "\n".join([head, *(r.line() for r in self.reports)])


def calibrate_cameras(
    images: Mapping[str, Sequence[ImageSource]],
    board: Board,
    *,
    world: Mapping[str, int] | None = None,
    fix_k3: bool = True,
    progress: Progress | None = None,
) -> CalibrationResult:
    """Calibrate several cameras from board images.

    ``images[name]`` are one camera's images (arrays or paths); ``world[name]`` (default 0)
    is the index of the image showing the board at the world origin. Every camera needs the
    board found in its world view and in at least 3 images in all. ``fix_k3`` keeps k3 = 0,
    which is steadier for ordinary lenses. Raises ``ValueError`` naming the camera otherwise.
    """
    world = dict(world or {})
    cams: list[Camera] = []
    reports: list[CameraReport] = []
    for name, sources in images.items():
        wi = world.get(name, 0)
        if not 0 <= wi < len(sources):
            raise ValueError(f"camera {name}: world view index {wi} out of range "
                             f"({len(sources)} images)")
        obj_pts: list[NDArray[np.float32]] = []
        img_pts: list[NDArray[np.float32]] = []
        size: tuple[int, int] | None = None
        world_slot = -1
        for k, src in enumerate(sources):
            gray = _load_gray(src)
            this = (gray.shape[1], gray.shape[0])
            if size is not None and this != size:
                raise ValueError(f"camera {name}: image {k} is {this[0]}x{this[1]}, "
                                 f"earlier ones {size[0]}x{size[1]}")
            size = this
            found = detect_board(board, gray)
            if found is not None:
                corners, ids = found
                if k == wi:
                    world_slot = len(obj_pts)
                obj_pts.append(board.board_points()[ids].astype(np.float32))
                img_pts.append(corners.astype(np.float32).reshape(-1, 1, 2))
            if progress is not None:
                progress(name, k + 1, len(sources))
        if world_slot < 0:
            raise ValueError(f"camera {name}: board not found in the world view (image {wi})")
        if len(obj_pts) < 3:
            raise ValueError(f"camera {name}: board found in only {len(obj_pts)} images; need 3")
        assert size is not None
        flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
        rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(
            obj_pts, img_pts, size, None, None, flags=flags,
            criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12))
        per_image = []
        for o, p, rv, tv in zip(obj_pts, img_pts, rvecs, tvecs, strict=True):
            proj, _ = cv2.projectPoints(o, rv, tv, K, dist)
            per_image.append(float(np.sqrt(np.mean(np.sum((proj - p) ** 2, axis=2)))))
        # Board pose in the world view → world→camera: x_cam = R_b x_board + t, with
        # x_board = B x_world (B = diag(1, -1, -1) is its own inverse).
        R_b = np.asarray(cv2.Rodrigues(rvecs[world_slot])[0], np.float64)
        R = R_b @ _BOARD_TO_WORLD
        t = np.asarray(tvecs[world_slot], np.float64).ravel()
        cam = Camera(name, size, np.asarray(K, np.float64),
                     np.asarray(dist, np.float64).ravel()[:5], R, t)
        cams.append(cam)
        c = cam.center
        reports.append(CameraReport(
            name, len(sources), len(obj_pts), float(rms), tuple(per_image),
            per_image[world_slot], (float(K[0, 0]), float(K[1, 1])),
            (float(c[0]), float(c[1]), float(c[2]))))
    if not cams:
        raise ValueError("calibrate: no cameras given")
    metadata = {"adjusted": False, "error": float(np.mean([r.rms_px for r in reports])),
                "board": f"{board.kind} {board.squares[0]}x{board.squares[1]} "
                         f"{board.square_size} m"}
    return CalibrationResult(CameraGroup(cams, metadata), tuple(reports))
