"""Propagation of the nominal state and the error covariance over the intervals between epochs.

The IMU samples between two epochs are preintegrated for all intervals at once
(:func:`mocap.inertial.preintegrate`, after Forster et al. 2017, "On-manifold preintegration for
real-time visual-inertial odometry"); this module turns those deltas into the per-interval
blocks of the transition ``Φ`` and the process noise, so that one step of the filter loop is a
handful of 3×3 and 15×15 products.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..base import rotations as quat
from ._kernels import propagate
from ._state import N_ERROR

_POSE_VEL = np.r_[0:6, 12:15]
_POSE_VEL_FLAT = (_POSE_VEL[:, None] * N_ERROR + _POSE_VEL[None, :]).ravel()
"""Flat indices into P (15×15) of the [δp, δθ, δv] block, where the deltas' covariance goes."""
_BG_DIAG = np.array([6 * 16, 7 * 16, 8 * 16])
_BA_DIAG = np.array([9 * 16, 10 * 16, 11 * 16])
_DELTA_ORDER = np.r_[0:3, 6:9, 3:6]
_DELTA_ORDER_FLAT = (_DELTA_ORDER[:, None] * 9 + _DELTA_ORDER[None, :]).ravel()
"""The deltas' covariance [p, v, θ] reordered to the error-state order [p, θ, v]: one take of the
flattened 9×9 blocks, which (unlike a broadcast fancy index, strided unless there is one interval)
is C-contiguous for any number of intervals, so the compiled loop sees one array layout and
compiles once."""


