"""Live cameras in the connection file (issue 14 item 2): capture nodes with ``source:`` and
``calibration:``, a local HTTP MJPEG stream, task-arg validation at node start, and a wrong
``image`` shape failing the run instead of passing as "ok, degraded"."""

from __future__ import annotations

import http.server
import os
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest

from mocap.cli import main as mocap_main
from mocap.nodes import capture
from mocap.nodes._live import open_live_camera
from mocap.studio import (
    FrameSpec,
    VideoWriter,
    open_source,
    read_frame_index,
    stamp_frame_index,
    yuyv_to_bgr,
)
from rpv_async._exceptions import TaskError
from rpv_async.config import load_connection
from rpv_async.launcher import simulate
from rpv_async.node import check_args

FRAMES = 8


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``mocap synth`` output for two cameras (cam05, cam06), plus cam05 re-encoded at the
    test cluster's 10 fps (one video frame per FSS) and cam06 as a PNG folder."""
    out = tmp_path_factory.mktemp("rig")
    assert mocap_main(["synth", "--cameras", "2", "--frames", str(FRAMES), "--mark", "-q",
                       "-o", str(out)]) == 0
    (out / "cam06_png").mkdir()
    cap = cv2.VideoCapture(str(out / "cam06.mp4"))
    for t in range(FRAMES):
        ok, image = cap.read()
        assert ok
        cv2.imwrite(str(out / "cam06_png" / f"{t:05d}.png"), image)
    cap.release()
    cap = cv2.VideoCapture(str(out / "cam05.mp4"))
    with VideoWriter(out / "cam05_10fps.mp4", (320, 240), 10.0) as writer:
        for _ in range(FRAMES):
            ok, image = cap.read()
            assert ok
            writer.write(image)
    cap.release()
    return out


def _cluster(rig: Path, tmp_path: Path, *, image_shape: str = "[240, 320, 2]",
             extra: str = "") -> Path:
    """Two live cameras (a video file and an image folder) and the integration node. 10 fps:
    eight frames in under a second, slow enough for a loaded 2-core box to keep up."""
    calib = rig / "calibration.toml"
    text = f"""
cluster: {{name: live2, frame_rate: 10, sync: 0, frames: {FRAMES}, error_mode: data_missing}}
nodes:
  0: {{keyword: rpv.sync}}
  1: &camera
    keyword: mocap.capture
    optional: true
    restart: true
    args: {{source: {rig / 'cam05_10fps.mp4'}, calibration: {calib}{extra}}}
    outputs:
      blobs: {{shape: [6, 6], dtype: float32}}
      image: {{shape: {image_shape}, dtype: uint8}}
    async_inputs:
      views: {{from: 7.views}}
  2:
    <<: *camera
    args: {{source: {rig / 'cam06_png'}, calibration: {calib}{extra}}}
  7:
    keyword: mocap.integrate
    min_sources: 2
    args: {{calibration: {calib}, out: {tmp_path / 'run'}, mosaic: false}}
    inputs:
      blobs: {{from: [1.blobs, 2.blobs]}}
      images: {{from: [1.image, 2.image]}}
    outputs:
      views: {{shape: [2, 6, 6], dtype: float64, async: true}}
"""
    path = tmp_path / "live2.yaml"
    path.write_text(text)
    return path


async def _run(file: Path) -> dict:
    with open(os.devnull, "w") as devnull:
        result = await simulate(load_connection(file), str(file), live=False, out=devnull,
                                timeout=60)
    summary = result.summary()
    summary["_exit_code"] = result.exit_code
    return summary


