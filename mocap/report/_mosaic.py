"""``mosaic.mp4``: every camera's image with its tracked blobs beside the fitted figure rendered
from that camera (paper Fig. 17).

Each camera gets one tile pair: on the left its input image with the tracked blob contours
and 2-D positions (filled dot = used for 3-D, ring = tracked but not used, cross = predicted
occluded), on the right the fitted body model drawn through the same camera on a dark
background. The two cameras of the selected frontal pair get a thick frame, as in the paper.
Tile pairs are laid out two per row (so six cameras make a 1280x720 video at 320x240).
"""

from __future__ import annotations

import queue as _queue
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from mocap.pipeline import FrameResult

__all__ = ["POINT_COLORS", "MosaicWriter", "compose_mosaic"]

# BGR colour per tracked point (POINT_NAMES order): torso, head, left/right hand, left/right foot.
POINT_COLORS: tuple[tuple[int, int, int], ...] = (
    (200, 200, 200), (0, 220, 255), (0, 255, 0), (255, 128, 0), (0, 160, 0), (200, 90, 0),
)
_FRAME_COLOR = (0, 0, 255)
_PAIRS_PER_ROW = 2


def _draw_blobs(
    image: NDArray[np.uint8],
    observation: Any,
    used: NDArray[np.float64],
    occluded_pred: NDArray[np.bool_] | None,
) -> None:
    """Contours, positions and flags of one camera's blobs, drawn in place."""
    if observation is not None:
        contours = getattr(observation, "contours", None)
        if contours is not None:
            for k, contour in enumerate(contours):
                if contour is None or len(contour) < 2:
                    continue
                pts = np.round(np.asarray(contour, dtype=np.float64)).astype(np.int32)
                cv2.polylines(image, [pts.reshape(-1, 1, 2)], True, POINT_COLORS[k % len(POINT_COLORS)], 1)
        positions = np.asarray(observation.positions, dtype=np.float64)
        for k, (u, v) in enumerate(positions):
            if np.isfinite(u) and np.isfinite(v):
                cv2.circle(image, (round(u), round(v)), 4, POINT_COLORS[k], 1, cv2.LINE_AA)
    for k, (u, v) in enumerate(used):
        if np.isfinite(u) and np.isfinite(v):
            cv2.circle(image, (round(u), round(v)), 2, POINT_COLORS[k], -1, cv2.LINE_AA)
    if occluded_pred is not None and observation is not None:
        positions = np.asarray(observation.positions, dtype=np.float64)
        for hidden in np.flatnonzero(occluded_pred):
            k = int(hidden)
            u, v = positions[k]
            if np.isfinite(u) and np.isfinite(v):
                cv2.drawMarker(image, (round(u), round(v)), POINT_COLORS[k], cv2.MARKER_TILTED_CROSS, 8)


def _figure_tile(
    camera: Any, result: FrameResult, size: tuple[int, int], model: Any, style: str
) -> NDArray[np.uint8]:
    """The fitted figure seen from ``camera`` on a dark tile, the reconstructed points
    marked with crosses."""
    tile = np.full((size[1], size[0], 3), 32, dtype=np.uint8)
    if result.joints is not None:
        from mocap import body

        segments = model.segments if model is not None else body.SEGMENTS
        body.draw_body(tile, camera, result.joints, segments=segments, points=result.points,
                       style=style)
    return tile


