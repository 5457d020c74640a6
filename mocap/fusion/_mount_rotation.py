"""Mount-rotation estimation: the IMU's sensor → paddle rotation from gyro and optical rotations.

For consecutive optical poses ``a, b`` the rotation between them in the paddle frame,
``θ_p = log(q_aᵀ q_b)``, and the integrated gyro over the same interval in the sensor frame,
``θ_s = ∫ ω dt``, obey ``θ_p ≈ R_ps θ_s`` (to first order in the frame interval). ``R_ps`` is the
least-squares rotation of Wahba's problem (Kabsch: SVD of ``Σ θ_p θ_sᵀ``), any rotation, not a
small correction; pairs beyond 5 median residuals are dropped and the fit repeated. The pairs are
frames 1, 2, 4, ... 32 intervals apart (the gyro preintegrated between them, for the rotation only),
so the axes vary; a gyro bias is fitted from the residuals and the fit repeated (the gyro is
preintegrated once: the bias enters each frame interval's rotation to first order, ``ΔR Exp(J_Rg b)``
(the preintegration's bias Jacobian),
and the spans are composed again, as quaternions). It is
identified when enough pairs rotate about at least two axes (the second singular value is not
small against the first); its uncertainty is a delete-one-block jackknife over blocks of the session's
time (by rank updates of the correlation, the whole fit's outliers held), and session.json's rotation
is tested against it (Hotelling's T², F(3, blocks − 3)) and by how much better the fits without each
block predict that block's pairs than session.json's rotation does (the held-out gain; the lever arm's
and gyro scale's test, :func:`mocap.fusion._robust.held_out_test`).
"""
from __future__ import annotations

import numpy as np

from ..base import rotations as quat
from ..inertial import build_grid, preintegrate
from ._robust import block_test, jackknife_spread


def _kabsch(th_p, th_s) -> tuple:
    """Rotation ``R`` minimising ``Σ |θ_p − R θ_s|²`` and the singular values of ``Σ θ_p θ_sᵀ``."""
    return _rotation_of(th_p.T @ th_s)


def _rotation_of(H) -> tuple:
    """Kabsch's rotation of the correlation ``H = Σ θ_p θ_sᵀ`` (3, 3) and its singular values."""
    U, S, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt, S


def _norms(v) -> np.ndarray:
    """Row norms (P,) of ``v`` (P, 3)."""
    return np.sqrt(np.einsum("ij,ij->i", v, v))


def _fit(th_p, th_s):
    """Kabsch fit of the pairs (P, 3), refit without those beyond 5 median residuals: the rotation,
    its singular values, the pairs kept (P,) bool and their ``th_p``, ``th_s`` (K, 3)."""
    R, S = _kabsch(th_p, th_s)
    r = _norms(th_p - th_s @ R.T)
    keep = r <= 5 * np.median(r) + 1e-12
    tp, ts = th_p[keep], th_s[keep]
    R, S = _kabsch(tp, ts)
    return R, S, keep, tp, ts


def _block_test(tp, ts, t0, R, R_stated, blocks) -> dict:
    """Delete-one-block jackknife of the fitted rotation ``R`` over ``blocks`` blocks of the pairs in
    time (``t0`` (K,) each pair's first frame time, s; every span level of a stretch of the session in
    the same block: the levels share their frames, so blocks of one level each would be correlated and
    the spread too small), by rank updates: each block's correlation subtracted from the whole's, the
    outliers of the whole fit held (``tp``, ``ts`` (K, 3) the pairs it used).

    Returns ``cov`` (3, 3) of the rotation vector of ``Rᵀ R_b`` (sensor frame), Hotelling's ``chi2``
    of session.json's rotation ``R_stated`` against it with its ``p_value`` (F(3, blocks − 3),
    :func:`mocap.fusion.jackknife_p_value`), and the ``held_out_gain`` (rad²): the squared residuals of
    each block's pairs predicted with ``R_stated`` minus with the fit that left the block out
    (``2 tr((R_b − R_stated)ᵀ H_b)``), summed, with its standard error ``held_out_gain_sigma``.
    """
    order = np.argsort(t0, kind="stable")
    edges = np.linspace(0, len(order), blocks + 1).astype(int)[:-1]
    H_b = np.add.reduceat(tp[order][:, :, None] * ts[order][:, None, :], edges, axis=0)
    U, _, Vt = np.linalg.svd(H_b.sum(axis=0) - H_b)                # Kabsch of every block left out at once
    U[:, :, 2] *= np.sign(np.linalg.det(U @ Vt))[:, None]
    R_b = U @ Vt
    cov = jackknife_spread(quat.log(quat.from_matrix(R.T @ R_b)))
    gains = 2.0 * np.einsum("bij,bij->b", R_b - R_stated, H_b)
    return block_test(quat.log(quat.from_matrix(R_stated.T @ R)), cov, gains)