@pytest.mark.timeout(90)
async def test_a_two_camera_cluster_runs_from_a_video_file_and_an_image_folder(
        rig: Path, tmp_path: Path) -> None:
    s = await _run(_cluster(rig, tmp_path))
    assert s["ok"] and s["_exit_code"] == 0, s["failed"]
    cams = {pc: s["nodes"][pc]["post"] for pc in ("1", "2")}
    assert cams["1"]["camera"] == "cam05" and cams["2"]["camera"] == "cam06"
    assert cams["1"]["source"]["kind"] == "VideoFileSource"
    assert cams["2"]["source"]["kind"] == "ImageSequenceSource"
    for post in cams.values():
        # Frames are read by FSS number: the last one read is the run's last frame.
        assert post["frames_read"] >= 1 and post["source"]["last_index"] == FRAMES - 1
        assert post["frames_tracked"] == post["frames_read"]
    # Drops are allowed on a loaded box (counted), but the integration node fused frames.
    integ = s["nodes"]["7"]
    assert integ["processed"] >= 1
    assert integ["processed"] + sum(integ["dropped"].values()) == FRAMES
    assert (tmp_path / "run" / "points3d.json").is_file()


@pytest.mark.timeout(90)
async def test_a_wrong_image_shape_fails_the_run_naming_each_camera(rig: Path,
                                                                   tmp_path: Path) -> None:
    # Every camera fails in pre; with min_sources 2 that is a failed run (exit 1), not
    # "ok, degraded", and each camera's own error is in the reason.
    s = await _run(_cluster(rig, tmp_path, image_shape="[200, 320, 2]"))
    assert not s["ok"] and s["_exit_code"] == 1
    reason = s["failed"]["reason"]
    assert s["failed"]["pc"] == 7 and "min_sources 2" in reason
    for pc, name in ((1, "cam05"), (2, "cam06")):
        assert (f"PC {pc}: node {pc} pre: ValueError: outputs.image: the connection file says "
                f"shape [200, 320, 2] but camera {name} delivers 320x240 YUV422 frames; "
                "set it to [240, 320, 2]") in reason
        assert s["nodes"][str(pc)]["restarts"] == 0  # a set-up error is not retried


@pytest.mark.timeout(90)
async def test_an_unknown_arg_fails_the_node_at_start_naming_pc_and_key(rig: Path,
                                                                       tmp_path: Path) -> None:
    s = await _run(_cluster(rig, tmp_path, extra=", detectr: blobs"))
    assert not s["ok"] and s["_exit_code"] == 1
    reason = s["failed"]["reason"]
    assert "PC 1: node 1 args: mocap.capture args.detectr: unknown argument" in reason
    assert "PC 2: node 2 args: mocap.capture args.detectr: unknown argument" in reason


def test_check_args_names_the_pc_and_each_wrong_key() -> None:
    good = check_args(capture, {"source": 0, "calibration": "c.toml", "camera": "2",
                                "_pc": 3})
    assert good["camera"] == 2 and good["_pc"] == 3  # coerced; private keys kept
    with pytest.raises(TaskError) as err:
        check_args(capture, {"sourc": "rtsp://cam", "camera": "left", "detector": "dnn",
                             "_pc": 3}, pc=3)
    text = str(err.value)
    assert text.startswith("node 3 args: mocap.capture args.")
    assert "args.sourc: unknown argument (known: calibration, camera, cameras" in text
    assert "args.camera: Input should be a valid integer" in text and "'left'" in text
    assert "args.detector: Input should be 'blobs' or 'keypoints', got 'dnn'" in text


def test_a_source_of_another_size_than_the_calibration_is_refused(rig: Path,
                                                                  tmp_path: Path) -> None:
    small = tmp_path / "small"
    small.mkdir()
    for t in range(3):
        cv2.imwrite(str(small / f"{t}.png"), np.zeros((120, 160, 3), np.uint8))
    args = {"source": str(small), "calibration": str(rig / "calibration.toml"), "_pc": 2}
    with pytest.raises(ValueError, match=r"frames are 160x120 but camera 'cam06' in "
                                         r"calibration.toml is 320x240"):
        open_live_camera(args, 2)[0].read(1, 0)


def test_keypoints_detector_is_a_clear_choice(rig: Path) -> None:
    # One dispatch point: without mocap.keypoints installed it says so; with it, a tracker.
    from mocap.detectors import DetectorUnavailable, make_detector

    try:
        tracker = make_detector("keypoints", skin=_unused, background=_unused)
    except DetectorUnavailable as exc:
        assert "detector 'keypoints' is not available" in str(exc)
    else:
        assert hasattr(tracker, "update") and hasattr(tracker, "reset")
    with pytest.raises(ValueError, match="expected one of blobs, keypoints, got 'sift'"):
        make_detector("sift", skin=_unused, background=_unused)


