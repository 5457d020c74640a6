"""Labels carried across linked runs of frames by the pose itself, and left out where still ambiguous.

The labeller (:class:`~mocap.optical.MarkerLabeller`) groups consecutive frames into runs whose
labels follow from frame-to-frame continuity; each run then has one free choice, its *anchor* (which
of the relabellings of its first frame is right). Distances alone decide the anchor of a run only
when the layout is asymmetric enough. Here consecutive runs are linked through the predicted
orientation: the end of one run, extrapolated with its angular velocity, must land near the start of
the next under a compatible pair of anchors, within what a paddle can physically do (a bound on
angular velocity and acceleration). Anchors are then chosen jointly along the whole chain of runs
(min-plus dynamic programming with a log-step scan, vectorised over runs), and a run whose best
anchor does not beat the next best by ``margin`` (χ²) is *ambiguous*: its frames get no labels.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..base import rotations as quat

MAX_ANGULAR_VELOCITY = 50.0
"""Largest paddle angular velocity (rad/s, ≈ 2900 °/s) assumed physically reachable."""
MAX_ANGULAR_ACCELERATION = 1000.0
"""Largest paddle angular acceleration (rad/s²); simulated vigorous strokes reach ≈ 550."""
ORIENTATION_NOISE = np.deg2rad(4.0)
"""Slack (rad) for the noise of one frame's orientation from three triangulated markers."""
MAX_LINK_BOUND = np.deg2rad(30.0)
"""A link whose prediction bound exceeds this (rad) carries no information and is dropped."""
LINK_PENALTY = 1e4
"""χ² of an anchor pair whose predicted orientation misses the next run beyond the bound."""
MAX_ANCHORS = 6
"""Anchors per run kept for the chain (lowest run cost first)."""


@dataclass
class RunChain:
    """Runs of frames in time order and their candidate anchors.

    Attributes
    ----------
    first, last : ndarray of int, shape (N,)
        First and last frame of each run.
    anchors : ndarray of int, shape (N, K)
        Anchor (relabelling index) of each of the K kept candidates.
    cost : ndarray, shape (N, K)
        Summed labelling χ² of the run under each kept anchor.
    """

    first: np.ndarray
    last: np.ndarray
    anchors: np.ndarray
    cost: np.ndarray


