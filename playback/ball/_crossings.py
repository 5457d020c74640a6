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

from ._kernels import crossing_fraction1


@njit(cache=True)
def crossing_fractions(f0, df0, f1, df1, h, out):
    """Fraction s in [0, 1] where the cubic Hermite of each step crosses zero, into ``out`` (N,).

    ``f0, df0, f1, df1, h`` (N,): the function and its time derivative at both ends of each step
    and the step length (s). The Newton iteration of :func:`playback.ball.crossing_fraction` per
    element (:func:`playback.ball._kernels.crossing_fraction1`: its early end at a common fixed
    point gives each element's own fixed point; NaN stays NaN).
    """
    for i in range(out.shape[0]):
        out[i] = crossing_fraction1(f0[i], df0[i], f1[i], df1[i], h[i])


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
                    s = crossing_fraction1(fa, direction * V[b, k, axis], fb, direction * V[b, k + 1, axis], h)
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
