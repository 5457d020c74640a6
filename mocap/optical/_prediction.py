"""Pose predictions for frames without a pose, from the posed frames around them (optical tracking).

Linear in position and slerp in orientation between posed frames, or constant-velocity
extrapolation from two posed frames on one side; world frame, quaternions ``[w, x, y, z]``.
"""
from __future__ import annotations

import numpy as np

from ..base import rotations as quat


def interpolate_poses(t, p, q, ok, max_gap):
    """Predict poses at frames without one from the nearest posed frames on both sides.

    Linear in position, slerp in orientation; only across gaps of at most ``max_gap`` frames.
    Returns ``(p (F,3), q (F,4), ok (F,))`` for the gap frames (posed frames unchanged).
    """
    F = len(t)
    idx = np.arange(F)
    good = np.flatnonzero(ok)
    pi, qi, oi = p.copy(), q.copy(), ok.copy()
    if len(good) < 2:
        return pi, qi, oi
    nxt = np.searchsorted(good, idx)                       # first good >= idx
    prv = nxt - 1
    inside = (~ok) & (prv >= 0) & (nxt < len(good))
    a = good[np.clip(prv, 0, len(good) - 1)]
    b = good[np.clip(nxt, 0, len(good) - 1)]
    inside &= (b - a - 1) <= max_gap
    if not inside.any():
        return pi, qi, oi
    s = ((t - t[a]) / np.where(t[b] > t[a], t[b] - t[a], 1.0))[inside]
    A, Bi = a[inside], b[inside]
    pi[inside] = p[A] + s[:, None] * (p[Bi] - p[A])
    qa = q[A]
    qb = q[Bi] * np.sign(np.sum(q[A] * q[Bi], 1, keepdims=True) + 1e-300)
    dq = quat.log(quat.multiply(qb, quat.conjugate(qa)))
    qi[inside] = quat.multiply(quat.exp(s[:, None] * dq), qa)
    oi[inside] = True
    return pi, qi, oi


def predict_from_neighbours(t, p, q, posed, frames):
    """Pose predictions (F,3), (F,4) for ``frames`` from posed neighbours: interpolation between the
    two adjacent frames when both are posed, else constant-velocity extrapolation from the two posed
    frames on one side, else the one adjacent pose."""
    F = len(t)
    pp = np.full((F, 3), np.nan)
    qp = np.full((F, 4), np.nan)
    idx = np.flatnonzero(frames)
    if len(idx) == 0:
        return pp, qp

    def ok(j):
        return (j >= 0) & (j < F) & posed[np.clip(j, 0, F - 1)]

    def extrapolate(a, b, i):
        """From posed frames a (nearer) and b (further) to frame i (constant velocity in time)."""
        a, b = np.clip(a, 0, F - 1), np.clip(b, 0, F - 1)
        s = (t[i] - t[a]) / np.where(t[a] != t[b], t[a] - t[b], 1.0)
        qa = q[a]
        qb = q[b] * np.sign(np.sum(qa * q[b], 1, keepdims=True) + 1e-300)
        rot = quat.log(quat.multiply(qa, quat.conjugate(qb)))
        return p[a] + s[:, None] * (p[a] - p[b]), quat.multiply(quat.exp(s[:, None] * rot), qa)

    prev1, prev2, next1, next2 = ok(idx - 1), ok(idx - 2), ok(idx + 1), ok(idx + 2)
    both = prev1 & next1
    # interpolation between idx-1 and idx+1 == extrapolation from idx-1 "backwards" from idx+1
    cases = [(both, idx - 1, idx + 1, True), (~both & prev1 & prev2, idx - 1, idx - 2, False),
             (~both & ~(prev1 & prev2) & next1 & next2, idx + 1, idx + 2, False)]
    done = np.zeros(len(idx), dtype=bool)
    for m, a, b, interp in cases:
        if not m.any():
            continue
        i = idx[m]
        if interp:
            a_, b_ = a[m], b[m]
            s = (t[i] - t[a_]) / (t[b_] - t[a_])
            qa = q[a_]
            qb = q[b_] * np.sign(np.sum(qa * q[b_], 1, keepdims=True) + 1e-300)
            rot = quat.log(quat.multiply(qb, quat.conjugate(qa)))
            pp[i] = p[a_] + s[:, None] * (p[b_] - p[a_])
            qp[i] = quat.multiply(quat.exp(s[:, None] * rot), qa)
        else:
            pp[i], qp[i] = extrapolate(a[m], b[m], i)
        done |= m
    single = ~done & (prev1 | next1)
    if single.any():
        j = np.where(prev1[single], idx[single] - 1, idx[single] + 1)
        pp[idx[single]] = p[j]
        qp[idx[single]] = q[j]
    return pp, qp
