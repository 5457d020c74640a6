"""Knot selection from the PCA: the grid times whose poses best determine the training strokes.

For a knot set ``K`` (grid indices, always holding the start, the hit and the end), a stroke's
pattern is the C2 quintic Hermite spline through its poses, velocities and accelerations at ``K``
(see :mod:`patterns.pattern`). Seen on the grid this is a *linear* map ``M_K`` of the stroke's
samples (derivatives from a cubic spline of the grid samples). The selection criterion is the
squared reconstruction error of all training strokes in the PCA subspace,

    Σ_i ||(I − M_K)(μ + Σ_m s_im c_m)||² = k ||(I − M_K) μ||² + Σ_m (Σ_i s_im²) ||(I − M_K) c_m||²

(scores are centred and uncorrelated), measured in the PCA metric (rotation columns × angle_scale).
The rule: greedy forward selection (add the candidate that lowers the criterion most), followed by
exchange passes (move one knot to another candidate while that lowers the criterion). Candidates
are the grid points kept by the curvature compaction of the training strokes (or all points).
Pure peaks of loading energy would cluster at the hit; this criterion spreads the knots where the
spline would otherwise miss the modes' shape.
"""
from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline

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


def select_knots(times: np.ndarray, y: np.ndarray, n_knots: int, fixed=(), candidates=None,
                 exchange_passes: int = 3, return_path: bool = False):
    """Greedy forward selection + exchange passes minimising ``knot_error``.

    Parameters
    ----------
    times : ndarray, shape (n,)
        Grid times (s).
    y : ndarray, shape (n, C)
        The curves to reconstruct (e.g. :func:`subspace_matrix`).
    n_knots : int
        Total number of knots, fixed ones included.
    fixed : sequence of int
        Knots that are always kept (0 and n-1 are added).
    candidates : array of int, optional
        Allowed indices; default all.
    return_path : bool
        Also return the greedy order (knot sets of every size, before exchange).

    Returns
    -------
    ndarray of int, shape (n_knots,)
        Sorted knot indices.
    """
    n = len(times)
    fixed = sorted(set(int(f) for f in fixed) | {0, n - 1})
    cand = np.arange(n) if candidates is None else np.unique(np.asarray(candidates, dtype=int))
    cand = np.array([c for c in cand if c not in fixed], dtype=int)
    if n_knots < len(fixed):
        raise ValueError(f"n_knots={n_knots} is fewer than the {len(fixed)} fixed knots")
    if n_knots - len(fixed) > len(cand):
        raise ValueError(f"only {len(cand)} candidate knots for {n_knots - len(fixed)} free knots")
    dy, ddy = curve_derivatives(times, y)
    err = lambda knots: knot_error(times, y, np.array(sorted(knots)), dy, ddy)
    chosen = list(fixed)
    path = [np.array(sorted(chosen))]
    while len(chosen) < n_knots:
        free = [c for c in cand if c not in chosen]
        errs = [err(chosen + [c]) for c in free]
        chosen.append(int(free[int(np.argmin(errs))]))
        path.append(np.array(sorted(chosen)))
    best = err(chosen)
    for _ in range(exchange_passes):
        improved = False
        for pos in range(len(fixed), len(chosen)):
            others = chosen[:pos] + chosen[pos + 1:]
            for c in cand:
                if c in chosen:
                    continue
                e = err(others + [int(c)])
                if e < best * (1 - 1e-9):
                    best, chosen[pos], improved = e, int(c), True
                    others = chosen[:pos] + chosen[pos + 1:]
        if not improved:
            break
    result = np.array(sorted(chosen))
    return (result, path) if return_path else result


def pca_knots(pca: StrokePCA, times: np.ndarray, hit_index: int, n_knots: int, candidates=None,
              exchange_passes: int = 3) -> np.ndarray:
    """Knots for a fitted :class:`StrokePCA` on the grid ``times`` (n,), hit always a knot."""
    return select_knots(times, subspace_matrix(pca), n_knots, fixed=(hit_index,), candidates=candidates,
                        exchange_passes=exchange_passes)
