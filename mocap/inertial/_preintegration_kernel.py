"""Compiled kernels of mocap.inertial (numba, ``cache=True``): the cubic Lagrange interpolation of
:mod:`mocap.inertial._strapdown` (:func:`lagrange4`) and the preintegration, :func:`mocap.inertial.preintegrate`'s loop over
intervals and their IMU steps, one pass in compiled code instead of a numpy pass per step index
over every interval (no (intervals × 9 × 9) temporaries per step). Same arithmetic as the numpy
code of :mod:`mocap.inertial._preintegration`, to rounding (``tests/mocap/test_eskf.py``)."""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..base import matmul_into


@njit(cache=True)
def _skew_times(R, f, out):
    """``R [f]×`` (3, 3)."""
    for i in range(3):
        out[i, 0] = R[i, 1] * f[2] - R[i, 2] * f[1]
        out[i, 1] = R[i, 2] * f[0] - R[i, 0] * f[2]
        out[i, 2] = R[i, 0] * f[1] - R[i, 1] * f[0]


@njit(cache=True)
def _covariance_step(S, Rk, dRs, fm, dt, qg, qa, X, T):
    """One trapezoid step of the deltas' covariance ``S`` (9, 9), order ``[p, v, θ]``, in place:
    ``S ← A S Aᵀ + Q`` with ``A = [[I, dt I, -½ dt² X], [0, I, -dt X], [0, 0, dRsᵀ]]``, ``X = Rk [fm]×``,
    the products written out over the non-zero blocks of ``A`` (``X`` (3, 3), ``T`` (9, 9) workspaces)."""
    _skew_times(Rk, fm, X)
    h2 = 0.5 * dt * dt
    for c in range(9):          # T = A S, block rows p, v, θ
        for i in range(3):
            xs = X[i, 0] * S[6, c] + X[i, 1] * S[7, c] + X[i, 2] * S[8, c]
            T[i, c] = S[i, c] + dt * S[3 + i, c] - h2 * xs
            T[3 + i, c] = S[3 + i, c] - dt * xs
            T[6 + i, c] = dRs[0, i] * S[6, c] + dRs[1, i] * S[7, c] + dRs[2, i] * S[8, c]
    for r in range(9):          # S = T Aᵀ, block columns p, v, θ
        for i in range(3):
            xt = X[i, 0] * T[r, 6] + X[i, 1] * T[r, 7] + X[i, 2] * T[r, 8]
            S[r, i] = T[r, i] + dt * T[r, 3 + i] - h2 * xt
            S[r, 3 + i] = T[r, 3 + i] - dt * xt
            S[r, 6 + i] = dRs[0, i] * T[r, 6] + dRs[1, i] * T[r, 7] + dRs[2, i] * T[r, 8]
    for i in range(3):
        S[6 + i, 6 + i] += qg
        S[3 + i, 3 + i] += qa * dt
        S[i, 3 + i] += 0.5 * qa * dt * dt
        S[3 + i, i] += 0.5 * qa * dt * dt
        S[i, i] += 0.25 * qa * dt * dt * dt


@njit(cache=True)
def _rotation_jacobian_step(theta, k, dRs, dt, J, W):
    """The gyro-bias Jacobian of the rotation delta through step ``k``, ``dRsᵀ J_Rg − Jr(θ_k) dt``,
    into ``W[2]`` (``J[0]`` the one so far; ``W[0]``, ``W[1]`` hold ``[θ_k]×`` and its square)."""
    K, K2, jrg1 = 0, 1, 2
    W[K, 0, 0], W[K, 1, 1], W[K, 2, 2] = 0.0, 0.0, 0.0
    W[K, 0, 1], W[K, 0, 2], W[K, 1, 2] = -theta[k, 2], theta[k, 1], -theta[k, 0]
    W[K, 1, 0], W[K, 2, 0], W[K, 2, 1] = theta[k, 2], -theta[k, 1], theta[k, 0]
    for i in range(3):
        for j in range(3):
            W[K2, i, j] = W[K, i, 0] * W[K, 0, j] + W[K, i, 1] * W[K, 1, j] + W[K, i, 2] * W[K, 2, j]
    for i in range(3):
        for j in range(3):
            s = dRs[0, i] * J[0, 0, j] + dRs[1, i] * J[0, 1, j] + dRs[2, i] * J[0, 2, j]
            jr = (1.0 if i == j else 0.0) - 0.5 * W[K, i, j] + W[K2, i, j] / 6.0
            W[jrg1, i, j] = s - jr * dt


