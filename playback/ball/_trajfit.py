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

CHI3_MEDIAN = 1.538
"""Median of the norm of a 3-D standard Gaussian vector."""
REJECT = 4.0
"""Residual norms above this many robust standard deviations are outliers."""
SIGMA_FLOOR = 2e-4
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


def robust_start(t: np.ndarray, p: np.ndarray, rounds: int = 3):
    """Position and velocity (6,) at ``t[0]`` of a robust polynomial fit (quadratic from 4 points on, else a
    line) and its inliers ``(K,)`` bool.

    Three starts, the polynomials through all the observations, their first and their last 60 %, are each
    trimmed ``rounds`` times (refitted to the observations within :data:`REJECT` robust sd's of their
    residual norms); the one with the most observations within :data:`REJECT` of the smallest of their
    robust sd's (then: the smallest robust sd) wins. The polynomial bends with the spin, which a start without spin cannot:
    judged by the start's own residuals, the first Gauss-Newton iteration of a short topspin segment left
    out its last (good) observations and kept outliers, and the fit stayed there (a post-bounce fit with 3
    outliers in 17 samples: restitution 7.8 sd low); and a fit through every observation is pulled by
    outliers at a short segment's end (2 in 14: 5.8 sd high).
    """
    s = t - t[0]
    u = s / max(s[-1], 1e-12)
    A = np.vander(u, 3 if len(t) >= 4 else 2, increasing=True)
    K, m = len(t), max(A.shape[1] + 1, int(np.ceil(0.6 * len(t))))

    def fit(keep):
        c = np.linalg.lstsq(A[keep], p[keep], rcond=None)[0]
        d = A @ c - p
        return c, np.sqrt(np.einsum("ki,ki->k", d, d))

    def trimmed(keep):
        c, r = fit(keep)
        for _ in range(rounds):
            new = r <= REJECT * max(float(np.median(r[keep])) / CHI3_MEDIAN, SIGMA_FLOOR)
            if new.sum() <= A.shape[1] or (new == keep).all():
                break
            keep = new
            c, r = fit(keep)
        return c, r, keep, max(float(np.median(r[keep])) / CHI3_MEDIAN, SIGMA_FLOOR)

    idx = np.arange(K)
    starts = [np.ones(K, dtype=bool)] + ([idx < m, idx >= K - m] if m < K else [])
    fits = [trimmed(keep) for keep in starts]
    cut = REJECT * min(f[3] for f in fits)
    c, _, keep, _ = max(fits, key=lambda f: (np.sum(f[1] <= cut), -f[3]))
    return np.concatenate([c[0], c[1] / max(s[-1], 1e-12)]), keep


def fit_segment(t: np.ndarray, p: np.ndarray, params: BallParams, *, dt: float = 0.04, start=None,
                spin_prior=None, spin_sd: float = 150.0, axial_sd: float = 10.0, noise: float = 0.002,
                iterations: int = 4, drag_sd: float | None = None, robust: bool = True,
                state_prior=None, restart: bool = False) -> SegmentFit:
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
    restart : bool
        Fit a second time from :func:`robust_start` (its state, when ``start`` is None, and its inliers
        for the first iteration) and return the fit with more observations within :data:`REJECT` of the
        smaller residual sd (:func:`_better`).

    Returns
    -------
    SegmentFit
    """
    t = np.ascontiguousarray(t, dtype=float)
    p = np.ascontiguousarray(p, dtype=float)
    t0 = float(t[0])
    prior = np.zeros(3) if spin_prior is None else np.asarray(spin_prior, dtype=float)
    robust = robust and len(t) > (4 if state_prior is not None else 9 if drag_sd is None else 10)
    theta = np.concatenate([initial_state(t, p), prior]) if start is None else np.asarray(start, float).copy()
    keep = np.ones(len(t), dtype=bool)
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
    fits = []
    for again in (False, True) if restart and robust else (False,):
        th, inl, cov = theta.copy(), keep.copy(), np.empty((n, n))
        if again:
            state, inl = robust_start(t, p)
            if start is None and state_prior is None:
                th[:6] = state
            if inl.sum() < max(4, len(t) // 2):
                continue
        try:
            sigma = gauss_newton(th, scale, np.full(n + 1, kd_), t, t0, km, np.asarray(params.gravity, float), h,
                                 steps, p, robust, REJECT, SIGMA_FLOOR, CHI3_MEDIAN, prior_jac,
                                 np.ascontiguousarray(prior_mean, dtype=float), first, iterations, inl, cov)
        except np.linalg.LinAlgError:
            if not again:
                raise
            continue
        fits.append(SegmentFit(th, t0, cov, sigma, inl))
    return fits[0] if len(fits) == 1 else _better(fits[0], fits[1], t, p, params, dt)


def _better(a: SegmentFit, b: SegmentFit, t, p, params: BallParams, dt: float) -> SegmentFit:
    """Of two fits of ``t (K,)``, ``p (K, 3)``, the one with more observations within :data:`REJECT` times the
    median residual norm (1.538 sd) of the larger of their residual sds (then: more of its own inliers, the smaller sd): the same data,
    judged by one cut. A fit locked on a few observations has a small sd of its own (at the floor, a
    restitution 11 sd low), its lost observations fall outside the cut and those of the other fit inside."""
    pos = segment_positions(np.stack([a.theta, b.theta]), t, a.t0, params, dt)
    r = np.sqrt(np.einsum("mki,mki->mk", pos - p, pos - p))
    n_in = np.sum(r <= REJECT * CHI3_MEDIAN * max(a.sigma, b.sigma), axis=1)
    return b if (n_in[1], b.inliers.sum(), -b.sigma) > (n_in[0], a.inliers.sum(), -a.sigma) else a
