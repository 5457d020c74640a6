"""Compiled rotation conversions (numba, ``cache=True``) for :mod:`mocap.base.rotations`.

:func:`matrix_checks` and :func:`markley_quaternions` do what ``scipy.spatial.transform.Rotation.from_matrix``
does for a stack of matrices (the determinant and orthogonality checks, then F. L. Markley's
"Unit quaternion from rotation matrix", 2008), in one compiled pass instead of some twenty numpy
passes over the stack; same results to rounding (``tests/mocap/test_rotations.py``).
:func:`exp_times_into`, :func:`geodesic_blend_into` and :func:`step_rotvecs_into` (and :func:`multiply_into`, one product) are compositions of
:func:`~mocap.base.rotations.exp`, ``multiply``, ``log`` and ``normalize`` over a stack of poses (a
pattern's orientations, the rally's re-plan blends, the IK's feed-forward rates), the same formulas in
one pass (``tests/mocap/test_quaternion.py``). Arrays are C-contiguous float64.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def matrix_checks(m, det, orthogonal):
    """Per matrix of ``m`` (N, 3, 3): the determinant into ``det`` (N,) and whether ``m mᵀ`` is
    the identity within scipy's tolerance (``isclose``, atol 1e-12, rtol 1e-5) into ``orthogonal``."""
    for i in range(m.shape[0]):
        a = m[i]
        det[i] = (a[0, 0] * (a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1])
                  - a[0, 1] * (a[1, 0] * a[2, 2] - a[1, 2] * a[2, 0])
                  + a[0, 2] * (a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]))
        ok = True
        for r in range(3):
            for c in range(3):
                g = a[r, 0] * a[c, 0] + a[r, 1] * a[c, 1] + a[r, 2] * a[c, 2]
                e = 1.0 if r == c else 0.0
                if not abs(g - e) <= 1e-12 + 1e-5 * e:
                    ok = False
        orthogonal[i] = ok


@njit(cache=True)
def markley_quaternions(m, out):
    """``[w, x, y, z]`` unit quaternions (``w ≥ 0``) of the orthogonal matrices ``m`` (N, 3, 3) into
    ``out`` (N, 4): the largest of the trace and the diagonal picks the formula (the first on ties)."""
    q = np.empty(4)
    for i in range(m.shape[0]):
        a = m[i]
        tr = a[0, 0] + a[1, 1] + a[2, 2]
        choice, best = 0, a[0, 0]
        for k, val in ((1, a[1, 1]), (2, a[2, 2]), (3, tr)):
            if val > best:
                choice, best = k, val
        if choice == 0:       # q is [x, y, z, w] here, as scipy's
            q[0], q[1], q[2], q[3] = 1 - tr + 2 * a[0, 0], a[1, 0] + a[0, 1], a[2, 0] + a[0, 2], a[2, 1] - a[1, 2]
        elif choice == 1:
            q[0], q[1], q[2], q[3] = a[1, 0] + a[0, 1], 1 - tr + 2 * a[1, 1], a[2, 1] + a[1, 2], a[0, 2] - a[2, 0]
        elif choice == 2:
            q[0], q[1], q[2], q[3] = a[2, 0] + a[0, 2], a[2, 1] + a[1, 2], 1 - tr + 2 * a[2, 2], a[1, 0] - a[0, 1]
        else:
            q[0], q[1], q[2], q[3] = a[2, 1] - a[1, 2], a[0, 2] - a[2, 0], a[1, 0] - a[0, 1], 1 + tr
        n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        sign = -1.0 if q[3] < 0 else 1.0
        out[i, 0] = sign * q[3] / n
        out[i, 1] = sign * q[0] / n
        out[i, 2] = sign * q[1] / n
        out[i, 3] = sign * q[2] / n


@njit(cache=True)
def multiply_into(a, b, out):
    """Hamilton product ``a ⊗ b`` of ``[w, x, y, z]`` quaternions (4,) into ``out`` (4,), which may be
    ``a`` or ``b``: :func:`mocap.base.rotations.multiply`'s sums in the same order."""
    aw, ax, ay, az = a[0], a[1], a[2], a[3]
    bw, bx, by, bz = b[0], b[1], b[2], b[3]
    out[0] = aw * bw - ax * bx - ay * by - az * bz
    out[1] = aw * bx + ax * bw + ay * bz - az * by
    out[2] = aw * by - ax * bz + ay * bw + az * bx
    out[3] = aw * bz + ax * by - ay * bx + az * bw


