"""Filter initialisation: rest detection, first optical pose, resting accelerometer.

All states here are of the IMU point (world frame) with the sensor → world rotation, as used by
:mod:`mocap.fusion`.
"""
from __future__ import annotations

import numpy as np

from ..base import row_norms
from ..base import rotations as quat
from ._state import InitialState


def rest_mask(t, gyro, accel, g_norm, window=0.2, gyro_thr=0.25, accel_thr=0.6, accel_std=0.15) -> np.ndarray:
    """Samples (N,) where the sensor is at rest over a centred ``window`` (s).

    At rest the gyro reads only its bias (a few °/s at most) and the accelerometer ``|g|`` plus
    bias and noise, steadily. The times enter only through the window's length in samples, so a
    time-offset or clock-drift correction of ``t`` leaves the mask as it is: :func:`mocap.fusion.fuse`
    computes it once per gyro and accelerometer stream and passes it on (``rest=``).
    """
    t = np.asarray(t, float)
    n = len(t)
    if n < 3:
        return np.zeros(n, bool)
    rate = (n - 1) / max(t[-1] - t[0], 1e-9)
    w = max(int(round(window * rate)), 3)
    an = row_norms(accel)
    gn = row_norms(gyro)

    lo = np.clip(np.arange(n) - w // 2, 0, n)
    hi = np.clip(np.arange(n) + w // 2 + 1, 0, n)
    count = hi - lo

    def moving(x):
        c = np.concatenate([[0.0], np.cumsum(x)])
        return (c[hi] - c[lo]) / count

    m = moving(an)
    s = np.sqrt(np.maximum(moving(an * an) - m * m, 0.0))
    gmax = moving(gn)
    return (np.abs(m - g_norm) < accel_thr) & (s < accel_std) & (gmax < gyro_thr)


def _run_containing(mask, i):
    """[a, b) bounds of the True run of ``mask`` containing index ``i`` (empty if mask[i] False)."""
    if not mask[i]:
        return i, i
    falses = np.flatnonzero(~mask)
    a = falses[falses < i]
    b = falses[falses > i]
    return (int(a[-1]) + 1 if len(a) else 0), (int(b[0]) if len(b) else len(mask))


def tilt_from_accel(f_mean, gravity) -> np.ndarray:
    """Sensor → world rotation (3, 3) aligning the resting specific force with ``-gravity`` (yaw 0)."""
    up_s = f_mean / np.linalg.norm(f_mean)
    up_w = -np.asarray(gravity, float) / np.linalg.norm(gravity)
    v = np.cross(up_s, up_w)
    s, c = np.linalg.norm(v), float(up_s @ up_w)
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    return quat.to_matrix(quat.exp(v / s * np.arctan2(s, c)))


def initial_state(t_imu, gyro, accel, obs, paddle, gravity, gyro_bias_sigma, accel_bias_sigma,
                  pos_sigma=3e-3, rot_sigma=np.deg2rad(2.0), rest=None) -> tuple:
    """Initial IMU-point state and covariance.

    The filter starts at the first optical frame with a pose (or at the first IMU sample when
    there is none). If the sensor rests there, the gyro bias is the resting gyro mean, the
    accelerometer bias the resting specific force minus gravity seen through the optical
    orientation, the velocity zero and the pose the mean optical pose of the rest; otherwise the
    biases start at zero (with their prior spread) and the velocity is the optical finite
    difference. Without optical data the orientation comes from the resting accelerometer (tilt;
    yaw 0) and the position is the origin. ``rest`` (N,) bool: :func:`rest_mask` of these samples
    when the caller has it (computed here otherwise).

    Returns
    -------
    (InitialState, info dict)
    """
    g = np.asarray(gravity, float)
    g_norm = float(np.linalg.norm(g))
    R_ps = quat.to_matrix(np.asarray(paddle.imu_quaternion, float))
    r_p = np.asarray(paddle.imu_position, float)
    rest = rest_mask(t_imu, gyro, accel, g_norm) if rest is None else rest
    info = {}
    ok = None
    if obs is not None:
        ok = np.flatnonzero(np.asarray(obs.pose_ok, bool) & np.isfinite(obs.p).all(1)
                            & np.isfinite(obs.q).all(1) & (obs.t >= t_imu[0]) & (obs.t <= t_imu[-1]))
    if ok is not None and len(ok):
        f0 = ok[0]
        t0 = float(obs.t[f0])
        i0 = int(np.clip(np.searchsorted(t_imu, t0), 0, len(t_imu) - 1))
        a, b = _run_containing(rest, i0)
        at_rest = b - a >= 20
        if at_rest:
            t_a, t_b = t_imu[a], t_imu[b - 1]
            frames = ok[(obs.t[ok] >= t0) & (obs.t[ok] <= t_b)]
            p_wp = np.mean(obs.p[frames], axis=0)
            q_mean = quat.make_continuous(obs.q[frames]).mean(axis=0)
            R_wp = quat.to_matrix(quat.normalize(q_mean))
            sel = slice(a, b)
            bg = gyro[sel].mean(axis=0)
            R_ws = R_wp @ R_ps
            ba = accel[sel].mean(axis=0) - R_ws.T @ (-g)
            v_wp = np.zeros(3)
            sig_v = 0.02
            sig_bg = max(0.1 * gyro_bias_sigma, np.deg2rad(0.05))
            sig_ba = max(min(accel_bias_sigma, g_norm * rot_sigma * 2), 0.02)
            info["rest_s"] = float(t_b - t_a)
        else:
            p_wp = obs.p[f0]
            R_wp = quat.to_matrix(obs.q[f0])
            R_ws = R_wp @ R_ps
            nxt = ok[1:3]
            if len(nxt) and obs.t[nxt[0]] - t0 < 0.1:
                v_wp = (obs.p[nxt[0]] - p_wp) / (obs.t[nxt[0]] - t0)
            else:
                v_wp = np.zeros(3)
            bg, ba = np.zeros(3), np.zeros(3)
            sig_v, sig_bg, sig_ba = 0.5, gyro_bias_sigma, accel_bias_sigma
            info["rest_s"] = 0.0
        w0 = R_ws @ (gyro[i0] - bg)
        lever = R_wp @ r_p
        p = p_wp + lever
        v = v_wp + np.cross(w0, lever)
    else:
        t0 = float(t_imu[0])
        a, b = _run_containing(rest, 0)
        sel = slice(a, b) if b - a >= 20 else slice(0, min(len(t_imu), 20))
        f_mean = accel[sel].mean(axis=0)
        R_ws = tilt_from_accel(f_mean, g)
        bg = gyro[sel].mean(axis=0) if b - a >= 20 else np.zeros(3)
        ba = np.zeros(3)
        p, v = R_ws @ (R_ps.T @ r_p), np.zeros(3)   # paddle origin at the world origin
        sig_v, sig_bg, sig_ba = 0.05, gyro_bias_sigma, accel_bias_sigma
        info["rest_s"] = float(t_imu[b - 1] - t_imu[a]) if b > a else 0.0
    # error-state order of mocap.fusion: [δp, δθ, δb_g, δb_a, δv]
    P = np.diag(np.concatenate([np.full(3, pos_sigma**2), np.full(3, rot_sigma**2), np.full(3, sig_bg**2),
                                np.full(3, sig_ba**2), np.full(3, sig_v**2)]))
    info["t0"] = t0
    return InitialState(t0, p, v, R_ws, bg, ba, P), info
