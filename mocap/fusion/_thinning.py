"""Thinning a fast optical stream to frames a minimum interval apart (the mount and time-offset fits)."""
from __future__ import annotations

import numpy as np


def thin_frames(t, ok, min_interval: float, max_gap: float) -> tuple:
    """Every ``stride``-th of the frames ``ok``, so kept frames are about ``min_interval`` apart.

    Parameters
    ----------
    t : ndarray, shape (F,)
        Frame times (s).
    ok : ndarray of int, shape (K,)
        Indices of the usable frames, increasing (K >= 2).
    min_interval : float
        Wanted spacing (s) of the kept frames.
    max_gap : float
        Largest spacing (s) the caller accepts between consecutive kept frames.

    Returns
    -------
    ok : ndarray of int
        The kept indices.
    max_gap : float
        ``max_gap``, widened to 2.5 strides where the stride exceeds it.
    stride : int
        ``min_interval / period`` rounded half up, at least 1; ``period`` is the median spacing of
        ``ok``. A ratio within 1e-6 of a half rounds up, so a rate's period read back from a CSV
        (1/60 s written as 0.01666667) gives the stride of the exact period.
    """
    period = float(np.median(np.diff(np.asarray(t, float)[ok])))
    stride = max(int(np.floor(min_interval / max(period, 1e-9) + 0.5 + 1e-6)), 1)
    return ok[::stride], max(max_gap, 2.5 * stride * period), stride
