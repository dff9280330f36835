"""Background subtraction against the synthetic scene's ground-truth silhouette."""

from __future__ import annotations

import numpy as np
import pytest

from mocap.track2d import BackgroundModel
from mocap.track2d.synthetic import SyntheticScene

# Anti-aliased rims and the 3x3 opening cost about one pixel of boundary: a ~5000 px figure
# with a ~700 px outline cannot score much above 0.95 IoU.
MIN_IOU = 0.90


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


@pytest.fixture(scope="module")
def scene() -> SyntheticScene:
    return SyntheticScene(seed=3, noise=2.0)


@pytest.fixture(scope="module")
def model(scene: SyntheticScene) -> BackgroundModel:
    return BackgroundModel.learn([scene.empty() for _ in range(6)])


@pytest.mark.parametrize("fmt", ["bgr", "yuyv"])
def test_silhouette_iou_and_bbox(scene: SyntheticScene, model: BackgroundModel, fmt: str) -> None:
    for t in (0, 13, 27):
        f = scene.render(t)
        sil = model.subtract(getattr(f, fmt))
        assert _iou(sil.mask > 0, f.silhouette) >= MIN_IOU
        ys, xs = np.nonzero(f.silhouette)
        assert sil.bbox is not None
        x, y, w, h = sil.bbox
        # Box edges within 3 px of the true figure's extremes.
        assert abs(x - xs.min()) <= 3 and abs(x + w - 1 - xs.max()) <= 3
        assert abs(y - ys.min()) <= 3 and abs(y + h - 1 - ys.max()) <= 3
        assert sil.area == int((sil.mask > 0).sum())


def test_empty_frame_with_noise_has_no_person() -> None:
    scene = SyntheticScene(seed=5, noise=4.0)
    model = BackgroundModel.learn([scene.empty() for _ in range(6)])
    for _ in range(3):
        sil = model.subtract(scene.empty())
        assert sil.bbox is None and sil.area == 0


def test_mild_lighting_change() -> None:
    scene = SyntheticScene(seed=4, noise=2.0)
    model = BackgroundModel.learn([scene.empty() for _ in range(6)])
    scene.gain = (1.12, 1.06, 0.93)  # brighter, warmer light after learning
    f = scene.render(10)
    sil = model.subtract(f.bgr)
    assert _iou(sil.mask > 0, f.silhouette) >= MIN_IOU - 0.02
    assert model.last_gain[0] == pytest.approx(1.12, abs=0.03)
    assert model.last_gain[2] == pytest.approx(0.93, abs=0.03)


def test_running_median_adapts_outside_the_person(scene: SyntheticScene) -> None:
    model = BackgroundModel.learn([scene.empty() for _ in range(3)], update_every=1)
    f = scene.render(0)
    shifted = np.clip(model.background.astype(np.int16) + 5, 0, 255).astype(np.uint8)
    sil = model.subtract(f.bgr)
    before = model.background.copy()
    for _ in range(8):
        model.update(shifted, sil)
    outside = ~(sil.mask > 0)
    far = outside & (np.abs(np.arange(320)[None, :] - 160) > 100)
    moved = model.background.astype(np.int16) - before.astype(np.int16)
    assert np.all(moved[far] == np.minimum(5, 255 - before[far].astype(np.int16)))
    assert np.all(moved[sil.mask > 0] == 0)  # the person is never learnt into the background


def test_rejects_bad_frames(model: BackgroundModel) -> None:
    with pytest.raises(ValueError, match="frame"):
        model.subtract(np.zeros((240, 320), np.uint8))
    with pytest.raises(ValueError, match="frame"):
        model.subtract(np.zeros((120, 160, 3), np.uint8))
    with pytest.raises(ValueError, match="empty frame"):
        BackgroundModel.learn([])
