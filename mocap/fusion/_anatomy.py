"""Body-model constraints applied to the fused points (beyond the paper).

Two cheap 3-D corrections the integration node makes after triangulation:

- :func:`rigid_torso` -- the head and the torso centroid are one rigid body in the model
  (head centre to torso centre = ``torso_upper + head_length / 2``, 0.437 m for the
  studio's subject). The head blob is triangulated to ~3 mm, the torso point (a silhouette
  estimate in every view) to ~15-30 mm, much of it *along* the head-torso axis (shoulders
  and raised arms lift the 2-D torso region; the walk's legs lower it). Keeping the measured
  axis direction and putting the torso at the model's distance from the head removes that
  component. Measured on the studio (6 cameras, offline, torso median / p95 mm):
  walk 19.5 / 58.8 -> 12.3 / 24.2, reach 8.8 / 40.4 -> 8.7 / 37.1, others within 1 mm.
  Given the fitted figure's right-to-left direction, it also puts the torso on the line
  from the head to the feet's midpoint sideways and at least 25 mm behind it (arms beside
  or in front of the chest pull the silhouette's region sideways or forward), when the
  feet stand side by side: all motions, 6 cameras, torso median / p95 mm, seed 0
  14.6 / 35.9 -> 6.4 / 28.4, seed 1 11.5 / 34.4 -> 7.1 / 30.4.
- :func:`limit_drift` -- a point that is not measured is predicted by the filter's constant
  velocity, which runs away over a long gap (a lifted foot lost for 15 frames ended 0.7 m
  off and then misled the trackers' labelling and occlusion test). The prediction is kept
  within ``max_drift`` of the last measured position and above the floor.

Conventions: world metres, Z up, points in ``mocap.body.POINT_NAMES`` order, NaN = unknown.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from mocap.layout import HEAD as _HEAD
from mocap.layout import LEFT_FOOT as _LEFT_FOOT
from mocap.layout import RIGHT_FOOT as _RIGHT_FOOT
from mocap.layout import TORSO as _TORSO

__all__ = ["head_to_torso", "limit_drift", "rigid_torso"]


def head_to_torso(model: object) -> float:
    """The model's rigid head-centre to torso-centroid distance in metres."""
    return float(model.torso_upper + 0.5 * model.head_length)  # type: ignore[attr-defined]


def rigid_torso(
    points: NDArray[np.float64],
    measured: NDArray[np.bool_],
    distance: float,
    side: NDArray[np.float64] | None = None,
    max_feet_angle: float = 15.0,
    min_behind: float = 0.025,
) -> NDArray[np.float64]:
    """Put the torso at ``distance`` from the head along the measured head-to-torso axis.

    With ``side`` (the body's right-to-left direction, world, any length: the fitted
    figure's right-to-left shoulder vector), both feet measured and the feet side by side
    as the body faces (their horizontal right-to-left vector within ``max_feet_angle``
    degrees of ``side``'s), the torso is first placed against the line through the head
    centre and the feet's midpoint, where the body model puts it:

    - *sideways* on that line: a lean or a step moves the torso forward or back of it,
      hardly sideways (studio truth, every motion: sideways offset 0, s.d. <= 7 mm), while
      the silhouette's torso region is pulled sideways by an arm hanging beside it
      (``wave``: 30 mm in every frame);
    - at least ``min_behind`` metres *behind* it: standing upright the torso centroid is
      24.5-33 mm behind (the foot point lies forward of the ankle), leaning forward more
      (``reach``: up to 0.3 m), and nothing here leans back; arms folded in front of the
      chest pull the region forward (``cross``: 22 mm, to about 5 mm behind the line).

    The feet gate matters: the fitted figure's pan swings +-21 degrees off in the walk
    (the IK twists toward the striding feet), and a wrong ``side`` turns the torso's
    backward offset into a sideways one (walk median 12 -> 23 mm without the gate).

    Args:
        points: ``(P >= 6, 3)`` fused points (``mocap.body.POINT_NAMES`` order: torso row
            0, head row 1, feet rows 4 and 5), metres; ``P >= 2`` without ``side``.
        measured: ``(P,)`` which rows were triangulated this frame; the torso is moved only
            when both torso and head were, against the head-feet line only when both feet
            were too.
        distance: head centre to torso centroid (metres, :func:`head_to_torso`).
        side: ``(3,)`` or None (only the distance rule).
        max_feet_angle: the feet gate, degrees (180 = no gate).
        min_behind: metres (0 = no backward limit).

    Returns:
        A copy of ``points`` (unchanged when the rule does not apply, or when the measured
        axis is degenerate, under 5 cm long).
    """
    out = np.array(points, dtype=np.float64, copy=True)
    if not (measured[_TORSO] and measured[_HEAD]) or distance <= 0:
        return out
    if side is not None and len(out) > _RIGHT_FOOT and measured[_LEFT_FOOT] \
            and measured[_RIGHT_FOOT] and _feet_along(out, side, max_feet_angle):
        feet = 0.5 * (out[_LEFT_FOOT] + out[_RIGHT_FOOT])
        out[_TORSO] = _on_midline(out[_TORSO], out[_HEAD], feet, side, min_behind)
    axis = out[_TORSO] - out[_HEAD]
    length = float(np.linalg.norm(axis))
    if not np.isfinite(length) or length < 0.05:
        return out
    out[_TORSO] = out[_HEAD] + axis * (distance / length)
    return out


