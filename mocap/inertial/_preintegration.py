"""IMU preintegration between filter epochs, vectorised over all intervals at once.

The filter propagates its nominal state and covariance from one epoch (an optical frame, or a
virtual epoch in a gap) to the next. Instead of a Python loop over IMU samples, the IMU samples of
every interval are integrated together (a loop over the step index inside an interval, each step a
handful of numpy operations on all intervals at once), in the interval's own start frame
(Lupton & Sukkarieh 2012; Forster et al. 2017, "On-manifold preintegration"):

    R_j = R_i ΔR,   v_j = v_i + g Δt + R_i Δv,   p_j = p_i + v_i Δt + ½ g Δt² + R_i Δp

with first-order bias Jacobians (so the filter can use a bias estimate different from the one the
deltas were computed with) and the covariance Σ of the deltas driven by the IMU white noise.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..base import rotations as quat
from ._preintegration_kernel import preintegrate_intervals
from ._strapdown import interpolate_cubic, rotation_increments


@dataclass
class Grid:
    """The IMU samples with the optical frame times inserted.

    Attributes
    ----------
    t : ndarray (N,)
        Sample times (s): the IMU times plus inserted epoch times.
    gyro, accel : ndarray (N, 3)
        Sensor-frame readings (rad/s, m/s²); cubic-interpolated at inserted times.
    clipped : ndarray (N,) bool
        Reading at or beyond the sensor range (either sensor).
    original : ndarray (N,) bool
        True where the sample is an IMU sample (False for inserted ones).
    epochs : ndarray (C+1,) int
        Indices of the filter epochs in the grid, strictly increasing.
    epoch_frame : ndarray (C+1,) int
        Optical frame index of each epoch (-1 for a virtual epoch).
    """

    t: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    clipped: np.ndarray
    original: np.ndarray
    epochs: np.ndarray
    epoch_frame: np.ndarray


def build_grid(t_imu, gyro, accel, clipped, t_frames, t_start, max_steps) -> Grid:
    """Insert the frame times into the IMU time line and choose the epochs.

    Parameters
    ----------
    t_imu : ndarray (N,)
        IMU times (s). gyro, accel (N, 3) (accel None: the grid's is None, for
        :func:`preintegrate`'s ``rotation_only``); clipped (N,) bool.
    t_frames : ndarray (F,)
        Optical frame times (s); those outside ``[t_start, t_imu[-1]]`` are ignored.
    t_start : float
        Time of the first epoch (the filter initialisation); must lie in the IMU span.
    max_steps : int
        Longest interval in grid steps; longer gaps get virtual epochs.
    """
    t_imu = np.asarray(t_imu, float)
    tf = np.asarray(t_frames, float)
    frame_ids = np.arange(len(tf))
    keep = (tf >= t_start) & (tf <= t_imu[-1])
    tf, frame_ids = tf[keep], frame_ids[keep]
    tol = 1e-7
    pos = np.searchsorted(t_imu, tf)
    near_next = (pos < len(t_imu)) & (np.abs(t_imu[np.minimum(pos, len(t_imu) - 1)] - tf) < tol)
    near_prev = (pos > 0) & (np.abs(t_imu[np.maximum(pos - 1, 0)] - tf) < tol)
    coincide = near_next | near_prev
    new_t = np.append(tf[~coincide], t_start if not np.any(np.abs(t_imu - t_start) < tol) else [])
    t_all = np.concatenate([t_imu, new_t])
    order = np.argsort(t_all, kind="stable")
    t_all = t_all[order]
    # drop duplicates created by identical frame times
    uniq = np.concatenate([[True], np.diff(t_all) > tol])
    t_all, order = t_all[uniq], order[uniq]
    original = order < len(t_imu)
    # inserted samples: cubic interpolation (4th-order, like the integrator)
    g = np.empty((len(t_all), 3))
    a = None if accel is None else np.empty((len(t_all), 3))
    rows = np.flatnonzero(original)          # integer rows and take: 2-4× faster than boolean masks, same values
    src = order[rows]
    g[rows] = np.take(gyro, src, axis=0)
    if a is not None:
        a[rows] = np.take(accel, src, axis=0)
    if (~original).any():
        g[~original] = interpolate_cubic(t_imu, gyro, t_all[~original])
        if a is not None:
            a[~original] = interpolate_cubic(t_imu, accel, t_all[~original])
    cl = np.zeros(len(t_all), bool)
    cl[original] = clipped[order[original]]
    if (~original).any():  # inserted sample inherits clipping of its neighbours
        j = np.searchsorted(t_imu, t_all[~original])
        cl[~original] = clipped[np.clip(j - 1, 0, len(t_imu) - 1)] | clipped[np.clip(j, 0, len(t_imu) - 1)]
    # optical epochs
    idx_frames = np.searchsorted(t_all, tf - tol)
    first = int(np.searchsorted(t_all, t_start - tol))
    ep = np.concatenate([[first], idx_frames])
    fr = np.concatenate([[-1], frame_ids])
    ok = ep >= first
    ep, fr = ep[ok], fr[ok]
    # one epoch per grid index (frame at t_start wins over the init epoch)
    order = np.lexsort((-fr, ep))
    ep, fr = ep[order], fr[order]
    u = np.concatenate([[True], np.diff(ep) > 0])
    ep, fr = ep[u], fr[u]
    if ep[-1] != len(t_all) - 1:
        ep = np.append(ep, len(t_all) - 1)
        fr = np.append(fr, -1)
    # split long intervals with virtual epochs
    gaps = np.diff(ep)
    n_extra = np.maximum(np.ceil(gaps / max_steps).astype(int) - 1, 0)
    if n_extra.any():
        i = np.repeat(np.arange(len(gaps)), n_extra)            # the long interval of each virtual epoch
        m = np.arange(len(i)) - np.repeat(np.cumsum(n_extra) - n_extra, n_extra) + 1    # 1 … n_extra[i]
        extra = ep[i] + np.round(m * gaps[i] / (n_extra[i] + 1)).astype(int)
        ep_all = np.concatenate([ep, extra])
        fr_all = np.concatenate([fr, np.full(len(extra), -1)])
        order = np.argsort(ep_all, kind="stable")
        ep, fr = ep_all[order], fr_all[order]
    return Grid(t_all, g, a, cl, original, ep.astype(np.int64), fr.astype(np.int64))


def _right_jacobian(theta: np.ndarray) -> np.ndarray:
    """SO(3) right Jacobian, series to second order (|θ| per IMU step is < 0.1 rad)."""
    s = quat.skew(theta)
    return np.eye(3) - 0.5 * s + (s @ s) / 6.0


@dataclass
class Deltas:
    """Preintegrated deltas of each interval (C intervals), in the interval's start frame.

    Attributes: dt (C,); dR (C,3,3); dv, dp (C,3); J_Rg, J_vg, J_va, J_pg, J_pa (C,3,3) bias
    Jacobians; cov (C,9,9) covariance of the [δp, δv, δθ] deltas (start frame for p, v; end
    frame for θ); partial (optional) per grid sample: the deltas from the interval start,
    ``part_R (N,3,3)``, ``part_v``, ``part_p`` (N,3).
    """

    dt: np.ndarray
    dR: np.ndarray
    dv: np.ndarray
    dp: np.ndarray
    J_Rg: np.ndarray | None = None
    J_vg: np.ndarray | None = None
    J_va: np.ndarray | None = None
    J_pg: np.ndarray | None = None
    J_pa: np.ndarray | None = None
    cov: np.ndarray | None = None
    part_R: np.ndarray | None = None
    part_v: np.ndarray | None = None
    part_p: np.ndarray | None = None


def _step_covariance(S, Rk, dRs, fm, dt, qg_step, qa_step) -> np.ndarray:
    """One trapezoid step of the deltas' covariance ``S (A, 9, 9)`` (order ``[p, v, θ]``).

    ``Rk`` (A, 3, 3) the rotation delta so far, ``dRs`` the step's, ``fm`` (A, 3) the mean specific
    force in the step's start frame, ``dt`` (A, 1); ``qg_step`` (A,) the gyro noise variance of the
    step (PSD × h), ``qa_step`` (A,) the accelerometer PSD.
    """
    I3 = np.eye(3)
    X = -(Rk @ quat.skew(fm)) * dt[:, :, None]            # -ΔR [f]× dt
    Y = 0.5 * X * dt[:, :, None]
    A = np.zeros((len(S), 9, 9))
    A[:, 0:3, 0:3] = I3
    A[:, 0:3, 3:6] = I3 * dt[:, :, None]
    A[:, 0:3, 6:9] = Y
    A[:, 3:6, 3:6] = I3
    A[:, 3:6, 6:9] = X
    A[:, 6:9, 6:9] = np.transpose(dRs, (0, 2, 1))
    S = A @ S @ np.transpose(A, (0, 2, 1))
    qg = qg_step[:, None, None]
    qa = qa_step[:, None, None]
    d1, d2, d3 = dt[:, :, None], dt[:, :, None] ** 2, dt[:, :, None] ** 3
    S[:, 6:9, 6:9] += qg * I3
    S[:, 3:6, 3:6] += qa * d1 * I3
    S[:, 0:3, 3:6] += 0.5 * qa * d2 * I3
    S[:, 3:6, 0:3] += 0.5 * qa * d2 * I3
    S[:, 0:3, 0:3] += 0.25 * qa * d3 * I3
    return S


def _step_jacobians(active, theta, dRs, Rk, Rk1, f0, f1, dt, J_Rg, J_vg, J_va, J_pg, J_pa) -> None:
    """Bias Jacobians of the deltas through one trapezoid step (``a0 = ΔR_k f0``, ``a1 = ΔR_k dR f1``),
    updated in place for the ``active`` intervals."""
    Jr = _right_jacobian(theta)
    jrg = J_Rg[active]
    jvg = J_vg[active]
    jva = J_va[active]
    d1 = dt[:, :, None]
    jrg1 = np.transpose(dRs, (0, 2, 1)) @ jrg - Jr * d1
    A0 = -(Rk @ quat.skew(f0)) @ jrg                      # ∂a0/∂b_g
    A1 = -(Rk1 @ quat.skew(f1)) @ jrg1                    # ∂a1/∂b_g
    J_pa[active] += jva * d1 - d1 * d1 * (Rk / 3.0 + Rk1 / 6.0)
    J_pg[active] += jvg * d1 + d1 * d1 * (A0 / 3.0 + A1 / 6.0)
    J_va[active] = jva - 0.5 * d1 * (Rk + Rk1)
    J_vg[active] = jvg + 0.5 * d1 * (A0 + A1)
    J_Rg[active] = jrg1


def preintegrate(grid: Grid, bias_g, bias_a, q_gyro=None, q_accel=None, jacobians=True,
                 partial=False, compiled=True, rotation_only=False) -> Deltas:
    """Preintegrate the grid's IMU samples over every epoch interval.

    Parameters
    ----------
    grid : Grid
    bias_g, bias_a : ndarray (3,) or (C, 3)
        Gyro (rad/s) and accelerometer (m/s²) bias subtracted, per interval or for all.
    q_gyro, q_accel : ndarray (N-1,), optional
        White-noise power spectral density of each grid step ((rad/s)²/Hz, (m/s²)²/Hz); with
        them, the delta covariance is computed.
    jacobians : bool
        Compute the bias Jacobians.
    partial : bool
        Also return the deltas at every grid sample (for the IMU-rate output).
    compiled : bool
        One compiled pass over the intervals (:mod:`mocap.inertial._preintegration_kernel`); False:
        the numpy loop over the step index (the reference, same results to rounding).
    rotation_only : bool
        Compiled: only ``dR`` (and ``J_Rg``, ``part_R``) are computed, ``dv``, ``dp`` (and
        ``part_v``, ``part_p``) left zero, no other Jacobian, no covariance; ``grid.accel`` and
        ``bias_a`` unused (may be None).
    """
    if rotation_only and compiled:
        return _preintegrate_rotation(grid, bias_g, jacobians, partial)
    ep = grid.epochs
    C = len(ep) - 1
    steps = np.diff(ep)
    L = int(steps.max()) if C else 0
    N = len(grid.t)
    bias_g = np.broadcast_to(np.asarray(bias_g, float), (C, 3))
    bias_a = np.broadcast_to(np.asarray(bias_a, float), (C, 3))
    # per-sample bias: the bias of the interval the sample starts (last sample: last interval)
    owner = np.clip(np.searchsorted(ep, np.arange(N), side="right") - 1, 0, C - 1)
    gyro = grid.gyro - bias_g[owner]
    accel = grid.accel - bias_a[owner]
    theta = rotation_increments(grid.t, gyro)                                  # (N-1, 3)
    h = np.diff(grid.t)

    dR = np.broadcast_to(np.eye(3), (C, 3, 3)).copy()
    dv = np.zeros((C, 3))
    dp = np.zeros((C, 3))
    want_cov = q_gyro is not None
    if jacobians:
        J_Rg, J_vg, J_va, J_pg, J_pa = (np.zeros((C, 3, 3)) for _ in range(5))
    if want_cov:
        cov = np.zeros((C, 9, 9))
    if partial:
        part_R = np.broadcast_to(np.eye(3), (N, 3, 3)).copy()
        part_v = np.zeros((N, 3))
        part_p = np.zeros((N, 3))
    if compiled and C:
        empty = np.zeros((0, 3, 3))
        preintegrate_intervals(ep, h, theta, accel, q_gyro if want_cov else h, q_accel if want_cov else h, want_cov,
                               jacobians, partial, dR, dv, dp, *((J_Rg, J_vg, J_va, J_pg, J_pa) if jacobians else
                                                                 (empty,) * 5),
                               cov if want_cov else np.zeros((0, 9, 9)), part_R if partial else empty,
                               part_v if partial else dv[:0], part_p if partial else dp[:0])
    else:
        _preintegrate_steps(ep, steps, L, h, theta, accel, q_gyro, q_accel, dR, dv, dp,
                            (J_Rg, J_vg, J_va, J_pg, J_pa) if jacobians else None, cov if want_cov else None,
                            (part_R, part_v, part_p) if partial else None)
    out = Deltas(grid.t[ep[1:]] - grid.t[ep[:-1]], dR, dv, dp)
    if jacobians:
        out.J_Rg, out.J_vg, out.J_va, out.J_pg, out.J_pa = J_Rg, J_vg, J_va, J_pg, J_pa
    if want_cov:
        out.cov = cov
    if partial:
        out.part_R, out.part_v, out.part_p = part_R, part_v, part_p
    return out


def _preintegrate_rotation(grid: Grid, bias_g, jacobians, partial) -> Deltas:
    """:func:`preintegrate` with ``rotation_only`` (compiled): ``dR``, ``J_Rg``, ``part_R`` only."""
    ep = grid.epochs
    C, N = len(ep) - 1, len(grid.t)
    bias_g = np.asarray(bias_g, float)
    gyro = grid.gyro
    if bias_g.ndim == 2 or np.any(bias_g):
        owner = np.clip(np.searchsorted(ep, np.arange(N), side="right") - 1, 0, C - 1)
        gyro = gyro - np.broadcast_to(bias_g, (C, 3))[owner]
    theta = rotation_increments(grid.t, gyro)
    h = np.diff(grid.t)
    dR = np.broadcast_to(np.eye(3), (C, 3, 3)).copy()
    dv, dp = np.zeros((C, 3)), np.zeros((C, 3))
    empty = np.zeros((0, 3, 3))
    J_Rg = np.zeros((C, 3, 3)) if jacobians else empty
    part_R = np.broadcast_to(np.eye(3), (N, 3, 3)).copy() if partial else empty
    part_v, part_p = (np.zeros((N, 3)), np.zeros((N, 3))) if partial else (dv[:0], dp[:0])
    if C:
        preintegrate_intervals(ep, h, theta, np.zeros((0, 3)), h, h, False, jacobians, partial, dR, dv, dp, J_Rg,
                               empty, empty, empty, empty, np.zeros((0, 9, 9)), part_R, part_v, part_p)
    out = Deltas(grid.t[ep[1:]] - grid.t[ep[:-1]], dR, dv, dp, J_Rg=J_Rg if jacobians else None)
    if partial:
        out.part_R, out.part_v, out.part_p = part_R, part_v, part_p
    return out


def partial_deltas(grid: Grid, bias_g, bias_a, chunk: int = 4096):
    """:func:`preintegrate` with ``partial=True`` (no Jacobians, no covariance), ``chunk`` intervals
    at a time, for the IMU-rate output of a long session without (N, 3, 3) arrays.

    Yields ``(c0, c1, deltas)``: intervals ``c0 … c1-1``, ``deltas.part_*`` at the grid samples
    ``epochs[c0] … epochs[c1]`` (inclusive). Same values as one :func:`preintegrate` call.
    """
    return deltas_in_chunks(grid, bias_g, bias_a, chunk, partial=True)


def deltas_in_chunks(grid: Grid, bias_g, bias_a, chunk: int = 4096, q_gyro=None, q_accel=None,
                     jacobians=False, partial=False):
    """:func:`preintegrate` (compiled) ``chunk`` intervals at a time: yields ``(c0, c1, deltas)`` for
    intervals ``c0 … c1-1`` (``part_*`` at the samples ``epochs[c0] … epochs[c1]``), so a long session
    never holds the deltas, Jacobians and covariances of every interval at once."""
    ep = grid.epochs
    C = len(ep) - 1
    N = len(grid.t)
    bias_g = np.broadcast_to(np.asarray(bias_g, float), (C, 3))
    bias_a = np.broadcast_to(np.asarray(bias_a, float), (C, 3))
    want_cov = q_gyro is not None
    for c0 in range(0, C, chunk):
        c1 = min(c0 + chunk, C)
        a, b = ep[c0], ep[c1]
        n, m = c1 - c0, (b - a + 1) if partial else 0
        # the chunk's samples and the stencil's (one before, two after): same values as the whole grid
        s1 = min(b + 3, N)
        s0 = max(min(a - 1, s1 - 4), 0)
        owner = np.clip(np.searchsorted(ep, np.arange(s0, s1), side="right") - 1, 0, C - 1)
        accel = (grid.accel[s0:s1] - bias_a[owner])[a - s0:]
        theta = rotation_increments(grid.t[s0:s1], grid.gyro[s0:s1] - bias_g[owner])[a - s0:]
        h = np.diff(grid.t[a:b + 1])
        qg, qa = (q_gyro[a:b], q_accel[a:b]) if want_cov else (h, h)
        d = Deltas(grid.t[ep[c0 + 1:c1 + 1]] - grid.t[ep[c0:c1]], np.broadcast_to(np.eye(3), (n, 3, 3)).copy(),
                   np.zeros((n, 3)), np.zeros((n, 3)))
        jac = [np.zeros((n if jacobians else 0, 3, 3)) for _ in range(5)]
        cov = np.zeros((n if want_cov else 0, 9, 9))
        part = (np.broadcast_to(np.eye(3), (m, 3, 3)).copy(), np.zeros((m, 3)), np.zeros((m, 3)))
        preintegrate_intervals(ep[c0:c1 + 1] - a, h, theta[:b - a], accel[:b - a + 1], qg, qa, want_cov,
                               jacobians, partial, d.dR, d.dv, d.dp, *jac, cov, *part)
        if jacobians:
            d.J_Rg, d.J_vg, d.J_va, d.J_pg, d.J_pa = jac
        if want_cov:
            d.cov = cov
        if partial:
            d.part_R, d.part_v, d.part_p = part
        yield c0, c1, d


def _preintegrate_steps(ep, steps, L, h, theta, accel, q_gyro, q_accel, dR, dv, dp, jac, cov, part) -> None:
    """:func:`preintegrate`'s numpy loop over the step index (all intervals at once), in place."""
    base = ep[:-1]
    for s in range(L):
        active = np.nonzero(steps > s)[0]
        if len(active) == 0:
            break
        k = base[active] + s                       # grid step index (sample k → k+1)
        dt = h[k][:, None]
        dRs = quat.exp_matrix(theta[k])                 # (A,3,3)
        Rk = dR[active]
        f0, f1 = accel[k], accel[k + 1]
        fm = 0.5 * (f0 + np.einsum("aij,aj->ai", dRs, f1))       # start-of-step frame
        a0 = np.einsum("aij,aj->ai", Rk, f0)
        Rk1 = Rk @ dRs
        a1 = np.einsum("aij,aj->ai", Rk1, f1)
        if cov is not None:
            cov[active] = _step_covariance(cov[active], Rk, dRs, fm, dt, q_gyro[k] * h[k], q_accel[k])
        if jac is not None:
            _step_jacobians(active, theta[k], dRs, Rk, Rk1, f0, f1, dt, *jac)
        dp[active] += dv[active] * dt + dt * dt * (a0 / 3.0 + a1 / 6.0)
        dv[active] += 0.5 * dt * (a0 + a1)
        dR[active] = Rk1
        if part is not None:
            part[0][k + 1] = Rk1
            part[1][k + 1] = dv[active]
            part[2][k + 1] = dp[active]
