"""The compiled (numba, ``cache=True``) control loop of :meth:`~playback.robot.IKController.track`:
steps of the kernels of :mod:`playback.robot._kernels` (kinematics, weighting, network) and
:mod:`playback.robot._limiting` (joint clamping, SNS velocity limiting) in one call, in the order
of :meth:`~playback.robot.IKController.step`.  The glue that hands the controller's state in and
out is :mod:`playback.robot._loop`.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ._distance import body_witnesses
from ._kernels import (advance, body_gradient, carried_contacts, chain_kinematics, growing_terms, limit_gradient,
                       network_equilibrium, network_implicit, task_command, velocity_check)
from ._limiting import limit_velocities

# indices of the float parameters ``fp`` and the float state ``fs`` of :func:`control_loop`
FP_DT, FP_GAIN, FP_LIMIT_CAP, FP_BODY_GAIN, FP_BODY_CAP, FP_INFLUENCE, FP_LEVER, FP_TOLERANCE, FP_CONTACT, \
    FP_REACH, FP_R, FP_ATOL, FP_RTOL = range(13)
FS_D_QUERY, FS_DISTANCE, FS_CRITERION, FS_PEAK, FS_RATIO = range(5)
# integer parameters / state ``ist``: weighting mode (0 identity, 1 limits, 2 full), network max_iter,
# warm start, settle, compiled body queries, witness count, body calls, body queries, network
# iterations (sum), last n_iter, last settled, solver (0 network, 1 closed form), SNS velocity limiting
# (0: uniform scaling), velocity-limited steps (sum)
IS_MODE, IS_MAX_ITER, IS_WARM, IS_SETTLE, IS_COMPILED, IS_WITNESS, IS_CALLS, IS_QUERIES, IS_ITERS, IS_N_ITER, \
    IS_SETTLED, IS_SOLVER, IS_SNS, IS_LIMITED = range(14)


@njit(cache=True)
def _body_term(q, M, origins, axes, fp, fs, ist, wit, fresh, shapes, grad):
    """The body-collision gradient of :meth:`~playback.robot.BodyCollisionWeighting.gradient` into
    ``grad`` (n,), from the witness points ``wit`` = (q_query (n,), k (4,), local, N, body (4, 3),
    d (4,), P (4, 3)) of the last query carried with the links, or from a fresh compiled query
    (:func:`~playback.robot._distance.body_witnesses`, into ``fresh``, laid out as ``wit``).

    Returns the fresh query's witness count (≥ 0), −1 when none was made, −2 when the step must go
    to Python (pybullet query due).  Updates ``fs``'s distance, criterion and (fresh) query distance.
    """
    q_query, wk, wlocal, wN, wbody, wd, wP = wit
    moved = 0.0
    for i in range(q.shape[0]):
        moved += abs(q[i] - q_query[i])
    moved *= fp[FP_LEVER]
    grad[:] = 0.0
    fs[FS_CRITERION] = 0.0
    if moved < fs[FS_D_QUERY] - fp[FP_INFLUENCE]:
        return -1
    C = ist[IS_WITNESS]
    if moved <= fp[FP_TOLERANCE]:
        if C == 0:
            fs[FS_DISTANCE] = fp[FP_REACH]
            return -1
        carried_contacts(M, wk[:C], wlocal[:C], wN[:C], wbody[:C], wd[:C], wP[:C])
        fs[FS_DISTANCE] = wd[:C].min()
        fs[FS_CRITERION] = body_gradient(wd[:C], wk[:C], wP[:C], wN[:C], origins, axes, fp[FP_INFLUENCE],
                                         fp[FP_CONTACT], grad)
        return -1
    if ist[IS_COMPILED] == 0:
        return -2
    fq, fk, flocal, fN, fbody, fd, fP = fresh
    C = body_witnesses(M, *shapes[:13], fp[FP_REACH], fk, flocal, fN, fbody, fd, fP, *shapes[13:])
    if C < 0:
        return -2
    fq[:] = q
    if C == 0:
        fs[FS_D_QUERY] = fs[FS_DISTANCE] = fp[FP_REACH]
        return 0
    fs[FS_D_QUERY] = fs[FS_DISTANCE] = fd[:C].min()
    fs[FS_CRITERION] = body_gradient(fd[:C], fk[:C], fP[:C], fN[:C], origins, axes, fp[FP_INFLUENCE],
                                     fp[FP_CONTACT], grad)
    return C


@njit(cache=True)
def control_loop(i, q, P_des, R_des, FF, H, axes_local, tip, lower, upper, lo, hi, inv_vmax, vmax, fp, fs, ist,
                 lim_prev, body_prev, wit, fresh, shapes, u_net, v_net, clamp_u, clamp_v, clamp_n, work, q_cmd, qd_cmd,
                 p_out, R_out, dist_out):
    """Control steps i, i+1, … of :meth:`~playback.robot.IKController.track`, each the same arithmetic
    as :meth:`~playback.robot.IKController.step` (the same kernels in the same order; the closed-form
    solver by Cholesky, :func:`network_equilibrium`, where the Python step uses LU), until the end or
    a step this loop leaves to Python; returns that step's index.

    Left to Python (nothing of that step is committed): a pybullet body query (compiled queries
    off, or a penetration without a unique answer), a rotation error beyond 3 rad, a failed
    Cholesky, a non-finite velocity.  Joint clamping and velocity limiting are :func:`~playback.robot._limiting.limit_velocities`
    (``vmax`` (n,) the velocity limits, rad/s; ``clamp_u`` (n,), ``clamp_v`` (m,), ``clamp_n`` (1,) the
    reduced problems' network state, updated in place).  ``q`` (n,) is
    the current joint vector (updated in place); ``P_des`` (N, 3), ``R_des`` (N, 3, 3), ``FF`` (N, 6)
    the targets and feed-forward (table frame); ``lim_prev``, ``body_prev`` (n,), ``wit`` (the body
    witness points, :func:`_body_term`), ``u_net`` (n,), ``v_net`` (m,) the weighting's and the
    network's state, committed in place after each step; ``fresh`` scratch laid out as ``wit``;
    ``shapes`` the collision shapes and GJK scratch (:meth:`~playback.robot.Arm.body_witnesses`);
    ``work`` scratch arrays (:func:`control_work`); outputs rows i… of ``q_cmd``, ``qd_cmd`` (N, n),
    ``p_out`` (N, 3), ``R_out`` (N, 3, 3), ``dist_out`` (N,).
    """
    M, origins, axes, p, R, J, w, g, grad, lim_new, body_new, xdot, u, v, q_next, u_taken, fs_try, u_cmd = work
    mode = ist[IS_MODE]
    dt = fp[FP_DT]
    N = P_des.shape[0]
    while i < N:
        chain_kinematics(q, H, axes_local, tip, M, origins, axes, p, R, J)
        w[:] = 1.0
        fs_try[:] = fs
        if mode > 0:
            limit_gradient(q, lower, upper, g)
            lim_new[:] = lim_prev
            growing_terms(g, lim_new, False, 1.0, fp[FP_LIMIT_CAP], w)
        queried = -1
        if mode == 2:
            queried = _body_term(q, M, origins, axes, fp, fs_try, ist, wit, fresh, shapes, grad)
            if queried == -2:
                return i
            body_new[:] = body_prev
            growing_terms(grad, body_new, False, fp[FP_BODY_GAIN], fp[FP_BODY_CAP], w)
        if not task_command(FF[i], fp[FP_GAIN], P_des[i], p, R_des[i], R, xdot):
            return i
        if ist[IS_WARM]:
            u[:] = u_net
            v[:] = v_net
        else:
            u[:] = 0.0
            v[:] = 0.0
        if ist[IS_SOLVER] == 1:         # the closed form (the network's equilibrium, one Cholesky)
            k, settled = 0, network_equilibrium(J, xdot, w, u, v)
            if not settled:
                return i
        else:
            k, settled = network_implicit(J, xdot, w, u, v, fp[FP_R], fp[FP_ATOL], fp[FP_RTOL], ist[IS_MAX_ITER])
            if k < 0 or (not settled and ist[IS_SETTLE] and not network_equilibrium(J, xdot, w, u, v)):
                return i
        ratio, finite, inside = velocity_check(q, u, lo, hi, dt, inv_vmax)
        if not finite:
            return i
        if inside and ratio <= 1.0:
            u_cmd[:] = u
        else:
            if limit_velocities(q, u, J, xdot, w, lo, hi, dt, inv_vmax, vmax, ratio, inside, ist[IS_SNS] == 1,
                                ist[IS_SOLVER] == 1, ist[IS_WARM] == 1, ist[IS_SETTLE] == 1, ist[IS_MAX_ITER],
                                fp[FP_R], fp[FP_ATOL], fp[FP_RTOL], clamp_u, clamp_v, clamp_n, u_cmd):
                ist[IS_LIMITED] += 1
        advance(q, u_cmd, dt, lo, hi, q_next, u_taken)
        # commit the step
        if mode > 0:
            lim_prev[:] = lim_new
        if mode == 2:
            body_prev[:] = body_new
            ist[IS_CALLS] += 1
            dist_out[i] = fs_try[FS_DISTANCE]
            if queried >= 0:
                wit[1][:] = fresh[1]
                wit[0][:] = fresh[0]
                wit[2][:] = fresh[2]
                wit[3][:] = fresh[3]
                wit[4][:] = fresh[4]
                wit[5][:] = fresh[5]
                wit[6][:] = fresh[6]
                ist[IS_WITNESS] = queried
                ist[IS_QUERIES] += 1
        fs[:] = fs_try
        fs[FS_RATIO] = ratio
        fs[FS_PEAK] = max(fs[FS_PEAK], ratio)
        u_net[:] = u
        v_net[:] = v
        ist[IS_ITERS] += k
        ist[IS_N_ITER] = k
        ist[IS_SETTLED] = settled
        q_cmd[i] = q
        qd_cmd[i] = u_taken
        p_out[i] = p
        R_out[i] = R
        q[:] = q_next
        i += 1
    return i


def control_work(n: int = 7, m: int = 6) -> tuple:
    """Scratch arrays of :func:`control_loop` for n joints and m task rows."""
    e = np.empty
    return (e((n, 4, 4)), e((n, 3)), e((n, 3)), e(3), e((3, 3)), e((m, n)), e(n), e(n), e(n), e(n), e(n),
            e(m), e(n), e(m), e(n), e(n), e(5), e(n))