def _interval_grids(t_imu, gyro, tf, max_gap, chunk) -> list:
    """The preintegration grids of the frame intervals ``chunk`` frames at a time (each block's own
    grid: memory follows the block, not the session; same values as one grid over the session),
    built once for every gyro bias :func:`_interval_rotations` is asked for.

    Returns ``[(k, grid, both, short)]`` per block: the frame intervals ``k`` it gives, its grid
    (no ``accel``: preintegrated for the rotation only), the indices of its epoch intervals they are (consecutive
    frames, no virtual epoch between) and whether each is no longer than ``max_gap``.
    """
    rate = (len(t_imu) - 1) / (t_imu[-1] - t_imu[0])
    max_steps = int(np.ceil(max_gap * rate)) + 2
    F = len(tf)
    out = []
    for f0 in range(0, F - 1, chunk):
        f1 = min(f0 + chunk, F - 1)                # frames f0 … f1, intervals f0 … f1-1
        i0 = max(int(np.searchsorted(t_imu, tf[f0])) - 3, 0)            # the stencils' samples around
        i1 = min(int(np.searchsorted(t_imu, tf[f1], side="right")) + 3, len(t_imu))
        sub = slice(i0, i1)
        grid = build_grid(t_imu[sub], gyro[sub], None, np.zeros(i1 - i0, bool), tf[f0:f1 + 1], tf[f0], max_steps)
        fr, ep = grid.epoch_frame, grid.epochs
        both = (fr[:-1] >= 0) & (fr[1:] >= 0)      # consecutive frames, no virtual epoch between
        short = (grid.t[ep[1:]] - grid.t[ep[:-1]])[both] <= max_gap
        out.append((fr[:-1][both] + f0, grid, np.flatnonzero(both), short))
    return out


def _interval_rotations(grids, F):
    """Gyro rotation between consecutive frames (F frames) in the sensor frame, preintegrated
    without a gyro bias over the grids of :func:`_interval_grids`, and its bias Jacobian.

    Returns (dR, J, valid): (F-1, 3, 3) (identity on the invalid ones); (F-1, 3, 3) s, with
    ``dR(b) ≈ dR Exp(J b)`` for a gyro bias ``b`` (3,) rad/s; (F-1,) bool, an interval being valid
    when no longer than the grids' ``max_gap`` and not split by a virtual epoch.
    """
    dR = np.broadcast_to(np.eye(3), (F - 1, 3, 3)).copy()
    J = np.zeros((F - 1, 3, 3))
    valid = np.zeros(F - 1, bool)
    for k, grid, both, short in grids:
        d = preintegrate(grid, np.zeros(3), None, jacobians=True, rotation_only=True)
        dR[k] = np.take(d.dR, both, axis=0)
        J[k] = np.take(d.J_Rg, both, axis=0)
        valid[k] = short
    return dR, J, valid


def _span_starts(valid, levels) -> list:
    """First frames (P_j,) of the valid spans of 1, 2, 4, ... ``2^(levels-1)`` frame intervals, per
    level, from the validity (C,) of single intervals (a span is valid when all its intervals are)."""
    out = []
    for j in range(levels):
        if j:
            half = 1 << (j - 1)
            valid = valid[:-half] & valid[half:]
        out.append(np.flatnonzero(valid))
    return out


