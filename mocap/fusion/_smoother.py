"""Rauch–Tung–Striebel smoothing over the error state of :mod:`mocap.fusion`.

After each update the forward filter resets its error state into the nominal state, so every
epoch's posterior is expressed around its own nominal ``x⁺_k``. The smoothed estimate is kept as
a correction ``e_k`` to that nominal, ``x^s_k = x⁺_k ⊕ e_k``, and the RTS recursion becomes

    e_k = C_k (δx_{k+1} + e_{k+1}),     C_k = P⁺_k Φ_kᵀ (P⁻_{k+1})⁻¹,

where ``δx_{k+1}`` is the correction the filter applied at epoch ``k+1`` (so that
``x^s_{k+1} ⊖ x⁻_{k+1} ≈ δx_{k+1} + e_{k+1}``; the reset Jacobian ``I - ½[δθ]×`` is taken as
the identity, as is usual for small corrections). For a linear filter without resets this is
exactly the RTS smoother; ``tests/mocap/test_eskf.py`` checks it against
``filterpy.kalman.rts_smoother``. We do not call filterpy's smoother itself because it needs the
full covariance sequences (15×15 per epoch, twice) in memory and re-predicts with ``F`` and
``Q``, and it has no notion of the reset; the forward pass stores only the gains ``C_k``
(float32, ~0.9 kB per epoch), and a long pass keeps them in a temporary file
(:mod:`mocap.fusion._gain_store`), so memory does not grow with them.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ..base import rotations as quat
from ._kernels import call_noting_compile
from ._state import IBA, IBG, IP, IT, IV


def rts_gain(P_post: np.ndarray, Phi: np.ndarray, P_prior_next: np.ndarray) -> np.ndarray:
    """``C = P⁺ Φᵀ (P⁻_next)⁻¹`` for one interval (all (n, n))."""
    return np.linalg.solve(P_prior_next, Phi @ P_post).T


def rts_corrections(gains: np.ndarray, dx: np.ndarray) -> np.ndarray:
    """Backward RTS recursion for the corrections ``e_k`` to the forward posteriors.

    Parameters
    ----------
    gains : ndarray (E-1, n, n) or GainStore
        RTS gains ``C_k`` (a :class:`mocap.fusion._gain_store.GainStore`: read block by block,
        last first; the same values).
    dx : ndarray (E, n)
        Forward-filter correction at each epoch (zeros where there was no update).

    Returns
    -------
    ndarray (E, n)
        ``e_k``; ``e_{E-1} = 0``.
    """
    dx = np.asarray(dx, float)
    e = np.zeros(dx.shape)
    if isinstance(gains, np.ndarray):
        call_noting_compile(_rts_backward, gains, dx, e)
        return e
    carry = np.zeros(dx.shape[1])       # e[k1], the correction after the block
    for k0, k1, block in gains.blocks_reversed():
        d = dx[k0:k1 + 1].copy()
        d[-1] += carry                  # dx[k1] + e[k1]: the sum the one-pass recursion forms there
        part = np.zeros(d.shape)
        call_noting_compile(_rts_backward, block, d, part)
        e[k0:k1] = part[:-1]
        carry = e[k0]
    return e


@njit(cache=True)
def _rts_backward(gains, dx, e):
    """``e[k] = gains[k] (dx[k+1] + e[k+1])`` for ``k = E-2 … 0`` into ``e`` (E, n), in compiled code
    (the float32 gains taken to float64)."""
    E, n = dx.shape
    acc = np.zeros(n)
    s = np.empty(n)
    for k in range(E - 2, -1, -1):
        for c in range(n):
            s[c] = dx[k + 1, c] + acc[c]
        for r in range(n):
            a = 0.0
            for c in range(n):
                a += np.float64(gains[k, r, c]) * s[c]
            acc[r] = a
            e[k, r] = a


def smooth(fwd) -> dict:
    """Smoothed nominal states at the epochs of a :class:`mocap.fusion.ForwardPass`.

    With gains for only the first ``G`` intervals (a causal run, ``ErrorStateKF.gains_until_s``)
    the smoother runs over the first ``G + 1`` epochs alone, as if the session ended there.

    Returns
    -------
    dict
        ``p``, ``v`` (G+1, 3) IMU point, world; ``R`` (G+1, 3, 3) sensor → world; ``bg``, ``ba``
        (G+1, 3) sensor frame; ``e`` (G+1, 15) the corrections (G + 1 = E with every gain).
    """
    n = len(fwd.gain) + 1
    e = rts_corrections(fwd.gain, fwd.dx[:n])
    R = fwd.R[:n] @ quat.to_matrix(quat.exp(e[:, IT]))
    return {"p": fwd.p[:n] + e[:, IP], "v": fwd.v[:n] + e[:, IV], "R": R,
            "bg": fwd.bg[:n] + e[:, IBG], "ba": fwd.ba[:n] + e[:, IBA], "e": e}
