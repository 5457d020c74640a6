"""Compiled (numba, ``cache=True``) plane crossings inside integration steps: the cubic-Hermite
zero of :func:`playback.ball.crossing_fraction` element by element (:func:`crossing_fractions`)
and the first crossings of bounce-free flights (:func:`free_crossings`, for the racket solve).

The arithmetic is that of the numpy functions in their operation order (float64, no fast-math),
so the numbers are the same (``tests/playback/test_crossings.py``); the numpy versions spent their
time in array-call overhead on a few rows. Table frame; m, m/s, s.
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def _clip01(x):
    """``numpy.clip(x, 0, 1)`` of a float (NaN stays NaN)."""
    if x < 0.0:
        return 0.0
    if x > 1.0:
        return 1.0
    return x


@njit(cache=True)
def _fraction(f0, df0, f1, df1, h, iterations):
    """The crossing fraction of one step (see :func:`crossing_fractions`)."""
    hv0, hv1 = h * df0, h * df1
    b = hv0
    c = 3.0 * (f1 - f0) - 2.0 * hv0 - hv1
    d = 2.0 * (f0 - f1) + hv0 + hv1
    b2, d3 = 2.0 * c, 3.0 * d
    tiny = 1e-12 * abs(h)
    s = _clip01(f0 / (f0 - f1 if f0 - f1 != 0 else 1.0))
    for _ in range(iterations):
        f = f0 + s * (b + s * (c + s * d))
        dfds = b + s * (b2 + s * d3)
        s_new = _clip01(s - f / (dfds if abs(dfds) > tiny else 1e-12))
        if s_new == s:                      # a fixed point (NaN never is: it stays NaN)
            break
        s = s_new
    return s


@njit(cache=True)
def crossing_fractions(f0, df0, f1, df1, h, iterations, out):
    """Fraction s in [0, 1] where the cubic Hermite of each step crosses zero, into ``out`` (N,).

    ``f0, df0, f1, df1, h`` (N,): the function and its time derivative at both ends of each step
    and the step length (s). The Newton iteration of :func:`playback.ball.crossing_fraction`, per
    element (its early end at a common fixed point gives each element's own fixed point).
    """
    for i in range(out.shape[0]):
        out[i] = _fraction(f0[i], df0[i], f1[i], df1[i], h[i], iterations)


@njit(cache=True)
def free_crossings(t, P, V, planes, out):
    """Position at the first crossing of each plane by each bounce-free flight, into ``out`` (M, N, 3).

    ``t`` (T,) sample times (s); ``P, V`` (N, T, 3) positions (m) and velocities (m/s);
    ``planes`` (M, 3) rows ``(value, direction, axis)``: the plane ``p[axis] = value`` crossed while
    ``direction * p[axis]`` increases. NaN where a flight does not cross. The arithmetic of
    :func:`playback.ball._racket._free_crossing` (a step with ``f < 0`` then ``f >= 0``, its
    crossing fraction, the cubic Hermite of the grid step holding the crossing time).
    """
    T = t.shape[0]
    for m in range(planes.shape[0]):
        value, direction, axis = planes[m, 0], planes[m, 1], int(planes[m, 2])
        for b in range(P.shape[0]):
            out[m, b, :] = np.nan
            fa = direction * (P[b, 0, axis] - value)
            for k in range(T - 1):
                fb = direction * (P[b, k + 1, axis] - value)
                if fa < 0 and fb >= 0:
                    h = t[k + 1] - t[k]
                    s = _fraction(fa, direction * V[b, k, axis], fb, direction * V[b, k + 1, axis], h, 6)
                    tq = t[k] + s * h
                    j = np.searchsorted(t, tq, side="right") - 1
                    j = min(max(j, 0), T - 2)
                    t0, t1 = t[j], t[j + 1]
                    hh = t1 - t0
                    u = (tq - t0) / hh
                    u2, u3 = u * u, u * u * u
                    h00, h10, h01, h11 = 2 * u3 - 3 * u2 + 1, u3 - 2 * u2 + u, -2 * u3 + 3 * u2, u3 - u2
                    for e in range(3):
                        out[m, b, e] = (h00 * P[b, j, e] + h10 * hh * V[b, j, e] + h01 * P[b, j + 1, e]
                                        + h11 * hh * V[b, j + 1, e])
                    break
                fa = fb