def _span_rotations(dq, starts) -> np.ndarray:
    """Rotations (P, 4) over the spans of :func:`_span_starts` (level after level) from those of
    single intervals ``dq`` (C, 4), composed by doubling."""
    out = np.empty((sum(map(len, starts)), 4))
    qs, o = dq, 0
    for j, first in enumerate(starts):
        dst = out[o:o + len(first)]
        if j == len(starts) - 1 and j:          # the last level: only its valid spans
            half = 1 << (j - 1)
            dst[:] = quat.multiply(np.take(qs, first, axis=0), np.take(qs, first + half, axis=0))
        else:
            if j:
                half = 1 << (j - 1)
                qs = quat.multiply(qs[:-half], qs[half:])
            np.take(qs, first, axis=0, out=dst)      # a row gather (qs[valid] is slower)
        o += len(first)
    return out


def _vectors(q) -> np.ndarray:
    """Rotation vectors (P, 3) rad, angle in [0, π], of quaternions ``q`` (P, 4) (either sign, unit
    to rounding)."""
    u = q[:, 1:]
    s = _norms(u)
    scale = np.arctan2(s, np.abs(q[:, 0]))
    scale *= 2.0 / np.maximum(s, 1e-300)             # → 2 / |w| as s → 0 (u = 0 gives 0)
    return u * np.copysign(scale, q[:, 0])[:, None]


def _frame_rotations(t_imu, gyro, obs, max_gap, levels, chunk=8192):
    """Optical frames' relative rotations over spans of 1, 2, 4, ... frame intervals, as rotation
    vectors: in the paddle frame (from the optical poses) and the sensor frame (the gyro,
    preintegrated between the frames, ``chunk`` frames at a time, once: a gyro bias enters each
    frame interval's rotation to first order, ``≈ 1e-3 rad``, and the spans are composed again).

    Returns (th_p, sensor, h, t0): (P, 3) rad, a function giving the sensor-frame ``th_s`` (P, 3) for
    a gyro bias (3,), the spans (P,) s and their first frames' times (P,) s; no (P, 3, 3) array of
    all pairs is held.
    """
    ok = np.flatnonzero(np.asarray(obs.pose_ok, bool) & np.isfinite(obs.q).all(1)
                        & (obs.t >= t_imu[0]) & (obs.t <= t_imu[-1]))
    if len(ok) < 3:
        return None
    tf = np.asarray(obs.t, float)[ok]
    qp = quat.normalize(np.asarray(obs.q, float)[ok])
    dR, J, valid = _interval_rotations(_interval_grids(t_imu, gyro, tf, max_gap, chunk), len(tf))
    dq = quat.from_matrix(dR)
    J = J.reshape(-1, 3)
    del dR
    starts = _span_starts(valid, levels)
    th_s0 = _vectors(_span_rotations(dq, starts))

    def sensor(bias):
        return th_s0 if not np.any(bias) else _vectors(_span_rotations(quat.multiply(dq, quat.exp(
            (J @ bias).reshape(-1, 3))), starts))

    a = np.concatenate(starts)
    b = a + np.repeat(1 << np.arange(levels), list(map(len, starts)))
    th_p = _vectors(quat.multiply(quat.conjugate(np.take(qp, a, axis=0)), np.take(qp, b, axis=0)))
    return th_p, sensor, tf[b] - tf[a], tf[a]


