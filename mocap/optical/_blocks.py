"""Bounded memory for optical tracking: per-frame work done a block of frames at a time.

The tracker's per-frame steps (undistortion, correspondence, pose refinement, pixel assignment)
are vectorised over frames, so their temporaries grow with the session (hundreds of bytes to a
few kB per frame: over a gigabyte for an hour at 60 Hz). Run a block at a time, into
preallocated outputs, they stay at the size of one block; every frame is computed exactly as
before (the steps never look across frames).
"""
from __future__ import annotations

import numpy as np

from ._triangulation import Candidates, correspond, undistort

FRAME_BLOCK = 8192
"""Frames per block (a few tens of MB of temporaries at most)."""
MIN_TAIL = 300
"""A last block shorter than this joins the one before (batched solvers switch method below 300)."""


def blocks(n: int, size: int | None = None) -> list:
    """Consecutive slices covering ``range(n)``, each of ``size`` items (default :data:`FRAME_BLOCK`;
    the last up to ``size + MIN_TAIL``)."""
    size = FRAME_BLOCK if size is None else size
    starts = list(range(0, n, size))
    if len(starts) > 1 and n - starts[-1] < MIN_TAIL:
        starts.pop()
    return [slice(a, b) for a, b in zip(starts, starts[1:] + [n])]


def undistort_in_blocks(cameras, uv: np.ndarray, size: int | None = None) -> np.ndarray:
    """Raw blob pixels ``(F, C, B, 2)`` → normalised undistorted coordinates ``(F, C, B, 2)`` (NaN passes)."""
    xy = np.empty(uv.shape)
    for s in blocks(len(uv), size):
        for c, cam in enumerate(cameras):
            xy[s, c] = undistort(cam, uv[s, c])
    return xy


def correspond_in_blocks(cameras, xy: np.ndarray, epipolar_gate: float, reprojection_gate: float,
                         max_rms: float, size: int | None = None) -> Candidates:
    """:func:`~mocap.optical.correspond` over ``xy`` (F, C, B, 2) a block of frames at a time.

    The same candidates; with two cameras in the same order, with more grouped by block first
    (the order of candidates sharing a frame is kept).
    """
    parts = []
    for s in blocks(len(xy), size):
        c = correspond(cameras, xy[s], epipolar_gate, reprojection_gate, max_rms)
        parts.append(Candidates(c.frame + s.start, c.X, c.views, c.rms))
    if len(parts) == 1:
        return parts[0]
    C = xy.shape[1]
    if not parts:
        return Candidates(np.zeros(0, int), np.zeros((0, 3)), np.zeros((0, C), int), np.zeros(0))
    return Candidates(*(np.concatenate([getattr(p, k) for p in parts]) for k in ("frame", "X", "views", "rms")))