@dataclass
class Propagation:
    """Per-interval propagation blocks (C intervals between C + 1 epochs).

    Attributes
    ----------
    dt : ndarray (C,)
        Interval lengths (s).
    dR, dv, dp, J_Rg : ndarray
        Preintegrated deltas (start frame) and the rotation delta's gyro-bias Jacobian.
    pv_blocks : ndarray (C, 2, 3, 9)
        Rows p and v of ``Φ`` over the columns ``[δθ, δb_g, δb_a]``, before rotation to the world.
    bias_jacobian : ndarray (C, 9, 6)
        ``[dθ; dv; dp] = J [δb_g; δb_a]``: first-order bias corrections of the deltas.
    delta_cov : ndarray (C, 9, 9)
        Covariance of the deltas in the error-state order ``[p, θ, v]``.
    q_bg, q_ba : ndarray (C,)
        Bias random-walk variances per interval.
    g_dt, g_dt2 : ndarray (C, 3)
        ``g h`` and ``½ g h²`` (world, m/s, m).
    bg_lin, ba_lin : ndarray (3,)
        The biases the deltas were preintegrated with.
    """

    dt: np.ndarray
    dR: np.ndarray
    dv: np.ndarray
    dp: np.ndarray
    J_Rg: np.ndarray
    pv_blocks: np.ndarray
    bias_jacobian: np.ndarray
    delta_cov: np.ndarray
    q_bg: np.ndarray
    q_ba: np.ndarray
    g_dt: np.ndarray
    g_dt2: np.ndarray
    bg_lin: np.ndarray
    ba_lin: np.ndarray

    @classmethod
    def from_deltas(cls, d, gravity, gyro_walk, accel_walk, bg_lin, ba_lin) -> "Propagation":
        """Blocks from preintegrated deltas ``d`` (:class:`mocap.inertial.Deltas`, with Jacobians)."""
        n = len(d.dt)
        pv = np.zeros((n, 2, 3, 9))
        pv[:, 0, :, 0:3] = -quat.skew(d.dp)
        pv[:, 0, :, 3:6] = d.J_pg
        pv[:, 0, :, 6:9] = d.J_pa
        pv[:, 1, :, 0:3] = -quat.skew(d.dv)
        pv[:, 1, :, 3:6] = d.J_vg
        pv[:, 1, :, 6:9] = d.J_va
        jb = np.zeros((n, 9, 6))
        jb[:, 0:3, 0:3] = d.J_Rg
        jb[:, 3:6, 0:3] = d.J_vg
        jb[:, 3:6, 3:6] = d.J_va
        jb[:, 6:9, 0:3] = d.J_pg
        jb[:, 6:9, 3:6] = d.J_pa
        g = np.asarray(gravity, float)
        dcov = np.take(d.cov.reshape(n, 81), _DELTA_ORDER_FLAT, axis=1).reshape(n, 9, 9)
        return cls(d.dt, d.dR, d.dv, d.dp, d.J_Rg, pv, jb, dcov,
                   gyro_walk**2 * d.dt, accel_walk**2 * d.dt, g[None, :] * d.dt[:, None],
                   0.5 * g[None, :] * d.dt[:, None] ** 2, bg_lin, ba_lin)

    def time_shifted(self, gyro_ends, accel_ends, shift) -> "Propagation":
        """These blocks for IMU readings shifted in time by ``shift`` (s; the IMU time stamps moved by
        ``+shift``, so an interval integrates the readings stamped ``shift`` earlier), to first order
        in ``shift``: ``ΔR' = Exp(s ω_a) ΔR Exp(−s ω_b)``, ``Δv' = Δv + s (f_a + ω_a × Δv − ΔR f_b)``,
        ``Δp' = Δp + s (f_a h + ω_a × Δp − Δv)`` (``Φ``'s ``Δp``, ``Δv`` blocks with them; the
        Jacobians, covariance and noise kept).

        ``gyro_ends``, ``accel_ends`` (C + 1, 3): the readings at the intervals' ends (sensor frame,
        the epochs' grid samples), without the preintegration biases ``bg_lin``, ``ba_lin`` removed.
        The error is second order (``(s ω)²``: 4e-6 rad at 0.25 ms and 8 rad/s).
        """
        w, f = gyro_ends - self.bg_lin, accel_ends - self.ba_lin
        wa, wb, fa, fb = w[:-1], w[1:], f[:-1], f[1:]
        dR = quat.exp_matrix(shift * wa) @ self.dR @ quat.exp_matrix(-shift * wb)
        fb_start = np.einsum("nij,nj->ni", self.dR, fb)             # f_b in the interval's start frame
        dv = self.dv + shift * (fa + np.cross(wa, self.dv) - fb_start)
        dp = self.dp + shift * (fa * self.dt[:, None] + np.cross(wa, self.dp) - self.dv)
        pv = self.pv_blocks.copy()
        pv[:, 0, :, 0:3] = -quat.skew(dp)
        pv[:, 1, :, 0:3] = -quat.skew(dv)
        return replace(self, dR=dR, dv=dv, dp=dp, pv_blocks=pv)

    def workspace(self) -> dict:
        """Arrays one step reuses: ``Phi`` (15, 15), ``G`` (9, 9) noise rotation, ``db`` (6,), ``dvp`` (3, 2);
        for :meth:`step_compiled` ``PhiP`` and ``P_prior`` (15, 15)."""
        G = np.zeros((9, 9))
        G[3:6, 3:6] = np.eye(3)
        return {"Phi": np.eye(N_ERROR), "G": G, "db": np.empty(6), "dvp": np.empty((3, 2)),
                "PhiP": np.empty((N_ERROR, N_ERROR)), "P_prior": np.empty((N_ERROR, N_ERROR))}

    def step_compiled(self, j: int, x, P, work: dict) -> tuple:
        """:meth:`step` by the compiled kernel (:func:`mocap.fusion._kernels.propagate`): ``x`` in
        place; returns ``work["P_prior"]`` and ``work["PhiP"]``, overwritten by the next call."""
        propagate(j, self.dt[j], self.dR, self.dv, self.dp, self.J_Rg, self.pv_blocks, self.bias_jacobian,
                  self.delta_cov, self.q_bg, self.q_ba, self.g_dt, self.g_dt2, self.bg_lin, self.ba_lin,
                  x.p, x.v, x.R, x.bg, x.ba, P, work["Phi"], work["PhiP"], work["P_prior"], j % 16 == 0)
        return work["P_prior"], work["PhiP"]

    def step(self, j: int, x, P, work: dict) -> tuple:
        """Propagate nominal state ``x`` (in place) and covariance ``P`` over interval ``j``.

        Returns the prior covariance at epoch ``j + 1`` and ``Φ P`` (for the RTS gain).
        """
        h = self.dt[j]
        db, dvp, Phi, G = work["db"], work["dvp"], work["Phi"], work["G"]
        db[0:3] = x.bg - self.bg_lin
        db[3:6] = x.ba - self.ba_lin
        corr = self.bias_jacobian[j] @ db
        dR = self.dR[j] @ quat.exp_small(corr[0:3])
        dvp[:, 0] = self.dv[j] + corr[3:6]
        dvp[:, 1] = self.dp[j] + corr[6:9]
        R_dvp = x.R @ dvp
        x.p = x.p + x.v * h + self.g_dt2[j] + R_dvp[:, 1]
        x.v = x.v + self.g_dt[j] + R_dvp[:, 0]
        R_pv = x.R @ self.pv_blocks[j]
        Phi[0:3, 3:12] = R_pv[0]
        Phi[12:15, 3:12] = R_pv[1]
        Phi[0:3, 12:15] = h * np.eye(3)
        Phi[3:6, 3:6] = dR.T
        Phi[3:6, 6:9] = self.J_Rg[j]
        G[0:3, 0:3] = x.R
        G[6:9, 6:9] = x.R
        x.R = x.R @ dR
        if j % 16 == 0:
            x.R = quat.orthonormalize(x.R)
        PhiP = Phi @ P
        P = PhiP @ Phi.T
        flat = P.reshape(-1)
        flat[_POSE_VEL_FLAT] += (G @ self.delta_cov[j] @ G.T).reshape(-1)
        flat[_BG_DIAG] += self.q_bg[j]
        flat[_BA_DIAG] += self.q_ba[j]
        return P, PhiP
