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
from ..inertial import Grid, partial_deltas
from ..inertial import sensor_to_paddle
from ..base import Trajectory


def imu_rate_states(grid: Grid, p, v, R, bg, ba, gravity, blend: bool, chunk: int = 4096):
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
    chunk : int
        Epoch intervals computed at a time (memory is proportional to it, not to the session).

    Returns
    -------
    dict
        ``p``, ``v`` (N, 3), ``q`` (N, 4) sensor → world, ``w`` (N, 3) world angular velocity,
        at the grid samples.
    """
    parts = list(_state_chunks(grid, p, v, R, bg, ba, gravity, blend, chunk))
    return {k: np.concatenate([s[k] for _, s in parts]) for k in ("p", "v", "q", "w")}


def _state_chunks(grid: Grid, p, v, R, bg, ba, gravity, blend: bool, chunk: int):
    """:func:`imu_rate_states` chunk by chunk: yields ``(samples, states)`` for consecutive sample
    slices (quaternions continuous across chunks)."""
    ep = grid.epochs
    E = len(ep)
    N = len(grid.t)
    g = np.asarray(gravity, float)
    q_last = None
    take = lambda x, i: np.take(x, i, axis=0)    # noqa: E731 (a gather of rows; x[i] is slower for 3-D x)
    for c0, c1, d in partial_deltas(grid, bg[:-1], ba[:-1], chunk):
        a = 0 if c0 == 0 else ep[c0]                 # the chunk's samples a … b-1 (the first chunk also has
        b = N if c1 == E - 1 else ep[c1]             # the samples before the first epoch: extrapolated)
        n = np.arange(a, b)
        owner = np.clip(np.searchsorted(ep, n, side="right") - 1, 0, E - 2)
        at_epoch = np.zeros(b - a, bool)
        at_epoch[ep[c0:c1 + 1][ep[c0:c1 + 1] < b] - a] = True
        tau = (grid.t[a:b] - take(grid.t, take(ep, owner)))[:, None]
        local = n - ep[c0]
        none = at_epoch | (local < 0)                # no delta: at an epoch, or before the first
        local = np.maximum(local, 0)
        pR, pv, pp = take(d.part_R, local), take(d.part_v, local), take(d.part_p, local)
        pR[none], pv[none], pp[none] = np.eye(3), 0.0, 0.0
        R0, v0 = take(R, owner), take(v, owner)
        Rn = R0 @ pR
        vn = v0 + g * tau + np.einsum("nij,nj->ni", R0, pv)
        pn = take(p, owner) + v0 * tau + 0.5 * g * tau**2 + np.einsum("nij,nj->ni", R0, pp)
        if blend and E > 1:
            pn, vn, Rn = _blend(p, v, R, g, d, c0, c1, owner, at_epoch, tau, pn, vn, Rn)
        q = quat.make_continuous(quat.from_matrix(Rn))
        if q_last is not None and q[0] @ q_last < 0:
            q = -q
        q_last = q[-1]
        w = np.einsum("nij,nj->ni", Rn, grid.gyro[a:b] - take(bg, owner))
        yield n, {"p": pn, "v": vn, "q": q, "w": w}


def _blend(p, v, R, g, d, c0, c1, owner, at_epoch, tau, pn, vn, Rn) -> tuple:
    """Spread each interval's end mismatch (propagated vs next epoch state) linearly over it."""
    dt = d.dt[:, None]
    Rk, vk, pk = R[c0:c1], v[c0:c1], p[c0:c1]
    R_end = Rk @ d.dR
    v_end = vk + g * dt + np.einsum("kij,kj->ki", Rk, d.dv)
    p_end = pk + vk * dt + 0.5 * g * dt**2 + np.einsum("kij,kj->ki", Rk, d.dp)
    mis_p = p[c0 + 1:c1 + 1] - p_end
    mis_v = v[c0 + 1:c1 + 1] - v_end
    mis_th = quat.log(quat.from_matrix(np.transpose(R_end, (0, 2, 1)) @ R[c0 + 1:c1 + 1]))
    o = owner - c0
    take = lambda x: np.take(x, o, axis=0)       # noqa: E731
    alpha = np.where(at_epoch, 0.0, tau[:, 0] / np.where(take(d.dt) > 0, take(d.dt), 1.0))[:, None]
    return (pn + alpha * take(mis_p), vn + alpha * take(mis_v), Rn @ quat.to_matrix(quat.exp(alpha * take(mis_th))))


def imu_rate_trajectory(grid: Grid, states: dict, gravity, blend: bool, paddle, select, chunk: int = 4096,
                        lead: Trajectory | None = None) -> Trajectory:
    """:func:`paddle_trajectory` of :func:`imu_rate_states` at the ``select``-ed grid samples, computed
    ``chunk`` epoch intervals at a time into the output arrays (a long session never holds the
    IMU-rate states of every grid sample at once).

    ``lead`` (optional): the samples before these, put first into the same arrays (the trajectory
    is assembled once, not concatenated); quaternions continuous across it, as
    :func:`mocap.fusion._passes.concat` makes them.
    """
    idx = np.flatnonzero(select)
    L = 0 if lead is None else len(lead)
    M = L + len(idx)
    t, p, q, v, w = np.empty(M), np.empty((M, 3)), np.empty((M, 4)), np.empty((M, 3)), np.empty((M, 3))
    t[L:] = grid.t[idx]
    filled, q_last = L, None
    if L:
        t[:L], p[:L], q[:L], v[:L], w[:L] = lead.t, lead.p, quat.make_continuous(lead.q), lead.v, lead.w
        q_last = q[L - 1]
    for n, s in _state_chunks(grid, states["p"], states["v"], states["R"], states["bg"], states["ba"], gravity,
                              blend, chunk):
        part = paddle_trajectory(grid.t[n], s, paddle, select[n])
        m = len(part)
        if m == 0:
            continue
        qp = part.q
        if q_last is not None and qp[0] @ q_last < 0:
            qp = -qp
        q_last = qp[-1]
        sl = slice(filled, filled + m)
        p[sl], q[sl], v[sl], w[sl] = part.p, qp, part.v, part.w
        filled += m
    return Trajectory(t, p, q, v, w)


def paddle_trajectory(t, states: dict, paddle, select=None) -> Trajectory:
    """Paddle-origin Trajectory from IMU-point states (optionally a boolean selection of samples)."""
    s = {k: (x if select is None else x[select]) for k, x in states.items()}
    tt = t if select is None else t[select]
    p, v, q = sensor_to_paddle(s["p"], s["v"], s["q"], s["w"], paddle.imu_position, paddle.imu_quaternion)
    return Trajectory(tt, p, q, v, s["w"])
