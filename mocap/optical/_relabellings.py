"""The other labellings of a frame's markers that distances allow, and whether an orientation prior rules them out.

A frame whose labels were decided by its predicted pose (a partial frame on a symmetric layout) is
labelled for certain only when no other labelling of its markers is possible: every relabelling
``φ`` of the labelled markers that keeps their inter-marker distances (within the labeller's
distance gate) and fits the layout rigidly implies another paddle orientation, ``R' = R Sᵀ`` with
``S m_i + c ≈ m_φ(i)`` (paddle frame), and the orientation prior of the frame must exclude each of
them (χ² over its gate). On the kite with its axis marker hidden, the mirror relabelling is a half
turn about the blade's symmetry axis; on an equilateral triangle the relabellings are thirds of a
turn about the blade normal and half turns about its medians.
"""
from __future__ import annotations

from functools import lru_cache
from itertools import permutations

import numpy as np

from ..base import rotations as quat
from ._pose import kabsch


@lru_cache(maxsize=256)
def _relabelling_rotations(model_key: bytes, M: int, labelled: tuple, tol: float) -> np.ndarray:
    model = np.frombuffer(model_key).reshape(M, 3)
    L = np.array(labelled, dtype=int)
    D = np.linalg.norm(model[:, None] - model[None], axis=-1)
    maps = np.array([p for p in permutations(range(M), len(L)) if p != tuple(L)], dtype=int).reshape(-1, len(L))
    if not len(maps) or len(L) < 3:
        return np.zeros((0, 3, 3))
    iu, ju = np.triu_indices(len(L), 1)
    keep = np.abs(D[maps[:, iu], maps[:, ju]] - D[L[iu], L[ju]]).max(1) < tol
    maps = maps[keep]
    if not len(maps):
        return np.zeros((0, 3, 3))
    S, c = kabsch(model[L], model[maps])                                   # (K,3,3): S m_L + c ≈ m_φ(L)
    fit = np.sqrt(np.mean(np.sum((model[L] @ np.swapaxes(S, 1, 2) + c[:, None] - model[maps]) ** 2, -1), -1))
    return S[fit < tol]


def relabelling_rotations(model: np.ndarray, labelled: np.ndarray, tol: float) -> np.ndarray:
    """Paddle-frame rotations ``S`` (K, 3, 3) of the relabellings of the ``labelled`` markers (mask (M,))
    that keep their inter-marker distances and rigid fit within ``tol`` (m); none below 3 markers
    (two markers and one ray leave no rigid relabelling without the third). Cached per layout and subset."""
    m = np.ascontiguousarray(model, dtype=float)
    return _relabelling_rotations(m.tobytes(), len(m), tuple(np.flatnonzero(labelled).tolist()), float(tol))


def alternative_orientations(q: np.ndarray, labelled: np.ndarray, model: np.ndarray, tol: float) -> np.ndarray:
    """Paddle orientations (n, K, 4) the other labellings of each frame's markers imply (NaN-padded).

    Parameters
    ----------
    q : ndarray, shape (n, 4)
        Orientations under the chosen labels (paddle → world).
    labelled : ndarray of bool, shape (n, M)
        Markers with a labelled observation in each frame.
    model : ndarray, shape (M, 3)
        Marker layout, paddle frame (m).
    tol : float
        Distance tolerance (m) of a relabelling (:func:`relabelling_rotations`).
    """
    masks, inverse = np.unique(labelled, axis=0, return_inverse=True) if len(q) else (np.zeros((0, 0)), [])
    rots = [relabelling_rotations(model, mask, tol) for mask in masks]      # a few distinct marker subsets
    out = np.full((len(q), max([len(S) for S in rots], default=0), 4), np.nan)
    inverse = np.asarray(inverse).ravel()
    for u, S in enumerate(rots):
        i = np.flatnonzero(inverse == u)
        if len(S) and len(i):
            out[i, :len(S)] = quat.multiply(q[i][:, None], quat.conjugate(quat.from_matrix(S))[None])   # R Sᵀ
    return out


def alternative_chi2(q_alt: np.ndarray, q_prior: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Least χ² (3 dof) of the other labellings' orientations ``q_alt`` (n, K, 4; NaN = none, from
    :func:`alternative_orientations`) against the orientation prior ``q_prior`` (n, 4), covariance
    ``P`` (n, 3, 3; rad², world-frame rotation vector). ``inf`` where no other labelling fits the distances."""
    if not q_alt.shape[1]:
        return np.full(len(q_alt), np.inf)
    dq = quat.multiply(q_alt, quat.conjugate(q_prior)[:, None])
    d = quat.log(dq * np.where(dq[..., :1] < 0, -1.0, 1.0))                                  # (n,K,3), |d| <= π
    chi2 = np.einsum("nki,nij,nkj->nk", d, np.linalg.inv(P + 1e-12 * np.eye(3)), d)
    return np.where(np.isfinite(chi2), chi2, np.inf).min(1)
