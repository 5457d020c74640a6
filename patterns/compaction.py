"""Curvature compaction of resampled strokes: a time-synchronised 6-D Douglas–Peucker.

A stroke is the curve ``y(t) = [p (m), angle_scale · r (m)]`` (position of the paddle origin and
rotation vector scaled by ``angle_scale`` m/rad, world frame). A point is dropped when the curve
between the two kept neighbours is followed to within ``tolerance`` by linear interpolation *in
time* (the synchronised Euclidean distance: the deviation is measured from the point of the chord
at the same time, not from the nearest point of the chord). Straight, uniformly travelled stretches
therefore compact away and curved or accelerating stretches (the backswing turn, the hit) keep
their points: the kept density follows the curvature of the 6-D curve.

Default weights: ``tolerance = 2 mm`` of position; ``angle_scale = 0.1 m/rad``, so 1° of
orientation counts as 1.75 mm.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .pca import ANGLE_SCALE


def _scaled(y: np.ndarray, angle_scale: float) -> np.ndarray:
    y = np.asarray(y, dtype=float)
    return np.concatenate([y[..., :3], angle_scale * y[..., 3:]], axis=-1)


def compact_curve(t: np.ndarray, y: np.ndarray, tolerance: float = 0.002,
                  angle_scale: float = ANGLE_SCALE) -> np.ndarray:
    """Indices of the points that carry the shape of one stroke.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Sample times (s), increasing.
    y : ndarray, shape (n, 6)
        ``[p (m), r (rad)]`` per sample, world frame.
    tolerance : float
        Largest allowed synchronised deviation (m, in the scaled metric).
    angle_scale : float
        Weight of the rotation part (m/rad).

    Returns
    -------
    ndarray of int, shape (m,)
        Sorted kept indices, always including 0 and n-1.
    """
    t = np.asarray(t, dtype=float)
    z = _scaled(y, angle_scale)
    n = len(t)
    keep = np.zeros(n, dtype=bool)
    keep[[0, n - 1]] = True
    stack = [(0, n - 1)]
    while stack:  # each segment is processed once, with a vectorised deviation
        a, b = stack.pop()
        if b - a < 2:
            continue
        u = (t[a + 1:b] - t[a]) / (t[b] - t[a])
        gap = z[a + 1:b] - (z[a] + u[:, None] * (z[b] - z[a]))      # from the chord at the same time
        gap *= gap
        dev = np.sqrt(gap.sum(axis=1))      # np.linalg.norm(axis=1)'s sums, without its checks (≈ 40 % of the loop)
        j = int(dev.argmax())
        if dev[j] > tolerance:
            c = a + 1 + j
            keep[c] = True
            stack.extend([(a, c), (c, b)])
    return np.flatnonzero(keep)


@dataclass
class Compaction:
    """Compaction of a set of aligned strokes.

    Attributes
    ----------
    indices : list of ndarray of int
        Kept grid indices per stroke.
    union : ndarray of int
        Grid indices kept in at least one stroke (sorted).
    n_points : int
        Grid size n.
    """

    indices: list
    union: np.ndarray
    n_points: int

    @property
    def kept_counts(self) -> np.ndarray:
        """Kept points per stroke, shape (k,)."""
        return np.array([len(i) for i in self.indices])

    @property
    def reduction_ratio(self) -> float:
        """Mean fraction of points kept per stroke (kept / n)."""
        return float(np.mean(self.kept_counts) / self.n_points)

    def frequency(self) -> np.ndarray:
        """Fraction of strokes keeping each grid index, shape (n,)."""
        f = np.zeros(self.n_points)
        for i in self.indices:
            f[i] += 1.0
        return f / max(len(self.indices), 1)


def compact_strokes(times: np.ndarray, features: np.ndarray, tolerance: float = 0.002,
                    angle_scale: float = ANGLE_SCALE) -> Compaction:
    """Compact every stroke of an aligned set.

    Parameters
    ----------
    times : ndarray, shape (k, n)
        Sample times of each stroke (s).
    features : ndarray, shape (k, n, 6)
        Aligned ``[p (m), r (rad)]`` features.
    """
    idx = [compact_curve(t, y, tolerance, angle_scale) for t, y in zip(times, features)]
    union = np.unique(np.concatenate(idx)) if idx else np.zeros(0, dtype=int)
    return Compaction(idx, union, features.shape[1])
