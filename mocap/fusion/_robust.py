"""Robust least squares and its uncertainty, for the estimators run before the filter.

Huber-weighted least squares, a delete-one-block jackknife covariance (Efron & Stein 1981;
Künsch 1989 for blocks of correlated rows) and the Wald statistic ``xᵀ Σ⁻¹ x`` that decides whether
an estimate is significant, with its p-value (:func:`jackknife_p_value`: the covariance is itself
estimated from the blocks, so the statistic is Hotelling's T², not χ²).
"""
from __future__ import annotations

import numpy as np
from numba import njit
from scipy.special import fdtrc

from ..base import cholesky_into
from ._held_out import compiled_refits
from ._kernels import _cho_solve, call_noting_compile, huber_scale, huber_weight


def huber_lstsq(A, y, k=1.5, iterations=8):
    """Huber-weighted least squares ``A x ≈ y`` with 3-row blocks weighted together.

    Parameters: A (T, 3, n), y (T, 3). Returns x (n,), the residuals (T, 3) and the weights (T,).
    Compiled (:func:`_huber_kernel`); the numpy loop when its normal equations are ill-conditioned.
    """
    A, y = np.require(A, float, "CW"), np.require(y, float, "CW")      # the kernel's one signature
    T, B, n = A.shape
    x, w, r = np.zeros(n), np.ones(T), np.empty((T, B))
    if T and call_noting_compile(_huber_kernel, A, y, float(k), int(iterations), 1e-10, x, w, r):
        return x, r, w
    w = np.ones(T)
    x = np.zeros(n)
    for _ in range(iterations):
        Aw = A * np.sqrt(w)[:, None, None]
        yw = y * np.sqrt(w)[:, None]
        x = _lstsq(Aw.reshape(-1, n), yw.reshape(-1))
        r = y - A @ x
        e = np.linalg.norm(r, axis=1)
        s = 1.4826 * np.median(e) / np.sqrt(2.0) + 1e-12      # per-component scale of a 3-vector norm
        u = e / (k * s * np.sqrt(3.0))
        w = np.where(u <= 1.0, 1.0, 1.0 / np.maximum(u, 1e-12))
    return x, y - A @ x, w


@njit(cache=True)
def _huber_kernel(A, y, k, iterations, min_pivot, x, w, r):
    """:func:`huber_lstsq`'s loop in compiled code (the normal equations of :func:`_lstsq`, rows
    weighted by ``w``), into ``x``, ``w``, ``r``; False when a column is zero or the equations are
    ill-conditioned (nothing is then to be trusted in the outputs)."""
    T, B, n = A.shape
    sc, g, a_s, z = np.empty(n), np.empty(n), np.empty(n), np.empty((n, 1))
    G, L = np.empty((n, n)), np.zeros((n, n))
    e = np.empty(T)
    for _ in range(iterations):
        sc[:] = 0.0
        for t in range(T):
            for b in range(B):
                for i in range(n):
                    sc[i] += w[t] * A[t, b, i] * A[t, b, i]
        for i in range(n):
            if not (sc[i] > 0 and np.isfinite(sc[i])):
                return False
            sc[i] = np.sqrt(sc[i])
        G[:, :] = 0.0
        g[:] = 0.0
        for t in range(T):
            for b in range(B):
                for i in range(n):
                    a_s[i] = A[t, b, i] / sc[i]
                for i in range(n):
                    ai = w[t] * A[t, b, i] / sc[i]
                    g[i] += ai * y[t, b]
                    for j in range(i + 1):
                        G[i, j] += ai * a_s[j]
        if not cholesky_into(G, n, L):
            return False
        for i in range(n):
            if L[i, i] * L[i, i] <= min_pivot:
                return False
        z[:, 0] = g
        _cho_solve(L, n, z, 1)          # L Lᵀ z = g
        for i in range(n):
            x[i] = z[i, 0] / sc[i]
        for t in range(T):
            q = 0.0
            for b in range(B):
                s = y[t, b]
                for i in range(n):
                    s -= A[t, b, i] * x[i]
                r[t, b] = s
                q += s * s
            e[t] = np.sqrt(q)
        scale = huber_scale(e)
        for t in range(T):
            w[t] = huber_weight(e[t], k, scale)
    if iterations == 0:
        for t in range(T):
            for b in range(B):
                r[t, b] = y[t, b]
    return True