def _unused() -> None:
    raise AssertionError("the keypoint detector needs no skin model or background")


# -- a local HTTP MJPEG stream ------------------------------------------------------------
class _MjpegHandler(http.server.BaseHTTPRequestHandler):
    """multipart/x-mixed-replace JPEG frames, each stamped with its index, at ~50 fps."""

    frames = 200

    def do_GET(self) -> None:
        self.send_response(200)
        self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
        self.end_headers()
        image = np.full((240, 320, 3), 90, np.uint8)
        try:
            for t in range(self.frames):
                stamp_frame_index(image, t)
                ok, jpg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])
                assert ok
                data = jpg.tobytes()
                self.wfile.write(b"--frame\r\nContent-Type: image/jpeg\r\n"
                                 b"Content-Length: %d\r\n\r\n" % len(data) + data + b"\r\n")
                time.sleep(0.02)
        except (BrokenPipeError, ConnectionResetError):
            pass  # the reader closed the stream

    def log_message(self, *args: object) -> None:
        pass


@pytest.fixture
def mjpeg_url() -> Iterator[str]:
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), _MjpegHandler)
    server.daemon_threads = True
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/stream.mjpg"
    finally:
        server.shutdown()
        server.server_close()
        thread.join(5)


@pytest.mark.timeout(30)
def test_an_http_mjpeg_stream_is_read_by_the_opencv_build(mjpeg_url: str) -> None:
    # This opencv-python-headless build's FFmpeg backend reads multipart MJPEG over HTTP,
    # so http:// sources go through cv2.VideoCapture (DeviceSource), no reader of our own.
    with open_source(mjpeg_url, FrameSpec(320, 240), timeout=5.0) as src:
        seen = []
        for t in range(5):
            frame = src.read(t)
            assert frame.shape == (240, 320, 2)
            index = read_frame_index(yuyv_to_bgr(frame))
            assert index is not None
            seen.append(index)
        stats = src.statistics()
    assert src.describe() == f"video device {mjpeg_url!r}"
    # The newest frame each time: indices increase (strictly, as read waits for a newer one).
    assert seen == sorted(seen) and len(set(seen)) == len(seen), seen
    assert stats["frames"] == 5 and stats["kind"] == "DeviceSource"


@pytest.mark.timeout(30)
def test_a_capture_node_input_takes_the_http_stream(mjpeg_url: str, rig: Path) -> None:
    # What a capture node with `source: http://...` opens: the stream, at the calibrated
    # size, without an end (a stream has no frame count to wrap round at).
    from mocap.nodes._live import STREAM_FRAMES

    run, tracker = open_live_camera({"source": mjpeg_url, "calibration":
                                     str(rig / "calibration.toml"), "track": False}, 1)
    try:
        assert tracker is None and run.frames == STREAM_FRAMES
        frames = [run.read(0, t) for t in range(3)]
        assert all(f.shape == (240, 320, 2) for f in frames)
        marks = [read_frame_index(yuyv_to_bgr(f)) for f in frames]
        assert None not in marks and marks == sorted(marks)
        assert run.sources[0].statistics()["kind"] == "DeviceSource"
    finally:
        run.close()


def test_rpv_conn_check_reports_wrong_task_args_with_their_position(
        rig: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from rpv_async.cli.conn import main as conn_main

    file = _cluster(rig, tmp_path, extra=", camera: left, sourc: 0")
    assert conn_main(["check", str(file)]) == 2
    err = capsys.readouterr().err.splitlines()
    # Line 9 of the generated file is camera 1's args.
    assert any(line.startswith(f"{file}:9:") and "nodes[1].args.camera: mocap.capture: "
               "Input should be a valid integer" in line for line in err), err
    assert any("nodes[2].args.sourc: mocap.capture: unknown argument" in line for line in err)
    assert conn_main(["check", str(_cluster(rig, tmp_path))]) == 0
