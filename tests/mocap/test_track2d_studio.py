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


def _feet_crop(bg: BackgroundModel, view: Any, truth_uv: Any) -> tuple[Any, Any, Any, float]:
    """The person's box of ``view`` as the tracker's feet rule gets it: the silhouette
    mask, the colour image, the feet's true points (crop pixels) and the box height."""
    sil = bg.subtract(view.bgr)
    assert sil.bbox is not None
    x, y, w, h = sil.bbox
    return (sil.mask[y : y + h, x : x + w], view.bgr[y : y + h, x : x + w],
            np.asarray(truth_uv)[4:] - (x, y), float(h))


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
            e = np.linalg.norm(obs.positions - gt.uv[c], axis=1)
            # Predicted-occluded points are flagged and never reported visible, except a
            # foot measured on pixels of its own (the shoes split the blob: the truth's
            # "hidden" is its centre pixel behind the other leg); then it must be
            # accurate (measured: 1.3 px, camera 4 frames 7 and 9).
            revealed = ~vis & ~obs.occluded
            assert not revealed[:4].any()
            assert np.all(e[revealed & obs.visible] <= 2.5), e
            assert np.array_equal(obs.occluded | revealed, ~vis)
            assert not (obs.visible & ~vis & ~revealed).any()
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
    from mocap.track2d._silhouette_points import feet_detail

    st = Studio(cameras=6, motion="wave", seed=0, frames=20)
    rng = np.random.default_rng(5)
    far_err, near_err, flagged_without = [], [], 0
    for c in (0, 2):  # the views where the feet overlap (docs/tracking.md)
        bg = BackgroundModel(st.background(c))
        for f in (4, 12):
            view = st.render(c, f)
            gt = st.ground_truth(f)
            assert gt.visible[c, 4:].all()
            mask, colour, truth, h = _feet_crop(bg, view, gt.uv[c])
            pred = truth + rng.uniform(-2.0, 2.0, truth.shape)
            pos, _, _, doubt, apart = feet_detail(mask, pred, h, bgr=colour)
            assert not doubt.any()
            # Each on shoe pixels of its own: the tracker overrules a predicted occlusion.
            assert apart.all()
            far = int(np.argmin(truth[:, 1]))
            e = np.linalg.norm(pos - truth, axis=1)
            far_err.append(e[far])
            near_err.append(e[1 - far])
            _, _, _, doubt0 = feet_with_doubt(mask, pred, h)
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
        mask, colour, truth, h = _feet_crop(bg, view, gt.uv[c])
        pred = truth + rng.uniform(-2.0, 2.0, truth.shape)
        far = int(np.argmin(truth[:, 1]))
        _, _, _, doubt0 = feet_with_doubt(mask, pred, h)
        assert doubt0[far]  # without colour: one behind the other, flagged
        pos, _, _, doubt = feet_with_doubt(mask, pred, h, bgr=colour)
        assert not doubt.any()
        errs.append(float(np.linalg.norm(pos[far] - truth[far])))
    assert np.median(errs) <= 2.5 and max(errs) <= 3.5, errs
    # A few frames on the shoes touch, but the nearer leg's shank hides most of the
    # farther shoe (less than half the nearer's sole band shows): its centroid would be
    # 3-5 px toward the toe, so it is flagged again; the nearer foot is still measured.
    for f in (31, 32, 33):
        view = st.render(c, f)
        gt = st.ground_truth(f)
        mask, colour, truth, h = _feet_crop(bg, view, gt.uv[c])
        pred = truth + rng.uniform(-2.0, 2.0, truth.shape)
        far = int(np.argmin(truth[:, 1]))
        pos, _, _, doubt = feet_with_doubt(mask, pred, h, bgr=colour)
        assert doubt[far] and not doubt[1 - far]
        assert np.linalg.norm(pos[1 - far] - truth[1 - far]) <= 3.0


def test_head_cover_limit_is_relative_to_the_cameras_clear_views(
    studio: Any, skin: SkinModel
) -> None:
    """Seed 1's hair leaves 0.26-0.39 of its clear head non-skin in camera 4 (above the
    fixed ``head_cover`` 0.28 in most frames): with the limit relative to the camera's own
    clear frames (hands far from the head, walking) the head is reported visible from the
    fifth such frame on, within 1.5 px (measured: 1.26 px at most); with the fixed limit
    alone (``cover_margin=0``) it is flagged covered in most frames."""
    c = 4
    flagged = {}
    for margin, frames in ((0.12, 10), (0.0, 8)):
        tracker = Tracker(skin, BackgroundModel(studio.background(c), noise=3.5),
                          cover_margin=margin)
        missed = []
        for f in range(frames):
            gt = studio.ground_truth(f)
            obs = tracker.update(studio.render(c, f).yuyv, gt.uv[c], gt.visible[c])
            assert gt.visible[c, 1]
            if obs.visible[1]:
                assert np.linalg.norm(obs.positions[1] - gt.uv[c, 1]) <= 1.5
            else:
                missed.append(f)
        flagged[margin] = missed
    assert all(f < 4 for f in flagged[0.12]), flagged  # the first four: no reference yet
    assert len(flagged[0.0]) >= 6, flagged  # measured: 7 of 8


