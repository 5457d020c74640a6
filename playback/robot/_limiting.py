"""Compiled (numba, ``cache=True``) joint clamping and SNS velocity limiting of one IK control step
(:meth:`~playback.robot.IKController.step` and the compiled loop,
:func:`~playback.robot._kernels.control_loop`, call the same kernel).

A joint the weighted least-norm step would carry past its position limit is held at the limit and
the task ``J u = ẋ`` is re-solved with the other joints (the w_i → ∞ limit of the weighting); a
joint over its velocity limit runs at the limit and the others meet the task, if they can
(saturation in the null space, Flacco, De Luca & Khatib 2012), else all velocities are scaled down
together.  The reduced problems are solved by a second Lagrangian network with the main one's
parameters and its own warm-start state (``cu``, ``cv``, ``cn``: neurons and the number of free
joints they belong to, −1 none), or by the closed form.  Joint vectors (n,) in
:attr:`~playback.robot.Arm.joint_names` order (rad, rad/s); task rows ``[v; ω]`` (m,), table frame.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._kernels import network_equilibrium, network_implicit


@njit(cache=True)
def _reduced_solve(J, rhs, w, fixed, closed, warm, settle, max_iter, r, atol, rtol, cu, cv, cn, out):
    """The task re-solved with the joints not ``fixed`` (n,): their velocities into ``out`` (n,).

    Returns False when the reduced problem is singular (nothing written, the warm-start state
    unchanged) or its solution is not finite (the warm-start state forgotten).
    """
    m, n = J.shape
    nf = 0
    for c in range(n):
        if not fixed[c]:
            nf += 1
    Jf = np.empty((m, nf))
    wf = np.empty(nf)
    j = 0
    for c in range(n):
        if not fixed[c]:
            for i in range(m):
                Jf[i, j] = J[i, c]
            wf[j] = w[c]
            j += 1
    uf = np.zeros(nf)
    vf = np.zeros(m)
    if closed:
        if not network_equilibrium(Jf, rhs, wf, uf, vf):
            return False
    else:
        if warm and cn[0] == nf:
            uf[:] = cu[:nf]
            vf[:] = cv
        k, settled = network_implicit(Jf, rhs, wf, uf, vf, r, atol, rtol, max_iter)
        if k < 0 or (not settled and settle and not network_equilibrium(Jf, rhs, wf, uf, vf)):
            return False
        cu[:nf] = uf
        cv[:] = vf
        cn[0] = nf
    for c in range(nf):
        if not math.isfinite(uf[c]):
            cn[0] = -1
            return False
    j = 0
    for c in range(n):
        if not fixed[c]:
            out[c] = uf[j]
            j += 1
    return True


@njit(cache=True)
def clamp_velocities(u, J, xdot, w, u_lo, u_hi, closed, warm, settle, max_iter, r, atol, rtol, cu, cv, cn):
    """Joints whose velocity in ``u`` (n,) is outside [u_lo, u_hi] (n,) are held at the bound and the
    task ``J u = ẋ`` is re-solved with the others, up to 3 rounds while m joints stay free; ``u`` is
    updated in place (unchanged when a round's reduced problem fails)."""
    m, n = J.shape
    over = np.empty(n, dtype=np.bool_)
    fixed = np.zeros(n, dtype=np.bool_)
    u_fix = np.zeros(n)
    rhs = np.empty(m)
    trial = np.empty(n)
    for c in range(n):
        over[c] = u[c] > u_hi[c] or u[c] < u_lo[c]
    for _ in range(3):
        n_over = n_free = 0
        for c in range(n):
            n_over += over[c]
            n_free += not (fixed[c] or over[c])
        if n_over == 0 or n_free < m:
            break
        for c in range(n):
            if over[c]:
                u_fix[c] = min(max(u[c], u_lo[c]), u_hi[c])
                fixed[c] = True
        for i in range(m):
            acc = 0.0
            for c in range(n):
                if fixed[c]:
                    acc += J[i, c] * u_fix[c]
            rhs[i] = xdot[i] - acc
        trial[:] = u_fix
        if not _reduced_solve(J, rhs, w, fixed, closed, warm, settle, max_iter, r, atol, rtol, cu, cv, cn, trial):
            break
        u[:] = trial
        for c in range(n):
            over[c] = (u[c] > u_hi[c] or u[c] < u_lo[c]) and not fixed[c]


@njit(cache=True)
def limit_velocities(q, u, J, xdot, w, lo, hi, dt, inv_vmax, vmax, ratio, inside, sns, closed, warm, settle,
                     max_iter, r, atol, rtol, cu, cv, cn, out):
    """The joint velocities ``out`` (n,) a control step takes from ``q`` for the solver's ``u`` (n,).

    ``ratio`` = max_i |u_i| / q̇_max,i and ``inside`` (every joint stays in [lo, hi] over dt) as from
    :func:`~playback.robot._kernels.velocity_check`.  Not inside: joint clamping
    (:func:`clamp_velocities` to the position bounds).  Then, over the velocity limits ``vmax``:
    with ``sns`` the clamping to the velocity and position bounds, kept if it is within the
    limits and meets the task (|J u − ẋ|∞ ≤ 10⁻⁶ |ẋ|∞); otherwise all velocities scaled down
    together.  Returns whether the velocities had to be limited.
    """
    n = q.shape[0]
    out[:] = u
    r_after = ratio
    u_lo = np.empty(n)
    u_hi = np.empty(n)
    if not inside:
        for i in range(n):
            u_lo[i] = (lo[i] - q[i]) / dt
            u_hi[i] = (hi[i] - q[i]) / dt
        clamp_velocities(out, J, xdot, w, u_lo, u_hi, closed, warm, settle, max_iter, r, atol, rtol, cu, cv, cn)
        r_after = 0.0
        for i in range(n):
            r_after = max(r_after, abs(out[i]) * inv_vmax[i])
    limited = r_after > 1.0
    if limited and sns:
        for i in range(n):
            u_lo[i] = max((lo[i] - q[i]) / dt, -vmax[i])
            u_hi[i] = min((hi[i] - q[i]) / dt, vmax[i])
        u_sns = out.copy()
        clamp_velocities(u_sns, J, xdot, w, u_lo, u_hi, closed, warm, settle, max_iter, r, atol, rtol, cu, cv, cn)
        ok = True
        for i in range(n):
            ok = ok and abs(u_sns[i]) <= vmax[i] * (1 + 1e-9)
        m = J.shape[0]
        res = x_max = 0.0
        for i in range(m):
            acc = -xdot[i]
            for c in range(n):
                acc += J[i, c] * u_sns[c]
            res = max(res, abs(acc))
            x_max = max(x_max, abs(xdot[i]))
        if ok and res <= 1e-6 * max(x_max, 1e-9):
            out[:] = u_sns
            r_after = 1.0
    if r_after > 1.0:
        for i in range(n):
            out[i] = out[i] / r_after
    return limited