def _feet_along(points: NDArray[np.float64], side: NDArray[np.float64], max_angle: float) -> bool:
    """Whether the feet's horizontal right-to-left vector is within ``max_angle`` degrees
    of ``side``'s (feet side by side, as the body faces)."""
    if max_angle >= 180.0:
        return True
    feet = points[_LEFT_FOOT, :2] - points[_RIGHT_FOOT, :2]
    s = np.asarray(side, dtype=np.float64)[:2]
    norm = float(np.linalg.norm(feet) * np.linalg.norm(s))
    if not np.isfinite(norm) or norm < 1e-9:
        return False
    return float(feet @ s) / norm >= np.cos(np.radians(max_angle))


def _on_midline(
    torso: NDArray[np.float64], head: NDArray[np.float64], feet: NDArray[np.float64],
    side: NDArray[np.float64], least: float,
) -> NDArray[np.float64]:
    """``torso`` with its offset from the head-feet line along ``side`` removed and moved
    back (forward = ``side`` x up) to at least ``least`` behind that line; both directions
    made perpendicular to the line; unchanged when the line or ``side`` is degenerate."""
    line = feet - head
    norm = float(np.linalg.norm(line))
    if not np.isfinite(norm) or norm < 0.5:
        return torso
    line = line / norm
    across = np.asarray(side, dtype=np.float64)
    across = across - (across @ line) * line
    width = float(np.linalg.norm(across))
    if not np.isfinite(width) or width < 1e-6:
        return torso
    across = across / width
    out = torso - ((torso - head) @ across) * across
    if least > 0:
        fwd = np.cross(across, line)  # side x down = -(side x up): flip to face forward
        fwd = -fwd / float(np.linalg.norm(fwd))
        ahead = float((out - head) @ fwd)
        if ahead > -least:
            out = out - (ahead + least) * fwd
    return out


def limit_drift(
    predicted: NDArray[np.float64],
    anchor: NDArray[np.float64],
    max_drift: float,
    floor: float = 0.0,
) -> NDArray[np.float64]:
    """Clamp predictions to ``max_drift`` metres from ``anchor`` and to ``z >= floor``.

    Args:
        predicted: ``(P, 3)`` the filter's prediction.
        anchor: ``(P, 3)`` each point's last measured position; NaN rows are not clamped
            to it (never measured).
        max_drift: radius in metres.
        floor: lowest allowed height (metres).

    Returns:
        The clamped copy (NaN rows stay NaN).
    """
    out = np.array(predicted, dtype=np.float64, copy=True)
    step = out - anchor
    dist = np.linalg.norm(step, axis=1)
    far = np.isfinite(dist) & (dist > max_drift)
    out[far] = anchor[far] + step[far] * (max_drift / dist[far])[:, None]
    z = out[:, 2]
    out[:, 2] = np.where(np.isfinite(z), np.maximum(z, floor), z)
    return out
