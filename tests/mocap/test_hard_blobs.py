"""The blob path without a studio (issue 14 item 4): the background estimated with the person
excluded, the self-trained skin model, against the hard studio's exact truth."""

from __future__ import annotations

import numpy as np
import pytest

from mocap.studio import BYSTANDER_PART, Studio
from mocap.track2d import (
    BackgroundModel,
    estimate_background,
    fit_auto,
    foreground_share,
    skin_prior,
)

FRAMES = 120


@pytest.fixture(scope="module")
def hard() -> Studio:
    # A subject turning on the spot: the middle of every view is covered in every frame,
    # which is what defeats a plain median.
    return Studio(4, "turn", 0, frames=FRAMES, fps=60, sleeves="short", bare_torso=True,
                  shorts=True, barefoot=True, bystander=True, light_drift=0.08,
                  size=(240, 426))


def _frames(studio: Studio, cam: int, count: int) -> list[np.ndarray]:
    return [studio.render(cam, int(t)).bgr for t in np.linspace(0, FRAMES - 1, count)]


def _iou(studio: Studio, cam: int, background: np.ndarray, frames: list[int]) -> float:
    model = BackgroundModel(background)
    inter = union = 0
    for t in frames:
        ids = studio.part_ids(cam, t)
        person = (ids > 0) & (ids < BYSTANDER_PART)
        sil = model.subtract(studio.render(cam, t).bgr).mask > 0
        inter += int((sil & person).sum())
        union += int((sil | person).sum())
    return inter / union


@pytest.fixture(scope="module")
def estimates(hard: Studio) -> dict[int, object]:
    return {c: estimate_background(_frames(hard, c, 24)) for c in (1, 3)}


@pytest.mark.parametrize("cam", [1, 3])
def test_background_without_empty_frame(hard: Studio, estimates: dict[int, object],
                                        cam: int) -> None:
    est = estimates[cam]
    truth = hard.background(cam).astype(np.float64)
    image = est.image.astype(np.float64)  # type: ignore[attr-defined]
    # Light drift is divided out relative to the footage's median level: compare after
    # one global gain per channel.
    gain = np.median((image + 1) / (truth + 1), axis=(0, 1))
    err = np.abs(image / gain - truth).sum(axis=2)
    # Tolerances: noise (sigma 2 per channel) gives a channel-sum error of a few levels;
    # what no frame showed uncovered (the person's core, filled in) may be off by more
    # but is at most 4 % of the image here.
    assert np.median(err) <= 4.0
    assert (err > 30).mean() <= 0.025
    assert est.covered_share <= 0.04  # type: ignore[attr-defined]
    # Silhouettes against it match the true person (the plain median gets fragments).
    picks = [15, 60, 105]
    iou = _iou(hard, cam, est.image, picks)  # type: ignore[attr-defined]
    plain = np.median(np.stack(_frames(hard, cam, 24)), axis=0).astype(np.uint8)
    assert iou >= 0.75, iou  # 0.78-0.86 here; the true background gives ~0.96
    assert iou >= _iou(hard, cam, plain, picks) + 0.3
    q = est.quality()  # type: ignore[attr-defined]
    assert q["frames"] == 24 and q["warnings"] == []


def test_choose_scores_empty_frames(hard: Studio, estimates: dict[int, object]) -> None:
    # The score `mocap background choose` uses: a frame of the empty scene scores ~0, a
    # frame with the subject far more.
    est = estimates[1]
    empty = hard.background(1).copy()
    shares = foreground_share([empty, hard.render(1, 30).bgr], est.image,  # type: ignore[attr-defined]
                              est.covered)  # type: ignore[attr-defined]
    assert shares[0] < 0.002 < 0.004 < shares[1], shares


