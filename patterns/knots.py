"""Knot selection from the PCA: the grid times whose poses best determine the training strokes.

For a knot set ``K`` (grid indices, always holding the start, the hit and the end), a stroke's
pattern is the C2 quintic Hermite spline through its poses, velocities and accelerations at ``K``
(see :mod:`patterns.pattern`). Seen on the grid this is a *linear* map ``M_K`` of the stroke's
samples (derivatives from a cubic spline of the grid samples). The selection criterion is the
squared reconstruction error of all training strokes in the PCA subspace,

    Σ_i ||(I − M_K)(μ + Σ_m s_im c_m)||² = k ||(I − M_K) μ||² + Σ_m (Σ_i s_im²) ||(I − M_K) c_m||²

(scores are centred and uncorrelated), measured in the PCA metric (rotation columns × angle_scale).
The criterion is a sum over knot intervals of costs that depend only on each interval's two knots,
so the rule minimises it *exactly* by dynamic programming (a shortest path through the candidates
with the requested number of nodes, forced through the hit). Candidates are the grid points kept
by the curvature compaction of the training strokes (or all points).
Pure peaks of loading energy would cluster at the hit; this criterion spreads the knots where the
spline would otherwise miss the modes' shape.
"""
from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline

from mocap.base import quintic_coefficients, quintic_horner

from .pattern import hermite5
from .pca import StrokePCA


def subspace_matrix(pca: StrokePCA) -> np.ndarray:
    """Columns (n, 6(m+1)) whose squared residual norm equals the training strokes' total error."""
    k = pca.scores_.shape[0]
    w = np.array([1.0, 1.0, 1.0, pca.angle_scale, pca.angle_scale, pca.angle_scale])
    weight = np.sqrt(np.concatenate([[k], np.sum(pca.scores_**2, axis=0)]))
    blocks = np.concatenate([pca.mean_[None], pca.components_], axis=0) * w * weight[:, None, None]
    return np.moveaxis(blocks, 0, 1).reshape(pca.mean_.shape[0], -1)