def test_head_cover_reference_needs_clear_frames_and_a_plausible_share(skin: SkinModel) -> None:
    """The rule itself: frames with a hand within ``clear_radii`` head radii of the head
    are no reference; five clear frames set the limit at their median + ``cover_margin``
    (never below ``head_cover``); a clear-frame median above ``cover_cap`` (a view where
    the face never shows: seed 0's `wave`, camera 0, 0.75-0.89) gives no reference."""
    bg = BackgroundModel(np.zeros((24, 32, 3), np.uint8))
    head, cov = np.array([50.0, 20.0]), np.diag([25.0, 25.0])  # radius 2 sigma = 10 px
    near = np.array([[0, 0], [50, 20], [60, 35], [40, 35], [0, 0], [0, 0]], float)
    far = np.array([[0, 0], [50, 20], [50, 90], [120, 20], [0, 0], [0, 0]], float)
    t = Tracker(skin, bg)
    for _ in range(10):  # hands near the face: an arm may be across it
        assert t._cover_limit(0.34, head, cov, near) == t.head_cover
    limits = [t._cover_limit(v, head, cov, far) for v in (0.33, 0.30, 0.36, 0.31, 0.34)]
    assert limits[:4] == [t.head_cover] * 4
    assert limits[4] == pytest.approx(0.33 + 0.12)
    assert t._cover_limit(0.1, head, cov, near) == pytest.approx(0.45)  # reference kept
    low = Tracker(skin, bg)
    for v in (0.10, 0.09, 0.12, 0.11, 0.10):
        lim = low._cover_limit(v, head, cov, far)
    assert lim == low.head_cover  # 0.10 + 0.12 < 0.28: the fixed limit stands
    hair = Tracker(skin, bg)
    for v in (0.80, 0.77, 0.85, 0.79, 0.81):
        lim = hair._cover_limit(v, head, cov, far)
    assert lim == hair.head_cover



def test_feet_split_by_shoes_despite_specks_are_measured(studio: Any) -> None:
    """Seed 1 walking (brown shoes): the feet band is one blob, and besides the one
    shoe region the shoe colour shows in specks. The specks are dropped and the region
    split: both feet are measured, within 1.5 px (measured 1.21 and 0.49 px in camera 4,
    frame 27, where the truth calls the farther foot's centre hidden); where the farther
    shoe mostly hides (camera 3, frame 3) it is flagged, the nearer still within 1.5 px
    (measured 0.9). Not marked *apart* (a predicted occlusion stands: the split is less
    sure after dropping specks)."""
    from mocap.track2d._silhouette_points import feet_detail

    for c, f, far_flagged in ((4, 27, False), (3, 3, True)):
        bg = BackgroundModel(studio.background(c))
        view = studio.render(c, f)
        gt = studio.ground_truth(f)
        mask, colour, truth, h = _feet_crop(bg, view, gt.uv[c])
        pos, _, _, doubt, apart = feet_detail(mask, truth, h, bgr=colour)
        far = int(np.argmin(truth[:, 1]))
        err = np.linalg.norm(pos - truth, axis=1)
        assert not apart.any()
        assert doubt[far] == far_flagged and not doubt[1 - far]
        assert err[1 - far] <= 1.5, err
        if not far_flagged:
            assert err[far] <= 1.5, err


def test_head_acquired_at_the_bodys_middle_column_not_the_bounding_boxs() -> None:
    """Seed 2's `cross` starts with both hands beside the head, one held farther out, so
    the bounding box's centre is off toward it: without predictions the head is the skin
    region nearest the top of the silhouette's median column, and head and hands are
    each acquired within 2.5 px (with the bounding box's centre the nearer hand was taken
    for the head, 15 px off, in cameras 0 and 3)."""
    st = Studio(cameras=6, motion="cross", seed=2, frames=1)
    train = Studio(cameras=6, motion="wave", seed=2, frames=60)
    views = [train.render(c, f) for c in (0, 3) for f in (5, 35)]
    skin = SkinModel.fit([v.bgr for v in views], [v.skin_mask for v in views])
    gt = st.ground_truth(0)
    for c in (0, 3):
        obs = Tracker(skin, BackgroundModel(st.background(c))).update(st.render(c, 0).yuyv)
        assert np.linalg.norm(obs.positions[1] - gt.uv[c, 1]) <= 2.5
        # Which hand is which is the integration node's call (seen from behind, the
        # image-side rule swaps them): each found hand is within 2.5 px of one of them.
        for i in (2, 3):
            assert np.min(np.linalg.norm(gt.uv[c, 2:4] - obs.positions[i], axis=1)) <= 2.5


def test_feet_side_by_side_in_one_blob_overrule_a_predicted_occlusion(
    studio: Any, skin: SkinModel
) -> None:
    """Seed 1 walking, camera 5 (from the front): the feet band is one blob, the feet
    side by side in it, and the truth (and so the Z-buffer prediction) calls both feet
    hidden (their centre pixels behind the shanks) in most frames. Neither covers the
    other in the image: both are measured and reported visible, within 2.5 px
    (measured 0.3-1.7 px); a prediction flagged hidden elsewhere (torso, head, hands)
    still stands."""
    from mocap.track2d._silhouette_points import feet_detail

    c = 5
    tracker = Tracker(skin, BackgroundModel(studio.background(c), noise=3.5))
    revealed = 0
    for f in range(0, 13, 4):
        gt = studio.ground_truth(f)
        obs = tracker.update(studio.render(c, f).yuyv, gt.uv[c], gt.visible[c])
        assert np.array_equal(obs.occluded[:4], ~gt.visible[c, :4])
        hidden = ~gt.visible[c, 4:]
        assert not obs.occluded[4:].any() and obs.visible[4:].all()
        assert np.all(np.linalg.norm(obs.positions[4:] - gt.uv[c, 4:], axis=1) <= 2.5)
        revealed += int(hidden.sum())
    assert revealed >= 4
    # The window split alone (no colour image) marks them apart too: the rule is the
    # side-by-side geometry, not the shoes.
    view, gt = studio.render(c, 10), studio.ground_truth(10)
    mask, _, truth, h = _feet_crop(BackgroundModel(studio.background(c)), view, gt.uv[c])
    *_, apart = feet_detail(mask, truth, h)
    assert apart.all()
