"""Video files for sessions, and frame-index marks that survive encoding.

Codec choice: the installed OpenCV (FFmpeg backend, no H.264 encoder) writes and reads back
``FFV1`` inside ``.mp4``, and FFV1 is **lossless**: a decoded frame equals the written BGR
frame bit for bit, so a replayed session is the rendered session. That is the default.
``mp4v`` (MPEG-4 part 2) is available for small, lossy files that more players open.
``MJPG`` also works. :func:`probe_codecs` reports what the local build supports.

Frame marks (:func:`stamp_frame_index` / :func:`read_frame_index`) write the frame number
as a row of 4x4-pixel black/white cells along the bottom-left edge, coarse enough to
survive lossy codecs, so a test (or a user) can check that a replay is frame-exact.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Self

import cv2
import numpy as np
from numpy.typing import NDArray

from mocap.studio._imaging import check_bgr

__all__ = [
    "DEFAULT_CODEC",
    "LOSSLESS_CODECS",
    "MARK_CELL",
    "MARK_SIZE",
    "VideoWriter",
    "probe_codecs",
    "read_frame_index",
    "stamp_frame_index",
]

DEFAULT_CODEC = "FFV1"
LOSSLESS_CODECS = frozenset({"FFV1", "png ", "HFYU"})

MARK_CELL = 4  # pixels per cell side
_MARK_BITS = 20  # frame numbers up to ~1 million
_MARK_CELLS = 2 + _MARK_BITS  # white + black reference cells, then the bits, MSB first
MARK_SIZE = (_MARK_CELLS * MARK_CELL, MARK_CELL)  # (width, height) of the marked strip


def stamp_frame_index(bgr: NDArray[np.uint8], index: int) -> None:
    """Write ``index`` (0 <= index < 2**20) into the bottom-left strip of ``bgr``, in place.

    The strip is :data:`MARK_SIZE` pixels; the image must be at least that large.
    """
    check_bgr(bgr, "bgr")
    h, w = bgr.shape[:2]
    if w < MARK_SIZE[0] or h < MARK_SIZE[1]:
        raise ValueError(f"stamp_frame_index: image {w}x{h} is smaller than the mark {MARK_SIZE}")
    if not 0 <= index < (1 << _MARK_BITS):
        raise ValueError(f"stamp_frame_index: index must be in [0, {1 << _MARK_BITS}), got {index}")
    bits = [1, 0] + [(index >> (_MARK_BITS - 1 - i)) & 1 for i in range(_MARK_BITS)]
    row = bgr[h - MARK_CELL : h]
    for i, bit in enumerate(bits):
        row[:, i * MARK_CELL : (i + 1) * MARK_CELL] = 255 if bit else 0


def read_frame_index(bgr: NDArray[np.uint8]) -> int | None:
    """The index stamped by :func:`stamp_frame_index`, or None when there is no mark.

    Each cell is read at its centre 2x2 pixels (away from codec ringing at cell edges) and
    thresholded halfway between the white and black reference cells.
    """
    check_bgr(bgr, "bgr")
    h, w = bgr.shape[:2]
    if w < MARK_SIZE[0] or h < MARK_SIZE[1]:
        return None
    row = bgr[h - MARK_CELL : h, : MARK_SIZE[0]].astype(np.float32).mean(axis=2)
    c0, c1 = MARK_CELL // 2 - 1, MARK_CELL // 2 + 1
    cells = row[c0:c1].reshape(c1 - c0, _MARK_CELLS, MARK_CELL)[:, :, c0:c1].mean(axis=(0, 2))
    white, black = float(cells[0]), float(cells[1])
    if white - black < 100:
        return None
    bits = cells[2:] > 0.5 * (white + black)
    value = 0
    for bit in bits:
        value = (value << 1) | int(bit)
    return value


class VideoWriter:
    """Write BGR frames of one fixed size to a video file (context manager).

    Raises ``ValueError`` when this OpenCV build cannot encode ``codec`` into ``path``'s
    container, and when a frame has the wrong shape.
    """

    def __init__(
        self, path: str | os.PathLike[str], size: tuple[int, int], fps: float,
        codec: str = DEFAULT_CODEC,
    ) -> None:
        if len(codec) != 4:
            raise ValueError(f"codec must be a four-character code, got {codec!r}")
        self.path = Path(path)
        self.size = (int(size[0]), int(size[1]))
        self.codec = codec
        self.frames = 0
        self._writer = cv2.VideoWriter(
            str(self.path), cv2.CAP_FFMPEG, cv2.VideoWriter.fourcc(*codec), float(fps), self.size
        )
        if not self._writer.isOpened():
            raise ValueError(
                f"cannot write {codec!r} video to {self.path} with this OpenCV build; "
                f"try one of {sorted(probe_codecs())}"
            )

    def write(self, bgr: NDArray[np.uint8]) -> None:
        """Append one ``(h, w, 3) uint8`` frame."""
        check_bgr(bgr, "bgr")
        if (bgr.shape[1], bgr.shape[0]) != self.size:
            raise ValueError(
                f"{self.path.name}: frame is {bgr.shape[1]}x{bgr.shape[0]}, "
                f"video is {self.size[0]}x{self.size[1]}"
            )
        self._writer.write(np.ascontiguousarray(bgr))
        self.frames += 1

    def close(self) -> None:
        self._writer.release()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def probe_codecs(
    candidates: tuple[str, ...] = ("FFV1", "png ", "mp4v", "MJPG"), suffix: str = ".mp4"
) -> dict[str, bool]:
    """Which codecs this build can write *and* read back: ``{fourcc: lossless}``.

    Writes two tiny frames per candidate to a temporary file and decodes them; the value is
    True when the decoded frames are bit-exact.
    """
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 256, (16, 16, 3), dtype=np.uint8) for _ in range(2)]
    ok: dict[str, bool] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for code in candidates:
            path = Path(tmp) / f"probe_{code.strip()}{suffix}"
            writer = cv2.VideoWriter(
                str(path), cv2.CAP_FFMPEG, cv2.VideoWriter.fourcc(*code), 30.0, (16, 16)
            )
            if not writer.isOpened():
                continue
            for f in frames:
                writer.write(f)
            writer.release()
            cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
            got = []
            while True:
                good, im = cap.read()
                if not good:
                    break
                got.append(im)
            cap.release()
            if len(got) == len(frames):
                ok[code] = all(np.array_equal(a, b) for a, b in zip(got, frames, strict=True))
    return ok
