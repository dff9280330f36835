"""Frame sources: conversion to the node's frame spec, pacing by frame number, counters, errors."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from mocap.studio import (
    DeviceSource,
    EndOfSource,
    FrameSpec,
    ImageSequenceSource,
    Studio,
    VideoFileSource,
    VideoWriter,
    bgr_to_yuyv,
    convert_frame,
    read_frame_index,
    stamp_frame_index,
    yuyv_to_bgr,
)


def _frames(n: int, size: tuple[int, int] = (320, 240)) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    out = []
    for i in range(n):
        img = np.empty((size[1], size[0], 3), np.uint8)
        img[:] = rng.integers(40, 200, 3)
        stamp_frame_index(img, i)
        out.append(img)
    return out


@pytest.fixture(scope="module")
def video(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("video") / "clip.mp4"
    with VideoWriter(path, (320, 240), 30.0) as writer:
        for img in _frames(20):
            writer.write(img)
    return path


# ---------------------------------------------------------------- FrameSpec / convert_frame
def test_frame_spec_shapes() -> None:
    assert FrameSpec().shape == (240, 320, 2)
    assert FrameSpec(64, 48, "bgr").shape == (48, 64, 3)
    assert FrameSpec(64, 48, "gray").shape == (48, 64)
    assert FrameSpec.from_shape((240, 320, 2)) == FrameSpec(320, 240, "yuyv")
    assert FrameSpec.from_shape([48, 64]) == FrameSpec(64, 48, "gray")
    with pytest.raises(ValueError, match="even width"):
        FrameSpec(321, 240)
    with pytest.raises(ValueError, match="uint8"):
        FrameSpec.from_shape((240, 320, 2), "float32")
    with pytest.raises(ValueError, match="cannot map shape"):
        FrameSpec.from_shape((240, 320, 5))


def test_convert_frame_formats_and_resize() -> None:
    img = np.zeros((480, 640, 3), np.uint8)
    img[:, :320] = (200, 100, 50)
    yuyv = convert_frame(img, FrameSpec())
    assert yuyv.shape == (240, 320, 2)
    back = yuyv_to_bgr(yuyv)
    # A 2x downscale keeps the left half's colour (INTER_AREA averages whole pixels).
    assert np.abs(back[:, :150].astype(int) - (200, 100, 50)).max() <= 3
    gray = convert_frame(img[:, :, 0], FrameSpec(320, 240, "bgr"))
    assert gray.shape == (240, 320, 3)
    bgra = np.dstack([img, np.full(img.shape[:2], 255, np.uint8)])
    assert convert_frame(bgra, FrameSpec(64, 48, "gray")).shape == (48, 64)
    out = np.zeros((240, 320, 2), np.uint8)
    assert convert_frame(img, FrameSpec(), out=out) is out
    np.testing.assert_array_equal(out, yuyv)
    # Same size, YUYV: exactly cv2's conversion.
    small = img[::2, ::2].copy()
    np.testing.assert_array_equal(convert_frame(small, FrameSpec()), bgr_to_yuyv(small))


def test_convert_frame_refuses_what_it_cannot_convert() -> None:
    wide = np.zeros((1080, 1920, 3), np.uint8)
    with pytest.raises(ValueError, match=r"1920x1080 frame to 320x240: aspect ratio 1.778"):
        convert_frame(wide, FrameSpec())
    wide[:, 840:1080] = 255  # a centred white band survives a centre crop
    cropped = convert_frame(wide, FrameSpec(320, 240, "gray"), fit="crop")
    assert cropped.shape == (240, 320) and cropped[:, 150:170].min() > 200
    assert convert_frame(wide, FrameSpec(320, 240, "gray"), fit="stretch").shape == (240, 320)
    with pytest.raises(ValueError, match="cannot interpret"):
        convert_frame(np.zeros((10, 10, 2), np.uint8), FrameSpec())
    with pytest.raises(ValueError, match="uint8"):
        convert_frame(np.zeros((10, 10, 3), np.float32), FrameSpec())
    with pytest.raises(ValueError, match="out has shape"):
        convert_frame(np.zeros((240, 320, 3), np.uint8), FrameSpec(),
                      out=np.zeros((240, 320, 3), np.uint8))


# ---------------------------------------------------------------- video files
def test_video_source_reads_every_frame_in_order(video: Path) -> None:
    with VideoFileSource(video, FrameSpec(320, 240, "bgr")) as src:
        assert len(src) == 20 and src.source_fps == 30.0
        assert [read_frame_index(src.read(t)) for t in range(20)] == list(range(20))
        with pytest.raises(EndOfSource):
            src.read(20)
        stats = src.statistics()
        assert stats["frames"] == 20 and stats["dropped"] == 0 and stats["repeated"] == 0


def test_video_source_counts_dropped_repeated_and_rewinds(video: Path) -> None:
    spec = FrameSpec(320, 240, "bgr")
    # Node at 15 fps on a 30 fps file: every other source frame is dropped.
    with VideoFileSource(video, spec, fps=15.0) as src:
        assert len(src) == 10
        assert [read_frame_index(src.read(t)) for t in range(10)] == list(range(0, 20, 2))
        assert src.statistics()["dropped"] == 9
    # Node at 60 fps: each source frame is shown twice.
    with VideoFileSource(video, spec, fps=60.0) as src:
        assert [read_frame_index(src.read(t)) for t in range(6)] == [0, 0, 1, 1, 2, 2]
        assert src.statistics()["repeated"] == 3
    # Skipping FSS numbers (a late node) drops source frames; going back seeks.
    with VideoFileSource(video, spec, loop=True) as src:
        assert read_frame_index(src.read(0)) == 0
        assert read_frame_index(src.read(5)) == 5
        assert read_frame_index(src.read(2)) == 2
        assert read_frame_index(src.read(23)) == 3  # loop: 23 mod 20
        stats = src.statistics()
        assert stats["dropped"] == 4 and stats["rewound"] == 1


def test_video_source_errors(tmp_path: Path, video: Path) -> None:
    with pytest.raises(FileNotFoundError, match="video file not found"):
        VideoFileSource(tmp_path / "missing.mp4")
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"\x00not a video\x00" * 100)
    with pytest.raises(ValueError, match="cannot (open|decode) video"):
        VideoFileSource(junk)
    with pytest.raises(ValueError, match="aspect ratio"):
        VideoFileSource(video, FrameSpec(320, 320))
    src = VideoFileSource(video)
    src.close()
    with pytest.raises(RuntimeError, match="after close"):
        src.read(0)


# ---------------------------------------------------------------- image sequences
def test_image_sequence_source(tmp_path: Path) -> None:
    for i, img in enumerate(_frames(5, (640, 480))):
        cv2.imwrite(str(tmp_path / f"f_{i:03d}.png"), img)
    for pattern in (tmp_path, str(tmp_path / "f_*.png"), str(tmp_path / "f_%03d.png")):
        with ImageSequenceSource(pattern, FrameSpec(640, 480, "bgr")) as src:
            assert len(src) == 5
            assert [read_frame_index(src.read(t)) for t in range(5)] == list(range(5))
            with pytest.raises(EndOfSource):
                src.read(5)
    # Resized to the node's 320x240 YUYV; a 60 fps node shows each 30 fps file twice.
    with ImageSequenceSource(tmp_path, node_fps=60.0) as src:
        assert len(src) == 10
        assert src.read(2).shape == (240, 320, 2)  # file 1
        src.read(3)  # file 1 again
        assert src.statistics()["repeated"] == 1 and src.statistics()["dropped"] == 0
    with pytest.raises(FileNotFoundError, match="no image files"):
        ImageSequenceSource(tmp_path / "x_*.png")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "a.png").write_bytes(b"garbage")
    with ImageSequenceSource(bad) as src, pytest.raises(ValueError, match="cannot read image"):
        src.read(0)
    gone = ImageSequenceSource([tmp_path / "f_000.png", tmp_path / "gone.png"],
                               FrameSpec(640, 480, "bgr"))
    gone.read(0)
    with pytest.raises(FileNotFoundError, match="gone.png"):
        gone.read(1)


# ---------------------------------------------------------------- live devices
class _FakeCapture:
    """A camera that delivers one frame each time the test releases it."""

    def __init__(self, frames: list[np.ndarray]) -> None:
        self.frames = frames
        self.gate = threading.Semaphore(0)
        self.released = False
        self.delivered = 0

    def isOpened(self) -> bool:
        return True

    def read(self) -> tuple[bool, Any]:
        self.gate.acquire()
        if self.delivered >= len(self.frames):
            return False, None
        img = self.frames[self.delivered]
        self.delivered += 1
        return True, img

    def release(self) -> None:
        self.released = True
        self.gate.release()


def test_device_source_newest_frame_dropped_and_repeated() -> None:
    fake = _FakeCapture(_frames(10))
    src = DeviceSource(0, FrameSpec(320, 240, "bgr"), timeout=5.0, capture_factory=lambda d: fake)
    try:
        fake.gate.release()
        assert read_frame_index(src.read(0)) == 0
        for _ in range(3):
            fake.gate.release()
        # Wait (bounded) until the pump has taken all three frames, then read the newest.
        with src._cond:
            assert src._cond.wait_for(lambda: src._seq == 3, timeout=5.0)
        assert read_frame_index(src.read(1)) == 3
        assert src.statistics()["dropped"] == 2
        src.timeout = 0.01  # no new frame: the last one is repeated after the timeout
        assert read_frame_index(src.read(2)) == 3
        assert src.statistics()["repeated"] == 1
    finally:
        fake.gate.release()  # let the pump's pending read return so close() joins at once
        src.close()
    assert fake.released


def test_device_source_errors() -> None:
    class Closed:
        def isOpened(self) -> bool:
            return False

        def release(self) -> None:
            pass

    with pytest.raises(ValueError, match="cannot open video device 7"):
        DeviceSource(7, capture_factory=lambda d: Closed())
    fake = _FakeCapture([])
    src = DeviceSource("rtsp://example/cam", timeout=5.0, capture_factory=lambda d: fake)
    try:
        fake.gate.release()  # the device ends without ever delivering a frame
        with pytest.raises(ValueError, match="stopped delivering"):
            src.read(0)
    finally:
        src.close()


# ---------------------------------------------------------------- synthetic
def test_synthetic_source_is_the_studio_view() -> None:
    studio = Studio(3, "wave", seed=0)
    with studio.source(1) as src:
        np.testing.assert_array_equal(src.read(7), studio.render(1, 7).yuyv)
        out = np.zeros((240, 320, 2), np.uint8)
        assert src.read(8, out) is out
        np.testing.assert_array_equal(out, studio.render(1, 8).yuyv)
        assert src.statistics()["frames"] == 2 and src.statistics()["dropped"] == 0
    with studio.source("cam03", FrameSpec(160, 120, "gray")) as small:
        assert small.read(0).shape == (120, 160)


def test_open_source_dispatches_on_location(tmp_path: Path, video: Path) -> None:
    from mocap.studio import open_source

    with open_source(video) as src:
        assert isinstance(src, VideoFileSource)
    cv2.imwrite(str(tmp_path / "one.png"), _frames(1)[0])
    with open_source(tmp_path / "one.png", FrameSpec(320, 240, "bgr")) as src:
        assert isinstance(src, ImageSequenceSource) and read_frame_index(src.read(0)) == 0
    with open_source(tmp_path) as src:
        assert isinstance(src, ImageSequenceSource)
    with pytest.raises(FileNotFoundError):
        open_source(tmp_path / "missing.mp4")
    fake = _FakeCapture([])
    for location in (0, "3", "device:2", "rtsp://cam.local/stream"):
        seen: list[object] = []

        def factory(d: int | str, seen: list[object] = seen) -> _FakeCapture:
            seen.append(d)
            return fake

        fake.gate.release()
        src = open_source(location, capture_factory=factory, timeout=5.0)
        src.close()
        assert isinstance(src, DeviceSource)
        assert seen[0] == ({"3": 3, "device:2": 2}.get(location, location)
                           if isinstance(location, str) else location)


def test_video_writer_and_codecs(tmp_path: Path) -> None:
    from mocap.studio import probe_codecs

    codecs = probe_codecs()
    assert codecs.get("FFV1") is True  # the session default is lossless on this build
    assert codecs.get("mp4v") is False  # available, lossy
    with pytest.raises(ValueError, match="four-character"):
        VideoWriter(tmp_path / "a.mp4", (64, 48), 30.0, codec="H26")
    with VideoWriter(tmp_path / "b.mp4", (64, 48), 30.0) as writer:
        with pytest.raises(ValueError, match="frame is 32x48, video is 64x48"):
            writer.write(np.zeros((48, 32, 3), np.uint8))
        writer.write(np.zeros((48, 64, 3), np.uint8))
        assert writer.frames == 1