def estimate_mount_rotation(t_imu, gyro, obs, stated_q, min_angle=0.02, max_angle=2.5, max_gap=0.1, levels=6,
                            min_pairs=100, blocks=20, min_spread=0.005, iterations=2, chunk=8192) -> dict:
    """Estimate the sensor → paddle rotation from gyro and optical orientations.

    Parameters
    ----------
    t_imu : ndarray (N,)
        IMU times on the optical clock (s). gyro (N, 3) rad/s, sensor frame.
    obs : OpticalObservations-like
        Uses ``t``, ``q`` (paddle → world), ``pose_ok``.
    stated_q : ndarray (4,)
        The session's ``paddle.imu.quaternion`` (sensor → paddle).
    min_angle, max_angle : float
        Only relative rotations of this size (rad) are used.
    max_gap : float
        Longest frame interval (s) inside a span.
    levels : int
        Spans of 1, 2, ..., 2^(levels-1) frame intervals (longer spans turn about more varied axes).
    min_pairs : int
        Fewer pairs: not identified.
    blocks : int
        Jackknife blocks (contiguous in time, every span level of a stretch in the same block), at
        least 12 (four times the parameters). With blocks of one span level each (the pairs in their
        order) the levels' shared frames made the blocks correlated: the sigma came out 2-4 times too
        small on fault-free simulated sessions (0.56° off at a sigma of 0.05°).
    min_spread : float
        Second singular value over the first below this: the rotation axes are too alike (not
        identified).
    iterations : int
        Rounds of gyro-bias estimation (from the residuals) and refit.
    chunk : int
        Frames preintegrated at a time (memory follows it, not the session; same result).

    Returns
    -------
    dict
        ``quaternion_estimated`` (4,) sensor → paddle, ``quaternion_stated``, ``angle_deg`` the
        rotation between them, ``sigma_deg`` (jackknife, per axis of the difference),
        ``gyro_bias_rad_s`` (sensor frame), ``pairs``, ``spread``, ``rms_rad`` /
        ``rms_rad_stated`` (residual per pair with the estimate / the stated mount), ``chi2``,
        ``p_value``, ``held_out_gain``, ``held_out_gain_sigma`` (:func:`_block_test`), ``identified``.
    """
    t_imu = np.asarray(t_imu, float)
    gyro = np.asarray(gyro, float)
    stated_q = np.asarray(stated_q, float)
    out = {"quaternion_stated": stated_q, "pairs": 0, "identified": False}
    rel = _frame_rotations(t_imu, gyro, obs, max_gap, levels, chunk)
    if rel is None:
        return out
    th_p_all, sensor, h, t0 = rel
    small_p = _norms(th_p_all) <= max_angle
    bias = np.zeros(3)
    for it in range(iterations + 1):
        th_s = sensor(bias)
        n_s = _norms(th_s)
        sel = np.flatnonzero((n_s >= min_angle) & (n_s <= max_angle) & small_p)
        if len(sel) < max(min_pairs, 10 * blocks):
            out["pairs"] = int(len(sel))
            return out
        th_p, th_s = np.take(th_p_all, sel, axis=0), np.take(th_s, sel, axis=0)
        R, S, used, tp, ts = _fit(th_p, th_s)
        if it < iterations:     # residual ≈ R b h: the gyro bias (sensor frame), least squares
            e = (tp - ts @ R.T) @ R
            hh = h[sel][used]
            bias = bias - (hh @ e) / (hh @ hh)
    out["pairs"] = int(len(th_p))
    R_stated = quat.to_matrix(stated_q)
    diff = quat.log(quat.from_matrix(R_stated.T @ R))                # paddle ← sensor error, sensor frame
    test = _block_test(tp, ts, t0[sel][used], R, R_stated, blocks)
    cov = test.pop("cov")
    H, n2 = tp.T @ ts, float(np.einsum("ij,ij->", tp, tp) + np.einsum("ij,ij->", ts, ts))
    # Σ |θ_p − M θ_s|² = Σ |θ_p|² + Σ |θ_s|² − 2 tr(Mᵀ H) for a rotation M
    rms = lambda M: float(np.sqrt(max(n2 - 2.0 * np.sum(M * H), 0.0) / len(tp)))
    spread = float(S[1] / S[0]) if S[0] > 0 else 0.0
    out.update({"quaternion_estimated": quat.from_matrix(R), "angle_deg": float(np.rad2deg(np.linalg.norm(diff))),
                "sigma_deg": np.rad2deg(np.sqrt(np.diag(cov))), "gyro_bias_rad_s": bias, "spread": spread,
                "rms_rad": rms(R), "rms_rad_stated": rms(R_stated), **test, "identified": bool(spread >= min_spread)})
    return out


def prefilter_correction_message(est) -> str:
    """The warning text of a mount rotation corrected from :func:`estimate_mount_rotation`'s ``est``."""
    return (f"the IMU mount rotation in session.json (paddle.imu.quaternion {np.round(est['quaternion_stated'], 4).tolist()}) "
            f"disagrees with the data by {est['angle_deg']:.1f} ± {np.max(est['sigma_deg']):.1f} deg; used the estimate "
            f"{np.round(est['quaternion_estimated'], 4).tolist()}")
