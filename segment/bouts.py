"""Whole-bout features and the stroke / non-stroke decision (issue 20).

A *bout* is one run the stopping detector calls dynamic (a row of segments.csv before any
decision). Real play is full of bouts that are no stroke: the player walks, waits, picks up a ball,
shakes the arm. The two-class detector cannot tell them apart (it sees motion, not strokes), so a
second, learned decision looks at each bout as a whole.

Signals
-------
:class:`BoutSignals` holds what the features are computed from, for either kind of recording:

- ``kind="imu"`` (IMU only, e.g. a wrist-worn watch): activity = gyro norm ``|ω|`` (rad/s),
  second = specific-force excess ``|f| - |g|`` (m/s²), vectors = gyro and specific force
  (rad/s, m/s², sensor frame);
- ``kind="pose"`` (a paddle trajectory from poses or fusion): activity = paddle speed ``|v|`` (m/s),
  second = angular speed ``|ω|`` (rad/s), vectors = velocity and angular velocity (m/s, rad/s,
  world frame).

Features (:data:`SHAPE_FEATURES`, :data:`VECTOR_FEATURES`, :data:`WINDOW_FEATURES`)
--------------------------------------------------------------------------------------
Per bout ``[t_start, t_end]`` with its peak at ``hit_time``: duration, log peak and log integral
of both norms (the integral ``∫ s dt`` over the bout: rad for the gyro), mean/peak ratio,
where the peak falls (fraction of the duration), the number of separate peaks above half the
maximum, the peak-to-peak gap; the mean and the at-peak value of both 3-vectors; and a window of
``±WINDOW_S`` around the peak resampled to :data:`WINDOW_POINTS` points per vector component
(the movement's shape, whatever the bout's boundaries). A model records the names of the columns
it was trained on, so a model never reads a different feature set.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from mocap.base import InputError

from .features import finite_columns
from .segmentation import concatenated_ranges

WINDOW_S = 0.5
"""Half-width (s) of the window around each bout's peak that is resampled for the shape."""
WINDOW_POINTS = 11
"""Points of the resampled window (per vector component)."""
SHAPE_FEATURES = ["duration", "log_peak", "log_integral", "fill", "peak_at", "n_peaks", "peak_gap",
                  "log_peak2", "log_integral2", "peak2_offset"]
"""Scalar shape features of a bout (s, log rad/s or m/s, log rad or m, ratios, count, s, …, s)."""
VECTOR_FEATURES = [f"{what}_{name}{axis}" for what in ("mean", "atpeak") for name in ("a", "b")
                   for axis in "xyz"]
"""Mean and at-peak value of the two 3-vectors (``a``: gyro or velocity, ``b``: force or ω)."""
WINDOW_FEATURES = [f"w{name}{axis}_{k}" for name in ("a", "b") for axis in "xyz" for k in range(WINDOW_POINTS)]
"""The two 3-vectors over ``±WINDOW_S`` around the peak, resampled (column-major by component)."""
STAT_FEATURES = [f"{stat}_{name}{axis}" for stat in ("min", "max", "std", "sum") for name in ("a", "b")
                 for axis in "xyz"]
"""Per component of the two 3-vectors over the ``±WINDOW_S`` window: minimum, maximum, standard
deviation, and the integral over the bout (``sum_a``: the gyro's integral, rad, a rotation-vector
estimate of the swing)."""
CONTEXT_S = 0.8
"""Half-width (s) of the wider window of :data:`CONTEXT_FEATURES` (backswing and follow-through)."""
CONTEXT_FEATURES = ([f"ctx_{stat}_{name}{axis}" for stat in ("mean", "std", "min", "max") for name in ("a", "b")
                     for axis in "xyz"] + [f"dir_b{axis}" for axis in "xyz"])
"""Per component of the two 3-vectors over ``±CONTEXT_S`` around the peak: mean, standard deviation,
minimum, maximum; and the direction (unit vector) of the mean of ``b`` there — for a wrist IMU the
mean specific force is about gravity, so this is the wrist's attitude during the stroke."""
GAIT_S, GAIT_LAGS_S = 1.5, (0.3, 0.8)
"""Half-width (s) of the window of :data:`GAIT_FEATURES`, and the lags (s) searched there."""
GAIT_FEATURES = ["gait_second", "gait_activity", "gait_excess"]
"""Periodicity of the second norm around the peak (for a wrist IMU, ``|f| - |g|``: the body's bounce
at every step of walking or jogging, 0.3–0.8 s apart, while the arm swings once per stride):
the highest normalised autocorrelation of ``second`` over ±``GAIT_S`` at a lag in ``GAIT_LAGS_S``,
that of ``activity`` at the same lag, and the first minus the positive part of the second (high
for gait, where the bounce repeats at a lag the arm's rotation does not)."""
ALL_FEATURES = SHAPE_FEATURES + VECTOR_FEATURES + WINDOW_FEATURES + STAT_FEATURES + CONTEXT_FEATURES + GAIT_FEATURES
"""Every column :func:`bout_features` returns, in order."""


