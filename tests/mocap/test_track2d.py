"""Skin blobs, the deformable ellipse (eq. 4), silhouette points and the per-camera Tracker,
against the synthetic scene's ground truth."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

import mocap.track2d as t2d
from mocap.track2d import (
    BackgroundModel,
    Observation2D,
    SkinModel,
    Tracker,
    deform_ellipse,
    initial_labelling,
    moments_in_contour,
)
from mocap.track2d.synthetic import SyntheticScene

# The synthetic 2-D figure is drawn with its torso centre 52 px below a head of minor
# semi-axis 11 px (4.7 head radii) and 92 px above the feet (0.36 of the way from head to
# feet), not with a human body's proportions (the tracker's defaults are the studio body
# model's), so the tracker is told the figure's.


def _tracker(skin: SkinModel, background: BackgroundModel, **kwargs: Any) -> Tracker:
    return Tracker(skin, background, head_to_torso=52.0 / 11.0, torso_fraction=52.0 / 144.0,
                   **kwargs)

SKIN = [1, 2, 3]


def _disc(cx: float, cy: float, r: float, size: tuple[int, int] = (80, 80)) -> np.ndarray:
    img = np.zeros((size[1], size[0]), np.uint8)
    cv2.circle(img, (round(cx * 16), round(cy * 16)), round(r * 16), 255, -1, cv2.LINE_AA, 4)
    return img


def test_public_api_sorted() -> None:
    assert list(t2d.__all__) == sorted(t2d.__all__)
    assert t2d.POINT_NAMES[0] == "torso" and len(t2d.POINT_NAMES) == 6


def test_initial_labelling_nearest_with_gate() -> None:
    xy = np.array([[0.0, 0.0], [9.0, 0.0], [50.0, 50.0], [1.0, 1.0]])
    pred = np.array([[1.0, 0.0], [10.0, 0.0], [np.nan, np.nan]])
    labels = initial_labelling(xy, pred, np.array([5.0, 5.0, 5.0]))
    assert labels.tolist() == [0, 1, -1, 0]


@pytest.mark.parametrize(("dx", "dy", "scale"), [(0.0, 0.0, 1.0), (2.5, -1.5, 0.7), (-2.0, 1.0, 1.3)])
def test_deformable_ellipse_finds_the_true_boundary(dx: float, dy: float, scale: float) -> None:
    # A disc of radius 10 px; the initial ellipse is shifted and too small or too big.
    cx, cy, r = 40.3, 38.6, 10.0
    aa = _disc(cx, cy, r)
    lik = aa.astype(np.float32) / 255.0
    mask = np.where(aa > 127, 255, 0).astype(np.uint8)
    sigma2 = (scale * r / 2.0) ** 2  # a uniform disc of radius R has variance R^2 / 4
    contour, edge = deform_ellipse(lik, np.array([cx + dx, cy + dy]), np.eye(2) * sigma2)
    radii = np.hypot(contour[:, 0] - cx, contour[:, 1] - cy)
    assert edge >= 0.9
    assert np.median(np.abs(radii - r)) <= 1.0  # px; offsets are searched in 1 px steps
    res = moments_in_contour(mask, contour)
    assert res is not None
    mean, cov, area = res
    assert np.hypot(mean[0] - cx, mean[1] - cy) <= 0.3  # px
    assert area == pytest.approx(np.count_nonzero(mask), rel=0.03)


def test_deformable_ellipse_stops_at_a_neighbour_of_another_colour() -> None:
    # Skin disc next to a non-skin one of the same size: J must not leak into it.
    mask = _disc(30.0, 40.0, 9.0)
    lik = mask.astype(np.float32) / 255.0
    contour, _ = deform_ellipse(lik, np.array([32.0, 40.0]), np.eye(2) * 36.0)
    assert contour[:, 0].max() <= 30.0 + 9.0 + 1.5


@pytest.fixture(scope="module")
def trained() -> tuple[SyntheticScene, SkinModel, list[np.ndarray]]:
    scene = SyntheticScene(seed=11, noise=2.0, motion="wave")
    train = [scene.render(t) for t in (0, 25, 50)]
    skin = SkinModel.fit([f.bgr for f in train], [f.skin for f in train])
    empties = [scene.empty() for _ in range(5)]
    return scene, skin, empties


def _errors(scene: SyntheticScene, tracker: Tracker, frames: range, *, feedback: bool = True,
            use_visibility: bool = True) -> tuple[np.ndarray, list[Observation2D], list]:
    errs, obs, gts = [], [], []
    prev: np.ndarray | None = None
    prev2: np.ndarray | None = None
    for t in frames:
        f = scene.render(t)
        # The integration node's prediction, modelled as constant-velocity extrapolation
        # of the true positions of the two previous frames.
        pred: np.ndarray | None = (
            None if prev is None else prev if prev2 is None else 2 * prev - prev2
        )
        o = tracker.update(f.yuyv, pred if feedback else None,
                           f.visible if use_visibility else None)
        prev2, prev = prev, f.points
        errs.append(np.where(f.visible, np.linalg.norm(o.positions - f.points, axis=1), np.nan))
        obs.append(o)
        gts.append(f)
    return np.array(errs), obs, gts


def test_tracker_accuracy_on_waving_figure(trained) -> None:
    scene, skin, empties = trained
    tracker = _tracker(skin, BackgroundModel.learn(empties))
    err, obs, _ = _errors(scene, tracker, range(0, 60, 2))
    assert not np.isnan(err[np.isfinite(err)]).any()
    detected = np.array([np.isfinite(o.positions).all(axis=1) for o in obs])
    assert detected.mean() == 1.0
    # Head and hands: centroid inside the deformed contour, within a pixel.
    assert np.nanmedian(err[:, SKIN]) <= 0.8
    assert np.nanmax(err[:, SKIN]) <= 2.0
    # Torso (opened silhouette) and feet (lowest rows): a few pixels.
    assert np.nanmedian(err[:, 0]) <= 2.0
    assert np.nanmedian(err[:, 4:]) <= 3.0
    o = obs[0]
    assert o.positions.shape == (6, 2) and o.covariances.shape == (6, 2, 2)
    assert o.areas.shape == o.confidence.shape == o.visible.shape == o.occluded.shape == (6,)
    assert len(o.contours) == 6 and all(len(o.contours[i]) == 24 for i in SKIN)
    assert (o.confidence[SKIN] >= 0.8).all() and o.visible.all() and not o.occluded.any()
    # The hands' pixel count is about the drawn ellipse's area (5.5 x 6.5 px semi-axes).
    assert o.areas[2] == pytest.approx(np.pi * 5.5 * 6.5, rel=0.25)


def test_occluded_blob_keeps_initial_ellipse_and_is_flagged(trained) -> None:
    _, skin, _ = trained
    scene = SyntheticScene(seed=11, noise=2.0, motion="cross")
    # The 2-D figure draws hands on top of the arms (no sleeve hides the wrist), so the
    # studio's sleeve correction does not apply.
    tracker = _tracker(skin, BackgroundModel.learn([scene.empty() for _ in range(5)]),
                       sleeve_correction=False)
    err, obs, gts = _errors(scene, tracker, range(0, 60))
    hidden = [i for i, f in enumerate(gts) if not f.visible[1]]
    assert len(hidden) >= 3, "the cross motion must hide the face behind a hand"
    for i in hidden:
        o = obs[i]
        assert o.occluded[1] and not o.visible[1]
        assert o.confidence[1] < 0.5
        # Initial ellipse: every contour point at Mahalanobis distance 2 from its centre.
        c = o.contours[1].astype(np.float64)
        mu = c.mean(axis=0)
        d = c - mu
        cov = np.cov(d.T, bias=True) * 2.0  # points evenly spaced on a 2-sigma ellipse
        m = np.sqrt(np.einsum("ni,ij,nj->n", d, np.linalg.inv(cov / 4.0), d))
        assert np.allclose(m, 2.0, atol=0.05)
    # The visible hand in front of the face: skin on skin has no colour boundary, so the
    # labelling split (Gaussian costs from the blobs' last shapes) decides; a few pixels.
    front = [i for i in hidden if gts[i].visible[3]]
    assert front and np.nanmedian(err[front, 3]) <= 2.0 and np.nanmax(err[front, 3]) <= 3.0
    seen = [i for i, f in enumerate(gts) if f.visible[1]]
    assert all(not obs[i].occluded[1] for i in seen)


def test_acquires_without_predictions_and_reacquires_after_loss(trained) -> None:
    scene, skin, empties = trained
    tracker = _tracker(skin, BackgroundModel.learn(empties))
    f = scene.render(5)
    o = tracker.update(f.bgr)  # no prediction at all: acquisition from skin regions
    err = np.linalg.norm(o.positions - f.points, axis=1)
    assert np.all(err[SKIN] <= 1.0)  # facing the camera: left hand on the image's right
    assert np.all(err[[0, 4, 5]] <= 4.0)
    lost = tracker.update(scene.empty())  # the person vanishes (e.g. a dropped frame)
    assert np.isnan(lost.positions).all() and not lost.visible.any()
    for _ in range(8):
        tracker.update(scene.empty())  # lost for longer than the coast limit
    f = scene.render(9)
    o = tracker.update(f.bgr)
    err = np.linalg.norm(o.positions - f.points, axis=1)
    assert np.all(err[SKIN] <= 1.0) and o.visible.all()


def test_tracker_without_feedback_follows_by_itself(trained) -> None:
    scene, skin, empties = trained
    tracker = _tracker(skin, BackgroundModel.learn(empties))
    err, _, _ = _errors(scene, tracker, range(0, 40), feedback=False, use_visibility=False)
    assert np.nanmedian(err[:, SKIN]) <= 0.8 and np.nanmax(err[:, SKIN]) <= 2.0


def test_tracker_rejects_bad_predictions(trained) -> None:
    scene, skin, empties = trained
    tracker = _tracker(skin, BackgroundModel.learn(empties))
    f = scene.render(0)
    with pytest.raises(ValueError, match="predicted_2d"):
        tracker.update(f.bgr, np.zeros((5, 2)))
    with pytest.raises(ValueError, match="predicted_visible"):
        tracker.update(f.bgr, None, np.ones(4, bool))


def test_train_color_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from mocap.cli import main

    scene = SyntheticScene(seed=2)
    (tmp_path / "img").mkdir()
    (tmp_path / "mask").mkdir()
    for t in (0, 15, 30):
        f = scene.render(t)
        cv2.imwrite(str(tmp_path / "img" / f"{t:03d}.png"), f.bgr)
        cv2.imwrite(str(tmp_path / "mask" / f"{t:03d}.png"), f.skin.astype(np.uint8) * 255)
    out = tmp_path / "skin.toml"
    rc = main(["train-color", str(tmp_path / "img"), str(tmp_path / "mask"), "-o", str(out),
               "--holdout", "1"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "hit rate" in text and "false alarms" in text and "held out" in text
    model = SkinModel.load(out)
    f = scene.render(45)
    core = cv2.erode(f.skin.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    assert model.classify(f.bgr)[core].mean() >= 0.9
    assert main(["train-color", str(tmp_path / "nope"), str(tmp_path / "mask"), "-o",
                 str(out)]) == 2


def test_sleeve_offset_moves_hand_toward_the_sleeve() -> None:
    # A horizontal hand (skin, x 40..60, half-width 4) whose left end runs into a sleeve.
    sil = np.zeros((60, 100), np.uint8)
    skin = np.zeros_like(sil)
    cv2.rectangle(sil, (10, 26), (60, 34), 255, -1)  # sleeve + hand
    cv2.rectangle(skin, (40, 26), (60, 34), 255, -1)  # hand only
    res = moments_in_contour(skin, np.array([[39.5, 25.5], [60.5, 25.5], [60.5, 34.5],
                                             [39.5, 34.5]]))
    assert res is not None
    mean, cov, _ = res
    shift = t2d.sleeve_offset(mean, cov, sil, skin)
    assert shift[0] < 0 and abs(shift[1]) < 0.05  # toward the sleeve, along the hand
    assert abs(shift[0]) == pytest.approx(0.75 * np.sqrt(3 * cov[1, 1]), rel=0.05)
    # A blob with no sleeve at either end, or a round one, is left alone.
    assert not t2d.sleeve_offset(mean, cov, skin, skin).any()
    assert not t2d.sleeve_offset(mean, np.eye(2) * 9.0, sil, skin).any()


def test_feet_are_the_lowest_part_of_each_leg() -> None:
    # Two legs (vertical bars) ending in feet (horizontal bars); the truth is the foot bar's
    # centre. Body height 200 px: the foot band is 0.085 * 200 = 17 px, so the bottom of the
    # shank is included; tolerance accordingly.
    sil = np.zeros((220, 120), np.uint8)
    cv2.rectangle(sil, (30, 20), (40, 200), 255, -1)
    cv2.rectangle(sil, (26, 200), (50, 208), 255, -1)  # right foot, centre (38, 204)
    cv2.rectangle(sil, (76, 20), (86, 196), 255, -1)
    cv2.rectangle(sil, (72, 196), (96, 204), 255, -1)  # left foot (lifted), centre (84, 200)
    pred = np.array([[86.0, 199.0], [36.0, 205.0]])
    pos, cov, area = t2d.feet_points(sil, pred, 200.0)
    assert np.hypot(*(pos[0] - (84, 200))) <= 4.0
    assert np.hypot(*(pos[1] - (38, 204))) <= 4.0
    assert (area > 50).all() and np.isfinite(cov).all()
    # Without predictions: facing the camera, the left foot is on the image's right.
    pos2, _, _ = t2d.feet_points(sil, None, 200.0)
    assert pos2[0, 0] > 60 > pos2[1, 0]


def test_feet_never_share_a_blob_when_the_prediction_is_off() -> None:
    # Two separate feet 24 px apart; both predictions lie nearer the right foot (the
    # integration node's 3-D estimate is off by most of the gap). Each label must still get
    # its own foot blob: the pairing with the smaller summed distance.
    sil = np.zeros((220, 120), np.uint8)
    cv2.rectangle(sil, (30, 20), (40, 200), 255, -1)
    cv2.rectangle(sil, (26, 200), (50, 208), 255, -1)  # right foot, centre (38, 204)
    cv2.rectangle(sil, (66, 20), (76, 200), 255, -1)
    cv2.rectangle(sil, (62, 200), (86, 208), 255, -1)  # left foot, centre (74, 204)
    pred = np.array([[52.0, 204.0], [36.0, 204.0]])  # left predicted 22 px off, near the right
    pos, _, _ = t2d.feet_points(sil, pred, 200.0)
    assert np.hypot(*(pos[0] - (74, 204))) <= 4.0
    assert np.hypot(*(pos[1] - (38, 204))) <= 4.0


def test_feet_one_behind_the_other_measure_only_the_nearer() -> None:
    # A side view: the far (left) foot shows above the near (right) one and they form one
    # blob. The prediction says one is above the other, so the far foot is reported not
    # found (the integration node drops this view for it) and the near foot is measured.
    sil = np.zeros((220, 120), np.uint8)
    cv2.rectangle(sil, (50, 20), (62, 200), 255, -1)  # the legs, overlapping
    cv2.rectangle(sil, (44, 192), (74, 200), 255, -1)  # far foot (left), centre (59, 196)
    cv2.rectangle(sil, (40, 200), (72, 208), 255, -1)  # near foot (right), centre (56, 204)
    pred = np.array([[60.0, 195.0], [55.0, 204.0]])
    pos, _, area = t2d.feet_points(sil, pred, 200.0)
    assert np.isnan(pos[0]).all() and area[0] == 0
    assert np.hypot(*(pos[1] - (56, 204))) <= 4.0
    # Predicted side by side (feet together, seen from the front): the blob is split.
    pred_side = np.array([[66.0, 202.0], [46.0, 202.0]])
    pos2, _, _ = t2d.feet_points(sil, pred_side, 200.0)
    assert np.isfinite(pos2).all() and pos2[0, 0] > pos2[1, 0] + 8
    # With the doubt flag, the far foot has a rough position, flagged.
    pos_d, _, _, doubt = t2d.feet_with_doubt(sil, pred, 200.0)
    assert doubt.tolist() == [True, False] and np.isfinite(pos_d).all()
    # Predicted on top of each other (within 0.035 x 200 = 7 px): one point from the one
    # blob for both.
    pred_same = np.array([[57.0, 203.0], [55.0, 204.0]])
    pos3, _, _, doubt3 = t2d.feet_with_doubt(sil, pred_same, 200.0)
    assert np.isfinite(pos3).all() and np.allclose(pos3[0], pos3[1]) and not doubt3.any()
    assert np.hypot(*(pos3[1] - (56, 204))) <= 6.0  # the far foot's sole is in the window


def test_head_with_an_arm_across_it_is_flagged_covered() -> None:
    # A head (skin disc, radius 12) with a clothed forearm (a 7 px bar, silhouette but not
    # skin) across it: the labelled skin still spans the head, the non-skin share inside
    # its 2-sigma ellipse is well above the tracker's 0.28; a clear head is far below it.
    from mocap.track2d._tracker import _covered_fraction

    sil = np.zeros((80, 80), np.uint8)
    cv2.circle(sil, (40, 40), 12, 255, -1)
    skin = sil.copy()
    ys, xs = np.nonzero(skin)
    pts = np.stack([xs, ys], axis=1).astype(np.float64)
    mean, cov = pts.mean(axis=0), np.cov(pts.T)
    clear = _covered_fraction(sil, skin, mean, cov)
    cv2.rectangle(sil, (10, 37), (70, 44), 255, -1)
    cv2.rectangle(skin, (10, 37), (70, 44), 0, -1)
    ys, xs = np.nonzero(skin)
    pts = np.stack([xs, ys], axis=1).astype(np.float64)
    covered = _covered_fraction(sil, skin, pts.mean(axis=0), np.cov(pts.T))
    assert clear < 0.1
    assert covered > 0.28


def test_torso_region_ignores_thin_limbs_and_closed_legs() -> None:
    # Torso ellipse (centre (60, 90), semi-axes 18 x 34) with arms, head and a thick
    # block of closed legs below it.
    sil = np.zeros((240, 120), np.uint8)
    cv2.ellipse(sil, (60, 90), (18, 34), 0, 0, 360, 255, -1)
    cv2.circle(sil, (60, 42), 10, 255, -1)  # head
    cv2.line(sil, (44, 66), (20, 120), 255, 7)  # arms
    cv2.line(sil, (76, 66), (100, 40), 255, 7)
    cv2.rectangle(sil, (43, 118), (77, 220), 255, -1)  # closed legs, as wide as the torso
    res = t2d.torso_point(sil, np.array([60.0, 42.0]))
    assert res is not None
    mean, _, _, peak = res
    assert peak == pytest.approx(18, abs=1.5)
    assert np.hypot(*(mean - (60, 90))) <= 4.0


def test_yuyv_and_bgr_inputs_agree(trained) -> None:
    scene, skin, empties = trained
    a = _tracker(skin, BackgroundModel.learn(empties))
    b = _tracker(skin, BackgroundModel.learn(empties))
    for t in (0, 1, 2):
        f = scene.render(t)
        oa = a.update(f.bgr, f.points)
        ob = b.update(f.yuyv, f.points)
        # YUV 4:2:2 halves the horizontal chroma resolution and the models were learnt
        # on BGR: rims move by a fraction of a pixel (measured up to 0.52 px here).
        assert np.allclose(oa.positions, ob.positions, atol=0.75)
