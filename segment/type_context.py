"""Stroke types in context: a sticky hidden-Markov smoothing along a recording's strokes (issue 20).

Players play runs of one stroke type (a drill, a rally pattern), so a stroke's neighbours say
something about its type. :func:`smooth_types` treats the type of the strokes, in time order, as a
Markov chain that keeps its type from one stroke to the next with probability ``1 - switch`` and
switches to each of the ``K - 1`` other types with probability ``switch / (K - 1)``; the
classifier's per-stroke probabilities are the emissions (the classifier is taken as calibrated
under a uniform prior). The forward-backward algorithm gives every stroke's posterior type
probability given *all* strokes of the recording.

``switch`` is a stated hyperparameter, not a property of the data: it says how often a player is
expected to change stroke type. ``switch = (K - 1) / K`` makes every row of the transition matrix
uniform, i.e. no smoothing at all (the posterior is the classifier's probability). Small values
(0.01) make long runs sticky and can erase a short real run (1–3 strokes of another type) when
the classifier is not confident about it. The shipped value (:data:`segment.train.TYPE_SWITCH`)
and how it was chosen (nested cross-validation on synthetic mixed-type sequences, never by
assuming one type per session) are documented in data/models/README.md.
"""
from __future__ import annotations

import numpy as np


def transition_matrix(k: int, switch: float) -> np.ndarray:
    """The sticky transition matrix (k, k): ``1 - switch`` on the diagonal, ``switch / (k - 1)`` elsewhere."""
    if k < 2:
        raise ValueError(f"need at least two types, got {k}")
    if not 0.0 < switch < 1.0:
        raise ValueError(f"switch must be in (0, 1), got {switch!r}")
    A = np.full((k, k), switch / (k - 1))
    np.fill_diagonal(A, 1.0 - switch)
    return A


def smooth_types(p: np.ndarray, switch: float) -> np.ndarray:
    """Posterior type probabilities of a sequence of strokes given all of them (forward-backward).

    Parameters
    ----------
    p : ndarray, shape (n, k)
        Per-stroke class probabilities of the classifier (rows sum to 1), strokes in time order.
    switch : float
        Probability (0–1, exclusive) that a stroke's type differs from the previous stroke's.

    Returns
    -------
    ndarray, shape (n, k)
        Smoothed probabilities (rows sum to 1); equal to ``p`` for ``switch = (k - 1) / k``.

    Notes
    -----
    The recursion over strokes is sequential (each step needs the previous one); it costs
    O(n k²) with k = 5 types, microseconds per stroke. Every step is normalised, so long sequences
    do not underflow; a stroke with probability 0 for every class is treated as uninformative.
    """
    p = np.asarray(p, dtype=float)
    if p.ndim != 2:
        raise ValueError(f"p must be (n, k), got shape {p.shape}")
    n, k = p.shape
    if n == 0:
        return p.copy()
    A = transition_matrix(k, switch)
    total = p.sum(axis=1, keepdims=True)
    emit = np.where(total > 0, p / np.where(total > 0, total, 1.0), 1.0 / k)
    emit = np.maximum(emit, 1e-300)
    fwd = np.empty((n, k))
    bwd = np.empty((n, k))
    fwd[0] = emit[0] / emit[0].sum()
    for i in range(1, n):
        f = (fwd[i - 1] @ A) * emit[i]
        fwd[i] = f / f.sum()
    bwd[-1] = 1.0 / k
    for i in range(n - 2, -1, -1):
        b = A @ (emit[i + 1] * bwd[i + 1])
        bwd[i] = b / b.sum()
    post = fwd * bwd
    return post / post.sum(axis=1, keepdims=True)