@dataclass
class BoutSignals:
    """The per-sample signals bout features are computed from.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Sample times (s), increasing.
    activity : ndarray, shape (N,)
        The activity signal the segmentation used (gyro norm rad/s or speed m/s).
    second : ndarray, shape (N,)
        The second norm (specific-force excess m/s², or angular speed rad/s).
    vectors : ndarray, shape (N, 6)
        ``[a_xyz, b_xyz]``: gyro (rad/s) and specific force (m/s²) in the sensor frame, or velocity
        (m/s) and angular velocity (rad/s) in the world frame.
    kind : str
        ``"imu"`` or ``"pose"``.
    """

    t: np.ndarray
    activity: np.ndarray
    second: np.ndarray
    vectors: np.ndarray
    kind: str

    @classmethod
    def from_imu(cls, imu_frame: pd.DataFrame, gravity) -> "BoutSignals":
        """Signals of a v1 imu stream (``t`` s, gyro rad/s, specific force m/s², sensor frame)."""
        values = finite_columns(imu_frame, ["t", "gx", "gy", "gz", "ax", "ay", "az"])
        g = float(np.linalg.norm(np.atleast_1d(np.asarray(gravity, dtype=float))))
        vec = values[:, 1:7]
        return cls(values[:, 0], np.linalg.norm(vec[:, :3], axis=1), np.linalg.norm(vec[:, 3:], axis=1) - g,
                   vec, "imu")

    @classmethod
    def from_trajectory(cls, traj) -> "BoutSignals":
        """Signals of a paddle trajectory (``v`` m/s and ``w`` rad/s, world frame)."""
        vec = np.column_stack([traj.v, traj.w])
        return cls(np.asarray(traj.t, dtype=float), np.linalg.norm(traj.v, axis=1), np.linalg.norm(traj.w, axis=1),
                   vec, "pose")


def _bout_index(t: np.ndarray, segments: pd.DataFrame):
    """Sample ranges ``[a_j, b_j)`` and peak samples of the bouts in ``segments`` (t_start, t_end, hit_time)."""
    for col in ("t_start", "t_end", "hit_time"):
        if col not in segments.columns:
            raise InputError("missing column", field=col)
    a = np.searchsorted(t, segments["t_start"].to_numpy(dtype=float), side="left")
    b = np.searchsorted(t, segments["t_end"].to_numpy(dtype=float), side="right")
    b = np.maximum(b, a + 1)
    return a, np.minimum(b, len(t)), np.minimum(np.searchsorted(t, segments["hit_time"].to_numpy(float)), len(t) - 1)


def _reduce(values: np.ndarray, a: np.ndarray, b: np.ndarray, ufunc) -> np.ndarray:
    """``ufunc.reduceat`` of ``values`` (N, ...) over the ranges ``[a_j, b_j)`` (non-empty, may overlap)."""
    out = np.empty((len(a),) + values.shape[1:])
    if not len(a):
        return out
    padded = np.concatenate([values, values[-1:]])
    order = np.argsort(a, kind="stable")
    # reduceat needs increasing pairs; bouts from one segmentation never overlap, so sorting suffices
    bounds = np.column_stack([a[order], b[order]]).reshape(-1)
    if np.any(np.diff(bounds) < 0):
        raise ValueError("overlapping bouts")
    out[order] = ufunc.reduceat(padded, bounds, axis=0)[::2]
    return out


def _first_argmax(s: np.ndarray, a: np.ndarray, b: np.ndarray, peak: np.ndarray) -> np.ndarray:
    """Sample index (k,) of the first maximum ``peak[j]`` of ``s`` (N,) in each range ``[a_j, b_j)``."""
    idx = concatenated_ranges(a, b)
    seg = np.repeat(np.arange(len(a)), b - a)
    at = np.flatnonzero(s[idx] == peak[seg])
    _, first = np.unique(seg[at], return_index=True)
    return idx[at[first]]


def _peaks_features(s: np.ndarray, t: np.ndarray, a: np.ndarray, b: np.ndarray, peak: np.ndarray):
    """Number of separate peaks above half the bout's maximum, and the time (s) from first to last."""
    n = len(s)
    local = np.zeros(n, dtype=bool)
    local[1:-1] = (s[1:-1] >= s[:-2]) & (s[1:-1] > s[2:])
    seg = np.full(n, -1)
    seg[concatenated_ranges(a, b)] = np.repeat(np.arange(len(a)), b - a)
    # above half peak, counted as separate when a dip below half separates them
    half = np.zeros(n)
    half[seg >= 0] = 0.5 * peak[seg[seg >= 0]]
    high = (s >= half) & (seg >= 0)
    starts = high & ~np.concatenate([[False], high[:-1]])
    count = np.bincount(seg[starts], minlength=len(a)).astype(float) if len(a) else np.zeros(0)
    top = local & high
    first = np.full(len(a), np.nan)
    last = np.full(len(a), np.nan)
    ti = np.flatnonzero(top)
    if len(ti):
        sj = seg[ti]
        np.fmin.at(first, sj, t[ti])
        np.fmax.at(last, sj, t[ti])
    return count, np.nan_to_num(last - first)


