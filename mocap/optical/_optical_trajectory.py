"""The optical-only paddle trajectory: poses smoothed (Savitzky–Golay) per contiguous segment."""
from __future__ import annotations

import numpy as np

from ..base import rotations as quat
from ..base import InputError, Trajectory
from ._observations import OpticalObservations
from ._tracking import OpticalTracker, optical_observations


def _segments(t: np.ndarray, gap_factor: float = 2.5):
    """Boolean array (N,): True where a new continuous segment starts (gap > factor × median step)."""
    start = np.ones(len(t), dtype=bool)
    if len(t) > 1:
        dt = np.diff(t)
        start[1:] = dt > gap_factor * np.median(dt)
    return start


def _savgol(x, window, polyorder, h):
    from scipy.signal import savgol_filter      # here: scipy.signal (with scipy.stats) is ~37 MB that fuse never uses

    return (savgol_filter(x, window, polyorder, axis=0),
            savgol_filter(x, window, polyorder, deriv=1, delta=h, axis=0))


def optical_trajectory(source, tracker: OpticalTracker | None = None, position_window: int = 1,
                       orientation_window: int = 7, polyorder: int = 3) -> Trajectory:
    """Optical-only paddle trajectory at the optical frame times that have a pose.

    The per-frame poses are split into continuous segments (a gap above 2.5 × the median frame
    step breaks a segment). By default positions are the per-frame poses and velocities central
    differences (one-sided at segment ends; a single sample gets zero velocity). Within segments of
    at least the window length, a Savitzky–Golay filter of ``polyorder`` smooths the positions
    (``position_window``) and the sign-continuous quaternion components (``orientation_window``),
    the velocities being the filter's analytic derivative; angular velocity (world frame) is
    ``2 q̇ ⊗ q*``. Window 1 = no smoothing. The defaults come from benchmarks/optical.py: on the
    default simulated rig the per-frame position is already at its ~1 mm noise floor and smoothing
    it at 60 Hz biases fast strokes by millimetres, while a 7-frame cubic on the orientation cuts
    its error by ~40 %.

    Parameters
    ----------
    source : Recording or OpticalObservations
    tracker : OpticalTracker, optional
    position_window, orientation_window : int
        Odd Savitzky–Golay windows (frames); 1 = no smoothing.
    polyorder : int

    Returns
    -------
    Trajectory
        World frame, paddle origin; times are the optical frame times with a pose.
    """
    obs = source if isinstance(source, OpticalObservations) else optical_observations(source, tracker)
    ok = obs.pose_ok & np.isfinite(obs.p).all(1) & np.isfinite(obs.q).all(1)
    t, p = obs.t[ok], obs.p[ok].copy()
    if len(t) == 0:
        raise InputError("no optical frame gave a paddle pose")
    for wdw in (position_window, orientation_window):
        if wdw < 1 or (wdw > 1 and (wdw % 2 == 0 or polyorder >= wdw)):
            raise ValueError("windows must be 1 or odd and larger than polyorder")
    q = quat.make_continuous(quat.normalize(obs.q[ok]))
    start = _segments(t)
    end = np.concatenate([start[1:], [True]])
    N = len(t)
    i = np.arange(N)
    lo = np.where(start, i, i - 1)
    hi = np.where(end, i, i + 1)
    dt = t[hi] - t[lo]
    safe = np.where(dt > 0, dt, 1.0)
    v = np.where((dt > 0)[:, None], (p[hi] - p[lo]) / safe[:, None], 0.0)
    w = np.where((dt > 0)[:, None], quat.log(quat.multiply(q[hi], quat.conjugate(q[lo]))) / safe[:, None], 0.0)
    bounds = np.flatnonzero(np.concatenate([start, [True]]))
    for a, b in zip(bounds[:-1], bounds[1:]):
        h = float(np.median(np.diff(t[a:b]))) if b - a > 1 else 1.0
        if position_window > 1 and b - a >= position_window:
            p[a:b], v[a:b] = _savgol(p[a:b], position_window, polyorder, h)
        if orientation_window > 1 and b - a >= orientation_window:
            qs, dqs = _savgol(q[a:b], orientation_window, polyorder, h)
            norm = np.linalg.norm(qs, axis=1, keepdims=True)
            qs = qs / norm
            dqs = dqs / norm - qs * np.sum(qs * dqs / norm, axis=1, keepdims=True)
            q[a:b] = qs
            w[a:b] = 2.0 * quat.multiply(dqs, quat.conjugate(qs))[:, 1:]
    return Trajectory(t, p, quat.normalize(q), v, w)