@njit(cache=True)
def slerp_into(t, q, tq, out):
    """Spherical linear interpolation of the unit quaternions ``q`` (N, 4) at the times ``t`` (N,),
    increasing, at ``tq`` (M,), inside ``[t[0], t[-1]]``) into ``out`` (M, 4), ``w ≥ 0`` — as scipy's
    ``Slerp``: interval ``i = searchsorted(t, tq) - 1`` (0 at ``t[0]``), ``q_i ⊗ Exp(α Log(q_i* ⊗ q_{i+1}))``
    with the shortest rotation between the two."""
    n = len(t)
    rel, step, qi = np.empty(4), np.empty(4), np.empty(4)
    i = 0
    for m in range(len(tq)):
        x = tq[m]
        # the first i with t[i] < x <= t[i+1] (searchsorted side left, minus one), from the last one
        if i > n - 2 or i < 0 or not (t[i] < x <= t[i + 1]):
            lo, hi = 0, n       # t[lo - 1] < x <= t[hi] ... binary search for the left insertion point
            while lo < hi:
                mid = (lo + hi) >> 1
                if t[mid] < x:
                    lo = mid + 1
                else:
                    hi = mid
            i = max(lo - 1, 0)
            i = min(i, n - 2)
        alpha = (x - t[i]) / (t[i + 1] - t[i])
        qi[0], qi[1], qi[2], qi[3] = q[i, 0], -q[i, 1], -q[i, 2], -q[i, 3]
        multiply_into(qi, q[i + 1], rel)
        if rel[0] < 0:
            for k in range(4):
                rel[k] = -rel[k]
        nv = math.sqrt(rel[1] * rel[1] + rel[2] * rel[2] + rel[3] * rel[3])
        angle = 2.0 * math.atan2(nv, rel[0])              # rotation angle of rel, in [0, π]
        half = 0.5 * alpha * angle
        s = math.sin(half) / nv if nv > 0 else 0.0
        step[0], step[1], step[2], step[3] = math.cos(half), rel[1] * s, rel[2] * s, rel[3] * s
        multiply_into(q[i], step, qi)
        nq = math.sqrt(qi[0] * qi[0] + qi[1] * qi[1] + qi[2] * qi[2] + qi[3] * qi[3])
        sign = -1.0 if qi[0] < 0 else 1.0
        for k in range(4):
            out[m, k] = sign * qi[k] / nq


@njit(cache=True)
def _exp_into(vx, vy, vz, b, out):
    """:func:`~mocap.base.rotations.exp` of the rotation vector ``b (vx, vy, vz)`` into ``out`` (4,)
    (the Taylor series of sin(θ/2)/θ below 1e-4 rad)."""
    x, y, z = b * vx, b * vy, b * vz
    angle = math.sqrt(x * x + y * y + z * z)
    half = 0.5 * angle
    sinc = 0.5 - angle * angle / 48.0 if angle < 1e-4 else math.sin(half) / angle
    out[0], out[1], out[2], out[3] = math.cos(half), x * sinc, y * sinc, z * sinc


@njit(cache=True)
def _normalized_into(q, out, i):
    """``q`` (4,) as a unit quaternion with ``w ≥ 0`` into row ``i`` of ``out`` (N, 4)."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if q[0] < 0:
        n = -n
    for k in range(4):
        out[i, k] = q[k] / n


@njit(cache=True)
def exp_times_into(r, q_ref, out):
    """``normalize(exp(r) ⊗ q_ref)`` (``w ≥ 0``) of the rotation vectors ``r`` (N, 3) (rad) and the
    quaternion ``q_ref`` (4,) into ``out`` (N, 4): :func:`~mocap.base.rotations.exp`,
    :func:`~mocap.base.rotations.multiply` and :func:`~mocap.base.rotations.normalize` in one pass."""
    e, p = np.empty(4), np.empty(4)
    for i in range(r.shape[0]):
        _exp_into(r[i, 0], r[i, 1], r[i, 2], 1.0, e)
        multiply_into(e, q_ref, p)
        _normalized_into(p, out, i)


@njit(cache=True)
def geodesic_blend_into(P, Q, p, q, b):
    """Blend the poses ``p`` (N, 3), ``q`` (N, 4) into ``P``, ``Q`` in place with the weights ``b`` (N,):
    ``P + b (p − P)`` and ``normalize(exp(b log(q ⊗ Q*)) ⊗ Q)`` (``w ≥ 0``; the logarithm of the
    relative rotation as :func:`~mocap.base.rotations.log`, angle in [0, π])."""
    rel, e, out = np.empty(4), np.empty(4), np.empty(4)
    qc = np.empty(4)
    for i in range(P.shape[0]):
        w = b[i]
        for k in range(3):
            P[i, k] = P[i, k] + w * (p[i, k] - P[i, k])
        _relative_log(q[i], Q[i], qc, rel)
        _exp_into(rel[0], rel[1], rel[2], w, e)
        multiply_into(e, Q[i], out)
        _normalized_into(out, Q, i)


@njit(cache=True)
def _relative_log(a, b, work, out):
    """:func:`~mocap.base.rotations.log` of ``a ⊗ b*`` (quaternions (4,)) into ``out[:3]`` (rad;
    ``work`` (4,) scratch)."""
    work[0], work[1], work[2], work[3] = b[0], -b[1], -b[2], -b[3]
    multiply_into(a, work, out)
    n = math.sqrt(out[0] * out[0] + out[1] * out[1] + out[2] * out[2] + out[3] * out[3])
    if out[0] < 0:
        n = -n
    rw, rx, ry, rz = min(max(out[0] / n, -1.0), 1.0), out[1] / n, out[2] / n, out[3] / n
    s = math.sqrt(rx * rx + ry * ry + rz * rz)
    if s < 1e-8:
        scale = 2.0 / (1.0 if rw == 0 else rw)
    else:
        scale = 2.0 * math.atan2(s, rw) / s
    out[0], out[1], out[2] = rx * scale, ry * scale, rz * scale


@njit(cache=True)
def step_rotvecs_into(q, dt, out):
    """``log(q[i+1] ⊗ q[i]*) / dt`` (the rotation from each quaternion of ``q`` (N, 4) to the next,
    over ``dt``) into ``out`` (N − 1, 3): :func:`~mocap.base.rotations.log` of
    :func:`~mocap.base.rotations.multiply` in one pass."""
    work, rel = np.empty(4), np.empty(4)
    for i in range(q.shape[0] - 1):
        _relative_log(q[i + 1], q[i], work, rel)
        for k in range(3):
            out[i, k] = rel[k] / dt