def compose_mosaic(
    cameras: Sequence[Any],
    images: Sequence[NDArray[np.uint8] | None],
    result: FrameResult,
    observations: Sequence[Any] | None = None,
    predicted_visible: NDArray[np.bool_] | None = None,
    model: Any = None,
    style: str = "capsules",
) -> NDArray[np.uint8]:
    """One mosaic frame (BGR uint8) for ``result`` (module docstring).

    Args:
        cameras: the C cameras; tiles take the first camera's image size.
        images: per camera the BGR ``(H, W, 3)`` (or YUYV ``(H, W, 2)``) input image, or None
            (a grey tile, "no frame").
        result: the frame's :class:`FrameResult` (2-D positions used, joints, pair).
        observations: per camera the tracker's ``Observation2D`` (contours), or None.
        predicted_visible: ``(C, 6)`` the visibility predicted for this frame (crosses mark
            the predicted-occluded blobs).
        model: the ``mocap.body.BodyModel`` the joints belong to (segment radii).
        style: the figure as ``"capsules"`` (like the paper's Fig. 17) or ``"lines"``
            (about 7x cheaper to draw; for live runs).
    """
    w, h = (int(v) for v in cameras[0].size)
    tiles: list[NDArray[np.uint8]] = []
    for c, cam in enumerate(cameras):
        img = images[c] if c < len(images) else None
        if img is None:
            left = np.full((h, w, 3), 80, dtype=np.uint8)
            cv2.putText(left, "no frame", (10, h // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.6,
                        (255, 255, 255), 1, cv2.LINE_AA)
        else:
            left = _to_bgr(img)
            if left.shape[:2] != (h, w):
                left = np.asarray(cv2.resize(left, (w, h)), dtype=np.uint8)
        obs = observations[c] if observations is not None else None
        occl = None if predicted_visible is None else ~np.asarray(predicted_visible[c], dtype=bool)
        _draw_blobs(left, obs, result.uv_used[c], occl)
        right = _figure_tile(cam, result, (w, h), model, style)
        label = f"{getattr(cam, 'name', c)}  #{result.frame}"
        cv2.putText(left, label, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1,
                    cv2.LINE_AA)
        pair = np.hstack([left, right])
        if c in result.pair:
            cv2.rectangle(pair, (1, 1), (2 * w - 2, h - 2), _FRAME_COLOR, 3)
        tiles.append(pair)
    rows = []
    for start in range(0, len(tiles), _PAIRS_PER_ROW):
        row = tiles[start : start + _PAIRS_PER_ROW]
        while len(row) < _PAIRS_PER_ROW and len(tiles) > 1:
            row.append(np.zeros_like(tiles[0]))
        rows.append(np.hstack(row))
    return np.vstack(rows)


def _to_bgr(image: NDArray[np.uint8]) -> Any:
    if image.ndim == 3 and image.shape[2] == 2:
        return cv2.cvtColor(image, cv2.COLOR_YUV2BGR_YUYV)  # type: ignore[no-any-return]
    return np.array(image, dtype=np.uint8, copy=True)  # drawn on: never the caller's array


class MosaicWriter:
    """Stream mosaic frames into a video file (``mp4v`` in ``.mp4``; see mocap.studio).

    Args:
        path: output file.
        cameras: the C cameras (tile size from the first).
        fps: frame rate of the video.
        model: the ``mocap.body.BodyModel`` of the fitted figure.
        style: ``"capsules"`` or ``"lines"`` (see :func:`compose_mosaic`).
        threaded: compose and encode on a worker thread of this writer, so that
            :meth:`add` only copies the images (a live integration node must not spend its
            frame time on video); when the worker is ``queue`` frames behind, a frame is
            left out and counted in :attr:`skipped`. The thread is joined by :meth:`close`.
        queue: how many frames may wait for the worker.
        deferred: keep copies of the frames and compose and encode them all in
            :meth:`close` (a live run spends only a copy of the images per mosaic frame:
            ~0.1 ms for six 320x240 YUYV images, against ~9 ms to compose and encode; the
            cost moves to the end of the run, ~9 ms per frame kept). Frames beyond
            ``max_deferred_bytes`` of kept images are left out and counted in
            :attr:`skipped`. Overrides ``threaded``.
        max_deferred_bytes: the memory the deferred frames may hold.
    """

    def __init__(
        self, path: str | Path, cameras: Sequence[Any], fps: float, model: Any = None,
        style: str = "capsules", *, threaded: bool = False, queue: int = 4,
        deferred: bool = False, max_deferred_bytes: int = 1 << 30,
    ) -> None:
        from mocap.studio import VideoWriter

        self.cameras = list(cameras)
        self.model = model
        self.style = style
        w, h = (int(v) for v in self.cameras[0].size)
        n_rows = -(-len(self.cameras) // _PAIRS_PER_ROW)
        cols = min(len(self.cameras), _PAIRS_PER_ROW)
        self.size = (2 * w * cols, h * n_rows)
        self.path = Path(path)
        self.skipped = 0
        self._video = VideoWriter(self.path, self.size, fps, codec="mp4v")
        self._queue: _queue.Queue[tuple[Any, ...] | None] | None = None
        self._worker: threading.Thread | None = None
        self._error: BaseException | None = None
        self._deferred: list[tuple[Any, ...]] | None = [] if deferred else None
        self._deferred_bytes = 0
        self._max_deferred_bytes = int(max_deferred_bytes)
        if threaded and not deferred:
            self._queue = _queue.Queue(maxsize=max(1, int(queue)))
            self._worker = threading.Thread(target=self._run, name="mosaic-writer", daemon=True)
            self._worker.start()

    @property
    def frames(self) -> int:
        """Frames written so far."""
        return int(self._video.frames)

    def add(
        self,
        images: Sequence[NDArray[np.uint8] | None],
        result: FrameResult,
        observations: Sequence[Any] | None = None,
        predicted_visible: NDArray[np.bool_] | None = None,
    ) -> None:
        """Compose and append one frame (see :func:`compose_mosaic`); threaded, queue a copy
        of the images (they may be buffers the caller hands back) or skip when behind;
        deferred, keep a copy for :meth:`close`."""
        if self._deferred is not None:
            size = sum(0 if im is None else int(np.asarray(im).nbytes) for im in images)
            if self._deferred_bytes + size > self._max_deferred_bytes:
                self.skipped += 1
                return
            self._deferred_bytes += size
            self._deferred.append((
                [None if im is None else np.array(im, copy=True) for im in images], result,
                observations, None if predicted_visible is None else predicted_visible.copy()))
            return
        if self._queue is None:
            self._write(images, result, observations, predicted_visible)
            return
        if self._error is not None:
            raise RuntimeError(f"mosaic writer {self.path} failed") from self._error
        job = ([None if im is None else np.array(im, copy=True) for im in images], result,
               observations, None if predicted_visible is None else predicted_visible.copy())
        try:
            self._queue.put_nowait(job)
        except _queue.Full:
            self.skipped += 1

    def _write(self, images: Sequence[Any], result: FrameResult, observations: Any,
               predicted_visible: Any) -> None:
        frame = compose_mosaic(
            self.cameras, images, result, observations, predicted_visible, self.model,
            self.style,
        )
        self._video.write(frame)

    def _run(self) -> None:
        assert self._queue is not None
        while True:
            job = self._queue.get()
            if job is None:
                return
            if self._error is None:
                try:
                    self._write(*job)
                except BaseException as exc:  # reported to the producer by add()/close()
                    self._error = exc

    def close(self) -> None:
        """Finish the file (threaded: after the queued frames are written; deferred: after
        composing and encoding the kept frames)."""
        if self._deferred is not None:
            jobs, self._deferred = self._deferred, []
            for job in jobs:
                self._write(*job)
            self._deferred_bytes = 0
        if self._worker is not None and self._queue is not None:
            self._queue.put(None)
            self._worker.join()
            self._worker = None
        self._video.close()
        if self._error is not None:
            raise RuntimeError(f"mosaic writer {self.path} failed") from self._error

    def __enter__(self) -> MosaicWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