def test_auto_skin_model(hard: Studio, estimates: dict[int, object]) -> None:
    frames, sils, truth = [], [], []
    for c, est in estimates.items():
        model = BackgroundModel(est.image)  # type: ignore[attr-defined]
        for t in (10, 50, 90):
            view = hard.render(c, t)
            frames.append(view.bgr)
            sils.append(model.subtract(view.bgr).mask)
            truth.append(view.skin_mask & (view.part_ids < BYSTANDER_PART))
    skin, quality = fit_auto(frames, sils,
                             backgrounds=[e.image for e in estimates.values()])  # type: ignore[attr-defined]
    tp = fp = fn = 0
    for bgr, true in zip(frames, truth, strict=True):
        pred = skin.classify(bgr)
        tp += int((pred & true).sum())
        fp += int((pred & ~true).sum())
        fn += int((~pred & true).sum())
    precision, recall = tp / (tp + fp), tp / (tp + fn)
    # The true-mask model (SkinModel.fit on the studio's masks) reaches ~0.97 / ~0.85 on
    # lossless frames; the self-trained one must come close without any mask.
    assert precision >= 0.9, precision
    assert recall >= 0.7, recall
    assert quality["seed_pixels"] > 1000 and quality["background_false_alarm"] < 0.01
    assert quality["warnings"] == []


def test_skin_prior_and_errors() -> None:
    tones = np.array([[[180, 200, 240], [50, 70, 115], [150, 140, 125], [40, 40, 120]]],
                     np.uint8)  # light and dark skin, a grey-blue wall, red shoes
    assert skin_prior(tones).tolist() == [[True, True, False, False]]
    black = np.zeros((20, 20, 3), np.uint8)
    with pytest.raises(ValueError, match="skin-coloured pixels"):
        fit_auto([black], [np.full((20, 20), 255, np.uint8)])
    with pytest.raises(ValueError, match="at least 3 frames"):
        estimate_background([black, black])


HARD = dict(sleeves="short", bare_torso=True, shorts=True, barefoot=True, bystander=True,
            light_drift=0.08, size=(240, 426))


def test_tracker_on_bare_skin_subject() -> None:
    # The 2-D tracker alone, given the true predictions (what a converged integration node
    # sends), on a bare-torso subject: head above the shoulders, hands at the arms' ends.
    from mocap.offline import train_skin
    from mocap.track2d import Tracker

    studio = Studio(4, "wave", 0, frames=60, fps=60, **HARD)
    skin = train_skin(studio)
    errors: dict[int, list[float]] = {1: [], 0: [], 2: [], 3: []}
    seen = shown = 0
    for c in range(4):
        tracker = Tracker(skin, BackgroundModel(studio.background(c)))
        for t in range(0, 24, 2):
            truth = studio.ground_truth(t)
            obs = tracker.update(studio.render(c, t).yuyv, truth.uv[c], truth.visible[c])
            assert tracker.last_bare  # most of this silhouette is skin
            for k in errors:
                if truth.visible[c, k] and obs.visible[k]:
                    errors[k].append(float(np.hypot(*(obs.positions[k] - truth.uv[c, k]))))
            for k in (2, 3):
                shown += int(truth.visible[c, k])
                seen += int(truth.visible[c, k] and obs.visible[k])
    med = {k: float(np.median(v)) for k, v in errors.items()}
    # 1 px is ~16 mm at 3 m with these 240x426 cameras (f = 188 px). The long-sleeved
    # studio's figures are 0.3 / 1.2 / ~1 px; bare skin costs the hands most.
    assert med[1] <= 1.5 and med[0] <= 3.0, med
    assert med[2] <= 3.0 and med[3] <= 3.0, med
    assert seen >= 0.8 * shown
    # A long-sleeved subject is not taken for a bare one: the skin blobs as before.
    plain = Studio(4, "wave", 0, frames=60)
    tracker = Tracker(train_skin(plain), BackgroundModel(plain.background(0)))
    tracker.update(plain.render(0, 5).yuyv)
    assert not tracker.last_bare


