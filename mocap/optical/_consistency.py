"""Poses that disagree with their neighbours in time: a wrong blob the pose fit cannot see.

A spurious blob next to a marker's image, in a camera pair with a narrow baseline, moves the
triangulated marker along the depth direction: the pose fit absorbs it with a rotation and every
reprojection residual stays at the noise level, so no per-frame test finds it. The neighbouring
frames do: a paddle's orientation cannot leave the chord between two nearby poses by more than its
angular acceleration allows (``½ a Δt_a Δt_b``), nor an extrapolation by more than ``½ a Δt_1 Δt_2``.
:func:`inconsistent_poses` flags the posed frames whose orientation leaves that bound by more than
``k`` times the combined pose uncertainty; a wrong frame also spoils its neighbours' predictions,
so of a cluster of frames over the bound the one whose removal leaves the others consistent is flagged.
"""
from __future__ import annotations

import numpy as np

from ..base import rotations as quat
from ._runs import MAX_ANGULAR_ACCELERATION, ORIENTATION_NOISE

MAX_NEIGHBOUR_GAP = 3
"""Largest distance (frames) of a posed neighbour used to predict a frame's orientation."""


def _neighbours(ok: np.ndarray, max_gap: int) -> tuple:
    """Nearest posed frames before and after each frame ``(F,)`` each (-1 = none within ``max_gap``),
    and the second nearest before / after."""
    F = len(ok)
    good = np.flatnonzero(ok)
    idx = np.arange(F)
    out = []
    for shift in (0, 1):
        k = np.searchsorted(good, idx, side="left") - 1 - shift           # shift-th posed frame < idx
        prv = np.where(k >= 0, good[np.clip(k, 0, max(len(good) - 1, 0))], -1) if len(good) else np.full(F, -1)
        k = np.searchsorted(good, idx, side="right") + shift              # shift-th posed frame > idx
        nxt = np.where(k < len(good), good[np.clip(k, 0, max(len(good) - 1, 0))], -1) if len(good) else np.full(F, -1)
        out += [np.where((prv >= 0) & (idx - prv <= max_gap * (1 + shift)), prv, -1),
                np.where((nxt >= 0) & (nxt - idx <= max_gap * (1 + shift)), nxt, -1)]
    return tuple(out)                                                      # prev1, next1, prev2, next2


def _slerp(qa, qb, s):
    qb = qb * np.sign(np.sum(qa * qb, -1, keepdims=True) + 1e-300)
    return quat.multiply(quat.exp(s[:, None] * quat.log(quat.multiply(qb, quat.conjugate(qa)))), qa)


def pose_excess(t: np.ndarray, q: np.ndarray, ok: np.ndarray, sd: np.ndarray, k: float = 3.0,
                max_acceleration: float = MAX_ANGULAR_ACCELERATION, max_gap: int = MAX_NEIGHBOUR_GAP) -> np.ndarray:
    """How far each posed frame's orientation leaves what its neighbours allow, in units of the bound.

    Parameters
    ----------
    t : ndarray, shape (F,)
        Frame times (s).
    q : ndarray, shape (F, 4)
        Orientations (paddle → world).
    ok : ndarray of bool, shape (F,)
        Posed frames.
    sd : ndarray, shape (F,)
        Rotation uncertainty of each pose (rad, RMS angle: ``sqrt(trace Σ_θθ)``); NaN → 4°.
    k : float
        Multiple of the combined uncertainty allowed on top of the motion bound.
    max_acceleration : float
        Largest paddle angular acceleration (rad/s²).
    max_gap : int
        Largest distance (frames) of a neighbour used.

    Returns
    -------
    ndarray, shape (F,)
        Deviation from the neighbours' prediction divided by the allowed bound (> 1 = inconsistent);
        0 where the frame is not posed or has no usable neighbours.
    """
    F = len(t)
    out = np.zeros(F)
    if F < 3:
        return out
    sd = np.where(np.isfinite(sd), sd, ORIENTATION_NOISE)
    p1, n1, p2, n2 = _neighbours(ok, max_gap)
    f = np.arange(F)
    both = ok & (p1 >= 0) & (n1 >= 0)
    back = ok & ~both & (p1 >= 0) & (p2 >= 0)
    fwd = ok & ~both & ~back & (n1 >= 0) & (n2 >= 0)
    for mask, a, b, interp in ((both, p1, n1, True), (back, p1, p2, False), (fwd, n1, n2, False)):
        i = f[mask]
        if not len(i):
            continue
        a_, b_ = a[mask], b[mask]
        if interp:
            s = (t[i] - t[a_]) / (t[b_] - t[a_])
            motion = 0.5 * max_acceleration * (t[i] - t[a_]) * (t[b_] - t[i])
            var = (1 - s) ** 2 * sd[a_] ** 2 + s ** 2 * sd[b_] ** 2
        else:                                    # extrapolate from a_ (nearer) away from b_
            s = (t[i] - t[b_]) / (t[a_] - t[b_])
            motion = 0.5 * max_acceleration * np.abs((t[i] - t[a_]) * (t[i] - t[b_]))
            var = s ** 2 * sd[a_] ** 2 + (s - 1) ** 2 * sd[b_] ** 2
        pred = _slerp(q[b_], q[a_], s) if not interp else _slerp(q[a_], q[b_], s)
        dev = quat.angle_between(q[i], pred)
        out[i] = dev / (motion + k * np.sqrt(var + sd[i] ** 2))
    return np.where(np.isfinite(out), out, 0.0)


def inconsistent_poses(t: np.ndarray, q: np.ndarray, ok: np.ndarray, sd: np.ndarray, k: float = 3.0,
                       rounds: int = 4) -> np.ndarray:
    """Posed frames whose orientation its neighbours rule out (mask (F,)); see :func:`pose_excess`.

    A wrong frame also spoils its neighbours' predictions, so each round takes the frames over the
    bound in clusters (closer than ``2 MAX_NEIGHBOUR_GAP`` frames) and flags, per cluster, the one
    whose removal leaves the cluster's other frames most consistent (least summed excess); the rest
    is re-tested in the next round. Only the clusters are looped over (rare: a few per session).
    """
    ok = np.asarray(ok, dtype=bool).copy()
    bad = np.zeros(len(ok), dtype=bool)
    g = MAX_NEIGHBOUR_GAP
    for _ in range(rounds):
        cand = np.flatnonzero(pose_excess(t, q, ok, sd, k) > 1)
        if not len(cand):
            break
        cut = np.flatnonzero(np.diff(cand) > 2 * g) + 1
        for cluster in np.split(cand, cut):
            a, b = max(cluster[0] - 3 * g, 0), min(cluster[-1] + 3 * g + 1, len(ok))
            scores = []
            for c in cluster:
                okw = ok[a:b].copy()
                okw[c - a] = False
                scores.append(pose_excess(t[a:b], q[a:b], okw, sd[a:b], k)[okw].sum())
            bad[cluster[int(np.argmin(scores))]] = True
        ok &= ~bad
    return bad