def _lstsq(M, y, min_pivot=1e-10):
    """Least squares ``M x ≈ y`` (M (m, n), m ≫ n) by the normal equations of the column-equilibrated
    ``M`` (a Cholesky factor of an (n, n) matrix instead of an SVD of the tall one; the same solution
    to ~1e-12 relative); ``np.linalg.lstsq`` when a column is zero or the columns are nearly
    dependent (a squared Cholesky pivot below ``min_pivot``)."""
    scale = np.sqrt(np.einsum("ij,ij->j", M, M))
    if np.all(scale > 0) and np.all(np.isfinite(scale)):
        Ms = M / scale
        G = Ms.T @ Ms
        try:
            L = np.linalg.cholesky(G)
        except np.linalg.LinAlgError:
            L = None
        if L is not None and np.min(np.diag(L)) ** 2 > min_pivot:
            z = np.linalg.solve(L.T, np.linalg.solve(L, Ms.T @ y))
            return z / scale
    return np.linalg.lstsq(M, y, rcond=None)[0]


def held_out_refits(A, y, k, blocks, c, compiled=True):
    """Delete-one-block refits of the robust fit ``A x ≈ y`` with and without its first ``k`` columns
    (the parameters tested; the rest are nuisance), over ``blocks`` contiguous blocks of rows.

    Parameters: A (T, B, n), y (T, B), ``c`` the Huber threshold of the held-out loss (units of ``y``,
    on a row's B-vector residual). Returns the tested parameters with each block left out
    (blocks, k) and the held-out gain per block (blocks,): the Huber loss of the left-out block's
    residuals predicted without the tested columns minus with them (units of ``y`` squared).
    Compiled (:func:`mocap.fusion._held_out.compiled_refits`); a block whose refit is
    ill-conditioned there, or every block with ``compiled=False`` (the reference: the same fits to
    rounding), is refitted by :func:`huber_lstsq` on copies of its kept rows.
    """
    edges = np.linspace(0, len(y), blocks + 1).astype(int)
    if compiled:
        xs, gain, ok = compiled_refits(A, y, k, edges, c)
    else:
        xs, gain, ok = np.zeros((blocks, k)), np.zeros(blocks), np.zeros(blocks, bool)
    for b in np.flatnonzero(~ok):
        xs[b], gain[b] = _refit_block(A, y, k, edges[b], edges[b + 1], c)
    return xs, gain


def _refit_block(A, y, k, lo, hi, c) -> tuple:
    """One block of :func:`held_out_refits` (rows ``lo … hi-1`` left out) by :func:`huber_lstsq` on
    copies of the kept rows: the tested parameters (k,) and the held-out gain."""
    keep = np.ones(len(y), bool)
    keep[lo:hi] = False

    def loss(r):
        n = np.linalg.norm(r, axis=1)
        return float(np.sum(np.where(n <= c, 0.5 * n**2, c * n - 0.5 * c**2)))

    A_keep, y_keep = A[keep], y[keep]
    x = huber_lstsq(A_keep, y_keep, iterations=4)[0]
    x0 = huber_lstsq(A_keep[:, :, k:], y_keep, iterations=4)[0]
    out = ~keep
    return x[:k], loss(y[out] - A[out][:, :, k:] @ x0) - loss(y[out] - A[out] @ x)


def held_out_test(A, y, x, e, k, blocks) -> dict:
    """The test of the first ``k`` parameters of the robust fit ``x`` of ``A x ≈ y`` (A (T, B, n),
    y (T, B); ``e`` (T,) the norms of its rows' residuals): the delete-one-block refits
    (:func:`held_out_refits`, Huber threshold 1.5 robust sd of ``e``), their jackknife covariance
    ``cov`` (k, k), Hotelling's ``chi2`` of ``x[:k]`` against it with its ``p_value`` (F(k, blocks − k),
    :func:`jackknife_p_value`), and the summed ``held_out_gain`` with its standard error
    ``held_out_gain_sigma`` (units of ``y`` squared)."""
    xs, gains = held_out_refits(A, y, k, blocks, 1.5 * 1.4826 * np.median(e) * np.sqrt(1.5))
    return block_test(x[:k], jackknife_spread(xs), gains)


def block_test(x, cov, gains) -> dict:
    """A delete-one-block test's summary: ``cov`` (k, k) the jackknife covariance of the tested
    difference ``x`` (k,), Hotelling's ``chi2`` of ``x`` against it with its ``p_value`` (F(k,
    blocks − k), :func:`jackknife_p_value`), and the held-out gains (blocks,) of the blocks summed,
    ``held_out_gain``, with its standard error ``held_out_gain_sigma`` (the gains' units)."""
    blocks, chi2 = len(gains), wald_chi2(x, cov)
    return {"cov": cov, "chi2": chi2, "p_value": jackknife_p_value(chi2, len(x), blocks),
            "held_out_gain": float(gains.sum()), "held_out_gain_sigma": float(np.sqrt(blocks) * np.std(gains, ddof=1))}


