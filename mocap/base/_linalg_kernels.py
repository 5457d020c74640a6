"""Small dense products for the compiled kernels (numba, ``cache=True``), written into ``out``."""
from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def matmul_into(A, B, out):
    """``out = A B`` (A (n, k), B (k, m))."""
    for i in range(A.shape[0]):
        for j in range(B.shape[1]):
            s = 0.0
            for k in range(A.shape[1]):
                s += A[i, k] * B[k, j]
            out[i, j] = s


@njit(cache=True)
def matmul_t_into(A, B, out):
    """``out = A Bᵀ`` (A (n, k), B (m, k))."""
    for i in range(A.shape[0]):
        for j in range(B.shape[0]):
            s = 0.0
            for k in range(A.shape[1]):
                s += A[i, k] * B[j, k]
            out[i, j] = s


@njit(cache=True)
def cholesky_into(A, n, L):
    """Lower Cholesky factor of ``A[:n, :n]`` into ``L``; False when not positive definite.

    Only the lower triangle of ``A`` is read; ``L`` may be ``A`` itself (factor in place).
    """
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return False
        L[j, j] = math.sqrt(d)
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
    return True
