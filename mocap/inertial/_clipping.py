"""Saturated (clipped) IMU samples: detection, reconstruction and the error left.

A reading at the sensor's full-scale range says only "at least this much". Each run of clipped
samples of one axis is bridged by a quadratic fitted to the unclipped samples just before and
after it (never below the range, at most twice it); what remains unknown is expressed as a
standard deviation that the filter adds to the sensor noise of those samples.
"""
from __future__ import annotations

import numpy as np


def reconstruct_clipped(t, x, limit, margin=0.995, context=3, floor=0.05) -> tuple:
    """Bridge clipped runs.

    Parameters
    ----------
    t : ndarray (N,)
        Sample times (s).
    x : ndarray (N, 3)
        Readings (sensor frame).
    limit : float or None
        Full-scale range (same unit as ``x``); None = no clipping.
    margin : float
        A reading with ``|x| >= margin * limit`` counts as clipped.
    context : int
        Unclipped samples used on each side of a run.
    floor : float
        Minimum standard deviation of a clipped reading, as a fraction of ``limit``.

    Returns
    -------
    x_hat : ndarray (N, 3)
        Readings with clipped runs replaced by the bridge.
    sigma : ndarray (N,)
        Standard deviation (unit of ``x``) of the remaining error of each sample (0 = not clipped).
    clipped : ndarray (N,) bool
        Any axis clipped.
    """
    x = np.asarray(x, dtype=float)
    x_hat = x.copy()
    sigma = np.zeros(len(x))
    if not limit:
        return x_hat, sigma, np.zeros(len(x), bool)
    mask = np.abs(x) >= margin * limit
    for k in range(x.shape[1]):
        m = mask[:, k]
        if not m.any():
            continue
        edges = np.diff(np.concatenate([[0], m.astype(np.int8), [0]]))
        starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
        for a, b in zip(starts, ends):
            idx = np.r_[max(a - context, 0):a, b:min(b + context, len(x))]
            idx = idx[~m[idx]]
            s = np.sign(x[a:b, k])
            if len(idx) >= 3:
                tc = t[a]
                coef = np.polyfit(t[idx] - tc, x[idx, k], 2)
                fit = np.polyval(coef, t[a:b] - tc)
                mag = np.clip(np.abs(fit), np.abs(x[a:b, k]), 2 * limit)
                mag = np.where(np.sign(fit) == s, mag, np.abs(x[a:b, k]))
            else:
                mag = np.abs(x[a:b, k])
            x_hat[a:b, k] = s * mag
            sd = 0.5 * (mag - np.abs(x[a:b, k])) + floor * limit
            sigma[a:b] = np.maximum(sigma[a:b], sd)
    return x_hat, sigma, mask.any(axis=1)
