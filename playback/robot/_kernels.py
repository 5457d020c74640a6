"""Compiled (numba, ``cache=True``) kernels of one IK control step: the arm's forward kinematics
and Jacobian in one pass, the Lagrangian network's backward-Euler steps by the Schur complement,
and the body-collision gradient over the contacts (the whole loop of steps is
:func:`playback.robot._loop_kernel.control_loop`).

At this size (7 joints, 6 task rows, a few contacts) a control step in numpy is some 60 small
array calls, each costing more than its arithmetic; these loops do the same float64 arithmetic
without that overhead.  Compiled on first use and cached next to this file (``__pycache__``), so a
warm start costs no compile time.  Frames and units are those of the callers
(:mod:`playback.robot._arm`, :mod:`playback.robot._lagrangian`, :mod:`playback.robot._weighting`).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from mocap.base import cholesky_into



@njit(cache=True)
def chain_kinematics(q, H, axes_local, tip, M, origins, axes, p, R, J):
    """Link frames, joint frames, paddle pose and geometric Jacobian in one pass, written into the
    output arrays ``M, origins, axes, p, R, J`` (boxing new arrays costs more than the arithmetic).

    Parameters
    ----------
    q : ndarray, shape (n,)
        Joint angles (rad).
    H : ndarray, shape (3, n, 4, 4)
        Joint transform coefficients: joint i's homogeneous transform (from the frame after joint
        i−1) is ``H[0, i] + sin q_i H[1, i] + (1 − cos q_i) H[2, i]``.
    axes_local : ndarray, shape (n, 3)
        Unit joint axes in their child link frames.
    tip : ndarray, shape (4, 4)
        Paddle frame in the last link frame.

    Outputs
    -------
    M : ndarray, shape (n, 4, 4)
        Child link frame of each joint in the table frame.
    origins, axes : ndarray, shape (n, 3)
        Joint origins (m) and unit axes, table frame.
    p : ndarray, shape (3,)
        Paddle origin (m), table frame.
    R : ndarray, shape (3, 3)
        Paddle → table rotation.
    J : ndarray, shape (6, n)
        Geometric Jacobian of the paddle origin, rows ``[v; ω]`` (table frame).
    """
    n = q.shape[0]
    A = np.empty((4, 4))
    for i in range(n):
        s = math.sin(q[i])
        c1 = 1.0 - math.cos(q[i])
        for r in range(4):
            for c in range(4):
                A[r, c] = H[0, i, r, c] + s * H[1, i, r, c] + c1 * H[2, i, r, c]
        if i == 0:
            M[0] = A
        else:
            for r in range(3):
                for c in range(4):
                    acc = 0.0
                    for k in range(4):
                        acc += M[i - 1, r, k] * A[k, c]
                    M[i, r, c] = acc
            M[i, 3, 0] = M[i, 3, 1] = M[i, 3, 2] = 0.0
            M[i, 3, 3] = 1.0
    for i in range(n):
        for r in range(3):
            origins[i, r] = M[i, r, 3]
            axes[i, r] = M[i, r, 0] * axes_local[i, 0] + M[i, r, 1] * axes_local[i, 1] \
                + M[i, r, 2] * axes_local[i, 2]
    last = M[n - 1]
    for r in range(3):
        for c in range(3):
            R[r, c] = last[r, 0] * tip[0, c] + last[r, 1] * tip[1, c] + last[r, 2] * tip[2, c]
        p[r] = last[r, 0] * tip[0, 3] + last[r, 1] * tip[1, 3] + last[r, 2] * tip[2, 3] + last[r, 3]
    for i in range(n):
        ax, ay, az = axes[i, 0], axes[i, 1], axes[i, 2]
        dx, dy, dz = p[0] - origins[i, 0], p[1] - origins[i, 1], p[2] - origins[i, 2]
        J[0, i] = ay * dz - az * dy
        J[1, i] = az * dx - ax * dz
        J[2, i] = ax * dy - ay * dx
        J[3, i], J[4, i], J[5, i] = ax, ay, az


@njit(cache=True)
def cho_solve(L, b):
    """Solve (L Lᵀ) x = b in place in ``b`` (m,)."""
    m = L.shape[0]
    for i in range(m):
        acc = b[i]
        for k in range(i):
            acc -= L[i, k] * b[k]
        b[i] = acc / L[i, i]
    for i in range(m - 1, -1, -1):
        acc = b[i]
        for k in range(i + 1, m):
            acc -= L[k, i] * b[k]
        b[i] = acc / L[i, i]


@njit(cache=True)
def network_implicit(J, xdot, w, u, v, r, atol, rtol, max_iter):
    """Backward-Euler steps of the Lagrangian network from the state (u (n,), v (m,)), updated in
    place, until it settles.

    One step solves (I − rA) z⁺ = z + r b with A = [[−W, −Jᵀ], [J, 0]], b = [0; −ẋ] by the
    Schur complement of the diagonal block D = I + rW: S = I + r² J D⁻¹ Jᵀ (m, m, SPD, one
    Cholesky per call), then v⁺ = S⁻¹(v − rẋ + r J D⁻¹ u), u⁺ = D⁻¹(u − r Jᵀ v⁺) — no inverse.
    Stops after the first step that changes u by at most atol + rtol ‖u₀‖∞ (∞-norm, u₀ the initial
    state) with ‖J u − ẋ‖∞ ≤ atol + rtol ‖ẋ‖∞, or after ``max_iter`` steps.

    Returns
    -------
    k : int
        Steps taken (−1: S not positive definite, u and v unchanged).
    converged : bool
    """
    m, n = J.shape
    utol = atol + rtol * max(np.abs(u).max(), 1e-300)
    tol = atol + rtol * np.abs(xdot).max()
    Dinv = 1.0 / (1.0 + r * w)
    S = np.empty((m, m))
    for i in range(m):
        for j in range(i + 1):
            acc = 0.0
            for c in range(n):
                acc += J[i, c] * Dinv[c] * J[j, c]
            S[i, j] = r * r * acc + (1.0 if i == j else 0.0)
    if not cholesky_into(S, S.shape[0], S):
        return -1, False
    y = np.empty(m)
    k = 0
    converged = False
    while k < max_iter:
        for i in range(m):
            acc = 0.0
            for c in range(n):
                acc += J[i, c] * Dinv[c] * u[c]
            y[i] = v[i] - r * xdot[i] + r * acc
        cho_solve(S, y)
        du = 0.0
        for c in range(n):
            acc = 0.0
            for i in range(m):
                acc += J[i, c] * y[i]
            x = Dinv[c] * (u[c] - r * acc)
            du = max(du, abs(x - u[c]))
            u[c] = x
        v[:] = y
        k += 1
        if du <= utol:
            res = 0.0
            for i in range(m):
                acc = -xdot[i]
                for c in range(n):
                    acc += J[i, c] * u[c]
                res = max(res, abs(acc))
            if res <= tol:
                converged = True
                break
    return k, converged


@njit(cache=True)
def gram_into(J, w, damping, S):
    """The lower triangle of J W⁻¹ Jᵀ + damping I (m, m) into ``S``, for J (m, n) and the diagonal w (n,)
    of W (damping 0: J W⁻¹ Jᵀ itself)."""
    m, n = J.shape
    for i in range(m):
        for j in range(i + 1):
            acc = 0.0
            for c in range(n):
                acc += J[i, c] * J[j, c] / w[c]
            S[i, j] = acc + damping if i == j else acc
    return S


@njit(cache=True)
def network_equilibrium(J, xdot, w, u, v):
    """The network's equilibrium W u + Jᵀ v = 0, J u = ẋ: v = −(J W⁻¹ Jᵀ)⁻¹ ẋ, u = −W⁻¹ Jᵀ v
    (one Cholesky of the m × m Schur complement), written into u (n,) and v (m,). False if
    J W⁻¹ Jᵀ is not positive definite."""
    m, n = J.shape
    S = np.empty((m, m))
    gram_into(J, w, 0.0, S)
    if not cholesky_into(S, S.shape[0], S):
        return False
    for i in range(m):
        v[i] = -xdot[i]
    cho_solve(S, v)
    for c in range(n):
        acc = 0.0
        for i in range(m):
            acc += J[i, c] * v[i]
        u[c] = -acc / w[c]
    return True


@njit(cache=True)
def carried_contacts(M, k, local, N, body, d, P):
    """Witness points carried with their links: P_c = T_{k_c − 1} local_c (table frame, m) and the
    distances d_c = N_c · (P_c − body_c) (m), written into d (C,) and P (C, 3).
    Shapes: M (n, 4, 4), k (C,), local, N, body (C, 3)."""
    C = k.shape[0]
    for c in range(C):
        T = M[k[c] - 1]
        acc = 0.0
        for r in range(3):
            P[c, r] = T[r, 0] * local[c, 0] + T[r, 1] * local[c, 1] + T[r, 2] * local[c, 2] + T[r, 3]
            acc += N[c, r] * (P[c, r] - body[c, r])
        d[c] = acc


@njit(cache=True)
def body_gradient(d, k, P, N, origins, axes, influence, contact, grad):
    """∂P/∂q, written into ``grad`` (n,), and P (returned) of the body criterion over the contacts
    nearer than ``influence`` (m).

    p(d) = (1/d − 1/d₀)² down to ``contact`` d_c, its tangent below; ∂d_c/∂q_j = N_c · (a_j ×
    (P_c − o_j)) for the k_c joints that move contact c's link (0 for the others).
    """
    grad[:] = 0.0
    crit = 0.0
    for c in range(d.shape[0]):
        if not d[c] < influence:
            continue
        de = max(d[c], contact)
        excess = 1.0 / de - 1.0 / influence
        coef = -2.0 * excess / (de * de)
        crit += excess * excess + coef * (d[c] - de)
        nx, ny, nz = N[c, 0], N[c, 1], N[c, 2]
        for j in range(k[c]):
            ax, ay, az = axes[j, 0], axes[j, 1], axes[j, 2]
            px, py, pz = P[c, 0] - origins[j, 0], P[c, 1] - origins[j, 1], P[c, 2] - origins[j, 2]
            grad[j] += coef * (nx * (ay * pz - az * py) + ny * (az * px - ax * pz) + nz * (ax * py - ay * px))
    return crit


@njit(cache=True)
def limit_criterion(q, lower, upper):
    """Chan–Dubey H(q) = Σ_i (q_max − q_min)² / (4 (q_max − q)(q − q_min)) (+∞ at or beyond a limit),
    summed in order."""
    acc = 0.0
    for i in range(q.shape[0]):
        span = upper[i] - lower[i]
        den = 4.0 * (upper[i] - q[i]) * (q[i] - lower[i])
        acc += span * span / den if den > 0 else math.inf
    return acc


@njit(cache=True)
def bounded_move(q, dq, lo, hi, cap, out):
    """``out`` (n,) = q + t dq (rad), t ≤ 1 the largest factor keeping every joint within ``cap`` rad
    of motion and inside [lo, hi] (the step stops where a joint reaches its bound; t ≥ 0)."""
    big = 0.0
    room = math.inf
    for i in range(q.shape[0]):
        big = max(big, abs(dq[i]))
        if dq[i] > 0:
            room = min(room, (hi[i] - q[i]) / dq[i])
        elif dq[i] < 0:
            room = min(room, (lo[i] - q[i]) / dq[i])
    t = max(min(1.0, cap / max(big, 1e-300), room), 0.0)
    for i in range(q.shape[0]):
        out[i] = min(max(q[i] + t * dq[i], lo[i]), hi[i])


@njit(cache=True)
def limit_gradient(q, lower, upper, out):
    """Chan–Dubey ∂H/∂q (rad⁻¹) into ``out`` (n,): (q_max − q_min)² (2q − q_max − q_min) /
    (4 (q_max − q)² (q − q_min)²), distances to the limits floored at 1e-6 rad."""
    for i in range(q.shape[0]):
        a = max(upper[i] - q[i], 1e-6)
        b = max(q[i] - lower[i], 1e-6)
        ab = a * b
        span = upper[i] - lower[i]
        out[i] = span * span * (2.0 * q[i] - upper[i] - lower[i]) / (4.0 * ab * ab)


@njit(cache=True)
def growing_terms(g, previous, first, gain, max_term, out):
    """Weighting terms min(gain |g_i|, max_term) where |g_i| has grown since ``previous`` (all of
    them when ``first``), else 0, added to ``out`` (n,); ``previous`` is updated to |g| in place."""
    for i in range(g.shape[0]):
        a = abs(g[i])
        if first or a >= previous[i]:
            out[i] += min(gain * a, max_term)
        previous[i] = a


@njit(cache=True)
def task_command(xdot_ff, gain, p_des, p, R_des, R, out):
    """Task command ``out`` (6,) = ẋ_ff + gain [p_des − p; log(R_des Rᵀ)] (table frame; m/s, rad/s).

    The SO(3) logarithm by the closed form of :func:`mocap.base.rotations.log_matrix`; returns False
    (``out`` unfinished) when the rotation error is beyond 3 rad, where the caller must use the
    robust route.
    """
    E = np.empty((3, 3))
    for r in range(3):
        for c in range(3):
            E[r, c] = R_des[r, 0] * R[c, 0] + R_des[r, 1] * R[c, 1] + R_des[r, 2] * R[c, 2]
    cth = 0.5 * (E[0, 0] + E[1, 1] + E[2, 2] - 1.0)
    wx, wy, wz = 0.5 * (E[2, 1] - E[1, 2]), 0.5 * (E[0, 2] - E[2, 0]), 0.5 * (E[1, 0] - E[0, 1])
    s = math.sqrt(wx * wx + wy * wy + wz * wz)
    a = math.atan2(s, max(min(cth, 1.0), -1.0))
    if s < 1e-9:
        f = 1.0
    elif a > 3.0:
        return False
    else:
        f = a / s
    for i in range(3):
        out[i] = xdot_ff[i] + gain * (p_des[i] - p[i])
    out[3] = xdot_ff[3] + gain * wx * f
    out[4] = xdot_ff[4] + gain * wy * f
    out[5] = xdot_ff[5] + gain * wz * f
    return True


@njit(cache=True)
def velocity_check(q, u, lo, hi, dt, inv_vmax):
    """For joint velocities u (n,) from q (n,) over dt (s): (max_i |u_i| / q̇_max,i, all u finite,
    every joint stays in [lo, hi] (rad): (lo − q)/dt ≤ u ≤ (hi − q)/dt)."""
    ratio = 0.0
    finite = True
    inside = True
    for i in range(q.shape[0]):
        if not math.isfinite(u[i]):
            finite = False
        ratio = max(ratio, abs(u[i]) * inv_vmax[i])
        if u[i] > (hi[i] - q[i]) / dt or u[i] < (lo[i] - q[i]) / dt:
            inside = False
    return ratio, finite, inside


@njit(cache=True)
def advance(q, u, dt, lo, hi, q_next, u_taken):
    """q_next = clip(q + u dt, lo, hi) (rad) and the velocity taken (q_next − q)/dt (rad/s), (n,)."""
    for i in range(q.shape[0]):
        x = min(max(q[i] + u[i] * dt, lo[i]), hi[i])
        q_next[i] = x
        u_taken[i] = (x - q[i]) / dt
