"""Robust Gauss-Newton fit of the flight model to one free-flight segment of observed ball centres.

Table frame, SI units as in :mod:`playback.ball`. Unknowns: the ball's position, velocity and spin
at the segment's first observation (9) and, optionally, its drag constant ``k_d`` (1/m), a 10th
unknown of the parameter fits (:mod:`playback.ball._ballfit`). The Jacobian is by finite
differences (the perturbed flights integrated together; the iterations compiled,
:func:`playback.ball._kernels.gauss_newton`), the spin held by a prior in a basis
aligned with the velocity (the component along ``v`` has no Magnus effect). Outliers are rejected
at every iteration: an observation whose residual norm exceeds 4 robust standard deviations (the
median residual norm / 1.538, the median of a 3-D isotropic Gaussian's norm) has no weight, so a
5 % rate of 20 mm outliers leaves the fit of 1 mm-noise data as it is.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._flight import BallParams, flight_constants
from ._kernels import gauss_newton, poly_start, sample_free

_CHI3_MEDIAN = 1.538
"""Median of the norm of a 3-D standard Gaussian vector."""
_REJECT = 4.0
"""Residual norms above this many robust standard deviations are outliers."""
_SIGMA_FLOOR = 2e-4
"""Smallest per-axis observation noise (m) the fit assumes (a perfect fit has no zero covariance)."""


@dataclass
class SegmentFit:
    """A fitted segment.

    Attributes
    ----------
    theta : ndarray, shape (9,) or (10,)
        ``[p (3) m, v (3) m/s, w (3) rad/s, (k_d 1/m)]`` at ``t0``, table frame.
    t0 : float
        Time (s) of the state.
    cov : ndarray, shape (n, n)
        Covariance of ``theta`` (linearised, from the per-axis noise ``sigma``).
    sigma : float
        Per-axis residual standard deviation (m) of the inliers (at least the floor).
    inliers : ndarray of bool, shape (K,)
    """

    theta: np.ndarray
    t0: float
    cov: np.ndarray
    sigma: float
    inliers: np.ndarray


def velocity_basis(v: np.ndarray) -> np.ndarray:
    """Rows ``(e_v, e_side, e_up')`` (3, 3): unit velocity, horizontal normal, their cross product."""
    x, y, z = (float(c) for c in v)
    n = max(math.sqrt(x * x + y * y + z * z), 1e-9)
    x, y, z = x / n, y / n, z / n
    side = math.hypot(x, y)                                   # |e_v x up|
    sx, sy = (y / side, -x / side) if side > 1e-9 else (0.0, 1.0)
    return np.array([[x, y, z], [sx, sy, 0.0], [-z * sy, z * sx, x * sy - y * sx]])


def _grid(t_obs, t0, dt):
    """RK4 grid ``(h, steps)`` from ``t0`` to the last observation: ``ceil(span / dt)`` equal steps."""
    span = t_obs[-1] - t0
    steps = max(1, int(np.ceil(span / dt)))
    return (span / steps if span > 0 else dt), steps


def segment_positions(theta: np.ndarray, t_obs: np.ndarray, t0: float, params: BallParams, dt: float):
    """Positions (M, K, 3) at ``t_obs (K,)`` of M states ``theta (M, 9 or 10)`` at ``t0`` (free flight;
    compiled, :func:`playback.ball._kernels.sample_free`)."""
    theta = np.ascontiguousarray(theta, dtype=float)
    t_obs = np.ascontiguousarray(t_obs, dtype=float)
    h, steps = _grid(t_obs, t0, dt)
    kd_, km = flight_constants(params)
    kd = theta[:, 9].copy() if theta.shape[1] > 9 else np.full(len(theta), kd_)
    pos = np.empty((len(theta), len(t_obs), 3))
    sample_free(theta, kd, t_obs, float(t0), km, np.asarray(params.gravity, float), h, steps, pos)
    return pos


def initial_state(t: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Position and velocity (6,) at ``t[0]`` of a polynomial least-squares fit in ``t - t[0]``
    (quadratic from 4 points on; :func:`playback.ball._kernels.poly_start`)."""
    out = np.empty(6)
    poly_start(np.ascontiguousarray(t, dtype=float), np.ascontiguousarray(p, dtype=float), out)
    return out


def fit_segment(t: np.ndarray, p: np.ndarray, params: BallParams, *, dt: float = 0.04, start=None,
                spin_prior=None, spin_sd: float = 150.0, axial_sd: float = 10.0, noise: float = 0.002,
                iterations: int = 4, drag_sd: float | None = None, robust: bool = True,
                state_prior=None) -> SegmentFit:
    """Fit the flight model to observations ``t (K,)`` (s), ``p (K, 3)`` (m) of one free flight.

    Parameters
    ----------
    params : BallParams
        The flight model (its ``k_d`` is the drag prior when ``drag_sd`` is given).
    start : ndarray, shape (9,), optional
        Starting state at ``t[0]`` (a warm start); else a polynomial fit and ``spin_prior``.
    spin_prior : ndarray, shape (3,), optional
        Prior mean of the spin (rad/s); zero if None (then ``axial_sd`` holds the axial component).
    spin_sd, axial_sd : float
        Prior standard deviations (rad/s) of the spin across / along the velocity.
    noise : float
        Observation standard deviation (m) the priors are weighed against.
    drag_sd : float, optional
        Fit ``k_d`` too, with this prior standard deviation (1/m) about ``params.k_drag``.
    state_prior : (ndarray (9,), ndarray (9,)), optional
        A prior on the whole state at ``t[0]``: mean and standard deviations (independent; table
        frame), e.g. the pre-bounce flight carried through the bounce; replaces the spin prior.
    robust : bool
        Reject outliers (see the module docstring).

    Returns
    -------
    SegmentFit
    """
    t = np.ascontiguousarray(t, dtype=float)
    p = np.ascontiguousarray(p, dtype=float)
    t0 = float(t[0])
    prior = np.zeros(3) if spin_prior is None else np.asarray(spin_prior, dtype=float)
    theta = np.concatenate([initial_state(t, p), prior]) if start is None else np.asarray(start, float).copy()
    n = 9
    scale = [1e-4] * 3 + [1e-3] * 3 + [1.0] * 3
    if drag_sd is not None:
        theta, n = np.append(theta, params.k_drag), 10
        scale.append(1e-3)
    scale = np.array(scale)
    axial = axial_sd if spin_prior is None else spin_sd
    prior_jac = np.zeros((3 if drag_sd is None else 4, n))
    prior_jac[:3, 6:9] = noise * np.diag([1 / axial, 1 / spin_sd, 1 / spin_sd]) @ velocity_basis(theta[3:6])
    if drag_sd is not None:
        prior_jac[3, 9] = noise / drag_sd
    prior_mean = np.concatenate([prior, [params.k_drag]])[:n - 6]
    first = 6
    if state_prior is not None:
        mean, sd = (np.asarray(a, dtype=float) for a in state_prior)
        prior_jac = np.zeros((9, n))
        prior_jac[:, :9] = np.diag(noise / sd)
        prior_mean, first = mean, 0
        if start is None:
            theta[:9] = mean
    h, steps = _grid(t, t0, dt)
    kd_, km = flight_constants(params)
    keep, cov = np.empty(len(t), dtype=bool), np.empty((n, n))
    sigma = gauss_newton(theta, scale, np.full(n + 1, kd_), t, t0, km, np.asarray(params.gravity, float), h, steps, p,
                         robust and len(t) > n, _REJECT, _SIGMA_FLOOR, _CHI3_MEDIAN, prior_jac,
                         np.ascontiguousarray(prior_mean, dtype=float), first, iterations, keep, cov)
    return SegmentFit(theta, t0, cov, sigma, keep)
