"""Compiled (numba, ``cache=True``) knot-rate conversions of :mod:`patterns.pattern`.

:func:`angular_from_rotvec_into` and :func:`rotvec_from_angular_into` do per knot what
:func:`patterns.pattern.angular_from_rotvec` and :func:`~patterns.pattern.rotvec_from_angular` do
for a stack of knots with some thirty numpy calls each (the left Jacobian of SO(3), its central
difference along ṙ, the 3 × 3 products and solves): the same formulas in the same order, the
solves by LU with partial pivoting, so the numbers agree to rounding (``tests/patterns/test_pattern.py``).
Arrays are C-contiguous float64: rotation vectors and rates (K, 3).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Step (along ṙ) of the central difference of the left Jacobian (as ``left_jacobian_rate``'s default)
RATE_EPS = 1e-6


@njit(cache=True)
def _left_jacobian(x, y, z, J):
    """``J_l(r)`` (3, 3) of the rotation vector ``r = (x, y, z)`` into ``J``: I + a [r]× + b [r]×²
    (series of a and b below 1e-5 rad), as ``patterns.pattern.left_jacobian``."""
    theta = math.sqrt(x * x + y * y + z * z)
    if theta < 1e-5:
        a = 0.5 - theta ** 2 / 24.0
        b = 1.0 / 6.0 - theta ** 2 / 120.0
    else:
        a = (1.0 - math.cos(theta)) / theta ** 2
        b = (theta - math.sin(theta)) / theta ** 3
    k = ((0.0, -z, y), (z, 0.0, -x), (-y, x, 0.0))
    for i in range(3):
        for j in range(3):
            kk = k[i][0] * k[0][j] + k[i][1] * k[1][j] + k[i][2] * k[2][j]
            J[i, j] = ((1.0 if i == j else 0.0) + a * k[i][j]) + b * kk


@njit(cache=True)
def _jacobian_rate(r, rd, J, plus, minus, rate):
    """``J_l(r)`` into ``J`` and its central difference along ``rd`` into ``rate`` (3, 3)."""
    _left_jacobian(r[0], r[1], r[2], J)
    e = RATE_EPS
    _left_jacobian(r[0] + e * rd[0], r[1] + e * rd[1], r[2] + e * rd[2], plus)
    _left_jacobian(r[0] - e * rd[0], r[1] - e * rd[1], r[2] - e * rd[2], minus)
    for i in range(3):
        for j in range(3):
            rate[i, j] = (plus[i, j] - minus[i, j]) / (2.0 * e)


@njit(cache=True)
def _solve3(A, b, out):
    """``A⁻¹ b`` of a (3, 3) ``A`` and (3,) ``b`` into ``out`` (3,): LU with partial pivoting."""
    M = A.copy()
    x = b.copy()
    for c in range(3):
        p = c
        for r in range(c + 1, 3):
            if abs(M[r, c]) > abs(M[p, c]):
                p = r
        if p != c:
            for j in range(3):
                M[c, j], M[p, j] = M[p, j], M[c, j]
            x[c], x[p] = x[p], x[c]
        for r in range(c + 1, 3):
            f = M[r, c] / M[c, c]
            for j in range(c, 3):
                M[r, j] -= f * M[c, j]
            x[r] -= f * x[c]
    for c in range(2, -1, -1):
        s = x[c]
        for j in range(c + 1, 3):
            s -= M[c, j] * out[j]
        out[c] = s / M[c, c]


@njit(cache=True)
def angular_from_rotvec_into(r, rd, rdd, w, alpha):
    """World angular velocity ``ω = J_l ṙ`` and acceleration ``α = J_l r̈ + J̇_l ṙ`` (K, 3) into
    ``w`` and ``alpha``, from the rotation vectors ``r`` and their rates ``rd``, ``rdd`` (K, 3)."""
    J, plus, minus, rate = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    for n in range(r.shape[0]):
        _jacobian_rate(r[n], rd[n], J, plus, minus, rate)
        for i in range(3):
            w[n, i] = J[i, 0] * rd[n, 0] + J[i, 1] * rd[n, 1] + J[i, 2] * rd[n, 2]
            alpha[n, i] = ((J[i, 0] * rdd[n, 0] + J[i, 1] * rdd[n, 1] + J[i, 2] * rdd[n, 2])
                           + (rate[i, 0] * rd[n, 0] + rate[i, 1] * rd[n, 1] + rate[i, 2] * rd[n, 2]))


@njit(cache=True)
def rotvec_from_angular_into(r, w, alpha, rd, rdd):
    """The inverse of :func:`angular_from_rotvec_into`: ``ṙ = J_l⁻¹ ω`` and
    ``r̈ = J_l⁻¹ (α − J̇_l ṙ)`` (K, 3) into ``rd`` and ``rdd``."""
    J, plus, minus, rate = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    rhs = np.empty(3)
    for n in range(r.shape[0]):
        _left_jacobian(r[n, 0], r[n, 1], r[n, 2], J)
        _solve3(J, w[n], rd[n])
        _jacobian_rate(r[n], rd[n], J, plus, minus, rate)
        for i in range(3):
            rhs[i] = alpha[n, i] - (rate[i, 0] * rd[n, 0] + rate[i, 1] * rd[n, 1] + rate[i, 2] * rd[n, 2])
        _solve3(J, rhs, rdd[n])


@njit(cache=True)
def quintic_values_into(knots, h, coef, t, out):
    """Values of the piecewise quintic ``coef`` (K − 1, 6, D) (:class:`mocap.base.QuinticSpline`'s, on
    ``knots`` (K,) with the piece durations ``h`` (K − 1,)) at the times ``t`` (N,) into ``out``
    (N, D): ``QuinticSpline.evaluate(t, order=0)``'s arithmetic (times clamped to the knot span,
    the piece found by bisection, Horner's rule in normalised time)."""
    m = knots.shape[0] - 1
    for n in range(t.shape[0]):
        x = min(max(t[n], knots[0]), knots[m])
        lo, hi = 0, m + 1                      # searchsorted(knots, x, "right") − 1, clipped to a piece
        while lo < hi:
            mid = (lo + hi) >> 1
            if knots[mid] <= x:
                lo = mid + 1
            else:
                hi = mid
        k = min(max(lo - 1, 0), m - 1)
        tau = (x - knots[k]) / h[k]
        for d in range(coef.shape[2]):
            v = 0.0
            for j in range(5, -1, -1):
                v = v * tau + coef[k, j, d]
            out[n, d] = v