def _windowed_autocorrelation(x: np.ndarray, centres: np.ndarray, half: int, lags: np.ndarray) -> np.ndarray:
    """Normalised correlation (k, L) of ``x`` (N,) over ``[c - half, c + half]`` with itself ``lag`` samples on."""
    k = np.arange(-half, half + 1)
    a = x[np.clip(centres[:, None] + k[None, :], 0, len(x) - 1)]                               # (k, W)
    b = x[np.clip(centres[:, None, None] + k[None, None, :] + lags[None, :, None], 0, len(x) - 1)]  # (k, L, W)
    a = a - a.mean(axis=1, keepdims=True)
    b = b - b.mean(axis=2, keepdims=True)
    num = np.einsum("kw,klw->kl", a, b)
    return num / np.sqrt((a * a).sum(axis=1)[:, None] * (b * b).sum(axis=2) + 1e-12)


def gait_features(signals: BoutSignals, hit: np.ndarray) -> np.ndarray:
    """:data:`GAIT_FEATURES` (k, 3) of the bouts peaking at samples ``hit`` (k,)."""
    t = signals.t
    step = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    lags = np.arange(max(1, round(GAIT_LAGS_S[0] / step)), max(2, round(GAIT_LAGS_S[1] / step)) + 1)
    half = max(2, round(GAIT_S / step))
    second = _windowed_autocorrelation(np.asarray(signals.second, float), hit, half, lags)
    activity = _windowed_autocorrelation(np.asarray(signals.activity, float), hit, half, lags)
    best = np.argmax(second, axis=1)
    rows = np.arange(len(hit))
    s2, s1 = second[rows, best], activity[rows, best]
    return np.column_stack([s2, s1, s2 - np.maximum(s1, 0.0)])


def bout_features(signals: BoutSignals, segments: pd.DataFrame) -> pd.DataFrame:
    """Features of every bout, one row per row of ``segments``.

    Parameters
    ----------
    signals : BoutSignals
        The recording's signals (:meth:`BoutSignals.from_imu` / :meth:`BoutSignals.from_trajectory`).
    segments : DataFrame
        Bouts: ``t_start``, ``t_end``, ``hit_time`` (s), sorted and non-overlapping.

    Returns
    -------
    DataFrame, shape (k, len(ALL_FEATURES))
        Columns :data:`ALL_FEATURES` (see the module docstring for units).
    """
    t, s, s2, vec = signals.t, signals.activity, signals.second, signals.vectors
    if len(segments) == 0:
        return pd.DataFrame(np.zeros((0, len(ALL_FEATURES))), columns=ALL_FEATURES)
    a, b, hit = _bout_index(t, segments)
    step = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    dt = np.gradient(t) if len(t) > 1 else np.ones(1)
    duration = np.maximum(t[b - 1] - t[a], step)
    peak = _reduce(s, a, b, np.maximum)
    integral = _reduce(s * dt, a, b, np.add)
    peak2 = _reduce(s2, a, b, np.maximum)
    integral2 = _reduce(np.maximum(s2, 0.0) * dt, a, b, np.add)
    lengths = (b - a).astype(float)
    mean_vec = _reduce(vec, a, b, np.add) / lengths[:, None]
    n_peaks, gap = _peaks_features(s, t, a, b, peak)
    i2 = _first_argmax(s2, a, b, peak2)
    tiny = 1e-6
    shape = np.column_stack([
        duration, np.log(peak + tiny), np.log(integral + tiny), integral / (duration * peak + tiny),
        (t[hit] - t[a]) / duration, n_peaks, gap, np.log(np.maximum(peak2, 0.0) + tiny),
        np.log(integral2 + tiny), t[i2] - t[hit]])
    grid = t[hit][:, None] + np.linspace(-WINDOW_S, WINDOW_S, WINDOW_POINTS)[None, :]   # (k, P)
    window = np.stack([np.interp(grid, t, vec[:, c]) for c in range(6)], axis=1)        # (k, 6, P)
    fine = t[hit][:, None] + np.linspace(-WINDOW_S, WINDOW_S, 4 * WINDOW_POINTS)[None, :]
    dense = np.stack([np.interp(fine, t, vec[:, c]) for c in range(6)], axis=1)          # (k, 6, 4P)
    stats = np.column_stack([dense.min(axis=2), dense.max(axis=2), dense.std(axis=2),
                             _reduce(vec * dt[:, None], a, b, np.add)])
    wide = t[hit][:, None] + np.linspace(-CONTEXT_S, CONTEXT_S, 41)[None, :]
    ctx = np.stack([np.interp(wide, t, vec[:, c]) for c in range(6)], axis=1)                # (k, 6, 41)
    mean_b = ctx[:, 3:].mean(axis=2)
    direction = mean_b / np.maximum(np.linalg.norm(mean_b, axis=1, keepdims=True), tiny)
    context = np.column_stack([ctx.mean(axis=2), ctx.std(axis=2), ctx.min(axis=2), ctx.max(axis=2), direction])
    out = np.column_stack([shape, mean_vec, vec[hit], window.reshape(len(a), -1), stats, context,
                           gait_features(signals, hit)])
    return pd.DataFrame(out, columns=ALL_FEATURES)
