"""Time-offset estimation: the offset between the IMU clock and the optical clock.

An IMU stamps each sample with some latency (internal filtering, transport), so its samples
belong to slightly different instants than their time stamps on the common clock. The offset
``d`` (true time = stamp + d) is found by comparing, for consecutive optical poses, the rotation
angle between them with the angle of the gyro rate integrated over the same interval shifted by
``d`` (least squares over a grid of offsets, refined by a parabola).
"""
from __future__ import annotations

import numpy as np

from ..base import rotations as quat


def estimate_time_offset(t_imu, gyro, obs, max_offset=0.05, min_angle=0.05, max_gap=0.1) -> dict:
    """Estimate the IMU time offset from gyro and optical orientations.

    Parameters
    ----------
    t_imu : ndarray (N,)
        IMU stamps (s). gyro (N, 3) rad/s, sensor frame.
    obs : OpticalObservations-like
        Uses ``t``, ``q``, ``pose_ok``.
    max_offset : float
        Search range ±``max_offset`` (s).
    min_angle : float
        Only frame pairs rotating at least this much (rad) carry timing information.
    max_gap : float
        Longest frame pair interval used (s).

    Returns
    -------
    dict
        ``offset_s`` (true time = stamp + offset; 0 when not identifiable), ``pairs`` used,
        ``rms_rad`` residual at the optimum and ``rms_rad_at_zero``.
    """
    ok = np.flatnonzero(np.asarray(obs.pose_ok, bool) & np.isfinite(obs.q).all(1)
                        & (obs.t >= t_imu[0] + max_offset) & (obs.t <= t_imu[-1] - max_offset))
    out = {"offset_s": 0.0, "pairs": 0}
    if len(ok) < 3:
        return out
    a, b = ok[:-1], ok[1:]
    keep = (obs.t[b] - obs.t[a]) <= max_gap
    a, b = a[keep], b[keep]
    ang_opt = quat.angle_between(obs.q[a], obs.q[b])
    sel = ang_opt >= min_angle
    a, b, ang_opt = a[sel], b[sel], ang_opt[sel]
    out["pairs"] = int(len(a))
    if len(a) < 20:
        return out
    # cumulative gyro integral (trapezoid), sensor frame
    G = np.vstack([np.zeros(3), np.cumsum(0.5 * (gyro[1:] + gyro[:-1]) * np.diff(t_imu)[:, None], axis=0)])

    def cost(d):
        ga = np.column_stack([np.interp(obs.t[a] - d, t_imu, G[:, k]) for k in range(3)])
        gb = np.column_stack([np.interp(obs.t[b] - d, t_imu, G[:, k]) for k in range(3)])
        r = np.linalg.norm(gb - ga, axis=1) - ang_opt
        r = r[np.abs(r) < 5 * np.median(np.abs(r)) + 1e-9]
        return float(np.sqrt(np.mean(r * r)))

    step = 0.5e-3
    grid = np.arange(-max_offset, max_offset + step / 2, step)
    c = np.array([cost(d) for d in grid])
    i = int(np.argmin(c))
    d = grid[i]
    if 0 < i < len(grid) - 1:
        den = c[i - 1] - 2 * c[i] + c[i + 1]
        if den > 0:
            d = d + 0.5 * step * (c[i - 1] - c[i + 1]) / den
    out.update({"rms_rad": cost(d), "rms_rad_at_zero": cost(0.0)})
    if i in (0, len(grid) - 1):
        return out          # at the edge of the search: not identifiable
    out["offset_s"] = float(d)
    return out
