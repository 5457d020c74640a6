"""Compiled (numba, ``cache=True``) flight of one ball with its table bounces, net and floor stops:
:func:`playback.ball.fly` for N = 1 in one call (:func:`fly_one`) instead of a Python loop of
numpy calls per RK4 step.

Every step, event test and split is :func:`~playback.ball.fly`'s, in its operation order (RK4 of
:func:`playback.ball._kernels.rk4_one`, the crossings of :func:`playback.ball._kernels.crossing_fraction1`, the table
impulse of :mod:`playback.ball._impact`), so the grid, the bounces and the stops
are the same numbers (``tests/playback/test_fly_one.py``). Table frame; m, m/s, rad/s, s.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._impact import impact_row
from ._kernels import crossing_fraction1, rk4_one


@njit(cache=True, inline="always")
def _hermite_p(p0, v0, p1, v1, h, s, out):
    """Position of :func:`playback.ball.hermite` at fraction ``s`` of a step into ``out (3,)``."""
    s2, s3 = s * s, s * s * s
    h00, h10, h01, h11 = 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2
    for j in range(3):
        out[j] = h00 * p0[j] + h10 * h * v0[j] + h01 * p1[j] + h11 * h * v1[j]


@njit(cache=True)
def _net_block(p0, v0, p1, v1, dt, r, net_x, net_top, half_span, pc):
    """Step fraction of the net-plane crossing of a step (:func:`playback.ball._fly.net_crossing`),
    the centre there in ``pc (3,)``; returns ``(s, blocked)``."""
    s = crossing_fraction1(p0[0] - net_x, v0[0], p1[0] - net_x, v1[0], dt)
    _hermite_p(p0, v0, p1, v1, dt, s, pc)
    return s, pc[2] < net_top + r and abs(pc[1]) < half_span and pc[2] > -r


@njit(cache=True, inline="always")
def _crosses(a, b, net_x):
    fa, fb = a - net_x, b - net_x
    return np.sign(fa) != np.sign(fb) and fa != 0


@njit(cache=True)
def fly_one(p0, v0, w0, kd, km, g, dt, t0, steps, table, net, stop_x, until_bounce, r, m, kappa, e, mu,
            net_x, net_top, half_span, length, half_width, floor_z, P, V, W, bounces, stop):
    """One ball flown as :func:`playback.ball.fly` does (``stop_x`` NaN: none), into the grid
    ``P, V, W`` (steps + 1, 3).

    ``bounces`` (steps, 17) rows ``step, t, p, v_in, v_out, w_in, w_out``; ``stop`` (5,) ``t, p,
    kind`` of a net or floor stop (kind 0: none). Returns ``(points written, bounces, status)``
    with status 0 flying, 1 net, 2 floor.
    """
    for j in range(3):
        P[0, j], V[0, j] = p0[j], v0[j]
    for k in range(steps + 1):
        for j in range(3):
            W[k, j] = w0[j]
    w = w0.copy()
    p1, v1, pe, ve, vo, wo, pc = (np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3),
                                  np.empty(3))
    up, rest = np.array([0.0, 0.0, 1.0]), np.zeros(3)          # the table's normal and velocity
    status, nb, bounced = 0, 0, False
    stop[4] = 0.0
    for k in range(steps):
        p, v = P[k], V[k]
        tk = t0 + dt * k
        if status != 0:                                     # a stopped ball is held
            for j in range(3):
                P[k + 1, j], V[k + 1, j] = p[j], 0.0
            continue
        rk4_one(p, v, w, kd, km, g, dt, p1, v1)
        if table and p[2] - r >= 0 and p1[2] - r < 0 and v1[2] < 0:
            s = crossing_fraction1(p[2] - r, v[2], p1[2] - r, v1[2], dt)
            h1 = s * dt
            rk4_one(p, v, w, kd, km, g, h1, pe, ve)
            ok = pe[0] >= 0 and pe[0] <= length and abs(pe[1]) <= half_width
            if ok and net and _crosses(p[0], p1[0], net_x):
                s_net, blocked = _net_block(p, v, p1, v1, dt, r, net_x, net_top, half_span, pc)
                ok = not (blocked and s_net <= s)
            if ok:
                impact_row(ve, w, up, rest, e, mu, m, r, kappa, vo, wo)
                pe[2] = r
                row = bounces[nb]
                row[0], row[1] = k, tk + h1
                for j in range(3):
                    row[2 + j], row[5 + j], row[8 + j], row[11 + j], row[14 + j] = pe[j], ve[j], vo[j], w[j], wo[j]
                nb += 1
                for j in range(3):
                    w[j] = wo[j]
                for q in range(k + 1, steps + 1):
                    for j in range(3):
                        W[q, j] = wo[j]
                bounced = True
                rk4_one(pe, vo, w, kd, km, g, dt - h1, p1, v1)
        if net and (p[0] - net_x) * (p1[0] - net_x) <= 0 and _crosses(p[0], p1[0], net_x):
            s_net, blocked = _net_block(p, v, p1, v1, dt, r, net_x, net_top, half_span, pc)
            if blocked:
                status = 1
                for j in range(3):
                    p1[j], v1[j] = pc[j], 0.0
                stop[0] = tk + s_net * dt
                stop[1:4] = pc
                stop[4] = 1.0
        if status == 0 and p1[2] - r <= floor_z:
            status = 2
            for j in range(3):
                v1[j] = 0.0
            stop[0] = t0 + dt * (k + 1)
            stop[1:4] = p1
            stop[4] = 2.0
        for j in range(3):
            P[k + 1, j], V[k + 1, j] = p1[j], v1[j]
        if until_bounce and (bounced or status != 0):
            return k + 2, nb, status
        if not math.isnan(stop_x) and (status != 0 or (p1[0] < stop_x and v1[0] < 0)):
            return k + 2, nb, status
    return steps + 1, nb, status
