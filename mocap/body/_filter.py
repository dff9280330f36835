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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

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

    ``frame_rate`` in Hz (the capture rate; the filter assumes one update per frame).
    ``accel_std`` (m/s^2): how hard the points may accelerate; larger = less lag, less
    smoothing. ``meas_std`` (m): triangulation noise. ``gate``: reject a measurement whose
    innovation exceeds this many standard deviations (None = never). Not thread-safe; one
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
        n_points: int = 6,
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
        self.rejected = 0  # outliers rejected by the gate, over the filter's life
        self.reset()

    def reset(self) -> None:
        """Forget every track."""
        p = self.n_points
        self._pos = np.full((p, 3), np.nan)
        self._vel = np.zeros((p, 3))
        self._cov = np.zeros((p, 2, 2))
        self._missing = np.zeros(p, dtype=np.int64)

    def statistics(self) -> dict[str, object]:
        """Tracked points, frames since each was last seen, and outliers rejected."""
        return {
            "tracked": int(np.isfinite(self._pos[:, 0]).sum()),
            "missing_frames": self._missing.tolist(),
            "rejected": self.rejected,
        }

    def predict(self) -> Array:
        """Positions (P, 3) expected at the next frame (NaN: no track). Pure: no state change."""
        return self._pos + self.dt * self._vel

    def update(self, points: Array) -> FilterOutput:
        """Advance one frame with ``points`` (P, 3) metres, NaN rows = not observed."""
        z = np.asarray(points, dtype=np.float64)
        if z.shape != (self.n_points, 3):
            raise ValueError(f"points: expected shape ({self.n_points}, 3), got {z.shape}")
        dt = self.dt
        # Predict every existing track one frame ahead.
        self._pos = self._pos + dt * self._vel
        f = np.array([[1.0, dt], [0.0, 1.0]])
        self._cov = f @ self._cov @ f.T + self._q
        observed = np.asarray(np.isfinite(z).all(axis=1), dtype=bool)
        for i in range(self.n_points):
            if not observed[i]:
                self._missing[i] += 1
                if self._missing[i] > self.max_missing:
                    self._pos[i] = np.nan
                    self._vel[i] = 0.0
                continue
            if math.isnan(self._pos[i, 0]):
                # New track: start at the measurement, at rest, velocity uncertain (1 m/s).
                self._pos[i] = z[i]
                self._vel[i] = 0.0
                self._cov[i] = np.diag([self._r, 1.0])
                self._missing[i] = 0
                continue
            cov = self._cov[i]
            s = cov[0, 0] + self._r
            innovation = z[i] - self._pos[i]
            if self.gate is not None and float(innovation @ innovation) > self.gate**2 * 3 * s:
                self.rejected += 1
                self._missing[i] += 1
                continue
            k0, k1 = cov[0, 0] / s, cov[1, 0] / s
            self._pos[i] += k0 * innovation
            self._vel[i] += k1 * innovation
            # Joseph-free form is fine here: the 2x2 update stays symmetric to rounding.
            self._cov[i] = np.array(
                [[(1 - k0) * cov[0, 0], (1 - k0) * cov[0, 1]],
                 [cov[1, 0] - k1 * cov[0, 0], cov[1, 1] - k1 * cov[0, 1]]]
            )
            self._missing[i] = 0
        velocity = np.where(np.isfinite(self._pos), self._vel, np.nan)
        return FilterOutput(self._pos.copy(), self.predict(), velocity)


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