@njit(cache=True)
def _jacobian_step(theta, k, dRs, Rk, Rk1, accel, dt, J, W):
    """Bias Jacobians ``J`` (5, 3, 3: ``J_Rg, J_vg, J_va, J_pg, J_pa``) through trapezoid step ``k``
    (rotation increment ``theta[k]``, readings ``accel[k]``, ``accel[k + 1]``), in place (as
    ``_step_jacobians``); ``W`` (7, 3, 3) workspace."""
    M0, M1, A0, A1, jrg1 = 3, 4, 5, 6, 2
    _rotation_jacobian_step(theta, k, dRs, dt, J, W)
    for i in range(3):          # M0 = Rk [f0]×, M1 = Rk1 [f1]× (as _skew_times)
        for m, Rm, q in ((M0, Rk, k), (M1, Rk1, k + 1)):
            W[m, i, 0] = Rm[i, 1] * accel[q, 2] - Rm[i, 2] * accel[q, 1]
            W[m, i, 1] = Rm[i, 2] * accel[q, 0] - Rm[i, 0] * accel[q, 2]
            W[m, i, 2] = Rm[i, 0] * accel[q, 1] - Rm[i, 1] * accel[q, 0]
    for i in range(3):
        for j in range(3):
            W[A0, i, j] = W[M0, i, 0] * J[0, 0, j] + W[M0, i, 1] * J[0, 1, j] + W[M0, i, 2] * J[0, 2, j]
            W[A1, i, j] = W[M1, i, 0] * W[jrg1, 0, j] + W[M1, i, 1] * W[jrg1, 1, j] + W[M1, i, 2] * W[jrg1, 2, j]
    for i in range(3):
        for j in range(3):
            a0, a1 = -W[A0, i, j], -W[A1, i, j]
            J[4, i, j] += J[2, i, j] * dt - dt * dt * (Rk[i, j] / 3.0 + Rk1[i, j] / 6.0)
            J[3, i, j] += J[1, i, j] * dt + dt * dt * (a0 / 3.0 + a1 / 6.0)
            J[2, i, j] = J[2, i, j] - 0.5 * dt * (Rk[i, j] + Rk1[i, j])
            J[1, i, j] = J[1, i, j] + 0.5 * dt * (a0 + a1)
            J[0, i, j] = W[jrg1, i, j]


@njit(cache=True)
def _exp_matrix(theta, k, out):
    """Rotation matrix of the rotation vector ``theta[k]`` (via the quaternion, as ``rotations.exp_matrix``)."""
    angle = math.sqrt(theta[k, 0] * theta[k, 0] + theta[k, 1] * theta[k, 1] + theta[k, 2] * theta[k, 2])
    half = 0.5 * angle
    sinc = 0.5 - angle * angle / 48.0 if angle < 1e-4 else math.sin(half) / angle
    w, x, y, z = math.cos(half), theta[k, 0] * sinc, theta[k, 1] * sinc, theta[k, 2] * sinc
    out[0, 0], out[0, 1], out[0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    out[1, 0], out[1, 1], out[1, 2] = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    out[2, 0], out[2, 1], out[2, 2] = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)


@njit(cache=True)
def _interval(i, ep, h, theta, accel, q_gyro, q_accel, want_cov, jacobians, partial, Rk, dv, dp, J, S, part_R,
              part_v, part_p, W3, T, Wj):
    """The steps of interval ``i`` on its running deltas (``Rk`` (3, 3), ``dv``, ``dp`` (3,), ``J``
    (5, 3, 3), ``S`` (9, 9), in place); ``W3`` (4, 3, 3), ``T`` (9, 9), ``Wj`` (7, 3, 3) workspaces."""
    dRs, Rk1, X = W3[0], W3[1], W3[2]
    fm, a0, a1, f1r = W3[3, 0], W3[3, 1], W3[3, 2], np.empty(3)
    if accel.shape[0] == 0:     # the rotation only: ΔR and J_Rg (no velocity, position, covariance)
        for k in range(ep[i], ep[i + 1]):
            _exp_matrix(theta, k, dRs)
            matmul_into(Rk, dRs, Rk1)
            if jacobians:
                _rotation_jacobian_step(theta, k, dRs, h[k], J, Wj)
                J[0, :, :] = Wj[2]
            Rk[:, :] = Rk1
            if partial:
                part_R[k + 1] = Rk1
        return
    for k in range(ep[i], ep[i + 1]):
        dt = h[k]
        _exp_matrix(theta, k, dRs)
        for r in range(3):
            f1r[r] = dRs[r, 0] * accel[k + 1, 0] + dRs[r, 1] * accel[k + 1, 1] + dRs[r, 2] * accel[k + 1, 2]
            fm[r] = 0.5 * (accel[k, r] + f1r[r])
            a0[r] = Rk[r, 0] * accel[k, 0] + Rk[r, 1] * accel[k, 1] + Rk[r, 2] * accel[k, 2]
        matmul_into(Rk, dRs, Rk1)
        for r in range(3):
            a1[r] = Rk1[r, 0] * accel[k + 1, 0] + Rk1[r, 1] * accel[k + 1, 1] + Rk1[r, 2] * accel[k + 1, 2]
        if want_cov:
            _covariance_step(S, Rk, dRs, fm, dt, q_gyro[k] * h[k], q_accel[k], X, T)
        if jacobians:
            _jacobian_step(theta, k, dRs, Rk, Rk1, accel, dt, J, Wj)
        for r in range(3):
            dp[r] += dv[r] * dt + dt * dt * (a0[r] / 3.0 + a1[r] / 6.0)
            dv[r] += 0.5 * dt * (a0[r] + a1[r])
        for r in range(3):
            for c in range(3):
                Rk[r, c] = Rk1[r, c]
        if partial:
            for r in range(3):
                part_v[k + 1, r], part_p[k + 1, r] = dv[r], dp[r]
                for c in range(3):
                    part_R[k + 1, r, c] = Rk1[r, c]


