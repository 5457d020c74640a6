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
the segments, so the samples near the table are judged too. While the post-bounce segment is short (at
most :data:`WINDOW` samples after the bounce rule's), its samples and the last ones before the bounce are
judged by the bounce's local model instead (:func:`_judge_bounce`): the post-bounce path continues from
where the pre-bounce samples meet the table, which three post-bounce samples alone cannot tell.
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
    sd = max(float(np.median(d[judged] / spread[judged])) / CHI3_MEDIAN, SIGMA_FLOOR) if judged.any() else SIGMA_FLOOR
    return out, flagged, np.where(judged, d / spread, np.inf), sd


def _kinked(t, p, use, grid, radius, g: float = DEFAULT_BALL.gravity[2]):
    """The bounce's local model fitted to the samples ``use`` (K,) bool of ``t (K,)``, ``p (K, 3)`` (table frame,
    m) with the bounce at each time of ``grid`` (G,) (s): the centre at the table's height ``radius`` then, per
    axis a velocity before and one after it (x and y: a position then too), gravity's part of z known (``g``,
    m/s^2, negative); no restitution or friction assumed, only that the path is continuous and bends on the table.

    Returns
    -------
    model : ndarray, shape (G, K, 3)
        The fit at every sample.
    drop : ndarray, shape (G, K)
        How much the residual sum of squares (m^2) drops without each used sample (``r^2 / (1 - h)`` summed
        over the axes, ``h`` its leverage; 0 for the others).
    loo : ndarray, shape (G, K)
        Each used sample's distance (m) from the fit without it (``r / (1 - h)``).
    spread : ndarray, shape (G, K)
        That distance's standard deviation in units of the noise's (``1 / sqrt(1 - h)``, the largest axis').
    ssr : ndarray, shape (G,)
        The residual sums of squares (m^2).
    """
    s = t[None, :] - grid[:, None]                                   # (G, K)
    pre = s < 0
    A = np.stack([np.ones_like(s), np.where(pre, s, 0.0), np.where(pre, 0.0, s)], axis=2)     # (G, K, 3)
    y = np.broadcast_to(p, s.shape + (3,)).copy()
    y[..., 2] -= radius + 0.5 * g * s * s
    w = use.astype(float)[None, :, None]
    model, keep = np.empty_like(y), np.empty_like(y)
    for axes, D in (([0, 1], A), ([2], A[..., 1:])):             # z starts on the table: no position term
        Dw = D * w
        G = np.linalg.pinv(np.einsum("gki,gkj->gij", Dw, D))
        coef = G @ np.einsum("gki,gka->gia", Dw, y[..., axes])
        model[..., axes] = D @ coef
        keep[..., axes] = np.maximum(1 - np.einsum("gki,gij,gkj->gk", D, G, D), 1e-3)[..., None]
    r = y - model
    drop = np.where(use, np.sum(r * r / keep, axis=2), 0.0)
    loo = np.sqrt(np.sum((r / keep) ** 2, axis=2))
    model[..., 2] += radius + 0.5 * g * s * s
    return model, drop, loo, 1 / np.sqrt(keep.min(axis=2)), np.sum(r * r * w, axis=(1, 2))


def _judge_bounce(t, p, kb, flagged, sd, threshold, radius, rounds: int = 2):
    """The samples from ``kb - 1 -`` :data:`WINDOW` on (``kb`` the bounce rule's first post-bounce sample, followed
    by at most :data:`WINDOW`) judged against the bounce's local model (:func:`_kinked`): the post-bounce path
    starts where the pre-bounce one meets the table, so the few samples after the bounce, and the lowest before
    it, too few for the local fits or with neighbours on one side only, are judged by the samples on both sides.
    The bounce time is chosen on a grid from sample ``kb - 3`` to ``kb + 1`` (each sample before or after it by its
    time) by the residual sum of squares; each round leaves out the sample whose removal lowers it most (at its
    own best bounce time) and flags it when its distance from that fit exceeds the larger of ``threshold`` and
    :data:`~playback.ball._trajfit.REJECT` ``sd`` times the prediction's spread. Returns the window's first
    index, its flagged mask and its samples with the flagged ones repaired (the model without them)."""
    lo = max(kb - 1 - WINDOW, 0)
    tw, pw = t[lo:], p[lo:]
    k = kb - lo
    mine = np.r_[flagged[lo:kb - 1], np.zeros(len(t) - kb + 1, dtype=bool)]   # the local fits' before it stay
    use = ~mine
    grid = np.linspace(tw[max(k - 3, 0)], tw[min(k + 1, len(tw) - 1)], 33)
    for _ in range(rounds):
        _, drop, loo, spread, ssr = _kinked(tw, pw, use, grid, radius)
        without = ssr[:, None] - drop                            # (grid, K): each sample left out
        after = tw[None, :] > grid[:, None]                      # (grid, K)
        n_after = np.sum(use & after, axis=1, keepdims=True) - after          # without each sample
        n_before = np.sum(use & ~after, axis=1, keepdims=True) - ~after
        without[(n_after < 2) | (n_before < 4) | ~use] = np.inf  # 2 after the bounce besides it: it is told apart
        if not np.isfinite(without).any():
            break
        j = int(np.argmin(without.min(axis=0)))
        b = int(np.argmin(without[:, j]))
        if loo[b, j] <= max(threshold, REJECT * sd * spread[b, j]):
            break
        use[j], mine[j] = False, True
    out = pw.copy()
    if mine.any():
        model, *_, ssr = _kinked(tw, pw, use, grid, radius)
        out[mine] = model[int(np.argmin(ssr)), mine]
    return lo, mine, out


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
    if 2 <= len(t) - kb <= WINDOW + 1:                  # a short post-bounce segment: judged with the bounce
        out, flagged, _, sd = _repair(t, p, (np.arange(len(t)) >= kb - 1).astype(int), threshold)
        lo, mine, fixed = _judge_bounce(t, p, kb, flagged, sd, threshold, radius)
        flagged = np.r_[flagged[:lo], mine]
        return (np.r_[out[:lo], fixed] if flagged.any() else p), flagged
    best = None
    for c in (kb, kb - 1, kb + 1):
        if not 0 < c < len(t):
            continue
        out, flagged, d, _ = _repair(t, p, (np.arange(len(t)) >= c).astype(int), threshold)
        below = np.clip(radius - out[flagged, 2], 0.0, threshold)              # a repair inside the table
        cost = float(np.sum(np.minimum(d[max(kb - 3, 0):kb + 3], threshold) ** 2) + np.sum(below ** 2))
        if best is None or cost < best[0]:
            best = (cost, out, flagged)
    out, flagged = best[1:]
    return out, flagged
