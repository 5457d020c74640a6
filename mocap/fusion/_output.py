"""IMU-rate states from the filter's epoch states (forward or smoothed).

Between two epochs the state is propagated from the earlier epoch with the preintegrated IMU
deltas (computed with that epoch's bias estimate). With ``blend`` (smoothed output) the mismatch
between that propagation and the next epoch's state (µm-level for the smoother) is spread
linearly over the interval, so the output is continuous; without it (causal output) the
trajectory is what a real-time filter would have reported: the prediction, corrected at epochs.

:func:`imu_rate_trajectory` (the filter's output) computes the samples of each chunk in one compiled
pass (:func:`_chunk_states`, numba ``cache=True``), only at the samples it returns;
:func:`imu_rate_states` is the numpy code it replaced (every grid sample; the same values to
rounding, ``tests/mocap/test_fusion_kernels.py``).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..base import rotations as quat
from ..inertial import Grid, partial_deltas
from ..inertial import sensor_to_paddle
from ..base import Trajectory
from ._kernels import call_noting_compile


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
        # the state's epoch: the owner, but the last epoch's own state at the last epoch (whose
        # interval owner is E-2: its deltas end there)
        own = np.where(n == ep[-1], E - 1, owner)
        tau = (grid.t[a:b] - take(grid.t, take(ep, own)))[:, None]
        local = n - ep[c0]
        none = at_epoch | (local < 0)                # no delta: at an epoch, or before the first
        local = np.maximum(local, 0)
        pR, pv, pp = take(d.part_R, local), take(d.part_v, local), take(d.part_p, local)
        pR[none], pv[none], pp[none] = np.eye(3), 0.0, 0.0
        R0, v0 = take(R, own), take(v, own)
        Rn = R0 @ pR
        vn = v0 + g * tau + np.einsum("nij,nj->ni", R0, pv)
        pn = take(p, own) + v0 * tau + 0.5 * g * tau**2 + np.einsum("nij,nj->ni", R0, pp)
        if blend and E > 1:
            pn, vn, Rn = _blend(p, v, R, g, d, c0, c1, owner, at_epoch, tau, pn, vn, Rn)
        q = quat.make_continuous(quat.from_matrix(Rn))
        if q_last is not None and q[0] @ q_last < 0:
            q = -q
        q_last = q[-1]
        w = np.einsum("nij,nj->ni", Rn, grid.gyro[a:b] - take(bg, own))
        yield n, {"p": pn, "v": vn, "q": q, "w": w}


def _mismatch(p, v, R, g, d, c0, c1) -> tuple:
    """Each interval's end mismatch, propagated vs next epoch state: ``(δp, δv, δθ)`` (C, 3) each."""
    dt = d.dt[:, None]
    Rk, vk, pk = R[c0:c1], v[c0:c1], p[c0:c1]
    R_end = Rk @ d.dR
    v_end = vk + g * dt + np.einsum("kij,kj->ki", Rk, d.dv)
    p_end = pk + vk * dt + 0.5 * g * dt**2 + np.einsum("kij,kj->ki", Rk, d.dp)
    mis_th = quat.log(quat.from_matrix(np.transpose(R_end, (0, 2, 1)) @ R[c0 + 1:c1 + 1]))
    return p[c0 + 1:c1 + 1] - p_end, v[c0 + 1:c1 + 1] - v_end, mis_th


def _blend(p, v, R, g, d, c0, c1, owner, at_epoch, tau, pn, vn, Rn) -> tuple:
    """Spread each interval's end mismatch (propagated vs next epoch state) linearly over it."""
    mis_p, mis_v, mis_th = _mismatch(p, v, R, g, d, c0, c1)
    o = owner - c0
    take = lambda x: np.take(x, o, axis=0)       # noqa: E731
    alpha = np.where(at_epoch, 0.0, tau[:, 0] / np.where(take(d.dt) > 0, take(d.dt), 1.0))[:, None]
    return (pn + alpha * take(mis_p), vn + alpha * take(mis_v), Rn @ quat.to_matrix(quat.exp(alpha * take(mis_th))))


