"""Small dense products for the compiled kernels (numba, ``cache=True``), written into ``out``."""
from __future__ import annotations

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
