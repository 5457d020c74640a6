"""Isolated outliers among consecutive observed ball centres: found against a local fit of their
neighbours and repaired from it, for the polynomial and EMA predictors.

Table frame, SI units as in :mod:`playback.ball`. Each sample is compared with the value at its time of
a least-squares polynomial (a quadratic from 5 neighbours on, else a line from 3) through its up to
:data:`WINDOW` neighbours on each side within its free-flight segment (before / after the bounce), the
flagged ones left out: an outlier moves its neighbours' fits by a fraction of its size, so two adjacent
outliers are both found. A sample is an outlier when its distance exceeds the larger of ``threshold``
and :data:`~playback.ball._trajfit.REJECT` robust standard deviations (the median of the distances,
each over its fit's own spread, / 1.538; a segment's end, extrapolated, needs more), in rounds that add
the farthest out within two samples (:func:`_repair`).

Repaired rather than dropped: a polynomial or EMA predictor fitted to a flight it does not model exactly
(its residuals are mm of model error, not noise) moves by millimetres at the plane when a few samples
are left out (the leverage of each times its model error), while a sample replaced by its neighbours'
fit keeps the predictor where the clean observations put it (issue 15: 5 % of 20 mm outliers moved the
two-phase median error by 2-8 mm on 30 flights when the outliers were dropped).

The bounce bends the flight: it is found (:func:`~playback.ball._tracking.detect_bounce`) on the
samples left by :func:`spikes`, the neighbour test that skips the table's vicinity, and then splits
the segments, so the samples near the table are judged too.
"""
from __future__ import annotations

import numpy as np

from ._flight import DEFAULT_BALL
from ._trajfit import CHI3_MEDIAN, REJECT, SIGMA_FLOOR
from ._tracking import detect_bounce

WINDOW = 6
"""Neighbours (samples) on each side of the local fit."""


def spikes(p: np.ndarray, threshold: float = 0.008, z_min: float = 0.05) -> np.ndarray:
    """Mask (K,) of isolated outliers among consecutive ball centres ``p (K, 3)`` (m): an interior
    observation farther than ``threshold`` from the mean of its two neighbours (a flight bends it by
    well under 1 mm at camera rates), unless one of the three is below ``z_min`` (the bounce bends them); the
    newest observation is tested against the line through the two before it."""
    out = np.zeros(len(p), dtype=bool)
    if len(p) >= 3:
        mid = 0.5 * (p[:-2] + p[2:])
        low = np.minimum(np.minimum(p[:-2, 2], p[1:-1, 2]), p[2:, 2]) <= z_min
        out[1:-1] = (np.linalg.norm(p[1:-1] - mid, axis=1) > threshold) & ~low
    if len(p) >= 4 and not out[-3:-1].any():        # the newest: against the line through the two before it
        out[-1] = np.linalg.norm(p[-1] - (2 * p[-2] - p[-3])) > threshold and p[-3:, 2].min() > z_min
    return out


def local_fit(t: np.ndarray, p: np.ndarray, segment: np.ndarray, usable: np.ndarray, window: int = WINDOW,
              reach: int = 1):
    """Each sample's value from its neighbours (module docstring).

    Parameters
    ----------
    t : ndarray, shape (K,)
        Times (s).
    p : ndarray, shape (K, 3)
        Ball centres (m), table frame.
    segment : ndarray of int, shape (K,)
        Segment of each sample: neighbours come from the same one.
    usable : ndarray of bool, shape (K,)
        Samples that may serve as neighbours.
    window : int
        Neighbours on each side.
    reach : int
        With ``reach > 1``, the ``2 window`` nearest usable neighbours up to ``reach window`` samples
        away on either side: a sample near its segment's end (or beside flagged ones) gets as many
        neighbours as an interior one, the missing side's share from the other side.

    Returns
    -------
    fit : ndarray, shape (K, 3)
        The neighbours' polynomial at each ``t`` (the sample itself left out).
    spread : ndarray, shape (K,)
        ``sqrt(1 + var)``, ``var`` the fit's variance there in units of the noise's.
    judged : ndarray of bool, shape (K,)
        Samples with at least 3 neighbours.
    """
    K = len(t)
    side = np.arange(1, reach * window + 1)
    off = np.ravel(np.column_stack([-side, side]))                        # nearest first
    J = np.arange(K)[:, None] + off
    Jc = np.clip(J, 0, K - 1)
    w = (J >= 0) & (J < K) & (segment[Jc] == segment[:, None]) & usable[Jc]                    # (K, 2 reach W)
    w = (w & (np.cumsum(w, axis=1) <= 2 * window)).astype(float)          # the 2W nearest usable ones
    n = w.sum(axis=1)
    s = (t[Jc] - t[:, None]) * (50.0 * w)                                 # in 20 ms: conditioning
    s2 = s * s
    V = np.stack([w, s, s2], axis=1)                                      # (K, 3, 2 reach W) weighted powers
    M = [n, s.sum(axis=1), s2.sum(axis=1), (s2 * s).sum(axis=1), (s2 * s2).sum(axis=1)]
    A = np.stack([np.stack(M[0:3], -1), np.stack(M[1:4], -1), np.stack(M[2:5], -1)], axis=1)   # (K, 3, 3)
    line = n < 5                                                          # a line: the quadratic term pinned
    A[line, 2, :] = 0.0
    A[line, :, 2] = 0.0
    A[line, 2, 2] = 1.0
    V[line, 2] = 0.0
    judged = n >= 3
    A[~judged] = np.eye(3)
    e0 = np.zeros((K, 3, 1))
    e0[:, 0] = 1.0
    row = np.linalg.solve(A, e0)[:, :, 0]                                 # first row of A^-1 (symmetric)
    fit = np.einsum("km,kmi->ki", row, V @ p[Jc])
    return fit, np.sqrt(1.0 + row[:, 0]), judged


