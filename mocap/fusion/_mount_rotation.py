"""Mount-rotation estimation: the IMU's sensor → paddle rotation from gyro and optical rotations.

For consecutive optical poses ``a, b`` the rotation between them in the paddle frame,
``θ_p = log(q_aᵀ q_b)``, and the integrated gyro over the same interval in the sensor frame,
``θ_s = ∫ ω dt``, obey ``θ_p ≈ R_ps θ_s`` (to first order in the frame interval). ``R_ps`` is the
least-squares rotation of Wahba's problem (Kabsch: SVD of ``Σ θ_p θ_sᵀ``), any rotation, not a
small correction; pairs beyond 5 median residuals are dropped and the fit repeated. The pairs are frames 1, 2, 4, ... 32 intervals apart (the gyro preintegrated between them), so the axes vary; a gyro bias is fitted from the residuals and the fit repeated. It is
identified when enough pairs rotate about at least two axes (the second singular value is not
small against the first); its uncertainty is a delete-one-block jackknife.
"""
from __future__ import annotations

import numpy as np

from ..base import rotations as quat
from ..inertial import build_grid, preintegrate
from ._robust import jackknife_covariance


def _kabsch(th_p, th_s) -> tuple:
    """Rotation ``R`` minimising ``Σ |θ_p − R θ_s|²`` and the singular values of ``Σ θ_p θ_sᵀ``."""
    H = th_p.T @ th_s
    U, S, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt, S


def _fit(th_p, th_s):
    R, S = _kabsch(th_p, th_s)
    r = np.linalg.norm(th_p - th_s @ R.T, axis=1)
    keep = r <= 5 * np.median(r) + 1e-12
    R, S = _kabsch(th_p[keep], th_s[keep])
    return R, S, keep


def _frame_rotations(t_imu, gyro, obs, max_gap, levels):
    """Optical frames' relative rotations over spans of 1, 2, 4, ... frame intervals, in the paddle
    frame (from the optical poses) and the sensor frame (the gyro, preintegrated, zero bias).

    Returns (Q_p, Q_s, h): (P, 3, 3), (P, 3, 3) and the spans (P,) s; and a function giving ``Q_s``
    again for a gyro bias (3,).
    """
    ok = np.flatnonzero(np.asarray(obs.pose_ok, bool) & np.isfinite(obs.q).all(1)
                        & (obs.t >= t_imu[0]) & (obs.t <= t_imu[-1]))
    if len(ok) < 3:
        return None
    tf = np.asarray(obs.t, float)[ok]
    rate = (len(t_imu) - 1) / (t_imu[-1] - t_imu[0])
    grid = build_grid(t_imu, gyro, gyro, np.zeros(len(t_imu), bool), tf, tf[0], int(np.ceil(max_gap * rate)) + 2)
    fr = grid.epoch_frame
    Rp = quat.to_matrix(np.asarray(obs.q, float)[ok])
    dt = np.diff(grid.t[grid.epochs])
    valid0 = (fr[:-1] >= 0) & (fr[1:] >= 0) & (dt <= max_gap)

    def sensor(bias):
        dR = preintegrate(grid, np.broadcast_to(bias, (len(dt), 3)), np.zeros((len(dt), 3)), jacobians=False).dR
        Rs, valid, out = dR, valid0, []
        for j in range(levels):
            n = 1 << j
            if j:
                half = n >> 1
                Rs = Rs[:-half] @ Rs[half:]
                valid = valid[:-half] & valid[half:]
            out.append((np.flatnonzero(valid), n, Rs[valid]))
        return out

    spans = sensor(np.zeros(3))
    a = np.concatenate([i for i, _, _ in spans])
    b = np.concatenate([i + n for i, n, _ in spans])
    Q_p = np.swapaxes(Rp[fr[a]], 1, 2) @ Rp[fr[b]]
    return Q_p, lambda bias: np.concatenate([R for _, _, R in sensor(bias)]), tf[fr[b]] - tf[fr[a]]


def estimate_mount_rotation(t_imu, gyro, obs, stated_q, min_angle=0.02, max_angle=2.5, max_gap=0.1, levels=6,
                            min_pairs=100, blocks=10, min_spread=0.005, iterations=2) -> dict:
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
    min_spread : float
        Second singular value over the first below this: the rotation axes are too alike (not
        identified).
    iterations : int
        Rounds of gyro-bias estimation (from the residuals) and refit.

    Returns
    -------
    dict
        ``quaternion_estimated`` (4,) sensor → paddle, ``quaternion_stated``, ``angle_deg`` the
        rotation between them, ``sigma_deg`` (jackknife, per axis of the difference),
        ``gyro_bias_rad_s`` (sensor frame), ``pairs``, ``spread``, ``rms_rad`` /
        ``rms_rad_stated`` (residual per pair with the estimate / the stated mount), ``identified``.
    """
    t_imu = np.asarray(t_imu, float)
    gyro = np.asarray(gyro, float)
    stated_q = np.asarray(stated_q, float)
    out = {"quaternion_stated": stated_q, "pairs": 0, "identified": False}
    rel = _frame_rotations(t_imu, gyro, obs, max_gap, levels)
    if rel is None:
        return out
    Q_p, sensor, h = rel
    th_p = quat.log(quat.from_matrix(Q_p))
    bias = np.zeros(3)
    for it in range(iterations + 1):
        th_s = quat.log(quat.from_matrix(sensor(bias)))
        sel = ((np.linalg.norm(th_s, axis=1) >= min_angle) & (np.linalg.norm(th_s, axis=1) <= max_angle)
               & (np.linalg.norm(th_p, axis=1) <= max_angle))
        if sel.sum() < max(min_pairs, 10 * blocks):
            out["pairs"] = int(sel.sum())
            return out
        R, S, used = _fit(th_p[sel], th_s[sel])
        if it < iterations:     # residual ≈ R b h: the gyro bias (sensor frame), least squares
            e = (th_p[sel] - th_s[sel] @ R.T)[used] @ R
            hh = h[sel][used]
            bias = bias - (hh @ e) / (hh @ hh)
    th_p, th_s = th_p[sel], th_s[sel]
    out["pairs"] = int(len(th_p))
    R_stated = quat.to_matrix(stated_q)
    diff = quat.log(quat.from_matrix(R_stated.T @ R))                # paddle ← sensor error, sensor frame
    cov = jackknife_covariance(lambda k: quat.log(quat.from_matrix(R.T @ _fit(th_p[k], th_s[k])[0])),
                               len(th_p), blocks)
    rms = lambda M: float(np.sqrt(np.mean(np.sum((th_p[used] - th_s[used] @ M.T) ** 2, axis=1))))
    spread = float(S[1] / S[0]) if S[0] > 0 else 0.0
    out.update({"quaternion_estimated": quat.from_matrix(R), "angle_deg": float(np.rad2deg(np.linalg.norm(diff))),
                "sigma_deg": np.rad2deg(np.sqrt(np.diag(cov))), "gyro_bias_rad_s": bias, "spread": spread,
                "rms_rad": rms(R), "rms_rad_stated": rms(R_stated), "identified": bool(spread >= min_spread)})
    return out