def test_offline_run_on_hard_session(tmp_path) -> None:  # type: ignore[no-untyped-def]
    # The whole blob path on a short `--hard` session folder: mp4v, 60 fps, portrait, no
    # empty-room frame and no skin model -- both estimated from the footage.
    from mocap.offline import open_input, run_offline
    from mocap.report import point_errors
    from mocap.studio import write_session

    frames = 20
    studio = Studio(4, "walk", 0, frames=frames, fps=60, **HARD)
    folder = write_session(studio, tmp_path / "hard", codec="mp4v", background=False)
    run_in = open_input(session=folder)
    try:
        assert run_in.models["skin"]["method"].startswith("auto")
        assert all(e["method"].startswith("estimated") for e in run_in.models["background"].values())
        run = run_offline(run_in.pipeline, range(frames), run_in.read, fps=run_in.fps,
                          ground_truth=run_in.ground_truth,
                          extra={"models": run_in.models})
    finally:
        run_in.close()
    err = point_errors(run.results, {t: studio.ground_truth(t).points for t in range(frames)})
    found = np.isfinite(err[5:])  # after the first frames (acquisition)
    # Tolerances: the targets for this session are 30 / 80 mm; a 20-frame run
    # (a third of a second of walking) measures 16.6 / 95.8 mm, all found (2026-12-24:
    # the p95 is the left foot and the right hand), checked with a margin against noise
    # in its few samples.
    assert found.mean() >= 0.95
    assert np.nanmedian(err[5:]) <= 0.025
    assert np.nanpercentile(err[5:], 95) <= 0.11
    assert "model_warnings" in run.summary


def test_bare_head_above_the_torso_not_a_raised_hand() -> None:
    # `cross` starts with both hands beside the face: without a prediction (acquisition)
    # the head is the silhouette above the torso's core, not a hand, in every view (on
    # the `mocap synth --hard` footage, estimated background, the top rows' median column
    # put it on the hand in two of the four views and the 3-D head followed the hand).
    from mocap.layout import HEAD
    from mocap.offline import train_skin
    from mocap.track2d import Tracker

    studio = Studio(4, "cross", 0, frames=10, fps=60, **HARD)
    skin = train_skin(studio)
    truth = studio.ground_truth(0)
    for c in range(4):
        tracker = Tracker(skin, BackgroundModel(studio.background(c)))
        obs = tracker.update(studio.render(c, 0).yuyv)
        assert tracker.last_bare
        # 1 px ~ 16 mm here; the raised hands are 15-30 px from the head.
        err = float(np.hypot(*(obs.positions[HEAD] - truth.uv[c, HEAD])))
        assert err <= 2.0, (c, err)


def test_bare_head_found_above_the_core_beside_a_hand_raised_higher() -> None:
    # A silhouette whose top rows are a raised hand beside the head: at acquisition the
    # head's column band starts over the torso's core (the old start, the median column
    # of the top fifth of the rows, lay on the hand and the head was measured there).
    import cv2

    from mocap.track2d._bare import head_from_top

    sil = np.zeros((170, 100), np.uint8)
    cv2.ellipse(sil, (50, 95), (18, 32), 0, 0, 360, 255, -1)  # torso
    cv2.circle(sil, (50, 36), 9, 255, -1)  # head, top row 27
    cv2.rectangle(sil, (46, 44), (54, 64), 255, -1)  # neck
    cv2.line(sil, (64, 68), (82, 14), 255, 6)  # raised arm
    cv2.circle(sil, (82, 12), 5, 255, -1)  # the hand, top row 7
    found = head_from_top(sil, np.full(2, np.nan), body_px=150.0)
    assert found is not None
    x, y = found[0]
    assert abs(x - 50) <= 1.5 and abs(y - 37) <= 3.0, (x, y)


def test_thin_skin_leaves_out_bare_legs() -> None:
    # An arm hanging beside the body and a bare lower leg standing on the floor are both
    # thin skin; only the arm may hold a hand.
    from mocap.track2d._bare import thin_skin

    body = 100.0
    skin = np.zeros((108, 60), np.uint8)  # the ROI: a 100 px person and 4 px margins
    skin[30:70, 5:9] = 255  # forearm and hand, ending above the knees
    skin[60:104, 30:35] = 255  # shank and foot, down to the silhouette's lowest row
    thin = thin_skin(skin, body)
    assert thin[30:70, 5:9].all()
    assert not thin[60:104, 30:35].any()
