"""IMU time offset from the accelerometer, for sessions whose paddle barely rotates.

The gyro path (:mod:`._time_offset`) needs rotation; a paddle that mostly translates still shows
its timing in the accelerometer. On a uniform grid ``τ`` the optical linear acceleration ``a(τ)``
(world frame: second derivative of the Gaussian-smoothed optical positions) gives the specific
force the IMU should read, in the paddle frame, ``y(τ) = Rᵀ(τ) (a(τ) − g)`` (``R`` paddle → world
from the optical orientation). The IMU specific force ``f`` (sensor frame), smoothed with the same
Gaussian, is read at its stamps ``τ − d``. For a candidate offset ``d`` the cost is the RMS of
``y − Q f(τ − d)`` with ``Q`` the best sensor → paddle rotation (Wahba, by SVD), so a wrong mount
in session.json does not disturb the estimate; the lever arm's rotational terms are ignored
(small when the paddle barely rotates).

Coarse to fine as the gyro path: a 5 ms grid over ±``max_offset``, a 0.25 ms grid around the
best, a parabola. The uncertainty is a delete-one-block jackknife over contiguous blocks of the
grid; the drift is a line through the offsets of time blocks when the session is long enough.
"""
from __future__ import annotations

import numpy as np
from scipy.ndimage import convolve1d, gaussian_filter1d

from ..base import rotations as quat
from ._robust import jackknife_covariance
from ._time_offset import grid_search


def _second_derivative_kernel(s, truncate=4.0) -> np.ndarray:
    """Second derivative of a Gaussian of ``s`` samples, truncated at ``truncate`` sigmas and corrected to
    exact moments (sum 0, ``Σ x² k / 2`` = 1): the truncated kernel of ``gaussian_filter1d`` has a
    sum that, times a position of a metre, is an acceleration error of the order of 1 m/s²."""
    x = np.arange(-int(truncate * s + 0.5), int(truncate * s + 0.5) + 1, dtype=float)
    g = np.exp(-0.5 * (x / s) ** 2)
    g /= g.sum()
    k = (x ** 2 / s ** 4 - 1 / s ** 2) * g
    k -= g * k.sum()                                   # sum 0 (g sums to 1)
    return k / (0.5 * np.sum(x ** 2 * k))


def _optical_specific_force(obs, gravity, t_lo, t_hi, step, sigma):
    """Grid ``τ`` (M,), the optical specific force (M, 3; paddle frame, m/s²) and its validity (M,):
    positions interpolated onto the grid, smoothed and twice differentiated; a grid point is valid
    when its smoothing support holds no optical gap longer than 3 frame periods."""
    ok = np.asarray(obs.pose_ok, bool) & np.isfinite(obs.p).all(1) & np.isfinite(obs.q).all(1)
    t = np.asarray(obs.t, float)[ok]
    p, q = np.asarray(obs.p, float)[ok], np.asarray(obs.q, float)[ok]
    tau = np.arange(max(t_lo, t[0]), min(t_hi, t[-1]), step)
    if len(tau) < 50:
        return tau, np.zeros((len(tau), 3)), np.zeros(len(tau), bool)
    period = float(np.median(np.diff(t)))
    j = np.clip(np.searchsorted(t, tau), 1, len(t) - 1)
    gap = (t[j] - t[j - 1]) > 3 * period + 1e-9
    s = sigma / step
    kernel = _second_derivative_kernel(s)
    half = len(kernel) // 2             # the kernel's whole support: an interpolated gap inside it biases a
    bad = np.convolve(gap.astype(float), np.ones(2 * half + 1), mode="same") > 0
    bad[: half + 1] = bad[-half - 1:] = True
    P = np.column_stack([np.interp(tau, t, p[:, k]) for k in range(3)])
    a = convolve1d(P, kernel, axis=0, mode="nearest") / step ** 2
    R = quat.to_matrix(q[np.clip(np.searchsorted(t, tau), 0, len(t) - 1)])
    y = np.einsum("nji,nj->ni", R, a - np.asarray(gravity, float))
    return tau, y, ~bad


