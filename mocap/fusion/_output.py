"""IMU-rate states from the filter's epoch states (forward or smoothed).

Between two epochs the state is propagated from the earlier epoch with the preintegrated IMU
deltas (computed with that epoch's bias estimate). With ``blend`` (smoothed output) the mismatch
between that propagation and the next epoch's state (µm-level for the smoother) is spread
linearly over the interval, so the output is continuous; without it (causal output) the
trajectory is what a real-time filter would have reported: the prediction, corrected at epochs.
"""
from __future__ import annotations

import numpy as np

from ..base import rotations as quat
from ..inertial import Grid, preintegrate
from ..inertial import sensor_to_paddle
from ..base import Trajectory


def imu_rate_states(grid: Grid, p, v, R, bg, ba, gravity, blend: bool) -> dict:
    """States at every grid sample.

    Parameters
    ----------
    grid : Grid
    p, v : ndarray (E, 3)
        IMU-point position / velocity at the epochs (world).
    R : ndarray (E, 3, 3)
        Sensor → world at the epochs.
    bg, ba : ndarray (E, 3)
        Bias estimates at the epochs (sensor frame).
    gravity : ndarray (3,)
    blend : bool
        Spread the end-of-interval mismatch linearly.

    Returns
    -------
    dict
        ``p``, ``v`` (N, 3), ``q`` (N, 4) sensor → world, ``w`` (N, 3) world angular velocity,
        at the grid samples.
    """
    ep = grid.epochs
    E = len(ep)
    N = len(grid.t)
    g = np.asarray(gravity, float)
    d = preintegrate(grid, bg[:-1], ba[:-1], jacobians=False, partial=True)
    owner = np.clip(np.searchsorted(ep, np.arange(N), side="right") - 1, 0, E - 2)
    at_epoch = np.zeros(N, bool)
    at_epoch[ep] = True
    tau = (grid.t - grid.t[ep[owner]])[:, None]
    pR = np.where(at_epoch[:, None, None], np.eye(3), d.part_R)
    pv = np.where(at_epoch[:, None], 0.0, d.part_v)
    pp = np.where(at_epoch[:, None], 0.0, d.part_p)
    R0 = R[owner]
    Rn = R0 @ pR
    vn = v[owner] + g * tau + np.einsum("nij,nj->ni", R0, pv)
    pn = p[owner] + v[owner] * tau + 0.5 * g * tau**2 + np.einsum("nij,nj->ni", R0, pp)
    if blend and E > 1:
        k = np.arange(E - 1)
        dt = d.dt[:, None]
        R_end = R[k] @ d.dR
        v_end = v[k] + g * dt + np.einsum("kij,kj->ki", R[k], d.dv)
        p_end = p[k] + v[k] * dt + 0.5 * g * dt**2 + np.einsum("kij,kj->ki", R[k], d.dp)
        mis_p = p[1:] - p_end
        mis_v = v[1:] - v_end
        mis_th = quat.log(quat.from_matrix(np.transpose(R_end, (0, 2, 1)) @ R[1:]))
        alpha = np.where(at_epoch, 0.0, tau[:, 0] / np.where(d.dt[owner] > 0, d.dt[owner], 1.0))[:, None]
        pn = pn + alpha * mis_p[owner]
        vn = vn + alpha * mis_v[owner]
        Rn = Rn @ quat.to_matrix(quat.exp(alpha * mis_th[owner]))
    q = quat.make_continuous(quat.from_matrix(Rn))
    bias_g = bg[owner]
    w = np.einsum("nij,nj->ni", Rn, grid.gyro - bias_g)
    return {"p": pn, "v": vn, "q": q, "w": w}


def paddle_trajectory(t, states: dict, paddle, select=None) -> Trajectory:
    """Paddle-origin Trajectory from IMU-point states (optionally a boolean selection of samples)."""
    s = {k: (x if select is None else x[select]) for k, x in states.items()}
    tt = t if select is None else t[select]
    p, v, q = sensor_to_paddle(s["p"], s["v"], s["q"], s["w"], paddle.imu_position, paddle.imu_quaternion)
    return Trajectory(tt, p, q, v, s["w"])