def _min_plus(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Batched min-plus product ``C[n, i, k] = min_j A[n, i, j] + B[n, j, k]``."""
    return np.min(A[:, :, :, None] + B[:, None, :, :], axis=2)


def _scan(M: np.ndarray, reverse: bool = False) -> np.ndarray:
    """Inclusive min-plus prefix products ``M_0 ⊗ … ⊗ M_i`` (or suffix ``M_i ⊗ … ⊗ M_{n-1}``), log-step."""
    S = M.copy()
    k = 1
    while k < len(S):
        if reverse:
            S[:-k] = _min_plus(S[:-k], S[k:])
        else:
            S[k:] = _min_plus(S[:-k], S[k:])
        k *= 2
    return S


def min_marginals(unary: np.ndarray, pair: np.ndarray) -> np.ndarray:
    """Min-marginals of a chain: ``m[i, a]``, the least total cost of any anchor sequence with
    anchor ``a`` at run ``i``.

    Parameters
    ----------
    unary : ndarray, shape (N, K)
    pair : ndarray, shape (N - 1, K, K)
        Cost of anchors ``(a, b)`` at runs ``(i, i + 1)``.
    """
    N, K = unary.shape
    if N == 1:
        return unary.copy()
    M = pair + unary[1:, None, :]                                      # (N-1,K,K)
    fwd = _scan(M)
    alpha = np.empty((N, K))
    alpha[0] = unary[0]
    alpha[1:] = np.min(unary[0][None, :, None] + fwd, axis=1)
    bwd = _scan(M, reverse=True)
    beta = np.zeros((N, K))
    beta[:-1] = np.min(bwd, axis=2)
    return alpha + beta


def link_costs(t: np.ndarray, chain: RunChain, orientation) -> np.ndarray:
    """Pairwise anchor costs ``(N - 1, K, K)`` between consecutive runs of ``chain``.

    ``orientation(frames, anchors)`` gives the paddle quaternions ``(n, K, 4)`` of ``frames`` (n,)
    labelled under the anchors ``(n, K)``. The end of run ``i`` is extrapolated with its last two
    frames' angular velocity (or the start of run ``i + 1`` backwards with its first two, or with
    no velocity at all) to the other run; anchor pairs whose orientations differ by more than the
    physical bound cost :data:`LINK_PENALTY`, links whose bound exceeds :data:`MAX_LINK_BOUND` cost 0.
    """
    first, last, A = chain.first, chain.last, chain.anchors
    N, K = A.shape
    if N < 2:
        return np.zeros((0, K, K))
    e, f = last[:-1], first[1:]
    qe, qf = orientation(e, A[:-1]), orientation(f, A[1:])             # (N-1,K,4)
    fwd = last[:-1] > first[:-1]                                       # run i has two frames at its end
    bwd = ~fwd & (last[1:] > first[1:])
    src = np.where(fwd, e - 1, np.where(bwd, f + 1, e))
    q2 = np.where(fwd[:, None, None], orientation(src, A[:-1]), orientation(np.where(bwd, src, f), A[1:]))
    # angular velocity (world frame) from the two frames at one side; extrapolate to the other side
    near, anchor_side = np.where(fwd[:, None, None], qe, qf), np.where(fwd, e, f)
    dt_v = np.abs(t[anchor_side] - t[src])
    dq = quat.multiply(near, quat.conjugate(q2 * np.sign(np.sum(near * q2, -1, keepdims=True) + 1e-300)))
    w = quat.log(dq) / np.where(dt_v > 0, dt_v, 1.0)[:, None, None] * np.where(fwd, 1.0, -1.0)[:, None, None]
    has_v = fwd | bwd
    w = np.where(has_v[:, None, None], w, 0.0)
    gap = t[f] - t[e]
    step = np.where(fwd, gap, -gap)
    pred = quat.multiply(quat.exp(w * step[:, None, None]), near)      # (N-1,K,4) at the other side
    other = np.where(fwd[:, None, None], qf, qe)
    ang = quat.angle_between(pred[:, :, None], other[:, None, :])     # (N-1,K,K), predicted side first
    # in (anchor of run i, anchor of run i + 1) order
    ang = np.where(fwd[:, None, None], ang, np.swapaxes(ang, 1, 2))
    aa = MAX_ANGULAR_ACCELERATION
    w_err = 0.5 * aa * dt_v + 2.0
    bound = np.where(has_v, ORIENTATION_NOISE + w_err * gap + 0.5 * aa * gap ** 2,
                     ORIENTATION_NOISE + MAX_ANGULAR_VELOCITY * gap)
    cost = np.where(ang > bound[:, None, None], LINK_PENALTY, 0.0)
    cost[bound > MAX_LINK_BOUND] = 0.0
    cost[~np.isfinite(ang)] = 0.0
    return cost


def choose_anchors(t: np.ndarray, total: np.ndarray, first: np.ndarray, valid: np.ndarray, orientation,
                   margin: float) -> tuple:
    """Anchor of every run, chosen jointly along the chain of valid runs.

    Parameters
    ----------
    t : ndarray, shape (F,)
        Frame times (s).
    total : ndarray, shape (R, Q)
        Summed χ² of each run under each anchor.
    first : ndarray of int, shape (R,)
        First frame of each run (runs are consecutive and cover all F frames).
    valid : ndarray of bool, shape (R,)
        Runs that have a labelling at all.
    orientation : callable
        See :func:`link_costs`.
    margin : float
        Least χ² by which the chosen anchor must beat every other for the run to be decided.

    Returns
    -------
    anchor : ndarray of int, shape (R,)
    decided : ndarray of bool, shape (R,)
    """
    R, Q = total.shape
    anchor = np.argmin(total, 1)
    decided = np.zeros(R, dtype=bool)
    vi = np.flatnonzero(valid)
    if len(vi) == 0:
        return anchor, decided
    last = np.append(first[1:], len(t)) - 1
    K = min(Q, MAX_ANCHORS)
    kept = np.argsort(total[vi], axis=1, kind="stable")[:, :K]
    chain = RunChain(first[vi], last[vi], kept, np.take_along_axis(total[vi], kept, 1))
    pair = link_costs(t, chain, orientation)
    m = min_marginals(chain.cost, pair)
    order = np.argsort(m, axis=1, kind="stable")
    best = np.take_along_axis(m, order[:, :1], 1)[:, 0]
    second = np.take_along_axis(m, order[:, 1:2], 1)[:, 0] if K > 1 else np.full(len(vi), np.inf)
    anchor[vi] = np.take_along_axis(kept, order[:, :1], 1)[:, 0]
    decided[vi] = second - best >= margin
    return anchor, decided
