"""Time-optimal path parameterisation of a joint path under velocity and acceleration limits, capped
at the demonstrated speed (private to :mod:`playback.robot`).

A joint path ``q(s)`` (rad) is given at grid values ``s_k`` of its path parameter, the stroke's own
(demonstrated) time in s, so ``ṡ = 1`` replays the stroke as demonstrated. With ``x = ṡ²`` and
``u = s̈`` the joint velocities and accelerations are ``q' ṡ`` and ``q' u + q'' x``; the limits

    |q'_i| √x ≤ v_i,    |q'_i u + q''_i x| ≤ a_i,    x ≤ cap²

bound ``x`` from above at every grid point (the maximum velocity curve) and ``u`` to an interval
that depends on ``x``. The profile is the classical numerical integration (Bobrow, Dubowsky &
Gibson 1985; Pham 2014): a forward pass at the largest acceleration and a backward pass at the
largest deceleration, each clipped to the maximum velocity curve, on ``x_{k+1} = x_k + 2 Δs u_k``.
With ``cap = 1`` it is the fastest timing that is never faster than the demonstration: the
stroke keeps its human timing wherever the arm can follow it and slows down only where a limit
binds. (toppra 0.6 solves the same problem as a sequence of LPs; it would be a compiled
dependency for ~80 lines, and :mod:`tests.playback.test_retiming` checks this one against a
brute-force search instead.) The two sequential passes are compiled (numba, as the IK kernels);
the maximum velocity curve is vectorised over the path points.
"""
from __future__ import annotations

import numpy as np
from numba import njit

_EPS = 1e-9


def _u_bounds(dq, ddq, x, a_max):
    """Bounds (lo, hi) of ``u`` at path points with ``q'`` (N, J), ``q''`` (N, J), ``x`` (N,)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        b1 = (-a_max - ddq * x[:, None]) / dq
        b2 = (a_max - ddq * x[:, None]) / dq
    moving = np.abs(dq) > _EPS
    lo = np.where(moving, np.minimum(b1, b2), -np.inf).max(axis=1)
    hi = np.where(moving, np.maximum(b1, b2), np.inf).min(axis=1)
    return lo, hi


@njit(cache=True)
def _u_bound(dq, ddq, x, a_max, upper):
    """The upper (``upper``) or lower bound of ``u`` at one path point (``dq``, ``ddq`` (J,)) and ``x``:
    the scalar form of :func:`_u_bounds`, for the sequential passes."""
    out = np.inf if upper else -np.inf
    for j in range(dq.shape[0]):
        d = dq[j]
        if abs(d) > _EPS:
            b1 = (-a_max[j] - ddq[j] * x) / d
            b2 = (a_max[j] - ddq[j] * x) / d
            if upper:
                out = min(out, max(b1, b2))
            else:
                out = max(out, min(b1, b2))
    return out


@njit(cache=True)
def _integrate(dq, ddq, ds, a_max, x):
    """The forward (largest acceleration) and backward (largest deceleration) passes, in place on
    the maximum velocity curve ``x`` (N,)."""
    n = x.shape[0]
    for k in range(n - 1):
        hi = _u_bound(dq[k], ddq[k], x[k], a_max, True)
        x[k + 1] = min(x[k + 1], max(x[k] + 2.0 * ds * hi, 0.0))
    for k in range(n - 1, 0, -1):
        lo = _u_bound(dq[k], ddq[k], x[k], a_max, False)
        x[k - 1] = min(x[k - 1], max(x[k] - 2.0 * ds * lo, 0.0))
    return x


def max_velocity_curve(dq, ddq, v_max, a_max, cap: float = 1.0, iterations: int = 40) -> np.ndarray:
    """Largest ``x = ṡ²`` (N,) at each path point allowed by the velocity limits, the cap and the
    existence of an admissible acceleration (bisection, vectorised over the points)."""
    with np.errstate(divide="ignore"):
        x_vel = np.min(np.where(np.abs(dq) > _EPS, (v_max / np.abs(dq)) ** 2, np.inf), axis=1)
        still = np.where(np.abs(dq) <= _EPS, a_max / np.maximum(np.abs(ddq), _EPS), np.inf).min(axis=1)
    hi = np.minimum(np.minimum(x_vel, still), cap * cap)
    lo_ok, hi_ok = _u_bounds(dq, ddq, hi, a_max)
    ok = lo_ok <= hi_ok
    if ok.all():
        return hi
    low, high = np.zeros_like(hi), hi.copy()
    for _ in range(iterations):              # the feasible x form an interval [0, x*] at each point
        mid = 0.5 * (low + high)
        lo_m, hi_m = _u_bounds(dq, ddq, mid, a_max)
        good = lo_m <= hi_m
        low = np.where(good, mid, low)
        high = np.where(good, high, mid)
    return np.where(ok, hi, low)


def speed_profile(dq, ddq, ds: float, v_max, a_max, cap: float = 1.0, x_start=None, x_end=None) -> np.ndarray:
    """``x = ṡ²`` (N,) along the path: the fastest profile within the limits and the cap.

    Parameters
    ----------
    dq, ddq : ndarray, shape (N, J)
        ``dq/ds`` (rad/s) and ``d²q/ds²`` (rad/s²) on a uniform grid of spacing ``ds`` (s).
    v_max, a_max : ndarray, shape (J,)
        Joint velocity (rad/s) and acceleration (rad/s²) limits.
    cap : float
        Largest ṡ (1 = never faster than the demonstration).
    x_start, x_end : float, optional
        Largest ``x`` at the ends (default: the maximum velocity curve's).
    """
    dq, ddq = np.asarray(dq, float), np.asarray(ddq, float)
    x = max_velocity_curve(dq, ddq, v_max, a_max, cap)
    if x_start is not None:
        x[0] = min(x[0], x_start)
    if x_end is not None:
        x[-1] = min(x[-1], x_end)
    # forward at the largest acceleration from x_k, backward at the largest deceleration into x_k
    return _integrate(np.ascontiguousarray(dq), np.ascontiguousarray(ddq), float(ds),
                      np.ascontiguousarray(a_max, dtype=float), x)


def retimed_times(x: np.ndarray, ds: float, floor: float = 1e-6) -> np.ndarray:
    """New times (N,) from 0 of the grid points for the profile ``x = ṡ²`` (trapezoid in ṡ)."""
    v = np.sqrt(np.maximum(x, floor))
    return np.concatenate([[0.0], np.cumsum(2.0 * ds / (v[1:] + v[:-1]))])
