"""Skin colour model (eqs. 1-2): fit, classification rates, likelihood, TOML files."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from mocap.track2d import SkinModel
from mocap.track2d.synthetic import SyntheticScene

# R2 R1 G2 G1 B2 B1, chosen so that (R + G + B) / 3 == i: the generator's intensity is
# the one the fit measures, so the fit must return these very numbers.
TRUE = (0.0012, 1.35, -0.0004, 0.95, -0.0008, 0.70)


def _pixels_from(coef: tuple[float, ...], n: int, noise: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    i = rng.uniform(40, 160, n)
    c = np.asarray(coef).reshape(3, 2)
    rgb = c[:, 0] * i[:, None] ** 2 + c[:, 1] * i[:, None]
    rgb += rng.normal(0, noise, rgb.shape)
    return np.clip(np.round(rgb[:, ::-1]), 0, 255).astype(np.uint8)  # BGR


def test_fit_recovers_eq1_coefficients() -> None:
    px = _pixels_from(TRUE, 4000, 0.8, seed=1).reshape(40, 100, 3)
    model = SkinModel.fit([px], [np.ones((40, 100), bool)])
    c2, c1 = np.asarray(model.coefficients).reshape(3, 2).T
    t2, t1 = np.asarray(TRUE).reshape(3, 2).T
    assert np.allclose(c2, t2, atol=5e-5)
    assert np.allclose(c1, t1, atol=0.01)


def test_exact_model_colours_are_skin_and_others_are_not() -> None:
    model = SkinModel((0.0, 1.3, 0.0, 0.93, 0.0, 0.74), threshold=1e-3)
    on = _pixels_from((0.0, 1.3, 0.0, 0.93, 0.0, 0.74), 500, 0.0, seed=2)
    lik = model.likelihood(on.reshape(1, -1, 3))
    # On the eq. 1 curve p(skin) ~ 1; rounding to integers and the 7-bit table cost a little.
    assert lik.min() >= 200 and np.median(lik) >= 250
    grey = np.full((1, 50, 3), 120, np.uint8)
    blue = np.tile(np.array([180, 60, 40], np.uint8), (1, 50, 1))
    assert not model.classify(grey).any() and not model.classify(blue).any()
    dark = np.full((1, 5, 3), 10, np.uint8)
    assert (model.likelihood(dark) == 0).all()


def test_likelihood_is_half_at_threshold() -> None:
    model = SkinModel((0.0, 1.3, 0.0, 0.93, 0.0, 0.74), threshold=2e-3)
    rng = np.random.default_rng(0)
    px = rng.integers(30, 256, (1, 20000, 3)).astype(np.uint8)
    err = model.error(px)[0]
    skin = model.classify(px)[0]
    # Away from the boundary (the table is quantised to 7 bits) eq. 2 and the table agree.
    clear = np.abs(err - model.threshold) > 0.5 * model.threshold
    assert clear.sum() > 15000
    assert np.array_equal(skin[clear], err[clear] < model.threshold)


def test_hit_and_false_alarm_rates_on_rendered_frames() -> None:
    scene = SyntheticScene(seed=7, noise=2.0)
    train = [scene.render(t) for t in (0, 20, 40)]
    test = [scene.render(t) for t in (10, 30, 50)]
    model = SkinModel.fit([f.bgr for f in train], [f.skin for f in train])
    # Rates on the person (inside the silhouette), where the tracker uses the model;
    # rims are half skin, so the hit rate is counted on pixels at least 1 px inside.
    hits, fas = [], []
    for f in test:
        core = cv2.erode(f.skin.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        cls = model.classify(f.bgr)
        hits.append(cls[core].mean())
        other = f.silhouette & ~cv2.dilate(f.skin.astype(np.uint8), np.ones((3, 3))).astype(bool)
        fas.append(cls[other].mean())
    assert np.mean(hits) >= 0.93
    assert np.mean(fas) <= 0.01
    report = model.evaluate([f.bgr for f in test], [f.skin for f in test])
    assert report.hit_rate >= 0.8 and report.skin_pixels > 1000
    assert "hit rate" in str(report)


def test_toml_round_trip(tmp_path: Path) -> None:
    model = SkinModel((1e-4, 1.31, -2e-5, 0.93, 3e-5, 0.74), threshold=1.5e-4, min_intensity=20)
    path = tmp_path / "skin.toml"
    model.save(path)
    again = SkinModel.load(path)
    assert again == model
    assert "[skin]" in path.read_text()


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("x = 1\n", r"missing \[skin\]"),
        ("[skin]\nR = [1.0]\nG = [0, 1]\nB = [0, 1]\nthreshold = 0.1\n", "skin.R"),
        ("[skin]\nR = [0, 1]\nG = [0, 1]\nB = [0, 1]\n", "skin.threshold"),
        ("[skin]\nR = [0, 1]\nG = [0, 1]\nB = [0, 1]\nthreshold = -1\n", "skin.threshold"),
        ("[skin\n", "not valid TOML"),
    ],
)
def test_load_errors_name_the_field(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=match):
        SkinModel.load(path)


def test_fit_needs_pixels() -> None:
    with pytest.raises(ValueError, match="usable skin pixels"):
        SkinModel.fit([np.zeros((10, 10, 3), np.uint8)], [np.ones((10, 10), bool)])
    with pytest.raises(ValueError, match="masks"):
        SkinModel.fit([np.zeros((10, 10, 3), np.uint8)], [])
