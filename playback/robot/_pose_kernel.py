"""The start-posture search's task step (:meth:`~playback.robot._pose.PoseSearch.task_step`)
compiled (numba, ``cache=True``): the damped least-squares step and the null-space part of the
criterion's gradient, with the joints held at their bounds, in one call.

In numpy the step costs ~90 µs (a 6×6 inverse, an SVD and some 30 small array calls, some 55
steps a search, 1.2 searches a rally ball); here it is a few µs. To keep the cold compile short
(numba's ``np.linalg`` costs seconds of compile per function that uses it, slice assignments
several times the code of element loops) the damped inverse Jᵀ(JJᵀ + 10⁻⁶I)⁻¹ e is a Cholesky
solve and the null-space projection of the gradient a Householder QR of Jᵀ, written as loops:
the same quantities as numpy's inverse and SVD to rounding (postures of whole searches agree to
~1e-14 rad, ``tests/playback/test_replay.py``), not bit for bit.

Where the compiled step cannot stand for numpy's it reports it and the numpy step is taken: a
null-space step whose free joints have no null space in the self-motion (the numpy step's
direction is then LAPACK's rounding noise, which the self-motion's step size scales up), or a
Jacobian too near singular to be sure of its rank (a bound of σ_max/σ_min over 10⁸; the numpy step
drops singular values below 10⁻⁹ σ_max).

Joint vectors in rad, the pose error ``[p; rotation vector]`` in the table frame (m, rad).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from mocap.base import cholesky_into

from ._kernels import cho_solve, gram_into

#: Kinds of :func:`task_step`: no null-space part, the descent of the reach, a self-motion step
NO_GRADIENT, DESCENT, SELF_MOTION = 0, 1, 2


@njit(inline="always")
def _damped_step(Jf, e, gain, dq):
    """``dq`` (k,) = Jfᵀ (Jf Jfᵀ + 10⁻⁶I)⁻¹ (gain e) for the free joints' Jacobian ``Jf`` (6, k)
    (Cholesky; False if the damped Gram matrix is not positive definite)."""
    m, k = Jf.shape
    G = gram_into(Jf, np.ones(k), 1e-6, np.empty((m, m)))
    if not cholesky_into(G, m, G):
        return False
    b = np.empty(m)
    for i in range(m):
        b[i] = gain * e[i]
    cho_solve(G, b)
    for c in range(k):
        acc = 0.0
        for i in range(m):
            acc += Jf[i, c] * b[i]
        dq[c] = acc
    return True


@njit(inline="always")
def _null_part(Jf, g, out):
    """``out`` (k,) = the part of ``g`` (k,) in the null space of ``Jf`` (6, k), (I − VVᵀ) g with V
    the row space, by a Householder QR of Jfᵀ (no pivoting). Returns 0, or 1 where the null space
    is empty (k ≤ 6; ``out`` zero), 2 where the rank is in doubt: ‖R‖_F ‖R⁻¹‖_F (a bound of
    σ_max/σ_min) above 10⁸."""
    m, k = Jf.shape
    if k <= m:
        for r in range(k):
            out[r] = 0.0
        return 1
    A, Vh, y = np.empty((k, m)), np.empty((m, k)), np.empty(k)   # Jfᵀ reduced in place to R; the
    for r in range(k):                                            # unit reflectors v_j on rows j…k−1
        y[r] = g[r]
        for c in range(m):
            A[r, c] = Jf[c, r]
    for j in range(m):
        norm = 0.0
        for r in range(j, k):
            norm += A[r, j] * A[r, j]
        norm = math.sqrt(norm)
        alpha = -norm if A[j, j] >= 0 else norm
        vn = 0.0
        for r in range(j, k):
            Vh[j, r] = A[r, j] - (alpha if r == j else 0.0)
            vn += Vh[j, r] * Vh[j, r]
        vn = math.sqrt(vn)
        if vn == 0.0:
            return 2
        for r in range(j, k):
            Vh[j, r] /= vn
        for c in range(j, m):                        # A ← (I − 2vvᵀ) A
            s = 0.0
            for r in range(j, k):
                s += Vh[j, r] * A[r, c]
            for r in range(j, k):
                A[r, c] -= 2.0 * s * Vh[j, r]
        s = 0.0                                      # y ← Qᵀ g, one reflector at a time
        for r in range(j, k):
            s += Vh[j, r] * y[r]
        for r in range(j, k):
            y[r] -= 2.0 * s * Vh[j, r]
    if _condition_bound(A, m) > 1e8:
        return 2
    for r in range(m):                               # keep the null-space coordinates, back to joints
        y[r] = 0.0
    for j in range(m - 1, -1, -1):
        s = 0.0
        for r in range(j, k):
            s += Vh[j, r] * y[r]
        for r in range(j, k):
            y[r] -= 2.0 * s * Vh[j, r]
    for r in range(k):
        out[r] = y[r]
    return 0


@njit(inline="always")
def _condition_bound(A, m):
    """‖R‖_F ‖R⁻¹‖_F (≥ σ_max/σ_min) of the upper triangle R of ``A[:m, :m]`` (inf if singular)."""
    fro, inv = 0.0, 0.0
    x = np.empty(m)
    for j in range(m):
        for i in range(j + 1):
            fro += A[i, j] * A[i, j]
        if A[j, j] == 0.0:
            return math.inf
    for col in range(m):                             # R x = e_col by back substitution
        for i in range(m - 1, -1, -1):
            acc = 1.0 if i == col else 0.0
            for c in range(i + 1, m):
                acc -= A[i, c] * x[c]
            x[i] = acc / A[i, i]
            inv += x[i] * x[i]
    return math.sqrt(fro * inv)


@njit(cache=True)
def task_step(q, e, J, gain, gradient, kind, alpha, cap, lo, hi, step, null):
    """:meth:`~playback.robot._pose.PoseSearch.task_step` from ``q`` (n,) with the pose error ``e``
    (6,), Jacobian ``J`` (6, n) and criterion gradient ``gradient`` (n,): the DLS step Δq = J⁺(gain e)
    into ``step`` (n,), with the null-space part −α N ∇C (at most ``cap`` rad per joint, into
    ``null``) unless ``kind`` is :data:`NO_GRADIENT`; joints at a bound (``lo``, ``hi``, rad) the step
    pushes outwards are held (up to 3 rounds). Returns the factor ≤ 1 the cap applied, or −1 where
    the numpy step must be taken instead (module docstring): the rank in doubt, or an empty null space
    in a :data:`SELF_MOTION` step (in a :data:`DESCENT` step the numpy step's null-space part is
    then rounding noise times 0.05, here 0)."""
    n = q.shape[0]
    free = np.ones(n, dtype=np.bool_)
    out = np.zeros(n, dtype=np.bool_)               # free joints the step pushes past their bound
    cols = np.empty(n, dtype=np.int64)
    held = False
    for i in range(n):
        held = held or q[i] >= hi[i] - 1e-12 or q[i] <= lo[i] + 1e-12
    capped = 1.0
    for _ in range(3):
        k = 0
        for i in range(n):
            if free[i]:
                cols[k] = i
                k += 1
        Jf, gf, dq, ns = np.empty((6, k)), np.empty(k), np.empty(k), np.zeros(k)
        for c in range(k):
            for r in range(6):
                Jf[r, c] = J[r, cols[c]]
            gf[c] = gradient[cols[c]]
        if not _damped_step(Jf, e, gain, dq):
            return -1.0
        capped = 1.0
        if kind != NO_GRADIENT:
            found = _null_part(Jf, gf, ns)
            if found == 2 or (found == 1 and kind == SELF_MOTION):
                return -1.0
            big = 0.0
            for c in range(k):
                ns[c] *= -alpha
                big = max(big, abs(ns[c]))
            if big > cap:
                capped = cap / big
                for c in range(k):
                    ns[c] *= capped
        for i in range(n):
            step[i] = null[i] = 0.0
        for c in range(k):
            null[cols[c]] = ns[c]
            step[cols[c]] = dq[c] + ns[c]
        if not held:
            break
        pushed, left = False, 0
        for i in range(n):
            out[i] = free[i] and ((q[i] >= hi[i] - 1e-12 and step[i] > 0) or (q[i] <= lo[i] + 1e-12 and step[i] < 0))
            pushed = pushed or out[i]
            if free[i] and not out[i]:
                left += 1
        if not pushed or left < 6:
            break
        for i in range(n):
            free[i] = free[i] and not out[i]
    return capped