def jackknife_spread(xs) -> np.ndarray:
    """The delete-one-block jackknife covariance (k, k) of the estimates ``xs`` (blocks, k), each
    with one block left out: ``(B − 1)/B Σ (x_b − x̄)(x_b − x̄)ᵀ``."""
    xs = np.asarray(xs, float)
    dev = xs - xs.mean(axis=0)
    return (len(xs) - 1) / len(xs) * dev.T @ dev


def jackknife_covariance(fit, n, blocks):
    """Delete-one-block jackknife covariance of ``fit(keep_mask) -> (k,)`` over ``blocks``
    contiguous blocks of ``n`` rows."""
    edges = np.linspace(0, n, blocks + 1).astype(int)
    xs = []
    for b in range(blocks):
        keep = np.ones(n, bool)
        keep[edges[b]:edges[b + 1]] = False
        xs.append(fit(keep))
    return jackknife_spread(xs)



def weighted_jackknife_covariance(A, y, w, blocks):
    """Delete-one-block jackknife covariance of the weighted least squares ``A x ≈ y`` (rows
    weighted by ``w``, e.g. the final weights of :func:`huber_lstsq`) over ``blocks`` contiguous
    blocks of rows, by rank updates: each block's normal equations subtracted from the whole's
    (the weights held, no refit; with reweighting the refits' covariance agrees to a few percent).

    Parameters: A (T, B, n), y (T, B), w (T,). Returns the covariance (n, n) of ``x``.
    """
    T, _, n = A.shape
    starts = np.linspace(0, T, blocks + 1).astype(int)[:-1]
    Aw = A * w[:, None, None]
    N_b = np.add.reduceat(np.einsum("tbi,tbj->tij", Aw, A), starts, axis=0)     # (blocks, n, n)
    g_b = np.add.reduceat(np.einsum("tbi,tb->ti", Aw, y), starts, axis=0)       # (blocks, n)
    N, g = N_b.sum(axis=0) - N_b, g_b.sum(axis=0) - g_b
    sc = np.sqrt(np.einsum("kii->ki", N))[:, :, None]                          # column equilibration
    xs = np.linalg.solve(N / sc / np.swapaxes(sc, 1, 2), (g[:, :, None] / sc))[:, :, 0] / sc[:, :, 0]
    return jackknife_spread(xs)


def effective_blocks(A, w, blocks, column) -> float:
    """Kish's effective number ``(Σ I_b)² / Σ I_b²`` of ``blocks`` contiguous blocks of rows of the
    weighted least squares ``A x ≈ y`` (A (T, B, n), row weights w (T,)) for one parameter: I_b the
    block's information on it (its diagonal entry of the block's normal equations). ``blocks`` when
    the blocks carry it evenly, about 1 when one block carries it all: the degrees of freedom (plus
    one) of a delete-one-block jackknife variance of that parameter, e.g. of a slope in time fitted
    on a few strokes near a session's ends."""
    starts = np.linspace(0, len(A), blocks + 1).astype(int)[:-1]
    info = np.add.reduceat(w * np.einsum("tb,tb->t", A[:, :, column], A[:, :, column]), starts)
    total = float(np.sum(info))
    return total * total / float(np.sum(info * info)) if total > 0 else 0.0


def wald_chi2(x, cov) -> float:
    """``xᵀ Σ⁻¹ x`` (least squares when ``Σ`` is singular; 0 if that fails)."""
    try:
        return float(x @ np.linalg.lstsq(cov, x, rcond=None)[0])
    except np.linalg.LinAlgError:
        return 0.0


def jackknife_p_value(chi2, k, blocks) -> float:
    """The p-value of a Wald statistic ``xᵀ Σ⁻¹ x`` of ``k`` parameters whose covariance ``Σ`` is a
    delete-one-block jackknife over ``blocks`` blocks (about ``blocks − 1`` degrees of freedom).

    Such a ``Σ`` is itself an estimate, so the statistic is Hotelling's T², not χ²:
    ``(B − k) / (k (B − 1)) T² ~ F(k, B − k)``. With 10 blocks and 3 parameters a T² of 25 (p 4e-6
    as a χ²) has p ≈ 0.02. ``blocks`` may be an effective number (:func:`effective_blocks`). 1.0 when
    ``blocks ≤ k`` (no test possible).
    """
    if blocks <= k or not np.isfinite(chi2):
        return 1.0
    return float(fdtrc(k, blocks - k, max(float(chi2), 0.0) * (blocks - k) / (k * (blocks - 1))))
