"""Tracking on the synthetic studio's 3-D renders, against its ground truth.

Tolerances come from ``scripts/accuracy_track2d.py`` runs (all motions, 6 cameras), with
margin: head and hands are measured on skin (sub-pixel to ~1 px), torso and feet on the
silhouette (a few px; their truth is the centre of a clothed 3-D part).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from mocap.track2d import BackgroundModel, SkinModel, Tracker

studio_mod = pytest.importorskip("mocap.studio")
Studio: Any = getattr(studio_mod, "Studio", None)
if Studio is None:  # pragma: no cover - studio still being built
    pytest.skip("mocap.studio.Studio not available", allow_module_level=True)


@pytest.fixture(scope="module")
def studio() -> Any:
    return Studio(cameras=6, motion="walk", seed=1, frames=30)


@pytest.fixture(scope="module")
def skin(studio: Any) -> SkinModel:
    # A different session of the same subject (another motion), as a user would train.
    train = Studio(cameras=6, motion="wave", seed=1, frames=60)
    views = [train.render(c, f) for c in range(6) for f in (5, 35)]
    return SkinModel.fit([v.bgr for v in views], [v.skin_mask for v in views])


def test_silhouette_iou_against_part_ids(studio: Any) -> None:
    for c in (0, 2, 4):
        bg = BackgroundModel(studio.background(c), noise=3.5)
        for f in (3, 17):
            view = studio.render(c, f)
            sil = bg.subtract(view.yuyv).mask > 0
            truth = view.part_ids > 0
            iou = (sil & truth).sum() / (sil | truth).sum()
            assert iou >= 0.9, f"camera {c} frame {f}: IoU {iou:.3f}"


def test_skin_hit_and_false_alarm_rates(studio: Any, skin: SkinModel) -> None:
    views = [studio.render(c, f) for c in range(6) for f in (8, 22)]
    report = skin.evaluate([v.bgr for v in views], [v.skin_mask for v in views])
    assert report.hit_rate >= 0.9  # rims included: they are part-skin part-sleeve
    assert report.false_alarm_rate <= 0.002  # over the whole image, background included


def test_blob_centroids_and_occlusion_flags(studio: Any, skin: SkinModel) -> None:
    errs, detected, n_visible = [], 0, 0
    for c in (1, 4):
        tracker = Tracker(skin, BackgroundModel(studio.background(c), noise=3.5))
        prev: np.ndarray | None = None
        prev2: np.ndarray | None = None
        for f in range(20):
            view = studio.render(c, f)
            gt = studio.ground_truth(f)
            pred: np.ndarray | None = (
                None if prev is None else prev if prev2 is None else 2 * prev - prev2
            )
            obs = tracker.update(view.yuyv, pred, gt.visible[c])
            prev2, prev = prev, gt.uv[c]
            vis = gt.visible[c]
            # Predicted-occluded points are flagged and never reported visible.
            assert np.array_equal(obs.occluded, ~vis)
            assert not (obs.visible & ~vis).any()
            e = np.linalg.norm(obs.positions - gt.uv[c], axis=1)
            errs.append(np.where(vis, e, np.nan))
            detected += int(np.isfinite(e[vis]).sum())
            n_visible += int(vis.sum())
    err = np.array(errs)
    assert detected / n_visible >= 0.98
    assert np.nanmedian(err[:, 1]) <= 0.6  # head
    assert np.nanmedian(err[:, 2:4]) <= 2.0  # hands
    assert np.nanmedian(err[:, 0]) <= 3.5  # torso
    assert np.nanmedian(err[:, 4:]) <= 2.5  # feet
    assert np.nanpercentile(err[np.isfinite(err)], 95) <= 5.0  # all points
