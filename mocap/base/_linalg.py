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


def row_norms(x: np.ndarray) -> np.ndarray:
    """Euclidean norms (N,) of the rows of ``x`` (N, C), float: ``np.linalg.norm(x, axis=1)`` bit for
    bit (the squares summed left to right, as numpy reduces a row shorter than 8; longer rows, which
    numpy sums in another order, go to it), without its generic reduction, 2-3× faster on the (N, 3)
    streams of a session (IMU readings)."""
    x = np.asarray(x, float)
    if x.ndim != 2 or not 0 < x.shape[1] < 8:
        return np.linalg.norm(x, axis=1)
    s = x[:, 0] * x[:, 0]
    for c in range(1, x.shape[1]):
        s += x[:, c] * x[:, c]
    return np.sqrt(s)


def even_indices(count: int, n: int) -> np.ndarray:
    """``n`` indices (at most; int, increasing) evenly spread over ``0 … count − 1``, the first and the
    last included: ``np.unique(np.linspace(0, count − 1, n).round().astype(int))``, the repeats of the
    rounded (non-decreasing) grid dropped by comparison instead of numpy's hashing unique (3 ms for
    20 000 of them)."""
    k = np.linspace(0, count - 1, n).round().astype(int)
    return k[np.concatenate([[True], k[1:] != k[:-1]])] if len(k) else k
