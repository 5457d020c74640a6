"""Baseline static/dynamic detectors, to measure the stopping detector against.

- :class:`ThresholdDetector`: a fixed speed threshold with hysteresis (dynamic once the speed
  exceeds ``on``, static again once it falls below ``off``). No adaptation: the thresholds are
  physical constants chosen once.
- :func:`shoe_statistic` / :class:`ShoeDetector`: the SHOE zero-velocity detector (stance
  hypothesis optimal estimation; Skog, Händel, Nilsson, Rantakokko, "Zero-velocity detection — an
  algorithm evaluation", IEEE Trans. Biomed. Eng. 57(11), 2010), the GLRT for "the IMU is at
  rest" from a window of raw IMU samples::

      T_n = 1/W Σ_{k ∈ Ω_n} [ |f_k - g · f̄_n / |f̄_n||² / σ_a² + |ω_k|² / σ_ω² ]

  (``f`` specific force, ``ω`` angular rate, ``f̄_n`` the window mean, ``g = |gravity|``); the
  sample is static when ``T_n < γ``.

Both return per-sample labels (0 static, 1 dynamic) that go through the same hysteresis as the
stopping detector (:func:`segment.segmentation.apply_hysteresis`), so the comparison is fair.
"""
from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.ndimage import uniform_filter1d

from mocap.base import InputError


def hysteresis_threshold(signal: np.ndarray, on: float, off: float) -> np.ndarray:
    """Two-threshold classification of a signal, vectorised.

    Parameters
    ----------
    signal : ndarray, shape (N,)
    on, off : float
        ``signal > on`` switches to 1, ``signal < off`` back to 0 (``off <= on``); in between
        the previous state holds (0 at the start).

    Returns
    -------
    ndarray of int, shape (N,)
    """
    if off > on:
        raise ValueError(f"off ({off}) must not exceed on ({on})")
    s = np.asarray(signal, dtype=float)
    if np.isnan(s).any():
        raise InputError("signal contains NaN", row=int(np.argmax(np.isnan(s))) + 1)
    decided = (s > on) | (s < off)
    idx = np.where(decided, np.arange(len(s)), -1)
    last = np.maximum.accumulate(idx) if len(s) else idx
    state = np.where(last >= 0, s[np.maximum(last, 0)] > on, False)
    return state.astype(int)


class ThresholdDetector:
    """Fixed speed threshold with hysteresis (baseline).

    Parameters
    ----------
    on, off : float
        Speed thresholds (m/s) on column 0 of the features (the speed).
    """

    def __init__(self, on: float = 0.15, off: float = 0.08):
        self.on = on
        self.off = off

    def fit(self, X=None, y=None):
        """Nothing to learn (kept for a uniform interface)."""
        return self

    def predict(self, X) -> np.ndarray:
        """Labels (N,) from column 0 of ``X`` (N, d) or a 1-D speed (N,)."""
        X = np.asarray(X, dtype=float)
        return hysteresis_threshold(X[:, 0] if X.ndim == 2 else X, self.on, self.off)


def shoe_statistic(imu_frame: pd.DataFrame, gravity, window_s: float = 0.05,
                   sigma_a: float = 0.3, sigma_w: float = 0.15) -> np.ndarray:
    """SHOE test statistic per IMU sample (dimensionless).

    Parameters
    ----------
    imu_frame : DataFrame
        v1 imu stream (``t`` s; ``gx, gy, gz`` rad/s; ``ax, ay, az`` m/s²; sensor frame).
    gravity : array_like (3,) or float
        Gravity (m/s²) or its magnitude.
    window_s : float
        Window length (s), centred on each sample.
    sigma_a, sigma_w : float
        Standard deviations (m/s², rad/s) lumping sensor noise and the motion still called rest.

    Returns
    -------
    ndarray, shape (N,)
    """
    cols = ["t", "gx", "gy", "gz", "ax", "ay", "az"]
    for c in cols:
        if c not in imu_frame.columns:
            raise InputError("missing column", field=c)
    v = imu_frame[cols].to_numpy(dtype=float)
    if not np.isfinite(v).all():
        raise InputError("IMU stream contains NaN", row=int(np.argmax(~np.isfinite(v).all(axis=1))) + 1)
    t, w, f = v[:, 0], v[:, 1:4], v[:, 4:7]
    g = float(np.linalg.norm(np.atleast_1d(np.asarray(gravity, dtype=float))))
    size = max(1, int(round(window_s / float(np.median(np.diff(t)))))) if len(t) > 1 else 1
    fbar = uniform_filter1d(f, size=size, axis=0, mode="nearest")
    # Σ_k |f_k - g u|² = Σ|f_k|² - 2 g u·Σf_k + W g², u = f̄/|f̄|, evaluated with window means
    f2 = uniform_filter1d(np.einsum("ij,ij->i", f, f), size=size, mode="nearest")
    nbar = np.linalg.norm(fbar, axis=1)
    acc_term = f2 - 2.0 * g * nbar + g * g
    w2 = uniform_filter1d(np.einsum("ij,ij->i", w, w), size=size, mode="nearest")
    return np.maximum(acc_term, 0.0) / sigma_a**2 + w2 / sigma_w**2


class ShoeDetector:
    """SHOE zero-velocity detector (baseline): static where the statistic is below ``gamma``.

    Parameters
    ----------
    gamma : float
        Threshold of :func:`shoe_statistic`.
    window_s, sigma_a, sigma_w : float
        See :func:`shoe_statistic`.
    """

    def __init__(self, gamma: float = 10.0, window_s: float = 0.05, sigma_a: float = 0.3, sigma_w: float = 0.15):
        self.gamma = gamma
        self.window_s = window_s
        self.sigma_a = sigma_a
        self.sigma_w = sigma_w

    def predict(self, imu_frame: pd.DataFrame, gravity) -> np.ndarray:
        """Labels (N,) per IMU sample: 0 static (zero velocity), 1 dynamic."""
        T = shoe_statistic(imu_frame, gravity, self.window_s, self.sigma_a, self.sigma_w)
        return (T >= self.gamma).astype(int)


class PeakWindowDetector:
    """Peak threshold with fixed windows (baseline for real play, as the Apple Watch dataset's authors cut it).

    Every peak of the activity signal above ``height`` (at least ``distance`` s after the previous
    one) is a stroke spanning ``±half_window`` s around it.

    Parameters
    ----------
    height : float
        Minimum peak (rad/s for the gyro norm).
    distance : float
        Minimum time between peaks (s).
    half_window : float
        Half the fixed window (s).
    """

    def __init__(self, height: float = 5.0, distance: float = 0.5, half_window: float = 0.4):
        self.height = height
        self.distance = distance
        self.half_window = half_window

    def segments(self, t: np.ndarray, signal: np.ndarray) -> pd.DataFrame:
        """Segments (``stroke, t_start, t_end, duration, peak_speed, hit_time``) of a signal (N,) at times t (N,) s."""
        from scipy.signal import find_peaks

        t = np.asarray(t, dtype=float)
        s = np.asarray(signal, dtype=float)
        step = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
        idx, _ = find_peaks(s, height=self.height, distance=max(1, int(round(self.distance / step))))
        t0 = np.maximum(t[idx] - self.half_window, t[0]) if len(t) else t[idx]
        t1 = np.minimum(t[idx] + self.half_window, t[-1]) if len(t) else t[idx]
        return pd.DataFrame({"stroke": np.arange(len(idx)), "t_start": t0, "t_end": t1, "duration": t1 - t0,
                             "peak_speed": s[idx], "hit_time": t[idx]})
