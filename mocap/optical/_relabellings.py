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


def alternative_chi2(q: np.ndarray, q_prior: np.ndarray, P: np.ndarray, labelled: np.ndarray, model: np.ndarray,
                     tol: float) -> np.ndarray:
    """Least χ² (3 dof) against the orientation prior of any other labelling of each frame's markers.

    Parameters
    ----------
    q : ndarray, shape (n, 4)
        Orientations under the chosen labels (paddle → world).
    q_prior : ndarray, shape (n, 4)
        Prior (predicted) orientations.
    P : ndarray, shape (n, 3, 3)
        Prior covariances (rad², world-frame rotation vector).
    labelled : ndarray of bool, shape (n, M)
        Markers with a labelled observation in each frame.
    model : ndarray, shape (M, 3)
        Marker layout, paddle frame (m).
    tol : float
        Distance tolerance (m) of a relabelling.

    Returns
    -------
    ndarray, shape (n,)
        ``inf`` where no other labelling fits the distances.
    """
    out = np.full(len(q), np.inf)
    if not len(q):
        return out
    Pinv = np.linalg.inv(P + 1e-12 * np.eye(3))
    masks, inverse = np.unique(labelled, axis=0, return_inverse=True)
    for u, mask in enumerate(masks):                                       # a few distinct marker subsets
        S = relabelling_rotations(model, mask, tol)
        i = np.flatnonzero(inverse.ravel() == u)
        if not len(S) or not len(i):
            continue
        q_alt = quat.multiply(q[i][:, None], quat.conjugate(quat.from_matrix(S))[None])       # (n,K,4): R Sᵀ
        dq = quat.multiply(q_alt, quat.conjugate(q_prior[i])[:, None])
        d = quat.log(dq * np.where(dq[..., :1] < 0, -1.0, 1.0))                                # (n,K,3), |d| <= π
        out[i] = np.einsum("nki,nij,nkj->nk", d, Pinv[i], d).min(1)
    return out
