"""Quintic splines: the piecewise quintic Hermite spline and the quintic smoothstep.

Both interpolate values with zero-jerk-free (C2) joins: the Hermite spline matches value, first
and second derivative at every knot (the simulator's strokes, the stroke patterns); the
smoothstep ``b(u) = 10u³ − 15u⁴ + 6u⁵`` rises from 0 to 1 with zero slope and curvature at both
ends (blends and re-plans).
"""
from __future__ import annotations

import numpy as np


#: d-th derivative factors j!/(j-d)! of the 6 powers (0 for j < d), d = 0..5 (computed once, not per call)
_FACTORS = np.array([[np.prod(np.arange(j - d + 1, j + 1)) if j >= d else 0.0 for j in range(6)] for d in range(6)])


class QuinticSpline:
    """Piecewise quintic Hermite spline, C2 by construction.

    Parameters
    ----------
    t : ndarray, shape (K,)
        Knot times (s), strictly increasing.
    x, v, a : ndarray, shape (K, D)
        Value, first and second time derivative at each knot.
    """

    def __init__(self, t, x, v, a):
        t = np.asarray(t, dtype=float)
        x, v, a = (np.asarray(z, dtype=float).reshape(len(t), -1) for z in (x, v, a))
        if len(t) < 2 or np.any(np.diff(t) <= 0):
            raise ValueError("knot times must be at least 2 and strictly increasing")
        h = np.diff(t)[:, None]
        self.coef = quintic_coefficients(h, x[:-1], v[:-1], a[:-1], x[1:], v[1:], a[1:])    # (K-1, 6, D)
        self.t = t
        self.h = h[:, 0]

    def evaluate(self, t, order: int = 2) -> list:
        """Value and derivatives up to ``order`` (≤ 3) at times ``t`` (clamped to the knot span).

        Returns
        -------
        list of ndarray, each shape (N, D)
            ``[x, dx/dt, d²x/dt², ...]``.
        """
        t = np.clip(np.asarray(t, dtype=float), self.t[0], self.t[-1])
        k = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.h) - 1)
        h = self.h[k][:, None]
        tau = ((t - self.t[k]) / self.h[k])[:, None]
        c = self.coef[k]                                     # (N, 6, D)
        return [quintic_horner(c, tau, d) / h ** d for d in range(order + 1)]


def quintic_coefficients(h, x0, v0, a0, x1, v1, a1) -> np.ndarray:
    """Coefficients ``(..., 6, D)`` in normalised time ``τ = (t - t0) / h`` of the quintic piece with
    value ``x``, first and second time derivative ``v``, ``a`` (each ``(..., D)``) at its two ends.

    ``h`` (..., 1) is the piece's duration (s). One piece per leading index: the spline's consecutive
    knots, or any family of pieces (the knot selection's candidate intervals).
    """
    P = x1 - x0 - v0 * h - 0.5 * a0 * h ** 2
    V = (v1 - v0) * h - a0 * h ** 2
    A = (a1 - a0) * h ** 2
    return np.stack([x0, v0 * h, 0.5 * a0 * h ** 2,
                     10 * P - 4 * V + 0.5 * A, -15 * P + 7 * V - A, 6 * P - 3 * V + 0.5 * A], axis=-2)


def quintic_horner(coef: np.ndarray, tau, d: int = 0) -> np.ndarray:
    """The ``d``-th τ-derivative of the quintic pieces ``coef`` (..., 6, D) at ``tau`` (broadcast
    against (..., D)), by Horner's rule; divide by ``h**d`` for the time derivative."""
    fac = _FACTORS[d]                                         # j!/(j-d)! for j >= d
    val = np.zeros(np.broadcast_shapes(coef[..., 0, :].shape, np.shape(tau)))
    for j in range(5, d - 1, -1):                             # Horner over 6 terms, vectorised, in place
        val *= tau
        val += fac[j] * coef[..., j, :]
    return val


def smoothstep(t, ta: float, tb: float) -> np.ndarray:
    """Quintic smoothstep from 0 at ``ta`` to 1 at ``tb`` (zero slope and curvature at both ends), shape of ``t``."""
    u = np.clip((np.asarray(t, dtype=float) - ta) / max(tb - ta, 1e-9), 0.0, 1.0)
    return u**3 * (10.0 - 15.0 * u + 6.0 * u**2)


def smoothstep_derivatives(t, ta: float, tb: float) -> tuple:
    """:func:`smoothstep` and its first two time derivatives ``b, db/dt, d²b/dt²`` (1/s, 1/s²)."""
    d = max(tb - ta, 1e-9)
    u = np.clip((np.asarray(t, dtype=float) - ta) / d, 0.0, 1.0)
    b = u**3 * (10.0 - 15.0 * u + 6.0 * u**2)
    db = 30.0 * u**2 * (1.0 - u) ** 2 / d
    ddb = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u) / d**2
    return b, db, ddb
