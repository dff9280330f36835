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
- :func:`limit_drift` -- a point that is not measured is predicted by the filter's constant
  velocity, which runs away over a long gap (a lifted foot lost for 15 frames ended 0.7 m
  off and then misled the trackers' labelling and occlusion test). The prediction is kept
  within ``max_drift`` of the last measured position and above the floor.

Conventions: world metres, Z up, points in ``mocap.body.POINT_NAMES`` order, NaN = unknown.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["head_to_torso", "limit_drift", "rigid_torso"]

_TORSO, _HEAD = 0, 1


def head_to_torso(model: object) -> float:
    """The model's rigid head-centre to torso-centroid distance in metres."""
    return float(model.torso_upper + 0.5 * model.head_length)  # type: ignore[attr-defined]


def rigid_torso(
    points: NDArray[np.float64], measured: NDArray[np.bool_], distance: float
) -> NDArray[np.float64]:
    """Put the torso at ``distance`` from the head along the measured head-to-torso axis.

    Args:
        points: ``(P >= 2, 3)`` fused points (torso row 0, head row 1), metres.
        measured: ``(P,)`` which rows were triangulated this frame; the torso is moved only
            when both torso and head were.
        distance: head centre to torso centroid (metres, :func:`head_to_torso`).

    Returns:
        A copy of ``points`` (unchanged when the rule does not apply, or when the measured
        axis is degenerate, under 5 cm long).
    """
    out = np.array(points, dtype=np.float64, copy=True)
    if not (measured[_TORSO] and measured[_HEAD]) or distance <= 0:
        return out
    axis = out[_TORSO] - out[_HEAD]
    length = float(np.linalg.norm(axis))
    if not np.isfinite(length) or length < 0.05:
        return out
    out[_TORSO] = out[_HEAD] + axis * (distance / length)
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
