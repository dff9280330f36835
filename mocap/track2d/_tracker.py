"""The per-camera 2-D tracker: one call per frame (paper 3.3.1-3.3.3 and 3.3.5).

:class:`Tracker` chains the steps for one camera, keeping what it needs between frames:

1. frame (YUYV or BGR) to BGR, background subtraction, silhouette and bounding box;
2. skin likelihood (eqs. 1-2) inside the bounding box only, masked by the silhouette;
3. skin blobs for head and hands: initial labelling by proximity to the predicted positions,
   deformable ellipse (eq. 4), centroid inside the deformed contour;
4. feet and torso from the silhouette (:mod:`._silhouette_points`): the feet as the
   connected blobs of the silhouette's lowest band matched to the predictions (never both
   labels on one blob unless predicted together); the torso's offset across the
   head-to-feet line from the silhouette's torso region (averaged with a point placed from
   the head blob by body proportions), its position along that line a fixed fraction of
   the way from the head to the feet;
5. occlusion: a blob predicted invisible keeps its initial ellipse and is flagged, unless
   the image shows all of it (a skin blob at its whole size touching no other skin, a foot
   in a blob of its own: the Z-buffer prediction is conservative);
6. doubt: a point found but unreliable in this view (the farther of two feet one behind
   the other, a head with an arm across it) is reported not ``visible``, so the
   integration node leaves this view out for it.

Predictions come from the integration node (reprojected 3-D positions and Z-buffer
visibility); where none are given the tracker predicts from its own last two positions
(constant velocity). A skin blob without a prediction, or lost for a frame, is reacquired
from the connected skin regions not claimed by the others: the head is the region nearest
the top centre of the bounding box, hands are the largest remaining ones (facing the
camera, the left hand is on the image's right).

Pure numpy/OpenCV, no I/O, no asyncio: the camera node calls :meth:`Tracker.update` once per
frame.
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from mocap._cpu import StageTimes
from mocap.layout import (
    HEAD,
    LEFT_FOOT,
    LEFT_HAND,
    N_POINTS,
    POINT_NAMES,
    RIGHT_FOOT,
    RIGHT_HAND,
)

from ._background import BackgroundModel, Silhouette
from ._bare import arm_ends, bare_share, hand_at_arm_end, hand_on_skin, head_from_top, thin_skin
from ._blobs import (
    deform_ellipse,
    ellipse_points,
    initial_labelling,
    moments_in_contour,
    sleeve_offset,
)
from ._cv import compare, u8
from ._frames import to_bgr
from ._silhouette_points import feet_detail, torso_point
from ._skin import SkinModel

__all__ = ["POINT_NAMES", "Observation2D", "Tracker"]

_SKIN = (HEAD, LEFT_HAND, RIGHT_HAND)  # also sliced as [1:4] (views, cheaper than fancy-index copies)
_FEET = (LEFT_FOOT, RIGHT_FOOT)  # also sliced as [4:6]
# Re-acquisition: frames after it during which a given prediction this far (px) from the
# tracker's own is not used (a prediction moves ~10 px a frame at most here).
_DOUBT_FRAMES = 5
_NEVER = 10**6  # frames "lost" of a point never found since the last reset
_DOUBT_PX = 20.0
_KERNEL3 = np.ones((3, 3), np.uint8)
_EMPTY = np.zeros((0, 2), np.float32)
_PIXEL_VAR = np.eye(2) / 12.0  # variance of a unit square pixel
_EYE2 = np.eye(2)


def _empty_contours() -> tuple[NDArray[np.float32], ...]:
    return tuple(_EMPTY for _ in POINT_NAMES)


@dataclass(frozen=True)
class Observation2D:
    """What one camera saw in one frame, per point in :data:`POINT_NAMES` order.

    Attributes:
        positions: ``(6, 2)`` float64 image points (OpenCV pixels, x right, y down); NaN =
            not found.
        covariances: ``(6, 2, 2)`` px^2 spread of the pixels behind each point (NaN when
            not found).
        areas: ``(6,)`` pixels behind each point (0 when not found).
        confidence: ``(6,)`` in ``[0, 1]``: for skin blobs the share of contour points that
            found a colour boundary; 1 for silhouette points that were found; lower for
            occluded blobs and for a foot hidden behind the other (0.3); 0 when not found.
        visible: ``(6,)`` bool, found, not occluded, and not judged unreliable in this
            view (the farther of two feet one behind the other, a head with an arm
            across it): the points the integration node should use.
        occluded: ``(6,)`` bool, predicted occluded (and not seen whole after all, see
            ``Tracker(reveal_share=...)``): position from the initial ellipse.
        contours: six ``(M, 2)`` float32 outlines in image pixels, for display (empty when
            not found; skin blobs only).
        bbox: the person's bounding box ``(x, y, w, h)`` or ``None``.
    """

    positions: NDArray[np.float64]
    covariances: NDArray[np.float64]
    areas: NDArray[np.float64]
    confidence: NDArray[np.float64]
    visible: NDArray[np.bool_]
    occluded: NDArray[np.bool_]
    contours: tuple[NDArray[np.float32], ...] = field(default_factory=_empty_contours)
    bbox: tuple[int, int, int, int] | None = None

    @classmethod
    def empty(cls, occluded: NDArray[np.bool_] | None = None) -> Observation2D:
        """An observation with nothing found."""
        occ = np.zeros(N_POINTS, bool) if occluded is None else occluded.copy()
        return cls(
            np.full((N_POINTS, 2), np.nan), np.full((N_POINTS, 2, 2), np.nan),
            np.zeros(N_POINTS), np.zeros(N_POINTS), np.zeros(N_POINTS, bool), occ,
        )


def _covered_fraction(
    sil: NDArray[np.uint8], skin: NDArray[np.uint8], mean: NDArray[np.float64],
    cov: NDArray[np.float64],
) -> float:
    """Share of the silhouette inside the 2-sigma ellipse of ``(mean, cov)`` that is not
    skin: an arm or sleeve across the face leaves clothing inside the head's ellipse (the
    labelled skin on both sides of it still spans the whole head)."""
    poly = ellipse_points(mean, cov, 16)[0]
    h, w = sil.shape
    x0, y0 = max(int(poly[:, 0].min()), 0), max(int(poly[:, 1].min()), 0)
    x1, y1 = min(int(poly[:, 0].max()) + 2, w), min(int(poly[:, 1].max()) + 2, h)
    if x1 <= x0 or y1 <= y0:
        return 0.0
    canvas = np.zeros((y1 - y0, x1 - x0), np.uint8)
    cv2.fillPoly(canvas, [np.round((poly - (x0, y0)) * 16).astype(np.int32)], 255, cv2.LINE_8, 4)
    body = cv2.countNonZero(cv2.bitwise_and(canvas, sil[y0:y1, x0:x1]))
    if body == 0:
        return 0.0
    bare = cv2.countNonZero(cv2.bitwise_and(canvas, skin[y0:y1, x0:x1]))
    return float(max(body - bare, 0) / body)


def _touches_other(
    pts: NDArray[np.float64], xy: NDArray[np.float64], labels: NDArray[np.intp], k: int
) -> bool:
    """Whether the bounding box of blob ``k``'s pixels ``pts``, grown by 2 px, meets
    another blob's labelled pixels (``xy`` with ``labels``): skin on skin, where the
    labelling split, not the blob's outline, sets its size."""
    other = (labels >= 0) & (labels != k)
    if not other.any():
        return False
    lo, hi = pts.min(axis=0) - 2.0, pts.max(axis=0) + 2.0
    o = xy[other]
    inside = (o[:, 0] >= lo[0]) & (o[:, 0] <= hi[0]) & (o[:, 1] >= lo[1]) & (o[:, 1] <= hi[1])
    return bool(inside.any())