def curve_derivatives(times: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First and second time derivatives (n, C) of grid curves y (n, C) (cubic spline of the grid)."""
    s = CubicSpline(np.asarray(times, dtype=float), y)
    return s(times, 1), s(times, 2)


def knot_error(times: np.ndarray, y: np.ndarray, knots: np.ndarray, dy: np.ndarray | None = None,
               ddy: np.ndarray | None = None) -> float:
    """Sum of squared residuals of ``y`` (n, C) after the knot spline through ``knots``.

    The knot spline is the quintic Hermite spline through the knot values and the first two
    derivatives there (``dy``, ``ddy``, (n, C); from :func:`curve_derivatives` if omitted) — the
    StrokePattern interpolation.
    """
    times = np.asarray(times, dtype=float)
    knots = np.asarray(knots, dtype=int)
    if dy is None or ddy is None:
        dy, ddy = curve_derivatives(times, y)
    r = y - hermite5(times[knots], y[knots], dy[knots], ddy[knots], times)
    return float(np.sum(r * r))


def uniform_knots(n: int, n_knots: int) -> np.ndarray:
    """``n_knots`` grid indices spaced uniformly in phase (first 0, last n-1)."""
    if n_knots < 2 or n_knots > n:
        raise ValueError(f"need 2 <= n_knots <= {n}, got {n_knots}")
    return np.unique(np.round(np.linspace(0, n - 1, n_knots)).astype(int))


def uniform_knots_with_hit(n: int, n_knots: int, hit_index: int) -> np.ndarray:
    """Uniform knots with the one nearest the hit moved onto it (patterns need a hit knot)."""
    k = uniform_knots(n, n_knots)
    j = int(np.argmin(np.abs(k[1:-1] - hit_index))) + 1
    k[j] = hit_index
    return np.unique(k)


def segment_errors(times: np.ndarray, y: np.ndarray, cand: np.ndarray, dy: np.ndarray, ddy: np.ndarray,
                   barrier: int | None = None) -> np.ndarray:
    """Squared residual of ``y`` on every candidate interval under the quintic Hermite piece.

    Returns ``E`` (C, C) with ``E[i, j]`` the error of grid points strictly between ``cand[i]`` and
    ``cand[j]`` (i < j) when they are consecutive knots; ``inf`` below the diagonal and for intervals
    that would step over ``barrier`` (a knot that must be kept).

    The intervals are evaluated together, one group per length (so no padding); each interval's
    error is the sum over its own contiguous block of squared residuals, as one
    ``hermite5(times[[a, b]], ...)`` per interval would give it, to the bit.
    """
    cand = np.asarray(cand, dtype=int)
    n_cand = len(cand)
    errors = np.full((n_cand, n_cand), np.inf)
    i, j = np.triu_indices(n_cand, 1)
    a, b = cand[i], cand[j]
    if barrier is not None:
        keep = ~((a < barrier) & (barrier < b))
        i, j, a, b = i[keep], j[keep], a[keep], b[keep]
    gap = b - a
    errors[i[gap == 1], j[gap == 1]] = 0.0                  # adjacent grid points: nothing in between
    for g in np.unique(gap[gap > 1]):
        sel = gap == g
        ia, ib = a[sel], b[sel]
        h = (times[ib] - times[ia])[:, None]                     # (P, 1)
        coef = quintic_coefficients(h, y[ia], dy[ia], ddy[ia], y[ib], dy[ib], ddy[ib])   # (P, 6, C)
        pts = ia[:, None] + np.arange(1, g)                      # (P, g-1) grid points strictly inside
        tau = (times[pts] - times[ia][:, None]) / h              # (P, g-1)
        r = quintic_horner(coef[:, None], tau[..., None])
        np.subtract(y[pts], r, out=r)                            # residual (P, g-1, C)
        r *= r                                                   # each interval's block contiguous
        errors[i[sel], j[sel]] = [float(np.sum(block)) for block in r]
    return errors


def select_knots(times: np.ndarray, y: np.ndarray, n_knots: int, fixed=(), candidates=None) -> np.ndarray:
    """The knot set of a given size that minimises ``knot_error`` exactly (dynamic programming).

    The spline error is a sum over knot intervals of a cost that depends only on the interval's two
    knots, so the best ``n_knots`` knots from the first to the last grid point form a shortest path
    with exactly ``n_knots`` nodes: solved exactly by dynamic programming over the candidates.

    Parameters
    ----------
    times : ndarray, shape (n,)
        Grid times (s).
    y : ndarray, shape (n, C)
        The curves to reconstruct (e.g. :func:`subspace_matrix`).
    n_knots : int
        Total number of knots, the fixed ones included.
    fixed : sequence of int
        Interior knots that are always kept (at most one, the hit; 0 and n-1 are always knots).
    candidates : array of int, optional
        Allowed indices; default all.

    Returns
    -------
    ndarray of int, shape (n_knots,)
        Sorted knot indices.
    """
    n = len(times)
    fixed = sorted(set(int(f) for f in fixed) - {0, n - 1})
    if len(fixed) > 1:
        raise ValueError("at most one fixed interior knot (the hit)")
    cand = np.arange(n) if candidates is None else np.asarray(candidates, dtype=int)
    cand = np.unique(np.concatenate([cand, [0, n - 1], fixed])).astype(int)
    if n_knots < 2 + len(fixed):
        raise ValueError(f"n_knots={n_knots} is fewer than the {2 + len(fixed)} fixed knots")
    if n_knots > len(cand):
        raise ValueError(f"only {len(cand)} candidate knots for {n_knots} knots")
    dy, ddy = curve_derivatives(times, y)
    barrier = fixed[0] if fixed else None
    errors = segment_errors(times, y, cand, dy, ddy, barrier)
    c = len(cand)
    best = np.full(c, np.inf)
    best[0] = 0.0
    back = np.zeros((n_knots, c), dtype=int)
    for m in range(1, n_knots):               # best[j]: least error of a path 0 → cand[j] with m+1 nodes
        total = best[:, None] + errors
        back[m] = np.argmin(total, axis=0)
        best = total[back[m], np.arange(c)]
    if not np.isfinite(best[-1]):
        raise ValueError("no knot set of that size passes through the fixed knots")
    path, j = [c - 1], c - 1
    for m in range(n_knots - 1, 0, -1):
        j = back[m, j]
        path.append(j)
    return cand[np.array(path[::-1])]


def pca_knots(pca: StrokePCA, times: np.ndarray, hit_index: int, n_knots: int, candidates=None) -> np.ndarray:
    """Knots for a fitted :class:`StrokePCA` on the grid ``times`` (n,), hit always a knot."""
    return select_knots(times, subspace_matrix(pca), n_knots, fixed=(hit_index,), candidates=candidates)
