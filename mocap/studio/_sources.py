"""Frame sources: where a capture node gets frame ``t`` when FSS ``t`` arrives.

One interface, :class:`FrameSource`, paced by the caller: the node calls
``source.read(t)`` once per frame synchronisation signal (FSS) with the frame number, and
gets the frame converted to the node's :class:`FrameSpec` (size and pixel format, YUYV by
default). Implementations:

- :class:`~mocap.studio.SyntheticSource` (in ``_studio``): live render of camera ``i``;
- :class:`VideoFileSource`: a video file, frame ``t`` -> source frame ``floor(t * fps_src /
  fps_node)``;
- :class:`ImageSequenceSource`: a folder / glob / printf pattern of image files;
- :class:`DeviceSource`: a live ``cv2.VideoCapture`` (device index or URL such as RTSP),
  read continuously by a background thread so ``read`` returns the newest frame.

Every source counts source frames it **dropped** (skipped between two reads) and frames it
**repeated** (returned again because no newer one was due/available) in
:meth:`FrameSource.statistics`; nothing is skipped silently. Errors are clear:
``FileNotFoundError`` for a missing file, ``ValueError`` for an unreadable file or codec or
a size that cannot be converted, :class:`EndOfSource` (an ``EOFError``) past the end.
"""

from __future__ import annotations

import glob
import logging
import math
import os
import threading
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Self

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "DeviceSource",
    "EndOfSource",
    "FrameSource",
    "FrameSpec",
    "ImageSequenceSource",
    "VideoFileSource",
    "convert_frame",
    "open_source",
]

log = logging.getLogger(__name__)

PixelFormat = Literal["yuyv", "bgr", "gray"]
Fit = Literal["scale", "crop", "stretch"]
_ASPECT_TOLERANCE = 0.01  # relative aspect-ratio difference "scale" accepts


class EndOfSource(EOFError):
    """A finite source has no frame for the requested frame number."""


@dataclass(frozen=True)
class FrameSpec:
    """The node's frame format: ``width`` x ``height`` pixels in ``pixel_format``.

    ``yuyv``: ``(h, w, 2) uint8`` packed YUV 4:2:2 (needs an even width); ``bgr``:
    ``(h, w, 3) uint8``; ``gray``: ``(h, w) uint8``.
    """

    width: int = 320
    height: int = 240
    pixel_format: PixelFormat = "yuyv"

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"FrameSpec: size must be positive, got {self.width}x{self.height}")
        if self.pixel_format not in ("yuyv", "bgr", "gray"):
            raise ValueError(f"FrameSpec: unknown pixel_format {self.pixel_format!r}")
        if self.pixel_format == "yuyv" and self.width % 2:
            raise ValueError(f"FrameSpec: YUYV needs an even width, got {self.width}")

    @property
    def shape(self) -> tuple[int, ...]:
        """The numpy shape of one frame."""
        if self.pixel_format == "yuyv":
            return (self.height, self.width, 2)
        if self.pixel_format == "bgr":
            return (self.height, self.width, 3)
        return (self.height, self.width)

    @property
    def size(self) -> tuple[int, int]:
        return (self.width, self.height)

    @classmethod
    def from_shape(cls, shape: Sequence[int], dtype: str = "uint8") -> FrameSpec:
        """The spec of an output ``shape``/``dtype`` (as in a connection file's OutputSpec)."""
        if str(dtype) != "uint8":
            raise ValueError(f"FrameSpec.from_shape: frames are uint8, got dtype {dtype}")
        shape = tuple(int(v) for v in shape)
        if len(shape) == 2:
            return cls(shape[1], shape[0], "gray")
        if len(shape) == 3 and shape[2] in (2, 3):
            return cls(shape[1], shape[0], "yuyv" if shape[2] == 2 else "bgr")
        raise ValueError(f"FrameSpec.from_shape: cannot map shape {shape} to a pixel format")


