"""Mount-rotation estimation: the IMU's sensor → paddle rotation from gyro and optical rotations.

For consecutive optical poses ``a, b`` the rotation between them in the paddle frame,
``θ_p = log(q_aᵀ q_b)``, and the integrated gyro over the same interval in the sensor frame,
``θ_s = ∫ ω dt``, obey ``θ_p ≈ R_ps θ_s`` (to first order in the frame interval). ``R_ps`` is the
least-squares rotation of Wahba's problem (Kabsch: SVD of ``Σ θ_p θ_sᵀ``), any rotation, not a
small correction; pairs beyond 5 median residuals are dropped and the fit repeated. It is
identified when enough pairs rotate about at least two axes (the second singular value is not
small against the first); its uncertainty is a delete-one-block jackknife.
"""
from __future__ import annotations

import numpy as np

from ..base import rotations as quat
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


def estimate_mount_rotation(t_imu, gyro, obs, stated_q, min_angle=0.02, max_gap=0.1, min_pairs=100, blocks=10,
                            min_spread=0.02) -> dict:
    """Estimate the sensor → paddle rotation from gyro and optical orientations.

    Parameters
    ----------
    t_imu : ndarray (N,)
        IMU times on the optical clock (s). gyro (N, 3) rad/s, sensor frame.
    obs : OpticalObservations-like
        Uses ``t``, ``q`` (paddle → world), ``pose_ok``.
    stated_q : ndarray (4,)
        The session's ``paddle.imu.quaternion`` (sensor → paddle).
    min_angle : float
        Only pairs rotating at least this much (rad) are used.
    min_pairs : int
        Fewer pairs: not identified.
    min_spread : float
        Second singular value over the first below this: the rotation axes are too alike (not
        identified).

    Returns
    -------
    dict
        ``quaternion_estimated`` (4,) sensor → paddle, ``quaternion_stated``, ``angle_deg`` the
        rotation between them, ``sigma_deg`` (jackknife, per axis of the difference),
        ``pairs``, ``spread``, ``rms_rad`` / ``rms_rad_stated`` (residual per pair with the
        estimate / the stated mount), ``identified``.
    """
    t_imu = np.asarray(t_imu, float)
    gyro = np.asarray(gyro, float)
    stated_q = np.asarray(stated_q, float)
    out = {"quaternion_stated": stated_q, "pairs": 0, "identified": False}
    ok = np.flatnonzero(np.asarray(obs.pose_ok, bool) & np.isfinite(obs.q).all(1)
                        & (obs.t >= t_imu[0]) & (obs.t <= t_imu[-1]))
    if len(ok) < 3:
        return out
    a, b = ok[:-1], ok[1:]
    keep = (obs.t[b] - obs.t[a]) <= max_gap
    a, b = a[keep], b[keep]
    th_p = quat.log(quat.multiply(quat.conjugate(obs.q[a]), obs.q[b]))
    G = np.vstack([np.zeros(3), np.cumsum(0.5 * (gyro[1:] + gyro[:-1]) * np.diff(t_imu)[:, None], axis=0)])
    th_s = np.column_stack([np.interp(obs.t[b], t_imu, G[:, k]) - np.interp(obs.t[a], t_imu, G[:, k])
                            for k in range(3)])
    sel = np.linalg.norm(th_s, axis=1) >= min_angle
    th_p, th_s = th_p[sel], th_s[sel]
    out["pairs"] = int(len(th_p))
    if len(th_p) < max(min_pairs, 10 * blocks):
        return out
    R, S, used = _fit(th_p, th_s)
    R_stated = quat.to_matrix(stated_q)
    diff = quat.log(quat.from_matrix(R_stated.T @ R))                # paddle ← sensor error, sensor frame
    cov = jackknife_covariance(lambda k: quat.log(quat.from_matrix(R.T @ _fit(th_p[k], th_s[k])[0])),
                               len(th_p), blocks)
    rms = lambda M: float(np.sqrt(np.mean(np.sum((th_p[used] - th_s[used] @ M.T) ** 2, axis=1))))
    spread = float(S[1] / S[0]) if S[0] > 0 else 0.0
    out.update({"quaternion_estimated": quat.from_matrix(R), "angle_deg": float(np.rad2deg(np.linalg.norm(diff))),
                "sigma_deg": np.rad2deg(np.sqrt(np.diag(cov))), "spread": spread, "rms_rad": rms(R),
                "rms_rad_stated": rms(R_stated), "identified": bool(spread >= min_spread)})
    return out
