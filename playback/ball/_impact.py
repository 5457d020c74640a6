"""Compiled (numba, ``cache=True``) impulsive ball contact: :func:`playback.ball.impact` row by row
(:func:`impact_rows`), its arithmetic in its operation order (float64, no fast-math), so the same
numbers (``tests/playback/test_crossings.py``). Table frame; m, m/s, rad/s.
"""
from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def impact_row(v, w, n, u, e, mu, m, r, kappa, v_out, w_out):
    """One ball's contact with a plane of unit normal ``n (3,)`` moving at ``u (3,)`` (see
    :func:`playback.ball.impact`): ``v, w (3,)`` → ``v_out, w_out (3,)``."""
    r0, r1, r2 = v[0] - u[0], v[1] - u[1], v[2] - u[2]
    vn = r0 * n[0] + r1 * n[1] + r2 * n[2]
    jn = -(1 + e) * m * vn if vn < 0 else 0.0
    s0 = r0 - r * (w[1] * n[2] - w[2] * n[1])
    s1 = r1 - r * (w[2] * n[0] - w[0] * n[2])
    s2 = r2 - r * (w[0] * n[1] - w[1] * n[0])
    sn = s0 * n[0] + s1 * n[1] + s2 * n[2]
    t0, t1, t2 = s0 - sn * n[0], s1 - sn * n[1], s2 - sn * n[2]
    speed = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
    j_roll = m * speed / (1 + 1 / kappa)
    a = mu * jn
    jt = a if a < j_roll or math.isnan(a) else j_roll          # numpy.minimum (NaN propagates)
    if math.isnan(j_roll):
        jt = j_roll
    if speed > 1e-12:
        j0, j1, j2 = (-jt) * (t0 / speed), (-jt) * (t1 / speed), (-jt) * (t2 / speed)
    else:
        j0, j1, j2 = (-jt) * 0.0, (-jt) * 0.0, (-jt) * 0.0
    v_out[0] = v[0] + (jn * n[0] + j0) / m
    v_out[1] = v[1] + (jn * n[1] + j1) / m
    v_out[2] = v[2] + (jn * n[2] + j2) / m
    k = kappa * m * r
    w_out[0] = w[0] - (n[1] * j2 - n[2] * j1) / k
    w_out[1] = w[1] - (n[2] * j0 - n[0] * j2) / k
    w_out[2] = w[2] - (n[0] * j1 - n[1] * j0) / k


@njit(cache=True)
def impact_rows(v, w, n, u, e, mu, m, r, kappa, v_out, w_out):
    """:func:`impact_row` of N balls: ``v, w, n, u`` (N, 3), ``e, mu`` (N,) → ``v_out, w_out`` (N, 3)."""
    for i in range(v.shape[0]):
        impact_row(v[i], w[i], n[i], u[i], e[i], mu[i], m, r, kappa, v_out[i], w_out[i])
