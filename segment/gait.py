"""Walking or jogging in a wrist IMU: the physics check that rejects gait bouts (issue 20).

A learned stroke / non-stroke decision cannot reject walking when no walking is in its training
set, and a walker's arm swing (once per stride, about 1 s) looks like a stroke rhythm. Gait has
a signature strokes lack: the body bounces at every *step* (a cadence of 1.4–2.4 steps/s), so the
specific force along gravity repeats at the step lag, while the arm's angular rate repeats only per
stride (two steps): the forward and the backward swing differ (in the walking rest session of
../shared/data/applewatch-sessions ``|ω|`` correlates −0.19 at the step lag; a perfectly symmetric
pendulum would repeat ``|ω|`` every step and defeat this check). For every bout:

1. the gravity direction in the sensor frame, from a complementary filter (:func:`gravity_up`:
   the gyro turns it, the specific force's direction pulls it back with time constant
   :data:`GAIT_TAU_S`). A moving mean of the force will not do: a swinging arm's centripetal
   force (3–4 g) biases it;
2. over ±:data:`GAIT_WINDOW_S` around the bout's peak: the highest normalised autocorrelation of
   the vertical specific force at a step lag (``r_v``), and that of the gyro norm ``|ω|`` at the
   same lag (``r_g``); the *gait score* is ``r_v - max(r_g, 0)``;
3. the median score of the bouts peaking within ±:data:`GAIT_CONTEXT_S` (gait is sustained: one
   stroke among steps, or a step-like stroke, does not make a walk).

A bout whose median score is above :data:`WALKING_SCORE` is rejected with the reason
``walking``. The constants were chosen *after* seeing ../shared/data/applewatch-sessions (one
walking rest session, fast_rest_2021-03-02_00_20_40: median score 0.69; the highest of the 1917
stroke bouts of the 26 stroke sessions: 0.44 after step 3), so the benchmark's phantom figure
with them is optimistic.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .bouts import _windowed_autocorrelation

GAIT_TAU_S = 2.0
"""Time constant (s) of the complementary filter's pull towards the specific force's direction."""
GAIT_WINDOW_S = 3.0
"""Half-width (s) of the window of the autocorrelations."""
CADENCE = (1.4, 2.4)
"""Step cadences searched (steps/s); the step lags are their inverses."""
GAIT_CONTEXT_S = 6.0
"""Half-width (s) of the neighbourhood whose median gait score a bout takes."""
WALKING_SCORE = 0.5
"""Bouts with a (neighbourhood median) gait score above it are walking."""


@njit(cache=True)
def _complementary(dt, gyro, unit, tau, up):  # pragma: no cover - compiled
    u = unit[0].copy()
    for k in range(len(dt)):
        w = gyro[k]
        # the world's up seen in the sensor frame turns by -ω × u
        c0 = w[1] * u[2] - w[2] * u[1]
        c1 = w[2] * u[0] - w[0] * u[2]
        c2 = w[0] * u[1] - w[1] * u[0]
        a = dt[k] / tau
        u0 = u[0] - c0 * dt[k] + a * (unit[k, 0] - u[0])
        u1 = u[1] - c1 * dt[k] + a * (unit[k, 1] - u[1])
        u2 = u[2] - c2 * dt[k] + a * (unit[k, 2] - u[2])
        n = np.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
        u[0], u[1], u[2] = u0 / n, u1 / n, u2 / n
        up[k] = u


def gravity_up(t: np.ndarray, gyro: np.ndarray, force: np.ndarray, tau: float = GAIT_TAU_S) -> np.ndarray:
    """Unit vector (N, 3, sensor frame) opposite to gravity, from a complementary filter.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Sample times (s).
    gyro : ndarray, shape (N, 3)
        Angular rate (rad/s, sensor frame).
    force : ndarray, shape (N, 3)
        Specific force (m/s², sensor frame); at rest it points up.
    tau : float
        Time constant (s) of the pull towards the force's direction.
    """
    force = np.asarray(force, dtype=float)
    unit = force / np.maximum(np.linalg.norm(force, axis=1, keepdims=True), 1e-9)
    start = unit[: min(len(unit), 50)].mean(axis=0)
    unit = np.ascontiguousarray(unit)
    if len(unit):
        unit[0] = start / max(np.linalg.norm(start), 1e-9)
    up = np.empty_like(unit)
    dt = np.ascontiguousarray(np.diff(np.asarray(t, dtype=float), prepend=t[0] if len(t) else 0.0))
    _complementary(dt, np.ascontiguousarray(gyro, dtype=float), unit, float(tau), up)
    return up


def gait_scores(t: np.ndarray, gyro: np.ndarray, force: np.ndarray, hits: np.ndarray) -> np.ndarray:
    """Gait score (k,) of the bouts peaking at times ``hits`` (s), before the neighbourhood median.

    ``r_v - max(r_g, 0)`` (see the module docstring); ``gyro`` rad/s and ``force`` m/s², (N, 3),
    sensor frame.
    """
    hits = np.asarray(hits, dtype=float)
    if len(hits) == 0 or len(t) < 2:
        return np.zeros(len(hits))
    step = float(np.median(np.diff(t)))
    vertical = np.einsum("ij,ij->i", np.asarray(force, float), gravity_up(t, gyro, force))
    lags = np.arange(max(1, round(1.0 / CADENCE[1] / step)), max(2, round(1.0 / CADENCE[0] / step)) + 1)
    half = max(2, round(GAIT_WINDOW_S / step))
    centres = np.minimum(np.searchsorted(t, hits), len(t) - 1)
    r_v = _windowed_autocorrelation(vertical, centres, half, lags)
    r_g = _windowed_autocorrelation(np.linalg.norm(np.asarray(gyro, float), axis=1), centres, half, lags)
    best = np.argmax(r_v, axis=1)
    rows = np.arange(len(hits))
    return r_v[rows, best] - np.maximum(r_g[rows, best], 0.0)


def walking(t: np.ndarray, gyro: np.ndarray, force: np.ndarray, hits: np.ndarray, context=None):
    """Which bouts are walking: mask (k,) and their neighbourhood median gait score (k,).

    ``context`` (m,), optional: peak times (s) of the other bouts of the recording whose scores
    join the neighbourhoods (default: the bouts ``hits`` alone).
    """
    hits = np.asarray(hits, dtype=float)
    extra = np.setdiff1d(np.asarray(context, dtype=float), hits) if context is not None else np.zeros(0)
    every = np.concatenate([hits, extra])
    score = gait_scores(t, gyro, force, every)
    if len(hits) == 0:
        return np.zeros(0, dtype=bool), np.zeros(0)
    order = np.argsort(every)
    h, s = every[order], score[order]
    lo = np.searchsorted(h, hits - GAIT_CONTEXT_S, side="left")
    hi = np.searchsorted(h, hits + GAIT_CONTEXT_S, side="right")
    med = np.array([np.median(s[a:b]) for a, b in zip(lo, hi)])   # one median per bout, not per sample
    return med > WALKING_SCORE, med