class _AccelCost:
    """RMS mismatch (m/s²) between the optical and the shifted IMU specific force, best mount rotation."""

    def __init__(self, t_imu, accel, tau, y, sigma):
        rate = (len(t_imu) - 1) / (t_imu[-1] - t_imu[0])
        self.t = t_imu
        self.f = gaussian_filter1d(np.asarray(accel, float), sigma * rate, axis=0, truncate=4.0)
        self.tau, self.y = tau, y

    def residuals(self, d, sel=slice(None)) -> np.ndarray:
        """Norm of ``y − Q f(τ − d)`` (M,) of the selected grid points, ``Q`` fitted (Wahba)."""
        f = np.column_stack([np.interp(self.tau[sel] - d, self.t, self.f[:, k]) for k in range(3)])
        y = self.y[sel]
        U, _, Vt = np.linalg.svd(y.T @ f)
        D = np.diag([1.0, 1.0, np.linalg.det(U @ Vt)])
        return np.linalg.norm(y - f @ (U @ D @ Vt).T, axis=1)

    def __call__(self, d, sel=slice(None)) -> float:
        r = self.residuals(d, sel)
        return float(np.sqrt(np.mean(r * r)))


def _fine(cost, d, span, sel=slice(None)) -> float:
    """The offset refined within ``span`` s of ``d``: a 1 ms grid (when ``span`` is wider than 10 ms),
    then a 0.25 ms grid within 3 ms."""
    if span > 0.01:
        d = grid_search(cost, d - span, d + span, 1e-3, sel)[0]
    return grid_search(cost, d - 3e-3, d + 3e-3, 0.25e-3, sel)[0]


def _block_offset(cost, d, span, sel, h=2e-3):
    """Offset of one block of grid points refined around ``d`` and its weight: the block's
    points times the relative curvature of the squared mismatch there (0 where the paddle rests)."""
    db = _fine(cost, d, span, sel)
    c0, cp, cm = (cost(x, sel) ** 2 for x in (db, db + h, db - h))
    n = len(cost.tau[sel])
    return db, n * max(cp + cm - 2 * c0, 0.0) / max(c0, 1e-12)


def _drift(cost, d, span, blocks):
    """Offsets of ``blocks`` time blocks (refined around ``d``) and the weighted line through them:
    (t_ref, offset at t_ref, slope, their delete-one-block jackknife sigmas)."""
    edges = np.linspace(0, len(cost.tau), blocks + 1).astype(int)
    tb = np.array([cost.tau[edges[i]:edges[i + 1]].mean() for i in range(blocks)])
    db, w = np.array([_block_offset(cost, d, span, slice(edges[i], edges[i + 1])) for i in range(blocks)]).T
    t_ref = float(np.sum(w * tb) / max(np.sum(w), 1e-12))
    if np.count_nonzero(w > 0) < 4:                   # too few moving blocks for a line
        return t_ref, float(d), 0.0, np.inf, np.inf

    def line(keep):
        return np.polyfit(tb[keep] - t_ref, db[keep], 1, w=np.sqrt(w[keep]))

    x = line(w > 0)
    sd = np.sqrt(np.diag(jackknife_covariance(lambda keep: line(keep & (w > 0)), blocks, blocks)))
    return t_ref, float(x[1]), float(x[0]), float(sd[1]), float(sd[0])


