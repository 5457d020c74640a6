"""The delete-one-block refits of a robust fit in compiled code (numba, ``cache=True``).

:func:`mocap.fusion._robust.held_out_refits` refits the Huber-weighted least squares ``A x ≈ y``
(A (T, B, n), rows of B components weighted together) with each of ``blocks`` contiguous blocks
of rows left out, with and without the tested columns, and predicts the left-out block. The lever
arm's test (20 blocks, 7 columns) and the gyro scale's (up to 40 blocks, 12 columns) did it with
two :func:`mocap.fusion.huber_lstsq` calls per block on copies of the kept rows: 50 ms of a 30 s
session's 330 ms fusion.

Here every refit works on the rows' own normal equations ``S_t = Σ_b A_tbᵀ A_tb``, ``g_t =
Σ_b A_tbᵀ y_tb``, formed once, and their sums per block: an iteration's weighted normal equations
are the other blocks' sums less ``(1 − w_t) S_t`` of the down-weighted rows only (most rows keep
weight 1; a block where those would take most of a diagonal entry is refitted on copies), then
column-equilibrated and solved by Cholesky as :func:`mocap.fusion.huber_lstsq` does. The same
iterations, weights and scale (the median of the kept rows' residual norms): the same fits up to
the rounding of the sums' order (on the lever arm's and gyro scale's tests of a 30 s session the
refits agree to 1.2e-13 relative, the held-out gains to 1e-13 of their scale; 20 → 4 ms and 31 →
4 ms).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ..base import cholesky_into
from ._kernels import _cho_solve, call_noting_compile, huber_scale, huber_weight


@njit(cache=True)
def _refit(A, y, S, g, S_kept, g_kept, lo, hi, c0, k, iterations, x, w, e):
    """The Huber fit (threshold ``k``) of rows outside ``[lo, hi)`` on columns ``c0:`` into ``x``;
    ``S``, ``g`` the rows' normal equations, ``S_kept``, ``g_kept`` those of the kept rows summed,
    ``w`` (T,) and ``e`` (T,) workspaces. False when a column is zero or the equations are
    ill-conditioned (as :func:`mocap.fusion._robust._huber_kernel`), or when the down-weighted rows
    would take more than half of a diagonal entry (a column they carry: the difference would lose
    its digits; the caller refits the block on copies)."""
    T, B, n = A.shape
    m = n - c0
    G, L, z, sc = np.empty((m, m)), np.zeros((m, m)), np.empty((m, 1)), np.empty(m)
    w[:] = 1.0
    for _ in range(iterations):
        for i in range(m):
            z[i, 0] = g_kept[c0 + i]
            for j in range(i + 1):
                G[i, j] = S_kept[c0 + i, c0 + j]
        for t in range(T):
            if w[t] < 1.0 and (t < lo or t >= hi):
                f = 1.0 - w[t]
                for i in range(m):
                    z[i, 0] -= f * g[t, c0 + i]
                    for j in range(i + 1):
                        G[i, j] -= f * S[t, c0 + i, c0 + j]
        for i in range(m):
            if not (G[i, i] >= 0.5 * S_kept[c0 + i, c0 + i] and G[i, i] > 0 and np.isfinite(G[i, i])):
                return False
            sc[i] = np.sqrt(G[i, i])
        for i in range(m):
            z[i, 0] /= sc[i]
            for j in range(i + 1):
                G[i, j] /= sc[i] * sc[j]
        if not cholesky_into(G, m, L):
            return False
        for i in range(m):
            if L[i, i] * L[i, i] <= 1e-10:
                return False
        _cho_solve(L, m, z, 1)
        for i in range(m):
            x[i] = z[i, 0] / sc[i]
        kept = 0
        for t in range(T):
            if lo <= t < hi:
                continue
            q = 0.0
            for b in range(B):
                s = y[t, b]
                for i in range(m):
                    s -= A[t, b, c0 + i] * x[i]
                q += s * s
            e[kept] = np.sqrt(q)
            kept += 1
        scale = huber_scale(e[:kept])
        kept = 0
        for t in range(T):
            if lo <= t < hi:
                continue
            w[t] = huber_weight(e[kept], k, scale)
            kept += 1
    return True


@njit(cache=True)
def _refits_kernel(A, y, k, edges, iterations, huber, c, xs, gain, ok):
    """Every block's two refits and held-out gain (see :func:`held_out_refits`) into ``xs`` (blocks, k),
    ``gain`` (blocks,) and ``ok`` (blocks,): False where a refit failed (the caller redoes that block)."""
    T, B, n = A.shape
    blocks = len(edges) - 1
    S, g = np.zeros((T, n, n)), np.zeros((T, n))                  # each row's normal equations (lower)
    S_blk, g_blk = np.zeros((blocks, n, n)), np.zeros((blocks, n))   # and their sums per block
    for blk in range(blocks):
        for t in range(edges[blk], edges[blk + 1]):
            for b in range(B):
                for i in range(n):
                    a = A[t, b, i]
                    g[t, i] += a * y[t, b]
                    for j in range(i + 1):
                        S[t, i, j] += a * A[t, b, j]
            for i in range(n):
                g_blk[blk, i] += g[t, i]
                for j in range(i + 1):
                    S_blk[blk, i, j] += S[t, i, j]
    S_kept, g_kept = np.empty((n, n)), np.empty(n)
    x, w, e = np.empty(n), np.empty(T), np.empty(T)
    loss = np.zeros(2)
    for blk in range(blocks):
        lo, hi = edges[blk], edges[blk + 1]
        S_kept[:, :], g_kept[:] = 0.0, 0.0          # the other blocks' sums (no difference of large sums)
        for other in range(blocks):
            if other != blk:
                S_kept += S_blk[other]
                g_kept += g_blk[other]
        ok[blk] = True
        for fit in range(2):                         # with the tested columns, then without (from column k)
            c0 = fit * k
            if not _refit(A, y, S, g, S_kept, g_kept, lo, hi, c0, huber, iterations, x, w, e):
                ok[blk] = False
                break
            if fit == 0:
                xs[blk, :] = x[:k]
            loss[fit] = 0.0                          # the Huber loss of the left-out rows' predictions
            for t in range(lo, hi):
                q = 0.0
                for b in range(B):
                    s = y[t, b]
                    for i in range(c0, n):
                        s -= A[t, b, i] * x[i - c0]
                    q += s * s
                r = np.sqrt(q)
                loss[fit] += 0.5 * r * r if r <= c else c * r - 0.5 * c * c
        gain[blk] = loss[1] - loss[0]


def compiled_refits(A, y, k, edges, c, iterations=4, huber=1.5) -> tuple:
    """``(xs (blocks, k), gain (blocks,), ok (blocks,) bool)`` of the delete-one-block refits over the
    row ranges ``edges[b] … edges[b + 1]`` (see :func:`mocap.fusion._robust.held_out_refits`)."""
    A, y = np.require(A, float, "CW"), np.require(y, float, "CW")      # the kernel's one signature
    blocks = len(edges) - 1
    xs, gain, ok = np.zeros((blocks, k)), np.zeros(blocks), np.zeros(blocks, np.bool_)
    call_noting_compile(_refits_kernel, A, y, int(k), np.asarray(edges, np.int64), int(iterations), float(huber),
                        float(c), xs, gain, ok)
    return xs, gain, ok
