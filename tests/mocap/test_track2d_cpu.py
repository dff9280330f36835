"""The 2-D step's cheaper formulations give the results of the plain ones (issue 15: CPU).

Each test compares a shortcut with the straightforward computation it replaces, on inputs
where the two could part: blobs of different reach searched together, masks with many
components and with none, a silhouette with specks and holes.
"""

from __future__ import annotations

import cv2
import numpy as np

from mocap.track2d import BackgroundModel, deform_ellipse
from mocap.track2d._blobs import deform_ellipses
from mocap.track2d._cv import components, nonzero_xy


def _blob(shape: tuple[int, int], centre: tuple[float, float], axes: tuple[float, float],
          angle: float) -> np.ndarray:
    img = np.zeros(shape, np.uint8)
    cv2.ellipse(img, (round(centre[0] * 16), round(centre[1] * 16)),
                (round(axes[0] * 16), round(axes[1] * 16)), angle, 0, 360, 255, -1,
                cv2.LINE_AA, 4)
    return img


def test_blobs_searched_together_get_the_contours_of_one_at_a_time() -> None:
    # A face-sized blob and two hand-sized ones (different search reaches: 4 to 12 px),
    # one cut by the image border, each on its own likelihood image with speckle.
    rng = np.random.default_rng(3)
    shape = (120, 90)
    specs = [((45.0, 30.0), (14.0, 18.0), 10.0), ((12.0, 80.0), (5.0, 7.0), 40.0),
             ((85.0, 100.0), (4.0, 6.0), -20.0)]
    liks, means, covs = [], [], []
    for centre, axes, angle in specs:
        lik = _blob(shape, centre, axes, angle).astype(np.float32) / 255.0
        lik[rng.random(shape) < 0.05] = 1.0
        liks.append(lik)
        # A start that is off: shifted, too round.
        means.append(np.array(centre) + rng.normal(0.0, 1.5, 2))
        r = 0.5 * (axes[0] + axes[1])
        covs.append(np.array([[r * r / 4, 1.0], [1.0, r * r / 5]]))
    together = deform_ellipses(liks, means, covs)
    alone = [deform_ellipse(lik, m, c) for lik, m, c in zip(liks, means, covs, strict=True)]
    assert len({len(c) for c, _ in together}) == 1
    for (c1, e1), (c2, e2) in zip(together, alone, strict=True):
        assert np.array_equal(c1, c2)
        assert e1 == e2
    # The test means something: the blobs' own reaches differ.
    reaches = {min(max(round(0.6 * (2 * np.sqrt(np.linalg.eigvalsh(c)).mean()) + 2), 4), 12)
               for c in covs}
    assert len(reaches) > 1


def test_a_small_blob_searched_with_a_large_one_keeps_its_own_reach() -> None:
    # The small blob starts 3 px across inside a 9 px disc: its boundary is 6 px out,
    # beyond its own 4 px reach, so alone it finds none; searched with a face-sized blob
    # (reach 12) it must not find it either.
    small = _blob((80, 80), (40.0, 40.0), (9.0, 9.0), 0.0).astype(np.float32) / 255.0
    large = _blob((80, 80), (40.0, 40.0), (20.0, 24.0), 0.0).astype(np.float32) / 255.0
    start = np.array([40.0, 40.0])
    tiny, face = np.eye(2) * 1.5**2, np.eye(2) * 90.0
    alone = deform_ellipse(small, start, tiny)
    together = deform_ellipses([small, large], [start, start], [tiny, face])
    assert alone[1] == 0.0
    assert together[0][1] == 0.0 and np.array_equal(together[0][0], alone[0])
    assert together[1][1] > 0.5  # the face found its rim


def test_components_match_opencvs_default_labelling() -> None:
    rng = np.random.default_rng(5)
    for density in (0.0, 0.05, 0.3, 0.6):
        mask = np.where(rng.random((60, 80)) < density, 255, 0).astype(np.uint8)
        mask = cv2.dilate(mask, np.ones((2, 2), np.uint8))
        n, labels, stats, cents = components(mask, 8)
        n0, labels0, stats0, cents0 = cv2.connectedComponentsWithStats(mask, connectivity=8)
        assert n == n0
        assert np.array_equal(labels, labels0)
        assert np.array_equal(stats, stats0)
        assert np.allclose(cents, cents0, equal_nan=True, rtol=0, atol=0)


def test_nonzero_xy_is_numpys_nonzero_in_x_y_order() -> None:
    rng = np.random.default_rng(7)
    mask = np.where(rng.random((50, 70)) < 0.2, 255, 0).astype(np.uint8)
    ys, xs = np.nonzero(mask)
    xy = nonzero_xy(mask)
    assert xy.shape == (len(xs), 2)
    assert np.array_equal(xy[:, 0], xs) and np.array_equal(xy[:, 1], ys)
    empty = nonzero_xy(np.zeros((5, 5), np.uint8))
    assert empty.shape == (0, 2)


def test_silhouette_is_the_opened_then_closed_foreground() -> None:
    # The opening and closing by 3x3 squares is done as erode, dilate 5x5, erode: the
    # same mask as morphologyEx's open then close, specks, holes and image borders included.
    rng = np.random.default_rng(9)
    h, w = 120, 160
    background = np.full((h, w, 3), 90, np.uint8)
    frame = background.copy()
    frame[20:110, 60:100] = (30, 160, 200)  # a person
    frame[0:15, 0:12] = (200, 40, 40)  # something at the corner
    speck = rng.random((h, w)) < 0.02
    frame[speck] = 255 - frame[speck]
    hole = rng.random((h, w)) < 0.02
    frame[hole] = background[hole]
    model = BackgroundModel(background, noise=3.0)
    sil = model.subtract(frame)
    total = np.abs(frame.astype(np.int16) - background.astype(np.int16)).sum(axis=2)
    fg = np.where(np.minimum(total, 255) > model.threshold, 255, 0).astype(np.uint8)
    k3 = np.ones((3, 3), np.uint8)
    plain = cv2.morphologyEx(cv2.morphologyEx(fg, cv2.MORPH_OPEN, k3), cv2.MORPH_CLOSE, k3)
    assert sil.bbox is not None
    x, y, bw, bh = sil.bbox
    # The silhouette keeps the person's component (and what lies near it) as it is.
    assert np.array_equal(sil.mask[y:y + bh, x:x + bw], plain[y:y + bh, x:x + bw])
    assert not np.array_equal(fg[y:y + bh, x:x + bw], plain[y:y + bh, x:x + bw])
