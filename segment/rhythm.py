"""A session's own rhythm, and bouts made consistent with it (issue 20, item 2).

Real play at a ball robot is periodic: one stroke per ball, every 0.8–2 s. The stopping detector
finds the bouts of motion; in play where the arm never comes to rest between strokes, or where a
stroke pauses at its turnaround, a bout can hold two strokes (halving) or a stroke can fall in two
bouts (doubling), or a stroke whose dynamic run is too short is lost. :func:`refine_bouts` repairs
exactly these three cases from the session's own rhythm and leaves every other bout — and so every
breaking point the detector found — as it is:

- **merge**: two neighbouring bouts whose peaks are closer than :data:`MERGE_FRACTION` of the
  period are one stroke (their union);
- **split**: a bout holding two peaks of at least half its maximum, a period apart
  (:data:`PERIOD_TOLERANCE`), is two strokes, cut at the activity minimum between the peaks;
- **recover**: where two strokes are k ≥ 2 periods apart, a clear activity peak (at least
  :data:`RECOVER_FRACTION` of the session's median stroke peak) about one period after the first is
  a stroke the detector lost; its bout spans the samples around the peak above
  :data:`EDGE_FRACTION` of it (bounded by the activity minima half a period away).

The period comes from the autocorrelation of the activity signal (:func:`signal_period`, the rhythm
the benchmarks measure against; :func:`session_rhythm` prefers the shortest strong peak, so a
session with alternating strong and weak strokes is not read at twice its rhythm). Nothing is
changed when the session is not rhythmic (autocorrelation peak below :data:`MIN_STRENGTH`, or a
period outside :data:`PLAY_RANGE`) or has fewer than :data:`MIN_BOUTS` bouts.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

LO, HI = 0.6, 2.5
"""Range of periods (s) searched."""
MIN_STRENGTH = 0.25
"""Normalised autocorrelation at the period below which a session is not rhythmic."""
MIN_BOUTS = 8
"""Fewer bouts than this: no rhythm repair."""
PLAY_RANGE = (0.75, 2.1)
"""Periods (s) of play at a ball (the issue's 0.8–2 s with a margin); a rhythm outside (e.g. the
~0.6 s of walking) is not a stroke rhythm and triggers no repair."""
MERGE_FRACTION = 0.45
PERIOD_TOLERANCE = 0.25
RECOVER_FRACTION = 0.5
EDGE_FRACTION = 0.3


def _autocorrelation(t: np.ndarray, signal: np.ndarray):
    """Normalised autocorrelation (ac[0] = 1) and its lags (s) of a uniformly sampled signal (N,)."""
    fs = 1.0 / float(np.median(np.diff(t)))
    x = np.asarray(signal, dtype=float) - float(np.mean(signal))
    n = 1 << int(np.ceil(np.log2(2 * len(x))))
    f = np.fft.rfft(x, n)
    ac = np.fft.irfft(f * np.conj(f), n)[:len(x)]
    return ac / ac[0] if ac[0] > 0 else ac, np.arange(len(ac)) / fs


def signal_period(t: np.ndarray, signal: np.ndarray, lo: float = LO, hi: float = HI) -> float:
    """Dominant period (s) in [lo, hi] of a uniformly sampled signal, from its autocorrelation peak.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Sample times (s), uniform.
    signal : ndarray, shape (N,)
        E.g. the gyro norm (rad/s).
    """
    ac, lags = _autocorrelation(t, signal)
    m = (lags >= lo) & (lags <= hi)
    return float(lags[m][np.argmax(ac[m])])


def session_rhythm(t: np.ndarray, signal: np.ndarray, lo: float = LO, hi: float = HI, keep: float = 0.85):
    """The session's stroke period (s) and how periodic it is.

    The shortest lag in [lo, hi] that is a local maximum of the autocorrelation and reaches
    ``keep`` of its highest value there (the fundamental, not a multiple of it).

    Returns
    -------
    period : float
        s (NaN for fewer than 3 samples).
    strength : float
        Normalised autocorrelation at ``period`` (1 = perfectly periodic).
    """
    if len(t) < 3:
        return float("nan"), 0.0
    ac, lags = _autocorrelation(t, signal)
    m = (lags >= lo) & (lags <= hi)
    idx = np.flatnonzero(m)
    if len(idx) < 3:
        return float("nan"), 0.0
    seg = ac[idx]
    best = float(seg.max())
    local = np.zeros(len(seg), dtype=bool)
    local[1:-1] = (seg[1:-1] >= seg[:-2]) & (seg[1:-1] >= seg[2:])
    local[np.argmax(seg)] = True
    pick = np.flatnonzero(local & (seg >= keep * best))[0]
    return float(lags[idx[pick]]), float(seg[pick])


def _row(t, s, a: int, b: int, origin: str) -> dict:
    """A bout over samples ``[a, b)``: boundaries, peak and hit time from activity ``s``."""
    i = a + int(np.argmax(s[a:b]))
    return {"t_start": t[a], "t_end": t[b - 1], "duration": t[b - 1] - t[a], "peak_speed": s[i],
            "hit_time": t[i], "origin": origin}


def _merge_split(t, s, bouts: list, period: float) -> list:
    """Merge bouts (sample ranges + origin) closer than MERGE_FRACTION periods; split two-stroke bouts."""
    out = []
    for a, b, origin in bouts:                       # merge, left to right
        if out:
            pa, pb, _ = out[-1]
            hit_prev = t[pa + int(np.argmax(s[pa:pb]))]
            hit = t[a + int(np.argmax(s[a:b]))]
            if hit - hit_prev < MERGE_FRACTION * period:
                out[-1] = (pa, b, "merged")
                continue
        out.append((a, b, origin))
    result = []
    for a, b, origin in out:                          # split
        if t[b - 1] - t[a] < (1.0 - PERIOD_TOLERANCE) * period:
            result.append((a, b, origin))
            continue
        seg = s[a:b]
        half = 0.5 * seg.max()
        top = np.flatnonzero((seg[1:-1] >= seg[:-2]) & (seg[1:-1] > seg[2:]) & (seg[1:-1] >= half)) + 1
        if len(top) >= 2:
            i, j = top[np.argmax(seg[top])], None
            far = top[np.abs(t[a + top] - t[a + i]) >= (1.0 - PERIOD_TOLERANCE) * period]
            near = far[np.abs(np.abs(t[a + far] - t[a + i]) - period) <= PERIOD_TOLERANCE * period]
            if len(near):
                j = near[np.argmax(seg[near])]
                lo, hi = sorted((i, j))
                cut = lo + int(np.argmin(seg[lo:hi + 1]))
                result += [(a, a + cut, "split"), (a + cut + 1, b, "split")]
                continue
        result.append((a, b, origin))
    return result


def _recover(t, s, bouts: list, period: float) -> list:
    """Bouts for clear activity peaks a period after a stroke where the next stroke is ≥ 2 periods on."""
    peaks = np.array([s[a:b].max() for a, b, _ in bouts])
    level = RECOVER_FRACTION * float(np.median(peaks))
    hits = np.array([t[a + int(np.argmax(s[a:b]))] for a, b, _ in bouts])
    new = []
    for k in range(len(bouts) - 1):
        gap = hits[k + 1] - hits[k]
        n_missing = int(round(gap / period)) - 1
        if n_missing < 1 or abs(gap / (n_missing + 1) - period) > PERIOD_TOLERANCE * period:
            continue
        lo_b, hi_a = bouts[k][1], bouts[k + 1][0]
        for m in range(1, n_missing + 1):
            centre = hits[k] + m * gap / (n_missing + 1)
            w0, w1 = np.searchsorted(t, [centre - PERIOD_TOLERANCE * period, centre + PERIOD_TOLERANCE * period])
            w0, w1 = max(w0, lo_b), min(w1, hi_a)
            if w1 - w0 < 3:
                continue
            i = w0 + int(np.argmax(s[w0:w1]))
            if s[i] < level or i in (w0, w1 - 1):
                continue
            e0, e1 = np.searchsorted(t, [t[i] - 0.5 * period, t[i] + 0.5 * period])
            e0, e1 = max(e0, lo_b), min(e1, hi_a)
            below = s[e0:e1] < EDGE_FRACTION * s[i]
            left = np.flatnonzero(below[:i - e0])
            right = np.flatnonzero(below[i - e0:])
            a = e0 + (left[-1] + 1 if len(left) else 0)
            b = i + (right[0] if len(right) else e1 - i)
            if b - a >= 2:
                new.append((a, b, "recovered"))
    return sorted(bouts + new)


def refine_bouts(t: np.ndarray, activity: np.ndarray, segments: pd.DataFrame, period: float | None = None,
                 strength: float | None = None) -> pd.DataFrame:
    """Bouts made consistent with the session's rhythm (merge, split, recover; module docstring).

    Parameters
    ----------
    t : ndarray, shape (N,)
        Sample times (s).
    activity : ndarray, shape (N,)
        The activity signal (gyro norm rad/s, or speed m/s).
    segments : DataFrame
        Bouts (``t_start``, ``t_end``; s), sorted, non-overlapping.
    period, strength : float, optional
        The rhythm (:func:`session_rhythm` of ``activity`` by default).

    Returns
    -------
    DataFrame
        ``t_start, t_end, duration, peak_speed, hit_time`` and ``origin`` (``detector``, ``merged``,
        ``split`` or ``recovered``); the input rows unchanged when nothing needs repair.
    """
    t = np.asarray(t, dtype=float)
    s = np.asarray(activity, dtype=float)
    if period is None:
        period, strength = session_rhythm(t, s)
    frame = segments.copy()
    if "origin" not in frame.columns:
        frame["origin"] = "detector"
    if (len(frame) < MIN_BOUTS or not np.isfinite(period) or (strength or 0.0) < MIN_STRENGTH
            or not PLAY_RANGE[0] <= period <= PLAY_RANGE[1]):
        return frame
    a = np.searchsorted(t, frame["t_start"].to_numpy(dtype=float), side="left")
    b = np.searchsorted(t, frame["t_end"].to_numpy(dtype=float), side="right")
    bouts = _recover(t, s, _merge_split(t, s, list(zip(a, b, frame["origin"])), period), period)
    if [(x, y) for x, y, _ in bouts] == list(zip(a, b)):
        return frame
    out = pd.DataFrame([_row(t, s, x, y, o) for x, y, o in bouts])
    return out