def estimate_accel_offset(t_imu, accel, obs, gravity, max_offset=0.5, step=5e-3, sigma=0.03, blocks=10,
                          min_seconds=20.0, max_sigma=5e-3, min_improvement=0.0, drift_seconds=120.0,
                          drift_significance=5.0, min_ppm=20.0, max_ppm=300.0) -> dict:
    """Estimate the IMU time offset (and drift) from the accelerometer against the optical positions.

    Parameters
    ----------
    t_imu : ndarray (N,)
        IMU stamps (s). accel (N, 3): specific force, sensor frame (m/s²).
    obs : OpticalObservations-like
        Uses ``t``, ``p`` (world, m), ``q`` (paddle → world), ``pose_ok``.
    gravity : array-like (3,)
        Gravity, world frame (m/s²).
    max_offset, step, sigma : float
        Search range ±``max_offset`` (s), grid step (s), Gaussian smoothing of both signals (s).
    blocks : int
        Contiguous blocks of the jackknife and of the drift fit.
    min_seconds : float
        Less valid optical time: not identifiable.
    max_sigma, min_improvement : float
        Identified when inside the search, the jackknife sigma is at most ``max_sigma`` s and the
        mismatch at the optimum is at least ``min_improvement`` below that at zero offset.
    drift_seconds, drift_significance, min_ppm, max_ppm : float
        The drift (searched within ±``max_ppm``) is fitted on sessions of at least ``drift_seconds``
        s and identified when at least ``min_ppm`` and ``drift_significance`` sigmas.

    Returns
    -------
    dict
        ``method`` "accelerometer", ``identified``, ``offset_s`` (true time = stamp + offset; 0 when
        not identified), ``offset_sigma_s``, ``rms_ms2`` and ``rms_ms2_at_zero``, ``seconds`` used;
        with drift fitted ``drift_identified``, ``drift_ppm``, ``drift_sigma_ppm``, ``t_ref_s``,
        ``offset_at_ref_s``.
    """
    t_imu = np.asarray(t_imu, float)
    margin = max_offset + 4 * step + 4 * sigma
    tau, y, valid = _optical_specific_force(obs, gravity, t_imu[0] + margin, t_imu[-1] - margin, step, sigma)
    out = {"method": "accelerometer", "identified": False, "offset_s": 0.0, "drift_identified": False,
           "seconds": float(valid.sum() * step)}
    if out["seconds"] < min_seconds:
        return out
    cost = _AccelCost(t_imu, accel, tau[valid], y[valid], sigma)
    reach = max_offset + 4 * step
    d, inside = grid_search(cost, -reach, reach, step)
    if not inside:
        return out
    d = _fine(cost, d, 2 * step)
    cov = jackknife_covariance(lambda keep: np.array([_fine(cost, d, 2 * step, keep)]), len(cost.tau), blocks)
    sd = float(np.sqrt(cov[0, 0]))
    out.update(rms_ms2=cost(d), rms_ms2_at_zero=cost(0.0), offset_sigma_s=sd)
    out["identified"] = bool(abs(d) <= max_offset + step and sd <= max_sigma
                             and out["rms_ms2"] <= (1 - min_improvement) * out["rms_ms2_at_zero"])
    if not out["identified"]:
        return out
    out["offset_s"] = float(d)
    if tau[-1] - tau[0] >= drift_seconds:
        span = 1e-6 * max_ppm * (tau[-1] - tau[0]) / 2 + 2 * step    # block offsets within the drift range
        t_ref, d0, k, sd0, sk = _drift(cost, d, span, 2 * blocks)
        out.update(t_ref_s=t_ref, offset_at_ref_s=d0, offset_at_ref_sigma_s=sd0, drift_ppm=1e6 * k,
                   drift_sigma_ppm=1e6 * sk)
        out["drift_identified"] = bool(abs(k) * 1e6 >= max(min_ppm, drift_significance * sk * 1e6))
    return out


def accel_timing(t_imu, accel, obs, gravity, timing, significance=4.0, min_offset=2e-3) -> dict:
    """The gyro path's ``timing`` (:func:`mocap.fusion.estimate_time_offset`, not identified)
    replaced by the accelerometer estimate when that identifies the offset, with ``applied`` (an
    offset of at least ``min_offset`` s and ``significance`` sigmas) and ``drift_applied``; the
    gyro's result is kept under ``gyro``."""
    est = estimate_accel_offset(t_imu, accel, obs, gravity, max_offset=timing["search_s"])
    if not est["identified"]:
        timing["accelerometer"] = est
        return timing
    est.update(search_s=timing["search_s"], pairs=timing["pairs"], gyro=timing)
    est["drift_applied"] = est["drift_identified"]
    est["applied"] = bool(abs(est["offset_s"]) >= max(min_offset, significance * est["offset_sigma_s"])
                          or est["drift_applied"])
    return est
