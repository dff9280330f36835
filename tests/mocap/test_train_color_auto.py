"""``mocap train-color --auto`` on every kind of offline footage (issue 14).

The self-trained skin model must come out the same whichever way the same frames are
stored (video file, image folder, ``%04d`` pattern, a session folder without
session.toml), and it must agree with the model the studio fitted on its true skin masks.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from mocap.cli import main as mocap_main
from mocap.studio import FrameSpec, VideoFileSource
from mocap.track2d import SkinModel


@pytest.fixture(scope="module")
def synth(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 2-camera studio session (cam05, cam06), 24 frames, with its mask-fitted skin.toml."""
    out = tmp_path_factory.mktemp("synth")
    assert mocap_main(["synth", "--cameras", "2", "--frames", "24", "-q", "-o", str(out)]) == 0
    return out


def _as_images(video: Path, folder: Path) -> list[np.ndarray]:
    """The video's frames as PNG files ``folder/0000.png`` ..., and as arrays."""
    folder.mkdir()
    with VideoFileSource(video, FrameSpec(320, 240, "bgr")) as src:
        frames = [src.read(i).copy() for i in range(len(src))]
    for i, image in enumerate(frames):
        cv2.imwrite(str(folder / f"{i:04d}.png"), image)
    return frames


def _train(inputs: list[str], out: Path) -> SkinModel:
    assert mocap_main(["train-color", "--auto", *inputs, "-o", str(out)]) == 0
    return SkinModel.load(out)


def test_video_image_folder_and_pattern_give_the_same_model(synth: Path, tmp_path: Path) -> None:
    frames = _as_images(synth / "cam05.mp4", tmp_path / "img")
    from_video = _train([str(synth / "cam05.mp4")], tmp_path / "v.toml")
    from_folder = _train([str(tmp_path / "img")], tmp_path / "f.toml")
    from_pattern = _train([str(tmp_path / "img" / "%04d.png")], tmp_path / "p.toml")
    # The same decoded frames (PNG is lossless), so the same fit to rounding.
    for model in (from_folder, from_pattern):
        np.testing.assert_allclose(model.coefficients, from_video.coefficients, rtol=1e-9)
        assert model.threshold == pytest.approx(from_video.threshold, rel=1e-9)
    # Agreement with the model fitted on the studio's true skin masks: on the frames' pixels
    # that the mask-fitted model calls skin, the self-trained one finds most (the
    # iteration's own hit rate is 0.9 by default, and the seeds are a generic prior: 0.90
    # measured, 0.8 leaves room for the lossy video), and it marks few pixels the other
    # calls non-skin (2e-5 measured; the background is most of a frame, so even 0.2 % of
    # it would be a false-alarm blob the size of a hand).
    truth = SkinModel.load(synth / "skin.toml")
    hits = false = skin_px = other_px = 0
    for image in frames[::4]:
        want, got = truth.classify(image), from_video.classify(image)
        hits += int(np.count_nonzero(want & got))
        false += int(np.count_nonzero(~want & got))
        skin_px += int(np.count_nonzero(want))
        other_px += int(np.count_nonzero(~want))
    assert skin_px > 0
    assert hits / skin_px >= 0.8, (hits, skin_px)
    assert false / other_px <= 0.002, (false, other_px)


def test_a_session_folder_without_session_toml_trains_on_every_camera(
        synth: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "user"
    folder.mkdir()
    for name in ("calibration.toml", "cam05.mp4", "cam06.mp4"):
        shutil.copy(synth / name, folder)
    _train([str(folder)], tmp_path / "s.toml")
    err = capsys.readouterr().err
    assert "cam05.mp4: 24 frames" in err and "cam06.mp4: 24 frames" in err
    text = (tmp_path / "s.toml").read_text()
    assert "[auto]" in text and "frames = 16" in text  # 8 frames from each of two cameras


def test_footage_that_is_not_there_is_named(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "nope"
    assert mocap_main(["train-color", "--auto", str(missing), "-o",
                       str(tmp_path / "x.toml")]) != 0
    err = capsys.readouterr().err
    assert str(missing) in err and "image folder" in err
    assert not (tmp_path / "x.toml").exists()


def test_background_choose_takes_the_same_footage(synth: Path, tmp_path: Path) -> None:
    # `mocap background choose` reads footage the way train-color --auto does: the same
    # frames as a video or as an image folder give the same background, to the bit; a
    # session folder without session.toml writes one image per camera into background/.
    _as_images(synth / "cam05.mp4", tmp_path / "img")
    assert mocap_main(["background", "choose", str(synth / "cam05.mp4"),
                       "-o", str(tmp_path / "from_video")]) == 0
    assert mocap_main(["background", "choose", str(tmp_path / "img"),
                       "-o", str(tmp_path / "from_folder")]) == 0
    a = cv2.imread(str(tmp_path / "from_video" / "cam05.png"))
    b = cv2.imread(str(tmp_path / "from_folder" / "img.png"))
    assert a is not None and b is not None and a.shape == (240, 320, 3)
    np.testing.assert_array_equal(a, b)
    folder = tmp_path / "user"
    folder.mkdir()
    for name in ("calibration.toml", "cam05.mp4", "cam06.mp4"):
        shutil.copy(synth / name, folder)
    assert mocap_main(["background", "choose", str(folder)]) == 0
    assert {p.name for p in (folder / "background").iterdir()} == {
        "cam05.png", "cam06.png", "background.json"}