@njit(cache=True)
def preintegrate_intervals(ep, h, theta, accel, q_gyro, q_accel, want_cov, jacobians, partial, dR, dv, dp,
                           J_Rg, J_vg, J_va, J_pg, J_pa, cov, part_R, part_v, part_p):
    """Every interval ``i`` (samples ``ep[i] … ep[i+1]``) in turn, into the output arrays.

    ``h`` (N-1,) step lengths, ``theta`` (N-1, 3) rotation increments, ``accel`` (N, 3) bias-corrected;
    ``q_gyro``, ``q_accel`` (N-1,) the white-noise PSDs (used with ``want_cov``). Outputs as
    :class:`mocap.inertial.Deltas` (``dR`` starts as identities, the rest as zeros). An empty ``accel``
    (0, 3) computes the rotation only (``dR``, ``J_Rg``, ``part_R``; ``J_vg`` … ``J_pa`` may be empty). Each interval
    runs on local copies of its deltas, written back at its end (no per-step views or allocations).
    """
    Rk, v, p, J, S = np.empty((3, 3)), np.empty(3), np.empty(3), np.zeros((5, 3, 3)), np.zeros((9, 9))
    W3, T, Wj = np.empty((4, 3, 3)), np.empty((9, 9)), np.empty((7, 3, 3))
    for i in range(len(ep) - 1):
        Rk[:, :] = dR[i]
        v[:] = dv[i]
        p[:] = dp[i]
        if jacobians:
            J[0] = J_Rg[i]
            if len(J_vg):
                J[1], J[2], J[3], J[4] = J_vg[i], J_va[i], J_pg[i], J_pa[i]
        if want_cov:
            S[:, :] = cov[i]
        _interval(i, ep, h, theta, accel, q_gyro, q_accel, want_cov, jacobians, partial, Rk, v, p, J, S, part_R,
                  part_v, part_p, W3, T, Wj)
        dR[i], dv[i], dp[i] = Rk, v, p
        if jacobians:
            J_Rg[i] = J[0]
            if len(J_vg):
                J_vg[i], J_va[i], J_pg[i], J_pa[i] = J[1], J[2], J[3], J[4]
        if want_cov:
            cov[i] = S


@njit(cache=True)
def lagrange4(t, y, tq, first, out):
    """Cubic Lagrange interpolation of ``y`` (N, D) at ``tq`` (M,) through the samples ``first + 0..3``
    into ``out`` (M, D) (as the numpy ``_lagrange4`` of :mod:`mocap.inertial._strapdown`)."""
    w = np.empty(4)
    for i in range(len(tq)):
        f = first[i]
        for j in range(4):
            w[j] = 1.0
            for m in range(4):
                if m != j:
                    w[j] *= (tq[i] - t[f + m]) / (t[f + j] - t[f + m])
        for d in range(y.shape[1]):
            s = 0.0
            for j in range(4):
                s += w[j] * y[f + j, d]
            out[i, d] = s


@njit(cache=True)
def magnus_increments(t, gyro, first, g1, g2, c, out):
    """``θ_k = ½ h (ω₁ + ω₂) + c h² ω₁ × ω₂`` of each interval ``k`` (N-1 of them) into ``out``, the
    rates ``ω₁, ω₂`` at its Gauss points ``t_k + g1 h``, ``t_k + g2 h`` by the cubic of :func:`lagrange4`
    through the samples ``first[k] + 0..3`` (the same arithmetic as ``rotation_increments``'s numpy
    expression over :func:`lagrange4`'s values)."""
    w = np.empty(4)
    w1, w2 = np.empty(3), np.empty(3)
    for k in range(len(t) - 1):
        h = t[k + 1] - t[k]
        f = first[k]
        for q in range(2):
            tq = t[k] + (g1 if q == 0 else g2) * h
            for j in range(4):
                w[j] = 1.0
                for m in range(4):
                    if m != j:
                        w[j] *= (tq - t[f + m]) / (t[f + j] - t[f + m])
            dst = w1 if q == 0 else w2
            for d in range(3):
                s = 0.0
                for j in range(4):
                    s += w[j] * gyro[f + j, d]
                dst[d] = s
        half, hh = 0.5 * h, c * h * h
        cx = w1[1] * w2[2] - w1[2] * w2[1]
        cy = w1[2] * w2[0] - w1[0] * w2[2]
        cz = w1[0] * w2[1] - w1[1] * w2[0]
        out[k, 0] = half * (w1[0] + w2[0]) + hh * cx
        out[k, 1] = half * (w1[1] + w2[1]) + hh * cy
        out[k, 2] = half * (w1[2] + w2[2]) + hh * cz