@njit(cache=True)
def _chunk_states(a, b, c0, ep, t, gyro, select, p, v, R, bg, g, part, dt, mis, blend, out_p, out_v, out_R, out_w):
    """:func:`_state_chunks`' states at the selected samples ``a ≤ n < b`` of a chunk (intervals from
    ``c0`` on), in order, into ``out_p``, ``out_v`` (m, 3), ``out_R`` (m, 3, 3), ``out_w`` (m, 3).

    ``part``: the chunk's partial deltas ``(R, v, p)`` from sample ``ep[c0]`` on; ``dt`` (C,) and
    ``mis`` ``(δp, δv, δθ)`` (C, 3) its intervals' lengths and end mismatches (with ``blend``).
    """
    part_R, part_v, part_p = part
    mis_p, mis_v, mis_th = mis
    E = len(ep)
    o, i = c0, 0
    Rn, B, pR = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    pv, pp, rv = np.empty(3), np.empty(3), np.empty(3)
    for n in range(a, b):
        while o + 1 <= E - 2 and ep[o + 1] <= n:        # owner: the last epoch at or before n (clipped)
            o += 1
        if not select[n]:
            continue
        at_epoch = n == ep[o] or (o + 1 < E and n == ep[o + 1])
        s = o + 1 if o + 1 < E and n == ep[o + 1] else o   # the state's epoch: the last epoch's own at it
        tau = t[n] - t[ep[s]]
        none = at_epoch or n < ep[c0]                  # no delta: at an epoch, or before the first
        loc = max(n - ep[c0], 0)
        for r in range(3):
            pv[r], pp[r] = (0.0, 0.0) if none else (part_v[loc, r], part_p[loc, r])
            for c in range(3):
                pR[r, c] = (1.0 if r == c else 0.0) if none else part_R[loc, r, c]
        for r in range(3):
            for c in range(3):
                Rn[r, c] = R[s, r, 0] * pR[0, c] + R[s, r, 1] * pR[1, c] + R[s, r, 2] * pR[2, c]
            rpv = R[s, r, 0] * pv[0] + R[s, r, 1] * pv[1] + R[s, r, 2] * pv[2]
            rpp = R[s, r, 0] * pp[0] + R[s, r, 1] * pp[1] + R[s, r, 2] * pp[2]
            out_v[i, r] = v[s, r] + g[r] * tau + rpv
            out_p[i, r] = p[s, r] + v[s, r] * tau + 0.5 * g[r] * tau**2 + rpp
        if blend and E > 1 and not at_epoch:           # at an epoch: its own state, nothing to spread
            j = o - c0
            alpha = tau / (dt[j] if dt[j] > 0 else 1.0)
            for r in range(3):
                out_p[i, r] += alpha * mis_p[j, r]
                out_v[i, r] += alpha * mis_v[j, r]
                rv[r] = alpha * mis_th[j, r]
            _rotation(rv, B)
            for r in range(3):
                for c in range(3):
                    out_R[i, r, c] = Rn[r, 0] * B[0, c] + Rn[r, 1] * B[1, c] + Rn[r, 2] * B[2, c]
        else:
            out_R[i] = Rn
        for r in range(3):
            out_w[i, r] = (out_R[i, r, 0] * (gyro[n, 0] - bg[s, 0]) + out_R[i, r, 1] * (gyro[n, 1] - bg[s, 1])
                           + out_R[i, r, 2] * (gyro[n, 2] - bg[s, 2]))
        i += 1


@njit(cache=True)
def _rotation(rv, out):
    """Rotation matrix of the rotation vector ``rv`` (3,) into ``out``, as
    ``rotations.to_matrix(rotations.exp(rv))`` (the series below 1e-4 rad)."""
    angle = math.sqrt(rv[0] * rv[0] + rv[1] * rv[1] + rv[2] * rv[2])
    half = 0.5 * angle
    sinc = 0.5 - angle**2 / 48.0 if angle < 1e-4 else math.sin(half) / angle
    w, x, y, z = math.cos(half), rv[0] * sinc, rv[1] * sinc, rv[2] * sinc
    out[0, 0], out[0, 1], out[0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    out[1, 0], out[1, 1], out[1, 2] = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    out[2, 0], out[2, 1], out[2, 2] = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)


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
    ep, N = np.require(grid.epochs, np.int64, "CW"), len(grid.t)
    E = len(ep)
    g = np.array(gravity, float)
    P, V, R, BG = (np.require(states[k], float, "CW") for k in ("p", "v", "R", "bg"))
    sel_all = np.require(select, bool, "CW")
    t_grid, gyro = np.require(grid.t, float, "CW"), np.require(grid.gyro, float, "CW")
    none = np.zeros((0, 3))
    for c0, c1, d in partial_deltas(grid, BG[:-1], states["ba"][:-1], chunk):
        a = 0 if c0 == 0 else ep[c0]                 # the chunk's samples a … b-1 (the first chunk also has
        b = N if c1 == E - 1 else ep[c1]             # the samples before the first epoch: extrapolated)
        m = int(np.count_nonzero(sel_all[a:b]))
        if m == 0:
            continue
        blend_here = blend and E > 1
        mis = _mismatch(P, V, R, g, d, c0, c1) if blend_here else (none, none, none)
        pn, vn, Rn, wn = np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 3, 3)), np.empty((m, 3))
        call_noting_compile(_chunk_states, a, b, c0, ep, t_grid, gyro, sel_all, P, V, R, BG, g,
                            (d.part_R, d.part_v, d.part_p), d.dt, mis, blend_here, pn, vn, Rn, wn)
        pp, pv, qp = sensor_to_paddle(pn, vn, quat.from_matrix(Rn), wn, paddle.imu_position, paddle.imu_quaternion)
        if q_last is not None and qp[0] @ q_last < 0:
            qp = -qp
        q_last = qp[-1]
        sl = slice(filled, filled + m)
        p[sl], q[sl], v[sl], w[sl] = pp, qp, pv, wn
        filled += m
    return Trajectory(t, p, q, v, w)


def paddle_trajectory(t, states: dict, paddle, select=None) -> Trajectory:
    """Paddle-origin Trajectory from IMU-point states (optionally a boolean selection of samples)."""
    s = {k: (x if select is None else x[select]) for k, x in states.items()}
    tt = t if select is None else t[select]
    p, v, q = sensor_to_paddle(s["p"], s["v"], s["q"], s["w"], paddle.imu_position, paddle.imu_quaternion)
    return Trajectory(tt, p, q, v, s["w"])
