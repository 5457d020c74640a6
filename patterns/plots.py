"""Figures of the patterns stage (matplotlib, Agg backend); each function returns a Figure."""
from __future__ import annotations

import numpy as np
from matplotlib import colormaps
from matplotlib.figure import Figure

from mocap.plotting import fixed_margins

from segment.strokes import StrokeSet

from .patternset import PatternSet


def spread_indices(total: int, n: int = 4) -> list:
    """``min(n, total)`` indices spread evenly over ``range(total)``, first and last included."""
    return sorted({int(round(i)) for i in np.linspace(0, total - 1, min(n, total))}) if total > 0 else []


def plot_strokes_vs_patterns(strokes: StrokeSet, patternset: PatternSet, n: int = 4, start: int = 0,
                             rate_hz: float = 200.0, indices=None):
    """Paper Fig. 9: raw strokes in 3-D (left) beside their patterns with the knots marked (right).

    Parameters
    ----------
    strokes : StrokeSet
        The demonstrated strokes (paddle-origin positions, m, world frame).
    patternset : PatternSet
        Patterns learned from ``strokes`` (same order).
    n, start : int
        Plot ``n`` consecutive strokes from index ``start``.
    indices : sequence of int, optional
        The strokes to plot instead (e.g. :func:`spread_indices`).

    Returns
    -------
    Figure
        The titles say how many of the strokes are shown ("4 of 50 strokes").
    """
    fig = Figure(figsize=(11, 5))
    ax_raw = fig.add_subplot(1, 2, 1, projection="3d")
    ax_pat = fig.add_subplot(1, 2, 2, projection="3d")
    total = min(len(strokes), len(patternset.patterns))
    idx = [i for i in indices if 0 <= i < total] if indices is not None else range(start, min(start + n, total))
    colors = colormaps["tab10"](np.linspace(0, 1, 10))
    for c, i in enumerate(idx):
        col = colors[c % 10]
        p = strokes.records[i, :, :3]
        ax_raw.plot(p[:, 0], p[:, 1], p[:, 2], color=col, lw=1.2, label=f"stroke {strokes.segment_ids[i]}")
        pat = patternset.patterns[i]
        tr = pat.sample(rate_hz)
        ax_pat.plot(tr.p[:, 0], tr.p[:, 1], tr.p[:, 2], color=col, lw=1.2)
        kp = pat.knot_positions
        ax_pat.scatter(kp[:, 0], kp[:, 1], kp[:, 2], color=col, s=14, depthshade=False)
        ax_pat.scatter(*kp[pat.hit_knot], color=col, marker="*", s=90, edgecolor="k", depthshade=False)
    pts = strokes.records[list(idx), :, :3].reshape(-1, 3)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = 0.05 * (hi - lo).max()
    shown = f"{len(idx)} of {total} strokes" if len(idx) < total else f"all {total} strokes"
    for ax, title in ((ax_raw, f"raw strokes ({shown})"),
                      (ax_pat, f"their patterns ({len(patternset.knot_indices)} knots, ★ = hit)")):
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
        ax.set_zlim(lo[2] - pad, hi[2] + pad)
        ax.set_box_aspect(tuple(hi - lo + 2 * pad))
        ax.view_init(elev=25, azim=-60)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.set_title(title)
    ax_raw.legend(fontsize=7, loc="upper left")
    fixed_margins(fig, left=0.1, right=0.1, top=0.3, bottom=0.1, wspace=0.4)    # no layout pass
    return fig


def plot_explained_variance(patternset: PatternSet):
    """Explained variance per PCA mode (bars) and cumulative (line)."""
    r = patternset.pca.explained_variance_ratio_
    fig = Figure(figsize=(6, 3.5))
    ax = fig.subplots()
    m = np.arange(1, len(r) + 1)
    ax.bar(m, 100 * r, color="tab:blue", label="per mode")
    ax2 = ax.twinx()
    ax2.plot(m, 100 * np.cumsum(r), "o-", color="tab:red", ms=3, label="cumulative")
    ax2.set_ylim(0, 101)
    ax.set_xlabel("PCA mode")
    ax.set_ylabel("explained variance (%)")
    ax2.set_ylabel("cumulative (%)")
    ax.set_title(f"StrokePCA: {len(r)} modes, {100 * r.sum():.2f}% kept")
    fixed_margins(fig, left=0.62, right=0.62, top=0.3, bottom=0.5)    # no layout pass
    return fig


def plot_knot_curve(n_knots: np.ndarray, curves: dict, target: float | None = None, ylabel="position RMSE (mm)"):
    """RMSE against the number of knots for several knot rules (benchmark figure).

    Parameters
    ----------
    n_knots : ndarray, shape (J,)
    curves : dict of str → ndarray (J,)
        Rule name → RMSE per knot count.
    target : float, optional
        Horizontal target line.
    """
    fig = Figure(figsize=(6, 3.5))
    ax = fig.subplots()
    for name, y in curves.items():
        ax.semilogy(n_knots, y, "o-", ms=4, label=name)
    if target is not None:
        ax.axhline(target, color="k", ls="--", lw=0.8, label=f"target {target:g}")
    ax.set_xlabel("number of knots")
    ax.set_ylabel(ylabel)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    return fig
