"""Symmetric positive-definite solves: one system with many right-hand sides, or many small systems."""
from __future__ import annotations

import numpy as np
from scipy.linalg.lapack import dposv


def solve_spd(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A⁻¹ B`` for one symmetric positive-definite ``A`` (n, n) and ``B`` (n,) or (n, k).

    LAPACK ``posv`` (Cholesky); least squares when ``A`` is not numerically positive definite.
    """
    _, x, info = dposv(A, B)
    return x if info == 0 else np.linalg.lstsq(A, B, rcond=None)[0]


def solve_spd_batch(H: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Solve ``H x = g`` for many small symmetric positive-definite systems (vectorised Cholesky).

    Parameters
    ----------
    H : ndarray, shape (N, n, n)
        Symmetric positive-definite matrices (e.g. damped Gauss–Newton normal matrices).
    g : ndarray, shape (N, n)

    Returns
    -------
    ndarray, shape (N, n)
        Solutions. The factorisation runs over the n columns with numpy on length-N arrays, much
        faster than a batched LAPACK call for n ≤ 6; systems it cannot factor (not numerically
        positive definite), and batches of fewer than 300, go to ``np.linalg.solve``.
    """
    N, n = g.shape
    if N < 300:                                   # few systems: one LAPACK call is cheaper
        return np.linalg.solve(H, g[..., None])[..., 0]
    h = [[H[:, i, j] for j in range(n)] for i in range(n)]
    L = [[None] * n for _ in range(n)]
    with np.errstate(invalid="ignore", divide="ignore"):
        for j in range(n):
            d = h[j][j]
            for k in range(j):
                d = d - L[j][k] * L[j][k]
            L[j][j] = np.sqrt(d)
            for i in range(j + 1, n):
                v = h[i][j]
                for k in range(j):
                    v = v - L[i][k] * L[j][k]
                L[i][j] = v / L[j][j]
        y = [None] * n
        for i in range(n):
            v = g[:, i]
            for k in range(i):
                v = v - L[i][k] * y[k]
            y[i] = v / L[i][i]
        x = [None] * n
        for i in range(n - 1, -1, -1):
            v = y[i]
            for k in range(i + 1, n):
                v = v - L[k][i] * x[k]
            x[i] = v / L[i][i]
    out = np.stack(x, axis=1)
    bad = ~np.isfinite(out).all(1)
    if bad.any():
        out[bad] = np.linalg.solve(H[bad], g[bad][..., None])[..., 0]
    return out
