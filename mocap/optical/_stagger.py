"""Frames whose cameras were triggered at different instants while the paddle moved.

With staggered triggers a frame's cameras see the paddle at different times; triangulating them
together is only right while the markers move much less than the triangulation noise in between.
:func:`stagger_motion` estimates, per frame, how far a marker moved over the spread of the frame's
camera times (from the labelled markers of the neighbouring frames); the tracker drops the poses
and labels of frames where that exceeds a bound, so that the fusion filter labels their blobs
itself, camera by camera at each camera's own time.
"""
from __future__ import annotations

import numpy as np


def stagger_motion(t: np.ndarray, camera_t: np.ndarray, markers: np.ndarray) -> np.ndarray:
    """Largest marker displacement (m) over each frame's camera-time spread, shape (F,).

    Parameters
    ----------
    t : ndarray, shape (F,)
        Frame times (s).
    camera_t : ndarray, shape (F, C)
        Each camera's capture time (s; NaN: no row).
    markers : ndarray, shape (F, M, 3)
        Labelled markers, world frame (m; NaN: not labelled).

    Returns
    -------
    ndarray, shape (F,)
        0 where the cameras share one time; ``inf`` where the frame's cameras are spread but no
        marker speed can be estimated from a neighbouring frame (nothing says the paddle was still).
    """
    F = len(t)
    spread = np.nan_to_num(np.nanmax(camera_t, 1, initial=-np.inf) - np.nanmin(camera_t, 1, initial=np.inf),
                           nan=0.0, posinf=0.0, neginf=0.0)
    spread = np.maximum(spread, 0.0)
    speed = np.full((F, 2), np.nan)                     # to the previous and to the next frame
    if F > 1:
        dt = np.diff(t)[:, None]
        v = np.linalg.norm(np.diff(markers, axis=0), axis=-1) / dt          # (F-1,M) per marker
        vmax = np.where(np.isfinite(v).any(1), np.nanmax(np.where(np.isfinite(v), v, -np.inf), 1), np.nan)
        speed[1:, 0] = vmax
        speed[:-1, 1] = vmax
    known = np.isfinite(speed).any(1)
    s = np.where(known, np.nanmax(np.where(np.isfinite(speed), speed, -np.inf), 1), np.inf)
    out = np.zeros(F)
    moving = spread > 0
    out[moving] = s[moving] * spread[moving]
    return out