def _repair(t, p, segment, threshold, rounds: int = 6):
    """Repaired copy of ``p (K, 3)``, the flagged mask (K,) within the ``segment`` ids (K,) and each sample's
    distance from its neighbours' final fit over that fit's spread (K,) (m; inf where not judged).

    Each round keeps the flagged samples still out and adds the new ones that are the farthest out (over
    their cut) within two samples: an outlier's neighbours, whose fits it pulls, wait for the next round,
    fitted without it."""
    flagged = np.zeros(len(t), dtype=bool)
    for _ in range(rounds):
        fit, spread, judged = local_fit(t, p, segment, ~flagged)
        d = np.sqrt(np.einsum("ki,ki->k", p - fit, p - fit))
        if not judged.any():
            break
        sd = max(float(np.median(d[judged] / spread[judged])) / CHI3_MEDIAN, SIGMA_FLOOR)
        ratio = np.where(judged, d / np.maximum(threshold, REJECT * sd * spread), 0.0)
        new = np.where((ratio > 1) & ~flagged, ratio, 0.0)
        pad = np.pad(new, 2)
        peak = np.all([new >= pad[2 + k:len(new) + 2 + k] for k in (-2, -1, 1, 2)], axis=0)
        new = (flagged & (ratio > 1)) | ((new > 0) & peak)
        if (new == flagged).all():
            break
        flagged = new
    else:
        fit, spread, judged = local_fit(t, p, segment, ~flagged)
        d = np.sqrt(np.einsum("ki,ki->k", p - fit, p - fit))
    flagged &= judged                                   # left without enough unflagged neighbours: kept
    out = p
    if flagged.any():                                   # from the nearest 2 WINDOW: a segment's end is extrapolated
        out = p.copy()
        out[flagged] = local_fit(t, p, segment, ~flagged, reach=2)[0][flagged]
    return out, flagged, np.where(judged, d / spread, np.inf)


def repair_spikes(t: np.ndarray, p: np.ndarray, threshold: float = 0.008, z_min: float = 0.05,
                  radius: float = DEFAULT_BALL.radius):
    """Observed ball centres with isolated outliers repaired (module docstring).

    Parameters
    ----------
    t : ndarray, shape (K,)
        Observation times (s), increasing.
    p : ndarray, shape (K, 3)
        Observed ball centres (m), table frame.
    threshold : float
        Smallest distance (m) taken for an outlier.
    z_min : float
        Height (m) below which :func:`spikes` does not judge a sample (to find the bounce).
    radius : float
        Ball radius (m): the centre's height on the table.

    Returns
    -------
    p : ndarray, shape (K, 3)
        A copy with the flagged samples replaced (the input itself when none is).
    flagged : ndarray of bool, shape (K,)
    """
    t, p = np.asarray(t, dtype=float), np.asarray(p, dtype=float)
    if len(t) < 4:
        return p, np.zeros(len(t), dtype=bool)
    kept = np.flatnonzero(~spikes(p, threshold, z_min))
    kb = detect_bounce(t[kept], p[kept])
    if kb is None:
        return _repair(t, p, np.zeros(len(t), dtype=int), threshold)[:2]
    # the first post-bounce index: the bounce rule's or one either side, whichever puts the six samples
    # around the bounce nearest their segments' fits (each distance capped at ``threshold``: an outlier
    # among them does not decide; a repair that puts the ball into the table costs its depth, up to the cap); the lowest
    # sample, the rule's last before the bounce, may be the first after it when the ball met the table just
    # after the one before
    kb = kept[kb - 1] + 1
    best = None
    for c in (kb, kb - 1, kb + 1):
        if not 0 < c < len(t):
            continue
        out, flagged, d = _repair(t, p, (np.arange(len(t)) >= c).astype(int), threshold)
        below = np.clip(radius - out[flagged, 2], 0.0, threshold)              # a repair inside the table
        cost = float(np.sum(np.minimum(d[max(kb - 3, 0):kb + 3], threshold) ** 2) + np.sum(below ** 2))
        if best is None or cost < best[0]:
            best = (cost, out, flagged)
    return best[1], best[2]