class Tracker:
    """Stateful 2-D tracker for one camera.

    Args:
        skin_model: the fitted eq. 1-2 model.
        background: this camera's background model (updated in place as a running median
            when ``update_background``).
        n_points: contour points per deformable ellipse.
        half_window: eq. 4 window half-length (px).
        min_blob_pixels: fewer skin pixels than this and a blob counts as not found.
        update_background: keep the background model up to date outside the person.
        coast_frames: how many frames a lost point is still predicted from its last
            position and velocity before it must be reacquired from scratch.
        sleeve_correction: move each hand from the centroid of its visible skin to the
            centre of the hand, 0.75 hand radii toward the sleeve (see
            :func:`~mocap.track2d.sleeve_offset`).
        head_to_torso: distance from the head centre to a second torso estimate, in head
            radii; the torso point is the mean of it and the silhouette's torso region
            (0 = the region alone). The body model puts the torso centroid 0.235 h below
            the head centre and gives the head a radius of 0.046 h (ratio 5.1); the
            tracked head blob is a little smaller than the head (its shaded rim is not
            skin), and against the studio's truth 5.5 fits best (torso median 2.34 ->
            1.93 px with the integration node's predictions).
        radius_frames: the head radius used as that scale is the median over this many
            recent frames in which the head was seen whole.
        torso_median_x: the torso region's x is its median column (an arm raised on one
            side does not pull it), else its mean.
        torso_agree: the head-scale estimate is used only within this many torso radii
            (the largest silhouette half-width) of the region's point.
        torso_fraction: the torso's position along the line from the head centre to the
            feet's midpoint (0 = off). The projected 3-D torso centroid lies 0.268 of the
            way on the studio's ground truth, s.d. under a pixel over all motions.
        torso_across: weight of the estimate's offset across that line (1 = all of it).
        head_cover: a head whose 2-sigma ellipse holds more than this share of non-skin
            silhouette (an arm or sleeve across the face) is reported not visible.
        torso_lower_from: the median column is taken over the region's pixels at least
            this many torso radii below the head (0 = the whole region).
        shoe_split: two feet in one silhouette blob, one behind the other, are told
            apart by the shoes' colour (``feet_with_doubt(bgr=...)``), so the
            farther is measured and reported visible instead of flagged ambiguous.
        reveal_share: a skin blob predicted occluded whose labelled skin still covers at
            least this share of its size when last seen whole (the area of a uniform
            ellipse, ``4 pi sqrt(det Sigma)``), and does not touch another skin blob
            (skin on skin, a hand over the face, is the labelling's call), is in plain
            view after all (the integration node's Z-buffer is conservative: a hand
            hanging beside the torso): it is measured as usual and not flagged occluded
            (0 = never).
        cover_margin: the covered-head limit is relative to this camera's clear views
            (added 2026-12-12, late): the median share of non-skin in the head's ellipse
            over the recent frames where both hands are predicted farther than
            ``clear_radii`` head radii from the head (the last ``clear_frames`` such
            frames, at least five), plus this margin; never below ``head_cover``, and not
            used when that median exceeds ``cover_cap`` (no clear view of the face in this
            camera). 0 = the fixed ``head_cover`` alone. A subject whose hair or shading
            leaves 0.25-0.40 of a clear head non-skin in one view (the studio's seed 1)
            is then not reported covered in every frame there.
        cover_cap: see ``cover_margin``.
        clear_radii: see ``cover_margin``.
        clear_frames: see ``cover_margin``.
        bare_share: a subject with more than this share of the silhouette in skin (bare
            arms, torso: head and hands alone are 0.05-0.10) has the head measured above
            the shoulders and the hands at the ends of the arms (:mod:`._bare`) instead of
            as skin blobs; 1 = never.
        reacquire_after: a head or hand not found for this many frames although predicted
            visible is reacquired from the unclaimed skin regions (as without a
            prediction) instead of searched for at its prediction again: a prediction gone
            wrong (frames dropped upstream, a bad 3-D point) does not keep the point lost
            (0 = always trust the prediction).
    """

    def __init__(
        self,
        skin_model: SkinModel,
        background: BackgroundModel,
        *,
        n_points: int = 24,
        half_window: int = 3,
        min_blob_pixels: int = 6,
        update_background: bool = True,
        coast_frames: int = 5,
        sleeve_correction: bool = True,
        head_to_torso: float = 5.5,
        radius_frames: int = 15,
        torso_median_x: bool = True,
        torso_agree: float = 1.0,
        torso_fraction: float = 0.268,
        torso_across: float = 1.0,
        head_cover: float = 0.28,
        torso_lower_from: float = 0.0,
        shoe_split: bool = True,
        reveal_share: float = 0.8,
        cover_margin: float = 0.12,
        cover_cap: float = 0.4,
        clear_radii: float = 4.5,
        clear_frames: int = 45,
        bare_share: float = 0.2,
        reacquire_after: int = 1,
    ) -> None:
        self.skin_model = skin_model
        self.background = background
        self.n_points = n_points
        self.half_window = half_window
        self.min_blob_pixels = min_blob_pixels
        self.update_background = update_background
        self.coast_frames = coast_frames
        self.sleeve_correction = sleeve_correction
        self.head_to_torso = head_to_torso
        self.radius_frames = max(1, radius_frames)
        self.torso_median_x = torso_median_x
        self.torso_agree = torso_agree
        self.torso_fraction = torso_fraction
        self.torso_across = torso_across
        self.head_cover = head_cover
        self.torso_lower_from = torso_lower_from
        self.shoe_split = shoe_split
        self.reveal_share = reveal_share
        self.cover_margin = cover_margin
        self.cover_cap = cover_cap
        self.clear_radii = clear_radii
        self.clear_frames = max(1, clear_frames)
        self.bare_share = bare_share
        self.reacquire_after = reacquire_after
        self.last_head_cover = 0.0
        self.last_bare = False
        #: CPU per stage of :meth:`update` (to_bgr, background, skin, blobs, silhouette
        #: points, background update), summed over the calls.
        self.stage_cpu = StageTimes()
        self.reset()

    def reset(self) -> None:
        """Forget the past (positions, velocities, blob sizes)."""
        self._pos = np.full((N_POINTS, 2), np.nan)
        self._vel = np.zeros((N_POINTS, 2))
        self._area = np.zeros(N_POINTS)
        self._cov = np.full((N_POINTS, 2, 2), np.nan)
        self._lost = np.full(N_POINTS, _NEVER)
        # frames the given prediction is doubted
        self._doubt = np.zeros(N_POINTS, dtype=np.int64)
        self._head_radii: list[float] = []
        self._clear_covers: list[float] = []
        self.last_silhouette: Silhouette | None = None

    # -- predictions ----------------------------------------------------------------
    def _own_prediction(self) -> NDArray[np.float64]:
        pred = self._pos + self._vel
        pred[self._lost > self.coast_frames] = np.nan
        return pred

    def _distrust_failed(self, pred: NDArray[np.float64], own: NDArray[np.float64],
                         occluded: NDArray[np.bool_]) -> None:
        """Re-acquisition (in place on ``pred``, the given predictions): a skin point lost
        for ``reacquire_after`` frames while predicted visible gets no prediction, so that
        :meth:`_acquire` finds it afresh; for ``_DOUBT_FRAMES`` frames after that, its own
        track beats a given prediction more than ``_DOUBT_PX`` away from it (the one that
        lost it, until the integration node has caught up)."""
        if self.reacquire_after <= 0:
            return
        for i in _SKIN:
            if occluded[i] or not np.isfinite(pred[i]).all():
                continue
            if self.reacquire_after <= self._lost[i] < _NEVER:  # lost since it was found
                pred[i] = np.nan
                self._doubt[i] = _DOUBT_FRAMES
            elif self._doubt[i] > 0:
                self._doubt[i] -= 1
                if np.isfinite(own[i]).all() and np.hypot(*(pred[i] - own[i])) > _DOUBT_PX:
                    pred[i] = own[i]

    def _acquire(
        self,
        skin8: NDArray[np.uint8],
        pred: NDArray[np.float64],
        bbox_roi: tuple[int, int, int, int],
        sil: NDArray[np.uint8] | None = None,
    ) -> None:
        """Fill NaN skin predictions (ROI px, in place) from unclaimed skin regions
        (``sil``: the silhouette ROI, for the body's middle column)."""
        n, _, stats, cents = cv2.connectedComponentsWithStats(skin8, connectivity=8)
        if n <= 1:
            return
        x, y, w, h = bbox_roi
        known = [pred[i] for i in _SKIN if np.isfinite(pred[i]).all()]
        cand = []
        for c in range(1, n):
            area = stats[c, cv2.CC_STAT_AREA]
            if area < self.min_blob_pixels:
                continue
            ctr = cents[c]
            if any(np.hypot(*(ctr - k)) < 0.06 * h + 3 for k in known):
                continue  # already someone's blob
            cand.append((float(area), ctr))
        if np.isnan(pred[1]).any() and cand:
            # The body's middle column: the silhouette's median column, not the bounding
            # box's centre, which an arm held out to one side shifts toward that side
            # (the studio's `cross` starts with both hands beside the head, the bounding
            # box 10-15 px off centre, and the nearer hand was taken for the head).
            mid = x + w / 2
            if sil is not None:
                cols = np.count_nonzero(sil, axis=0).cumsum()
                if cols[-1] > 0:
                    mid = float(np.searchsorted(cols, 0.5 * cols[-1]))
            top = np.array([mid, y + 0.08 * h])
            j = int(np.argmin([np.hypot(*(c - top)) for _, c in cand]))
            if cand[j][1][1] < y + 0.4 * h:
                pred[1] = cand.pop(j)[1]
        cand.sort(key=lambda a: -a[0])
        missing = [i for i in (2, 3) if np.isnan(pred[i]).any()]
        if len(missing) == 2 and len(cand) >= 2:
            a, b = cand[0][1], cand[1][1]
            pred[2], pred[3] = (a, b) if a[0] >= b[0] else (b, a)
        elif missing and cand:
            pred[missing[0]] = cand[0][1]

    def _torso(
        self,
        sil_roi: NDArray[np.uint8],
        head: NDArray[np.float64],
        head_cov: NDArray[np.float64] | None,
        feet: NDArray[np.float64] | None = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], float] | None:
        """Torso point (ROI px), covariance and area; see :mod:`._silhouette_points`.

        ``head_cov`` is the head blob's covariance when the head was seen whole this frame;
        then the torso sits ``head_to_torso`` head radii from the head centre along the
        axis toward the silhouette's torso region (body proportions), which is steadier
        than the region's own centroid when arms fold over the chest or legs close.

        ``feet`` ``(2, 2)`` (ROI px, NaN rows unknown): with both feet and the head known,
        the torso's position *along* the head-to-feet line is fixed by body proportions
        (``torso_fraction`` of the way from the head centre to the feet's midpoint), and
        only its offset *across* that line comes from the estimate above (a leaning body,
        feet apart sideways).
        """
        est = self._torso_estimate(sil_roi, head, head_cov)
        if est is None or feet is None or self.torso_fraction <= 0:
            return est
        if not (np.isfinite(head).all() and np.isfinite(feet).all()):
            return est
        axis = 0.5 * (feet[0] + feet[1]) - head
        length = float(np.hypot(axis[0], axis[1]))
        if length < 10.0:
            return est
        unit = axis / length
        normal = np.array([-unit[1], unit[0]])
        across = float((est[0] - head) @ normal)
        mean = head + self.torso_fraction * length * unit + self.torso_across * across * normal
        return mean, est[1], est[2]

    def _torso_estimate(
        self,
        sil_roi: NDArray[np.uint8],
        head: NDArray[np.float64],
        head_cov: NDArray[np.float64] | None,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], float] | None:
        """The region (and head-scale) torso estimate, before the feet anchor it."""
        anchor = head if np.isfinite(head).all() else None
        region = torso_point(sil_roi, anchor, median_x=self.torso_median_x,
                             lower_from=self.torso_lower_from)
        if region is None:
            return None
        mean, cov, area = region[0], region[1], region[2]
        if anchor is not None and head_cov is not None and self.head_to_torso > 0:
            lam_min = 0.5 * (head_cov[0, 0] + head_cov[1, 1]) - math.sqrt(
                0.25 * (head_cov[0, 0] - head_cov[1, 1]) ** 2 + head_cov[0, 1] ** 2
            )
            # 2 sigma is the rim of the blob; the median over recent frames steadies it (the
            # subject's distance to the camera changes slowly).
            self._head_radii.append(2.0 * math.sqrt(max(lam_min, 0.0)))
            del self._head_radii[: -self.radius_frames]
            head_radius = statistics.median(self._head_radii)
            axis = mean - anchor
            dist = float(np.hypot(axis[0], axis[1]))
            if head_radius > 1.0 and dist > head_radius:
                scaled = anchor + (self.head_to_torso * head_radius / dist) * axis
                if float(np.hypot(*(scaled - mean))) > self.torso_agree * region[3]:
                    # The two disagree by more than the torso's half-width: the head's
                    # size was mismeasured (a hand beside it); the region alone.
                    return mean, cov, area
                # Half-and-half: the scaled point has a per-camera bias (the shaded rim of
                # the head counts as skin in one camera, not in another), the region's
                # centroid its own failures; their errors are largely independent.
                mean = 0.5 * (mean + scaled)
        return mean, cov, area

    def _cover_limit(
        self, covered: float, head: NDArray[np.float64], cov: NDArray[np.float64],
        pred_roi: NDArray[np.float64],
    ) -> float:
        """The covered-head limit for this frame, relative to this camera's clear views.

        How much of a clear head is not skin depends on the view (hair, a shaded rim: 0.07
        to 0.40 on the studio), so the share is compared with this head's own *clear*
        frames: those where both hands are predicted more than ``clear_radii`` head radii
        from the head (an arm across the face puts its hand nearer; 4.5 instead of 6
        radii revealed no hidden head on the studio's seed 0 and fewer false covers on
        seed 1, 97.5 -> 97.7 % detected). With at least five of them,
        the limit is their median plus ``cover_margin``, never below ``head_cover``; a
        median above ``cover_cap`` is no reference (a view where something is across the
        face even with the hands away, or the head shows mostly hair), nor are fewer than
        five clear frames: then the limit is ``head_cover``. ``covered`` is this
        frame's share, recorded when the frame is clear; ``head`` (ROI px) and ``cov``
        (px^2) the head's labelled pixels; ``pred_roi`` the predictions (ROI px). The head
        radius is the median of the recent whole views' (see ``radius_frames``), else this
        frame's.
        """
        if self.cover_margin <= 0:
            return self.head_cover
        if self._head_radii:
            radius = statistics.median(self._head_radii)
        else:
            # No whole view of the head yet (flagged covered from the start): the rim of
            # this frame's labelled head pixels, 2 sigma along their minor axis.
            a, b, c = float(cov[0, 0]), float(cov[0, 1]), float(cov[1, 1])
            lam = 0.5 * (a + c) - math.sqrt(0.25 * (a - c) ** 2 + b * b)
            radius = 2.0 * math.sqrt(max(lam, 0.0))
        hands = pred_roi[[2, 3]]
        if math.isfinite(radius) and radius > 1.0 and np.isfinite(hands).all():
            gap = float(np.hypot(*(hands - head).T).min())
            if gap > self.clear_radii * radius:
                self._clear_covers.append(covered)
                del self._clear_covers[: -self.clear_frames]
        if len(self._clear_covers) < 5:
            return self.head_cover
        ref = statistics.median(self._clear_covers)
        if ref > self.cover_cap:
            return self.head_cover
        return max(self.head_cover, ref + self.cover_margin)

    def _bare_skin(
        self,
        skin8: NDArray[np.uint8],
        sil_roi: NDArray[np.uint8],
        pred_given: NDArray[np.float64],
        pred_roi: NDArray[np.float64],
        bbox_h: float,
        occluded: NDArray[np.bool_],
        out: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                   NDArray[np.float64], NDArray[np.bool_]],
        contours: list[NDArray[np.float32]],
        origin: NDArray[np.float64],
        bgr_roi: NDArray[np.uint8],
    ) -> None:
        """Head and hands of a bare-skinned subject (:mod:`._bare`), over the skin-blob
        results in ``out`` = (positions, covs, areas, conf, ambiguous) (image px; the
        arguments are ROI px). The head's confidence stays below the torso's head-scale
        use (its size here is the silhouette's, not a skin blob's)."""
        positions, covs, areas, conf, ambiguous = out
        head_pred, feet = pred_given[1], pred_given[list(_FEET)]
        body_px = bbox_h
        if np.isfinite(head_pred).all() and np.isfinite(feet).all():
            body_px = float(np.hypot(*(0.5 * (feet[0] + feet[1]) - head_pred))) / 0.9
        head = head_from_top(sil_roi, head_pred, body_px)
        if head is None:
            return
        mean, cov, area = head
        positions[1], covs[1], areas[1], conf[1] = mean + origin, cov, area, 0.85
        ambiguous[1] = False
        contours[1] = ellipse_points(mean, cov, self.n_points)[0].astype(np.float32) + origin.astype(np.float32)
        neck = mean + np.array([0.0, 0.55 * 0.13 * body_px])
        thin = thin_skin(skin8, body_px)
        # The face's rim is as thin as an arm: not an arm's end.
        cv2.circle(thin, (int(round(mean[0])), int(round(mean[1]))),
                   int(round(0.6 * 0.13 * body_px)), 0, -1)
        # Facing the camera, the left hand is on the image's right: (left, right) hands.
        ends = np.stack(arm_ends(thin, neck, body_px)[::-1])
        hands = pred_given[[2, 3]]
        results = [hand_at_arm_end(thin, hands[k], neck, body_px)
                   if np.isfinite(hands[k]).all() else None for k in range(2)]
        if results[0] is not None and results[1] is not None and float(np.hypot(
                *(results[0][0][0] - results[1][0][0]))) <= 0.13 * body_px:
            # Both predictions found the same arm's end: it is the nearer one's; the other
            # hand looks for another arm below.
            miss = [float(np.hypot(*(results[k][0][0] - hands[k])))  # type: ignore[index]
                    for k in (0, 1)]
            results[int(np.argmax(miss))] = None
        for k in range(2):
            if results[k] is not None:
                continue
            # Not predicted, or no arm skin where predicted (lost): the arm's end on the
            # side the other hand does not hold.
            # Nearest the prediction first; with none, the side a facing subject's hand
            # is on (the fusion's label check and the 3-D filter correct a back view).
            other = results[1 - k]
            order = [k, 1 - k]
            if np.isfinite(hands[k]).all():
                gap = [float(np.hypot(*(ends[j] - hands[k]))) for j in (0, 1)]
                order = sorted((0, 1), key=lambda j: gap[j] if np.isfinite(gap[j]) else 1e9)
            for j in order:
                if np.isfinite(ends[j]).all():
                    found = hand_at_arm_end(thin, ends[j], neck, body_px)
                    if found is not None and (other is None or float(np.hypot(
                            *(found[0][0] - other[0][0]))) > 0.13 * body_px):
                        results[k] = found  # not the other hand's arm
                        break
        gray = None
        for k in range(2):
            # Not at an arm's end near its prediction: in front of bare skin, perhaps.
            if (results[k] is None or not results[k][1]) and np.isfinite(hands[k]).all():  # type: ignore[index]
                if gray is None:
                    gray = u8(cv2.cvtColor(bgr_roi, cv2.COLOR_BGR2GRAY))
                piece = hand_on_skin(gray, skin8, hands[k], body_px)
                if piece is not None:
                    results[k] = (piece, True)
            elif results[k] is None:
                # Never seen: a hand-sized piece of skin in front of the chest, if any (a
                # wrong one is outvoted by the other views in the fusion).
                if gray is None:
                    gray = u8(cv2.cvtColor(bgr_roi, cv2.COLOR_BGR2GRAY))
                chest = neck + np.array([0.0, 0.2 * body_px])
                piece = hand_on_skin(gray, skin8, chest, body_px, gate=2.5)
                other = results[1 - k]
                if piece is not None and (other is None or float(np.hypot(
                        *(piece[0] - other[0][0]))) > 0.13 * body_px):
                    results[k] = (piece, True)
        for k, i in enumerate((2, 3)):
            found = results[k]
            if found is None:
                positions[i], covs[i], areas[i], conf[i] = np.nan, np.nan, 0.0, 0.0
                contours[i] = _EMPTY
                continue
            (mean, cov, area), separable = found
            positions[i], covs[i], areas[i] = mean + origin, cov, area
            conf[i] = 0.3 if occluded[i] or not separable else 0.8
            ambiguous[i] = not separable
            contours[i] = ellipse_points(mean, cov, self.n_points)[0].astype(np.float32) + origin.astype(np.float32)

    # -- the per-frame step ---------------------------------------------------------------
    def update(
        self,
        frame: NDArray[np.uint8],
        predicted_2d: NDArray[np.floating] | None = None,
        predicted_visible: NDArray[np.bool_] | None = None,
    ) -> Observation2D:
        """Track one frame.

        Args:
            frame: YUYV ``(H, W, 2)`` or BGR ``(H, W, 3)`` uint8, the background's size.
            predicted_2d: ``(6, 2)`` predicted image positions (px) from the integration
                node; NaN rows (or ``None``) fall back to the tracker's own prediction.
            predicted_visible: ``(6,)`` bool; ``False`` marks a point predicted occluded
                (Z-buffer test on the integration node).

        Returns the :class:`Observation2D` of this frame.
        """
        clock = self.stage_cpu
        clock.start()
        occluded = np.zeros(N_POINTS, bool)
        if predicted_visible is not None:
            vis = np.asarray(predicted_visible)
            if vis.shape != (N_POINTS,):
                raise ValueError(
                    f"predicted_visible: expected shape ({N_POINTS},), got {vis.shape}")
            occluded = ~vis.astype(bool)
        own = self._own_prediction()
        pred = own
        if predicted_2d is not None:
            given = np.asarray(predicted_2d, np.float64)
            if given.shape != (N_POINTS, 2):
                raise ValueError(
                    f"predicted_2d: expected shape ({N_POINTS}, 2), got {given.shape}")
            pred = np.where(np.isfinite(given), given, own)
            self._distrust_failed(pred, own, occluded)
        bgr = to_bgr(frame)
        clock.lap("to_bgr")
        sil = self.background.subtract(bgr)
        clock.lap("background")
        self.last_silhouette = sil
        if sil.bbox is None:
            self._lost += 1
            return Observation2D.empty(occluded)
        obs = self._track(bgr, sil, pred, occluded)
        if self.update_background:
            self.background.update(bgr, sil)
            clock.lap("background_update")
        return obs

    def _track(
        self,
        bgr: NDArray[np.uint8],
        sil: Silhouette,
        pred: NDArray[np.float64],
        occluded: NDArray[np.bool_],
    ) -> Observation2D:
        assert sil.bbox is not None
        bx, by, bw, bh = sil.bbox
        img_h, img_w = bgr.shape[:2]
        margin = 4
        x0, y0 = max(bx - margin, 0), max(by - margin, 0)
        x1, y1 = min(bx + bw + margin, img_w), min(by + bh + margin, img_h)
        origin = np.array([x0, y0], np.float64)
        sil_roi = sil.mask[y0:y1, x0:x1]
        lik8 = self.skin_model.likelihood(bgr[y0:y1, x0:x1])
        lik8 = u8(cv2.min(lik8, cv2.dilate(sil_roi, _KERNEL3)))
        skin8 = compare(lik8, 127, cv2.CMP_GT)
        lik = lik8.astype(np.float32) * np.float32(1.0 / 255.0)
        clock = self.stage_cpu
        clock.lap("skin")

        positions = np.full((N_POINTS, 2), np.nan)
        covs = np.full((N_POINTS, 2, 2), np.nan)
        areas = np.zeros(N_POINTS)
        conf = np.zeros(N_POINTS)
        contours = list(_empty_contours())
        pred_roi = pred - origin
        # Points found but judged unreliable this frame (reported not visible, so the
        # integration node leaves this view out for them).
        ambiguous = np.zeros(N_POINTS, bool)

        # Skin blobs: head and hands.
        pred_given = pred_roi.copy()
        if np.isnan(pred_roi[1:4]).any():
            self._acquire(skin8, pred_roi, (bx - x0, by - y0, bw, bh), sil_roi)
        ys, xs = np.nonzero(skin8)
        xy = np.stack([xs, ys], axis=1).astype(np.float64)
        default_r = np.array([0.0, 0.065, 0.035, 0.035]) * bh
        radius = np.where(self._area[: 4] > 0, np.sqrt(self._area[:4] / np.pi), default_r)
        gate = 2.5 * radius[1:4] + 0.04 * bh + 4.0
        shapes = None
        if np.isfinite(self._cov[1:4]).all():
            # Sizes of the blobs when last seen whole, inflated a little for motion blur.
            shapes = self._cov[1:4] * 1.2 + _EYE2
        labels = initial_labelling(xy, pred_roi[1:4], gate, shapes)
        counts = np.bincount(labels + 1, minlength=len(_SKIN) + 1)[1:]
        # Pixels labelled to another blob count as non-skin for this one's boundary and
        # centroid, so a hand in front of the face neither grows over the face nor averages
        # it in. (Zeroed sparsely in copies: cheaper than comparing whole label images.)
        several = (counts >= self.min_blob_pixels).sum() > 1
        labelled = labels >= 0
        for k, i in enumerate(_SKIN):
            if counts[k] < self.min_blob_pixels:
                continue
            mine = labels == k
            pts = xy[mine]
            blob_lik, blob_skin = lik, skin8
            if several:
                other = ~mine & labelled
                if other.any():
                    oy, ox = ys[other], xs[other]
                    blob_skin = skin8.copy()
                    blob_skin[oy, ox] = 0
                    blob_lik = lik.copy()
                    blob_lik[oy, ox] = 0.0
            mu0 = pts.mean(axis=0)
            d = pts - mu0
            cov0 = d.T @ d / len(pts) + _PIXEL_VAR
            if (occluded[i] and self.reveal_share > 0 and np.isfinite(self._cov[i]).all()
                    and not _touches_other(pts, xy, labels, k)):
                whole = 4.0 * math.pi * math.sqrt(max(float(np.linalg.det(self._cov[i])), 0.0))
                if whole > 0 and len(pts) >= self.reveal_share * whole:
                    occluded[i] = False  # predicted hidden, but all of it shows
            if occluded[i]:
                # 3.3.5: no boundary search for a hidden blob; its initial ellipse stands.
                contour = ellipse_points(mu0, cov0, self.n_points)[0].astype(np.float32)
                mean, cov, area, c = mu0, cov0, float(len(pts)), 0.3
            else:
                contour, edge = deform_ellipse(
                    blob_lik, mu0, cov0, n_points=self.n_points, half_window=self.half_window
                )
                res = moments_in_contour(blob_skin, contour)
                if res is None:
                    mean, cov, area = mu0, cov0, float(len(pts))
                else:
                    mean, cov, area = res
                if i != 1 and self.sleeve_correction:
                    mean = mean + sleeve_offset(mean, cov, sil_roi, skin8)
                c = edge
                if i == 1 and self.head_cover < 1.0:
                    covered = _covered_fraction(sil_roi, skin8, mu0, cov0)
                    self.last_head_cover = covered
                    if covered > self._cover_limit(covered, mu0, cov0, pred_roi):
                        ambiguous[1] = True
            positions[i] = mean + origin
            covs[i] = cov
            areas[i] = area
            conf[i] = c
            contours[i] = contour + origin.astype(np.float32)

        self.last_bare = self.bare_share < 1.0 and bare_share(skin8, sil_roi) > self.bare_share
        if self.last_bare:
            self._bare_skin(skin8, sil_roi, pred_given, pred_roi, float(bh), occluded,
                            (positions, covs, areas, conf, ambiguous), contours, origin,
                            bgr[y0:y1, x0:x1])
        clock.lap("blobs")
        # Silhouette points: torso and feet.
        # The torso region is cut at the hips by its distance from the head; a head hidden
        # behind a hand is measured poorly, so its prediction anchors the cut instead, and
        # only a head seen whole (all of its boundary found) lends its size as the scale.
        head = positions[1] - origin
        head_cov = None
        if occluded[1] and np.isfinite(pred_roi[1]).all():
            head = pred_roi[1]
        elif np.isfinite(head).all() and conf[1] >= 0.9 and areas[1] >= 30 and not ambiguous[1]:
            head_cov = covs[1]
        fpos, fcov, farea, fdoubt, fapart = feet_detail(
            sil_roi, pred_roi[4:6], float(bh),
            bgr=bgr[y0:y1, x0:x1] if self.shoe_split else None,
        )
        for k, i in enumerate(_FEET):
            if np.isfinite(fpos[k]).all():
                if occluded[i] and fapart[k] and self.reveal_share > 0:
                    # Predicted hidden, but measured on pixels of its own: in view after all.
                    occluded[i] = False
                positions[i] = fpos[k] + origin
                covs[i], areas[i] = fcov[k], farea[k]
                # A foot hidden behind the other in this view: a rough position, flagged.
                conf[i] = 0.3 if fdoubt[k] else 1.0
                ambiguous[i] = fdoubt[k]
        # The feet anchor the torso's height: measured where found, else predicted.
        feet = np.where(np.isfinite(fpos) & ~fdoubt[:, None], fpos, pred_roi[4:6])
        torso = self._torso(sil_roi, head, head_cov, feet)
        if torso is not None:
            positions[0] = torso[0] + origin
            covs[0], areas[0], conf[0] = torso[1], torso[2], 1.0

        clock.lap("torso_feet")
        found = np.isfinite(positions).all(axis=1)
        moved = positions - self._pos
        self._vel = np.where(found[:, None] & np.isfinite(moved), moved, 0.0)
        self._pos = np.where(found[:, None], positions, self._pos)
        self._area = np.where(found, areas, self._area)
        # Keep the shape of a blob seen whole (all boundary found) for the next labelling.
        whole = found & ~occluded & (conf >= 0.75)
        self._cov = np.where(whole[:, None, None], covs, self._cov)
        self._lost = np.where(found, 0, self._lost + 1)
        return Observation2D(
            positions, covs, areas, conf, found & ~occluded & ~ambiguous, occluded.copy(),
            tuple(contours), sil.bbox,
        )