def _fit_size(
    src: tuple[int, int], dst: tuple[int, int], fit: Fit
) -> tuple[int, int, int, int] | None:
    """Crop box ``(x, y, w, h)`` in the source to resize to ``dst``; None means no crop."""
    sw, sh = src
    dw, dh = dst
    a_src, a_dst = sw / sh, dw / dh
    if fit == "stretch" or abs(a_src / a_dst - 1.0) <= _ASPECT_TOLERANCE:
        return None
    if fit == "scale":
        raise ValueError(
            f"cannot convert a {sw}x{sh} frame to {dw}x{dh}: aspect ratio {a_src:.3f} vs "
            f"{a_dst:.3f}; use fit='crop' (centre crop) or fit='stretch'"
        )
    if fit != "crop":
        raise ValueError(f"fit must be 'scale', 'crop' or 'stretch', got {fit!r}")
    if a_src > a_dst:
        cw = round(sh * a_dst)
        return ((sw - cw) // 2, 0, cw, sh)
    ch = round(sw / a_dst)
    return (0, (sh - ch) // 2, sw, ch)


def convert_frame(
    image: NDArray[np.uint8],
    spec: FrameSpec,
    *,
    fit: Fit = "scale",
    out: NDArray[np.uint8] | None = None,
) -> NDArray[np.uint8]:
    """Convert a decoded frame to ``spec``: resize, then change the pixel format.

    ``image`` is ``(h, w)`` grey, ``(h, w, 3)`` BGR or ``(h, w, 4)`` BGRA, ``uint8``. A
    different size is resized (``INTER_AREA`` when shrinking) if the aspect ratio matches
    within 1 %; otherwise ``fit='crop'`` centre-crops first and ``fit='stretch'`` distorts,
    and the default raises ``ValueError``. ``out`` (the node's send buffer, ``spec.shape``)
    receives the result when given. Returns the converted frame.
    """
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
        raise ValueError(
            f"convert_frame: expected a uint8 image, got {getattr(image, 'dtype', type(image))}"
        )
    img: Any = image  # cv2 results are typed MatLike; keep one loose name for them
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    if img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    if not (img.ndim == 2 or (img.ndim == 3 and img.shape[2] == 3)):
        raise ValueError(f"convert_frame: cannot interpret an image of shape {img.shape}")
    src = (img.shape[1], img.shape[0])
    if src != spec.size:
        box = _fit_size(src, spec.size, fit)
        if box is not None:
            x, y, w, h = box
            img = img[y : y + h, x : x + w]
        shrink = img.shape[1] > spec.width or img.shape[0] > spec.height
        img = cv2.resize(
            img, spec.size, interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
        )
    if out is not None and out.shape != spec.shape:
        raise ValueError(f"convert_frame: out has shape {out.shape}, spec needs {spec.shape}")
    gray = img.ndim == 2
    result: Any
    if spec.pixel_format == "yuyv":
        bgr = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if gray else img
        result = cv2.cvtColor(bgr, cv2.COLOR_BGR2YUV_YUYV)
    elif spec.pixel_format == "bgr":
        result = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if gray else img
    else:
        result = img if gray else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if out is not None:
        np.copyto(out, result)
        return out
    return np.ascontiguousarray(result)


class FrameSource(ABC):
    """Frames on demand, one call per FSS: ``read(t)`` returns frame ``t`` in :attr:`spec`.

    Subclasses implement :meth:`_read_source_frame`; the base class converts, counts and
    closes. ``read`` blocks for at most one decode (or, for a device, its ``timeout``).
    Not thread-safe: one caller (the capture node's processing loop).
    """

    spec: FrameSpec

    def __init__(self, spec: FrameSpec, *, fit: Fit = "scale") -> None:
        self.spec = spec
        self.fit: Fit = fit
        self._frames = 0
        self._dropped = 0
        self._repeated = 0
        self._rewound = 0
        self._last_index: int | None = None
        self._closed = False
        self._expected: tuple[tuple[int, int], str] | None = None

    def require_size(self, size: tuple[int, int], label: str) -> Self:
        """Refuse source frames that are not ``size`` (width, height) pixels, instead of
        resizing them: a calibrated camera's intrinsics hold for its own frame size only.
        ``label`` names what fixed the size (``camera 'cam01' in calibration.toml``) in the
        ``ValueError``. Checked at once where the size is known, else at each read."""
        self._expected = ((int(size[0]), int(size[1])), label)
        native = getattr(self, "source_size", None)
        if native is not None:
            self._check_size(tuple(native))
        return self

    def _check_size(self, native: tuple[int, ...]) -> None:
        if self._expected is None:
            return
        (w, h), label = self._expected
        if native != (w, h):
            raise ValueError(
                f"{self.describe()}: frames are {native[0]}x{native[1]} but {label} is "
                f"{w}x{h}; record at the calibrated size or recalibrate"
            )

    def describe(self) -> str:
        """What this source reads, for messages (a path, a URL, a device)."""
        return type(self).__name__

    def native_size(self) -> tuple[int, int]:
        """(width, height) of the source's own frames, before any conversion to
        :attr:`spec` (reads the first frame where the size is not known yet)."""
        native = getattr(self, "source_size", None)
        if native is None:
            image = self._read_source_frame(0)[1]
            native = (image.shape[1], image.shape[0])
        return int(native[0]), int(native[1])

    @abstractmethod
    def _read_source_frame(self, frame: int) -> tuple[int, NDArray[np.uint8]]:
        """The source's frame for FSS ``frame``: ``(source_index, image)``, unconverted."""

    def read(self, frame: int, out: NDArray[np.uint8] | None = None) -> NDArray[np.uint8]:
        """Frame number ``frame`` (>= 0) converted to :attr:`spec` (into ``out`` if given).

        Raises :class:`EndOfSource` past the end of a finite source, ``ValueError`` when
        the source frame cannot be decoded or converted, ``RuntimeError`` after close.
        """
        if self._closed:
            raise RuntimeError(f"{type(self).__name__}: read after close")
        if frame < 0:
            raise ValueError(f"read: frame must be >= 0, got {frame}")
        index, image = self._read_source_frame(int(frame))
        if self._expected is not None:
            self._check_size((image.shape[1], image.shape[0]))
        self._account(index)
        return convert_frame(image, self.spec, fit=self.fit, out=out)

    def _account(self, index: int) -> None:
        last = self._last_index
        if last is not None:
            if index == last:
                self._repeated += 1
            elif index > last + 1:
                self._dropped += index - last - 1
                log.debug("source.dropped count=%d at=%d", index - last - 1, index)
            elif index < last:
                self._rewound += 1
        self._last_index = index
        self._frames += 1

    def statistics(self) -> dict[str, Any]:
        """Counters: ``frames`` returned, source frames ``dropped`` between reads, frames
        ``repeated``, backwards jumps ``rewound``, and the ``last_index`` read."""
        return {
            "kind": type(self).__name__,
            "frames": self._frames,
            "dropped": self._dropped,
            "repeated": self._repeated,
            "rewound": self._rewound,
            "last_index": self._last_index,
        }

    def close(self) -> None:
        """Release the underlying file or device; idempotent."""
        self._closed = True

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _source_index(frame: int, src_fps: float, node_fps: float) -> int:
    # The small epsilon keeps exact ratios (e.g. 60 -> 30 fps) from flooring one frame low.
    return int(math.floor(frame * src_fps / node_fps + 1e-9))


class VideoFileSource(FrameSource):
    """Frames from a video file; FSS ``t`` shows source frame ``floor(t fps_src / fps)``.

    ``fps`` is the node's frame rate (default: the file's own, i.e. one source frame per
    FSS). Reading forward decodes sequentially (skipped frames are grabbed, not decoded,
    and counted as dropped); a backwards jump seeks. Past the last frame ``read`` raises
    :class:`EndOfSource`, or wraps around with ``loop=True``.

    Raises ``FileNotFoundError`` for a missing file and ``ValueError`` when OpenCV cannot
    open or decode it (unknown container or codec).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        spec: FrameSpec | None = None,
        *,
        fps: float | None = None,
        loop: bool = False,
        fit: Fit = "scale",
    ) -> None:
        super().__init__(spec or FrameSpec(), fit=fit)
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"video file not found: {self.path}")
        self._cap = cv2.VideoCapture(str(self.path), cv2.CAP_FFMPEG)
        if not self._cap.isOpened():
            raise ValueError(f"cannot open video {self.path}: unknown container or codec")
        good, first = self._cap.read()
        if not good or first is None:
            self._cap.release()
            raise ValueError(f"cannot decode video {self.path}: unreadable codec or empty file")
        self.source_fps = float(self._cap.get(cv2.CAP_PROP_FPS)) or 30.0
        self.fps = float(fps) if fps else self.source_fps
        count = int(self._cap.get(cv2.CAP_PROP_FRAME_COUNT))
        self.frame_count: int | None = count if count > 0 else None
        self.source_size = (first.shape[1], first.shape[0])
        self.loop = loop
        self._next = 1  # index of the frame the decoder returns next
        self._cached: tuple[int, Any] = (0, first)
        # Fail now, not at the first FSS, if the size cannot be converted.
        if self.source_size != self.spec.size:
            _fit_size(self.source_size, self.spec.size, fit)

    def describe(self) -> str:
        return f"video {self.path}"

    def __len__(self) -> int:
        """Number of FSS frames this source can serve (without looping)."""
        if self.frame_count is None:
            raise TypeError("frame count unknown for this video")
        return int(math.ceil(self.frame_count * self.fps / self.source_fps - 1e-9))

    def _read_source_frame(self, frame: int) -> tuple[int, Any]:
        index = _source_index(frame, self.source_fps, self.fps)
        if self.frame_count is not None and index >= self.frame_count:
            if not self.loop:
                raise EndOfSource(f"{self.path.name}: no frame {index} (has {self.frame_count})")
            index %= self.frame_count
        if index == self._cached[0]:
            return self._cached
        if index < self._next:  # backwards: seek
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, index)
            self._next = index
        while self._next < index:
            if not self._cap.grab():
                raise EndOfSource(f"{self.path.name}: ended before frame {index}")
            self._next += 1
        good, image = self._cap.read()
        if not good or image is None:
            raise EndOfSource(f"{self.path.name}: cannot decode frame {index}")
        self._next = index + 1
        self._cached = (index, image)
        return self._cached

    def close(self) -> None:
        if not self._closed:
            self._cap.release()
        super().close()


def _expand_images(pattern: str | os.PathLike[str] | Sequence[str | os.PathLike[str]]) -> list[Path]:
    if isinstance(pattern, str | os.PathLike):
        text = os.fspath(pattern)
        path = Path(text)
        if path.is_dir():
            exts = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".pgm"}
            files = sorted(p for p in path.iterdir() if p.suffix.lower() in exts)
            if not files:
                raise FileNotFoundError(f"no image files in folder {path}")
            return files
        if "%" in text:  # printf pattern, e.g. frame_%04d.png, numbered from 0 or 1
            files = []
            start = 0 if Path(text % 0).is_file() else 1
            i = start
            while Path(text % i).is_file():
                files.append(Path(text % i))
                i += 1
            if not files:
                raise FileNotFoundError(f"no image files match {text}")
            return files
        if any(ch in text for ch in "*?["):
            files = [Path(p) for p in sorted(glob.glob(text))]
            if not files:
                raise FileNotFoundError(f"no image files match {text}")
            return files
        raise FileNotFoundError(f"image sequence not found: {text}")
    files = [Path(p) for p in pattern]
    if not files:
        raise ValueError("image sequence: empty list of files")
    return files


class ImageSequenceSource(FrameSource):
    """Frames from numbered image files (a folder, a glob, a ``%04d`` pattern or a list).

    Files are ordered by name; ``fps`` is the sequence's frame rate and ``node_fps`` the
    node's (both default 30, i.e. file ``t`` for FSS ``t``). A listed file that is missing
    raises ``FileNotFoundError`` when it is due; one OpenCV cannot read raises ``ValueError``.
    """

    def __init__(
        self,
        pattern: str | os.PathLike[str] | Sequence[str | os.PathLike[str]],
        spec: FrameSpec | None = None,
        *,
        fps: float = 30.0,
        node_fps: float | None = None,
        loop: bool = False,
        fit: Fit = "scale",
    ) -> None:
        super().__init__(spec or FrameSpec(), fit=fit)
        self.files = _expand_images(pattern)
        self.source_fps = float(fps)
        self.fps = float(node_fps) if node_fps else self.source_fps
        self.loop = loop
        self._cached: tuple[int, Any] | None = None

    def describe(self) -> str:
        first = self.files[0]
        return f"images {first.parent}/{first.name}..." if len(self.files) > 1 else str(first)

    def __len__(self) -> int:
        return int(math.ceil(len(self.files) * self.fps / self.source_fps - 1e-9))

    def _read_source_frame(self, frame: int) -> tuple[int, NDArray[np.uint8]]:
        index = _source_index(frame, self.source_fps, self.fps)
        if index >= len(self.files):
            if not self.loop:
                raise EndOfSource(f"image sequence has no frame {index} ({len(self.files)} files)")
            index %= len(self.files)
        if self._cached is not None and self._cached[0] == index:
            return self._cached
        path = self.files[index]
        if not path.is_file():
            raise FileNotFoundError(f"image file not found: {path}")
        image: Any = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise ValueError(f"cannot read image {path}: unknown format or corrupt file")
        if image.dtype != np.uint8:  # 16-bit PNG/TIFF: keep the top 8 bits
            image = (image >> 8).astype(np.uint8) if image.dtype == np.uint16 else image.astype(
                np.uint8
            )
        cached = (index, image)
        self._cached = cached
        return cached


class DeviceSource(FrameSource):
    """A live camera: ``cv2.VideoCapture(device)`` with ``device`` an index or a URL.

    A daemon thread reads the device continuously and keeps only the newest frame with its
    sequence number, so ``read(t)`` returns the freshest picture without a growing queue
    (what a camera node wants). ``read`` waits up to ``timeout`` seconds for a frame newer
    than the one it returned last; if none comes it returns the last one again (counted as
    repeated), and device frames never returned are counted as dropped. Raises
    ``ValueError`` when the device cannot be opened, or when no first frame arrives within
    ``timeout``. ``capture_factory`` exists for tests (any object with ``read``/``release``).
    """

    def __init__(
        self,
        device: int | str,
        spec: FrameSpec | None = None,
        *,
        timeout: float = 1.0,
        fit: Fit = "scale",
        capture_factory: Callable[[int | str], Any] | None = None,
    ) -> None:
        super().__init__(spec or FrameSpec(), fit=fit)
        if isinstance(device, str) and device.strip().isdigit():
            device = int(device)  # "0" means device 0, as on a command line
        self.device = device
        self.timeout = float(timeout)
        factory = capture_factory or cv2.VideoCapture
        self._cap = factory(device)
        if hasattr(self._cap, "isOpened") and not self._cap.isOpened():
            raise ValueError(f"cannot open video device {device!r}")
        self._cond = threading.Condition()
        self._latest: tuple[int, Any] | None = None
        self._seq = -1
        self._stop = threading.Event()
        self._error: str | None = None
        self._thread = threading.Thread(
            target=self._pump, name=f"DeviceSource({device!r})", daemon=True
        )
        self._thread.start()

    def describe(self) -> str:
        return f"video device {self.device!r}"

    def _pump(self) -> None:
        while not self._stop.is_set():
            good, image = self._cap.read()
            with self._cond:
                if not good or image is None:
                    self._error = f"video device {self.device!r} stopped delivering frames"
                    self._cond.notify_all()
                    return
                self._seq += 1
                self._latest = (self._seq, image)
                self._cond.notify_all()

    def _read_source_frame(self, frame: int) -> tuple[int, NDArray[np.uint8]]:
        last = self._last_index
        with self._cond:
            self._cond.wait_for(
                lambda: self._error is not None
                or (self._latest is not None and (last is None or self._latest[0] > last)),
                timeout=self.timeout,
            )
            latest = self._latest
            error = self._error
        if latest is None:
            raise ValueError(error or f"no frame from video device {self.device!r} "
                             f"within {self.timeout} s")
        if error is not None and last is not None and latest[0] <= last:
            raise EndOfSource(error)
        return latest

    def close(self) -> None:
        if not self._closed:
            self._stop.set()
            self._thread.join(timeout=max(1.0, self.timeout))
            self._cap.release()
        super().close()


_VIDEO_SUFFIXES = {".mp4", ".avi", ".mkv", ".mov", ".webm", ".m4v", ".mpg", ".mpeg", ".wmv"}
_IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".pgm"}


def open_source(
    location: int | str | os.PathLike[str], spec: FrameSpec | None = None, **kwargs: Any
) -> FrameSource:
    """Open the real source named by ``location`` (what a capture node's ``args`` say).

    - an ``int``, a string of digits or ``device:N`` -> :class:`DeviceSource` (camera N);
    - a URL (``rtsp://``, ``http(s)://``, ``udp://``, ``tcp://``) -> :class:`DeviceSource`;
    - a folder, a glob, a ``%d`` pattern or an image file -> :class:`ImageSequenceSource`;
    - a video file -> :class:`VideoFileSource`.

    ``kwargs`` go to the source's constructor. Raises ``FileNotFoundError`` for a path
    that does not exist and ``ValueError`` for a file type it does not know.
    """
    if isinstance(location, int):
        return DeviceSource(location, spec, **kwargs)
    text = os.fspath(location)
    if text.startswith("device:"):
        return DeviceSource(int(text.split(":", 1)[1]), spec, **kwargs)
    if text.strip().isdigit():
        return DeviceSource(int(text), spec, **kwargs)
    if "://" in text:
        return DeviceSource(text, spec, **kwargs)
    path = Path(text)
    if path.is_dir() or "%" in text or any(ch in text for ch in "*?["):
        return ImageSequenceSource(text, spec, **kwargs)
    suffix = path.suffix.lower()
    if suffix in _IMAGE_SUFFIXES:
        if not path.is_file():
            raise FileNotFoundError(f"image file not found: {path}")
        return ImageSequenceSource([path], spec, **kwargs)
    if suffix in _VIDEO_SUFFIXES or path.is_file():
        return VideoFileSource(path, spec, **kwargs)
    raise FileNotFoundError(f"frame source not found: {text}")
