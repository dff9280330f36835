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


def test_foot_behind_the_other_measured_from_the_shoes() -> None:
    """Standing still, feet one behind the other in some views: with the colour image the
    shoes split the one silhouette blob, so the farther foot is measured (and not flagged
    ambiguous) within a pixel or two of the truth, even with predictions 2 px off; without
    it the farther foot is flagged, as before."""
    from mocap.track2d import feet_with_doubt

    st = Studio(cameras=6, motion="wave", seed=0, frames=20)
    rng = np.random.default_rng(5)
    far_err, near_err, flagged_without = [], [], 0
    for c in (0, 2):  # the views where the feet overlap (docs/tracking.md)
        bg = BackgroundModel(st.background(c))
        for f in (4, 12):
            view = st.render(c, f)
            gt = st.ground_truth(f)
            assert gt.visible[c, 4:].all()
            sil = bg.subtract(view.bgr)
            assert sil.bbox is not None
            x, y, w, h = sil.bbox
            mask = sil.mask[y : y + h, x : x + w]
            colour = view.bgr[y : y + h, x : x + w]
            truth = gt.uv[c, 4:] - (x, y)
            pred = truth + rng.uniform(-2.0, 2.0, truth.shape)
            pos, _, _, doubt = feet_with_doubt(mask, pred, float(h), bgr=colour)
            assert not doubt.any()
            far = int(np.argmin(truth[:, 1]))
            e = np.linalg.norm(pos - truth, axis=1)
            far_err.append(e[far])
            near_err.append(e[1 - far])
            _, _, _, doubt0 = feet_with_doubt(mask, pred, float(h))
            flagged_without += int(doubt0[far])
    # Measured on the studio: farther 0.1-1.1 px, nearer 0.2-1.8 px (integrator loop).
    assert max(far_err) <= 1.5, far_err
    assert max(near_err) <= 2.5, near_err
    assert flagged_without == 4  # the window rule alone cannot tell, and says so


def test_hand_predicted_hidden_but_in_plain_view_is_measured(studio: Any, skin: SkinModel) -> None:
    """The integration node's Z-buffer may call a hand hidden that shows whole (hanging
    beside the torso): the tracker measures it and reports it visible, within 3 px;
    with ``reveal_share=0`` the prediction's flag stands (paper 3.3.5). (A face partly
    behind a hand keeps its flag: ``test_occluded_blob_keeps_initial_ellipse_and_is_flagged``.)"""
    c = 1
    tracker = Tracker(skin, BackgroundModel(studio.background(c), noise=3.5))
    for f in range(6):  # learn the blobs' whole shapes
        gt = studio.ground_truth(f)
        obs = tracker.update(studio.render(c, f).yuyv, gt.uv[c], gt.visible[c])
    f = 6
    gt = studio.ground_truth(f)
    assert gt.visible[c, 2:4].all()
    lie = gt.visible[c].copy()
    lie[2:4] = False  # a wrong "hidden" for both hands
    obs = tracker.update(studio.render(c, f).yuyv, gt.uv[c], lie)
    assert not obs.occluded[2:4].any() and obs.visible[2:4].all()
    assert np.all(np.linalg.norm(obs.positions[2:4] - gt.uv[c, 2:4], axis=1) <= 3.0)
    tracker.reveal_share = 0.0  # the same tracker (blob shapes known), overrule off
    gt = studio.ground_truth(7)
    lie = gt.visible[c].copy()
    lie[2:4] = False
    obs = tracker.update(studio.render(c, 7).yuyv, gt.uv[c], lie)
    assert obs.occluded[2:4].all() and not obs.visible[2:4].any()


def test_foot_behind_the_other_with_shoes_apart_keeps_the_window_estimate() -> None:
    """Walking, seen from the side: the farther foot is higher in the image, one blob with
    the nearer leg, but its shoe does not touch the nearer shoe; it is reported (the
    window estimate) instead of flagged, within the studio's 1.9 px median / 4.6 px p95.
    Where the farther shoe is mostly hidden, it stays flagged."""
    from mocap.track2d import feet_with_doubt

    st = Studio(cameras=6, motion="walk", seed=0, frames=34)
    rng = np.random.default_rng(5)
    c = 2
    bg = BackgroundModel(st.background(c))
    errs = []
    for f in range(20, 31, 2):
        view = st.render(c, f)
        gt = st.ground_truth(f)
        assert gt.visible[c, 4:].all()
        sil = bg.subtract(view.bgr)
        assert sil.bbox is not None
        x, y, w, h = sil.bbox
        mask = sil.mask[y : y + h, x : x + w]
        truth = gt.uv[c, 4:] - (x, y)
        pred = truth + rng.uniform(-2.0, 2.0, truth.shape)
        far = int(np.argmin(truth[:, 1]))
        _, _, _, doubt0 = feet_with_doubt(mask, pred, float(h))
        assert doubt0[far]  # without colour: one behind the other, flagged
        pos, _, _, doubt = feet_with_doubt(mask, pred, float(h), bgr=view.bgr[y : y + h, x : x + w])
        assert not doubt.any()
        errs.append(float(np.linalg.norm(pos[far] - truth[far])))
    assert np.median(errs) <= 2.5 and max(errs) <= 3.5, errs
    # A few frames on the shoes touch, but the nearer leg's shank hides most of the
    # farther shoe (less than half the nearer's sole band shows): its centroid would be
    # 3-5 px toward the toe, so it is flagged again; the nearer foot is still measured.
    for f in (31, 32, 33):
        view = st.render(c, f)
        gt = st.ground_truth(f)
        sil = bg.subtract(view.bgr)
        assert sil.bbox is not None
        x, y, w, h = sil.bbox
        truth = gt.uv[c, 4:] - (x, y)
        pred = truth + rng.uniform(-2.0, 2.0, truth.shape)
        far = int(np.argmin(truth[:, 1]))
        pos, _, _, doubt = feet_with_doubt(sil.mask[y : y + h, x : x + w], pred, float(h),
                                           bgr=view.bgr[y : y + h, x : x + w])
        assert doubt[far] and not doubt[1 - far]
        assert np.linalg.norm(pos[1 - far] - truth[1 - far]) <= 3.0
