"""Causal smoothing and next-frame prediction of the six tracked points.

A constant-velocity Kalman filter per point (the three axes share one covariance, as their
noise is alike): state = position and velocity, white-acceleration process noise. Each
frame it takes the triangulated points (NaN = not observed) and gives

- ``smoothed``: the filtered position at this frame (causal: uses this and past frames);
- ``predicted``: the position expected at the *next* frame, which the 2-D trackers use for
  their initial labelling and occlusion test (paper 3.3, "predicted 3-D positions flow
  back to the camera nodes").

A point unobserved for more than ``max_missing`` frames is dropped (NaN) until seen again;
a measurement further than ``gate`` standard deviations from the prediction is rejected as
an outlier (counted). :func:`measure_lag` measures the filter's delay on a known
trajectory; the figures are in docs/body-model.md.

Recovery from dropped frames (issue 15): ``update(points, steps=k)`` advances k frame times
at once (a frame the caller skipped, or one that never came: the prediction is by frame
number, not by "the last frame I processed"). The filter never jumps: the speed is capped
(``max_speed``); a coasting point's velocity decays and it stays within ``max_coast`` of
where it was last measured; and an innovation larger than ``max_innovation`` (plus what
``max_accel`` allows over the time since the last update) is not applied -- the
measurement is rejected, and only when ``reset_after`` such measurements in a row agree
with each other is the track reset cleanly at the latest one (position there, at rest,
the start-up covariance). Each is counted (``capped``, ``resets``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mocap.layout import N_POINTS

__all__ = ["FilterOutput", "LagReport", "PointFilter", "measure_lag"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class FilterOutput:
    """One frame of :meth:`PointFilter.update`: ``smoothed``, ``predicted`` (next frame) and
    ``velocity`` (m/s), each (P, 3) metres, NaN where the point has no track."""

    smoothed: Array
    predicted: Array
    velocity: Array


class PointFilter:
    """Constant-velocity Kalman filter for P points (P = 6 for the body).

    ``frame_rate`` in Hz (the capture rate; ``update(steps=k)`` advances k frames).
    ``accel_std`` (m/s^2): how hard the points may accelerate; larger = less lag, less
    smoothing. ``meas_std`` (m): triangulation noise. ``gate``: reject a measurement whose
    innovation exceeds this many standard deviations (None = never). ``max_speed`` (m/s):
    cap on each point's speed (a hand in the studio's fastest motion ~4 m/s).
    ``max_innovation`` (m, None = off), ``max_accel`` (m/s^2), ``reset_after``: the
    innovation cap and clean reset (module docstring); ``max_coast`` (m, None = off) and
    ``coast_decay`` (velocity factor per unobserved frame): coasting. Not thread-safe; one
    filter per subject.
    """

    def __init__(
        self,
        frame_rate: float = 30.0,
        *,
        accel_std: float = 8.0,
        meas_std: float = 0.01,
        max_missing: int = 15,
        gate: float | None = None,
        n_points: int = N_POINTS,
        max_speed: float = 6.0,
        max_innovation: float | None = 0.25,
        max_accel: float = 30.0,
        reset_after: int = 3,
        max_coast: float | None = 0.15,
        coast_decay: float = 0.8,
    ) -> None:
        if not frame_rate > 0:
            raise ValueError(f"frame_rate: expected a positive rate in Hz, got {frame_rate!r}")
        if not (accel_std > 0 and meas_std > 0):
            raise ValueError(f"accel_std, meas_std: expected positive values, got {accel_std!r}, {meas_std!r}")
        self.frame_rate = float(frame_rate)
        self.dt = 1.0 / self.frame_rate
        dt = self.dt
        q = accel_std**2
        # Discretised white-acceleration noise (the standard CV model).
        self._q = q * np.array([[dt**4 / 4, dt**3 / 2], [dt**3 / 2, dt**2]])
        self._r = meas_std**2
        self.max_missing = int(max_missing)
        self.gate = gate
        self.n_points = int(n_points)
        if not (max_speed > 0 and max_accel >= 0 and reset_after >= 1
                and 0.0 <= coast_decay <= 1.0):
            raise ValueError(
                f"max_speed > 0, max_accel >= 0, reset_after >= 1, 0 <= coast_decay <= 1: "
                f"got {max_speed!r}, {max_accel!r}, {reset_after!r}, {coast_decay!r}")
        if max_innovation is not None and not max_innovation > 0:
            raise ValueError(f"max_innovation: expected a positive distance in metres or "
                             f"None, got {max_innovation!r}")
        self.max_speed = float(max_speed)
        self.max_innovation = max_innovation
        self.max_accel = float(max_accel)
        self.reset_after = int(reset_after)
        self.max_coast = max_coast
        self.coast_decay = float(coast_decay)
        self.rejected = 0  # outliers rejected by the gate, over the filter's life
        self.capped = 0  # measurements rejected by the innovation cap
        self.resets = 0  # tracks reset at a measurement after reset_after capped ones
        self.reset()

    def reset(self) -> None:
        """Forget every track."""
        p = self.n_points
        self._pos = np.full((p, 3), np.nan)
        self._vel = np.zeros((p, 3))
        self._cov = np.zeros((p, 2, 2))
        self._missing = np.zeros(p, dtype=np.int64)
        self._last_seen = np.full((p, 3), np.nan)  # the last measurement applied
        self._far: list[list[np.ndarray]] = [[] for _ in range(p)]  # capped ones in a row

    def statistics(self) -> dict[str, object]:
        """Tracked points, frames since each was last seen, and outliers rejected."""
        return {
            "tracked": int(np.isfinite(self._pos[:, 0]).sum()),
            "missing_frames": self._missing.tolist(),
            "rejected": self.rejected,
            "capped": self.capped,
            "resets": self.resets,
        }

    def predict(self, steps: int = 1) -> Array:
        """Positions (P, 3) expected ``steps`` frames after the last update (NaN: no
        track), coasting as :meth:`update` would. Pure: no state change."""
        pos = self._pos.copy()
        vel = self._vel.copy()
        missing = self._missing.copy()
        for _ in range(max(1, int(steps))):
            pos, vel, missing = self._coast(pos, vel, missing)
        return pos

    def _coast(self, pos: Array, vel: Array, missing: NDArray[np.int64]
               ) -> tuple[Array, Array, NDArray[np.int64]]:
        """One frame ahead at constant velocity; a point unobserved for a frame or more
        (``missing``) slows down and stays within ``max_coast`` of where it was last seen."""
        pos = pos + self.dt * vel
        coasting = missing > 0
        if coasting.any():
            vel = np.where(coasting[:, None], vel * self.coast_decay, vel)
            if self.max_coast is not None:
                step = pos - self._last_seen
                dist = np.linalg.norm(step, axis=1)
                far = coasting & np.isfinite(dist) & (dist > self.max_coast)
                if far.any():
                    pos[far] = self._last_seen[far] + step[far] * (
                        self.max_coast / dist[far])[:, None]
                    vel[far] = 0.0
        return pos, vel, missing

    def innovation_cap(self, steps: int = 1) -> float:
        """The largest innovation (m) applied after ``steps`` frame times (inf: no cap):
        ``max_innovation`` plus how far ``max_accel`` can take a point off its constant
        velocity in that time."""
        if self.max_innovation is None:
            return math.inf
        t = max(1, int(steps)) * self.dt
        return float(self.max_innovation + 0.5 * self.max_accel * t * t)

    def update(self, points: Array, steps: int = 1) -> FilterOutput:
        """Advance ``steps`` frames (>= 1: the frame numbers since the last update) and
        apply ``points`` (P, 3) metres, NaN rows = not observed."""
        z = np.asarray(points, dtype=np.float64)
        if z.shape != (self.n_points, 3):
            raise ValueError(f"points: expected shape ({self.n_points}, 3), got {z.shape}")
        steps = int(steps)
        if steps < 1:
            raise ValueError(f"steps: expected >= 1 frames since the last update, got {steps}")
        dt = self.dt
        # Predict every existing track ``steps`` frames ahead. The frames between never came
        # (skipped, not lost): a point measured last time keeps its velocity through them,
        # a point already coasting goes on slowing down; they count towards max_missing.
        f = np.array([[1.0, dt], [0.0, 1.0]])
        for _ in range(steps):
            self._pos, self._vel, _ = self._coast(self._pos, self._vel, self._missing)
            self._cov = f @ self._cov @ f.T + self._q
        self._missing += steps - 1
        cap = self.innovation_cap(steps)
        observed = np.asarray(np.isfinite(z).all(axis=1), dtype=bool)
        for i in range(self.n_points):
            if not observed[i]:
                self._missing[i] += 1
                if self._missing[i] > self.max_missing:
                    self._drop(i)
                continue
            if self._missing[i] > self.max_missing:
                self._drop(i)  # lost in the frames skipped: start again here
            if math.isnan(self._pos[i, 0]):
                self._start(i, z[i])
                continue
            cov = self._cov[i]
            s = cov[0, 0] + self._r
            innovation = z[i] - self._pos[i]
            if self.gate is not None and float(innovation @ innovation) > self.gate**2 * 3 * s:
                self.rejected += 1
                self._missing[i] += 1
                continue
            if float(np.linalg.norm(innovation)) > cap:
                self._capped(i, z[i], cap)
                continue
            self._far[i].clear()
            k0, k1 = cov[0, 0] / s, cov[1, 0] / s
            self._pos[i] += k0 * innovation
            self._vel[i] += k1 * innovation
            # Joseph-free form is fine here: the 2x2 update stays symmetric to rounding.
            self._cov[i] = np.array(
                [[(1 - k0) * cov[0, 0], (1 - k0) * cov[0, 1]],
                 [cov[1, 0] - k1 * cov[0, 0], cov[1, 1] - k1 * cov[0, 1]]]
            )
            self._missing[i] = 0
            self._last_seen[i] = z[i]
            speed = float(np.linalg.norm(self._vel[i]))
            if speed > self.max_speed:
                self._vel[i] *= self.max_speed / speed
        velocity = np.where(np.isfinite(self._pos), self._vel, np.nan)
        return FilterOutput(self._pos.copy(), self.predict(), velocity)

    def _start(self, i: int, z: Array) -> None:
        """New track: at the measurement, at rest, velocity uncertain (1 m/s)."""
        self._pos[i] = z
        self._vel[i] = 0.0
        self._cov[i] = np.diag([self._r, 1.0])
        self._missing[i] = 0
        self._last_seen[i] = z
        self._far[i].clear()

    def _drop(self, i: int) -> None:
        self._pos[i] = np.nan
        self._vel[i] = 0.0
        self._far[i].clear()

    def _capped(self, i: int, z: Array, cap: float) -> None:
        """A measurement too far from the prediction: rejected (the point coasts), unless
        it is the ``reset_after``-th in a row agreeing with the one before -- then the track
        was wrong, and starts again at it."""
        self.capped += 1
        far = self._far[i]
        if far and float(np.linalg.norm(z - far[-1])) > cap:
            far.clear()  # the far measurements disagree among themselves: start counting
        far.append(z.copy())
        if len(far) >= self.reset_after:
            self.resets += 1
            self._start(i, z)
            return
        self._missing[i] += 1


@dataclass(frozen=True)
class LagReport:
    """Delay of a filter on a known trajectory, in frames (sub-frame resolution).

    ``smoothed_lag``: how far the smoothed output trails the truth. ``predicted_lag``: how
    far the next-frame prediction trails the truth at that next frame. ``rms_raw`` and
    ``rms_smoothed`` / ``rms_predicted`` (m): errors of the noisy input and the outputs.
    """

    frequency_hz: float
    smoothed_lag: float
    predicted_lag: float
    rms_raw: float
    rms_smoothed: float
    rms_predicted: float


def _best_shift(signal: Array, truth_at: object, t: Array) -> float:
    """The delay tau (s) minimising sum |signal(t) - truth(t - tau)|^2, by a coarse grid and a
    parabola through the three best grid points."""
    taus = np.linspace(-0.2, 0.5, 701)
    costs = np.array([float(np.sum((signal - truth_at(t - tau)) ** 2)) for tau in taus])  # type: ignore[operator]
    k = int(np.clip(np.argmin(costs), 1, len(taus) - 2))
    c0, c1, c2 = costs[k - 1], costs[k], costs[k + 1]
    denom = c0 - 2 * c1 + c2
    step = taus[1] - taus[0]
    return float(taus[k] + (0.5 * (c0 - c2) / denom * step if denom > 0 else 0.0))


def measure_lag(
    filt: PointFilter,
    *,
    frequency_hz: float = 1.0,
    amplitude_m: float = 0.3,
    seconds: float = 10.0,
    noise_m: float = 0.01,
    seed: int = 0,
) -> LagReport:
    """Feed ``filt`` a sinusoid of ``frequency_hz`` and ``amplitude_m`` (on every point and
    axis, plus Gaussian noise of ``noise_m``) for ``seconds`` and measure its delay in
    frames. The first second (the filter's start-up) is left out. Resets ``filt``."""
    filt.reset()
    rate = filt.frame_rate
    n = int(round(seconds * rate))
    t = np.arange(n) / rate
    phases = np.linspace(0.0, 2 * math.pi, filt.n_points * 3, endpoint=False).reshape(filt.n_points, 3)

    def truth_at(times: Array) -> Array:
        return amplitude_m * np.sin(2 * math.pi * frequency_hz * times[:, None, None] + phases)

    truth = truth_at(t)
    rng = np.random.default_rng(seed)
    raw = truth + rng.normal(0.0, noise_m, truth.shape)
    smoothed = np.empty_like(raw)
    predicted = np.empty_like(raw)
    for i in range(n):
        out = filt.update(raw[i])
        smoothed[i], predicted[i] = out.smoothed, out.predicted
    keep = slice(int(rate), n - 1)
    tk = t[keep]
    lag_s = _best_shift(smoothed[keep], truth_at, tk)
    # predicted[i] is the estimate for frame i + 1.
    lag_p = _best_shift(predicted[keep], truth_at, tk + 1.0 / rate)

    def rms(a: Array, b: Array) -> float:
        return float(np.sqrt(np.mean((a - b) ** 2)))

    nxt = slice(int(rate) + 1, n)
    return LagReport(
        frequency_hz=frequency_hz,
        smoothed_lag=lag_s * rate,
        predicted_lag=lag_p * rate,
        rms_raw=rms(raw[keep], truth[keep]),
        rms_smoothed=rms(smoothed[keep], truth[keep]),
        rms_predicted=rms(predicted[keep], truth[nxt]),
    )
