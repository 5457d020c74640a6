"""Figures of the segmentation stage (matplotlib, Agg backend; each function returns a Figure).

- :func:`plot_class_marginals`: the univariate marginals of both Gaussian classes of the
  stopping detector over the feature histograms (the paper's Fig. 7).
- :func:`plot_speed_segments`: speed over time with the detected strokes shaded and the true
  strokes marked (the paper's Fig. 8).
"""
from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from mocap.trajectory import Trajectory

from .detector import StoppingDetector
from .features import SPEED_FEATURES

_LABELS = {
    "speed": "|v_t| (m/s)", "speed_prev": "|v_{t-1}| (m/s)", "speed_diff": "|v_t| − |v_{t-1}| (m/s)",
    "angular_speed": "|ω_t| (rad/s)",
}
_COLORS = ("tab:blue", "tab:red")


def plot_class_marginals(detector: StoppingDetector, X: np.ndarray, feature_names=None,
                         bins: int = 120) -> Figure:
    """The univariate marginals of both classes (paper Fig. 7).

    Parameters
    ----------
    detector : StoppingDetector
        A fitted detector.
    X : ndarray, shape (N, d')
        Feature vectors it was fitted on (or the first ``d' ≤ d`` columns of them: the marginals
        of a Gaussian are the sub-blocks of its mean and covariance).
    feature_names : list of str, optional
        Column names; default the speed features (+ angular speed).
    bins : int
        Histogram bins.

    Returns
    -------
    Figure
        One panel per feature: density histogram of the samples of each predicted class, scaled
        by the class share, and the class's Gaussian marginal ``P(ω_i) N(μ_ij, Σ_ijj)``.
    """
    X = np.asarray(X, dtype=float)
    d = X.shape[1]
    if d > detector.means_.shape[1]:
        raise ValueError(f"X has {d} features, the detector {detector.means_.shape[1]}")
    if feature_names is None:
        feature_names = (SPEED_FEATURES + ["angular_speed"])[:d] if d <= 4 else [f"x{j}" for j in range(d)]
    if X.shape[1] == detector.means_.shape[1]:
        labels = detector.predict(X)
    else:  # fewer columns: classify by the two classes' marginal densities of column 0
        mu = detector.means_[:, 0]
        sd = np.sqrt(np.maximum(detector.covariances_[:, 0, 0], 1e-300))
        logp = np.log(detector.priors_) - np.log(sd) - 0.5 * ((X[:, :1] - mu) / sd) ** 2
        labels = np.argmax(logp, axis=1)
    fig = Figure(figsize=(4.0 * d, 3.4), constrained_layout=True)
    axes = fig.subplots(1, d, squeeze=False)[0]
    for j, ax in enumerate(axes):
        x = X[:, j]
        lo, hi = np.percentile(x, [0.1, 99.9])
        span = max(hi - lo, 1e-9)
        grid = np.linspace(lo - 0.05 * span, hi + 0.05 * span, 600)
        edges = np.linspace(grid[0], grid[-1], bins + 1)
        for i, name in enumerate(("static", "dynamic")):
            sel = x[labels == i]
            if len(sel):
                hist, _ = np.histogram(sel, bins=edges, density=True)
                ax.stairs(hist * len(sel) / len(x), edges, color=_COLORS[i], alpha=0.35, fill=True)
            mu = detector.means_[i, j]
            sd = np.sqrt(max(detector.covariances_[i, j, j], 1e-300))
            pdf = detector.priors_[i] * np.exp(-0.5 * ((grid - mu) / sd) ** 2) / (sd * np.sqrt(2 * np.pi))
            ax.plot(grid, pdf, color=_COLORS[i], lw=1.6,
                    label=f"{name}: μ={mu:.3g}, σ={sd:.3g}, P={detector.priors_[i]:.2f}")
        # inset: the static class is far narrower than the dynamic one; zoom on it
        mu0 = detector.means_[0, j]
        sd0 = np.sqrt(max(detector.covariances_[0, j, j], 1e-300))
        zoom = np.linspace(mu0 - 5 * sd0, mu0 + 5 * sd0, 200)
        sel = x[(labels == 0) & (x >= zoom[0]) & (x <= zoom[-1])]
        ins = ax.inset_axes([0.52, 0.32, 0.45, 0.4])
        if len(sel):
            ins.hist(sel, bins=40, density=True, color=_COLORS[0], alpha=0.35)
        ins.plot(zoom, np.exp(-0.5 * ((zoom - mu0) / sd0) ** 2) / (sd0 * np.sqrt(2 * np.pi)), color=_COLORS[0])
        ins.tick_params(labelsize=6)
        ins.set_title("static class", fontsize=7)
        ax.set_xlabel(_LABELS.get(feature_names[j], feature_names[j]))
        ax.set_ylabel("P(ω) p(x | ω)")
        ax.set_yscale("symlog", linthresh=1e-2)
        ax.legend(fontsize=6, loc="upper right")
    fig.suptitle("Stopping detector: univariate marginals of the two Gaussian classes")
    return fig


def plot_speed_segments(traj: Trajectory, segments: pd.DataFrame, truth_strokes: pd.DataFrame | None = None,
                        window: tuple | None = None) -> Figure:
    """Speed over time with the detected strokes shaded (paper Fig. 8).

    Parameters
    ----------
    traj : Trajectory
        The segmented trajectory.
    segments : DataFrame
        ``t_start, t_end`` (s) and, if present, ``hit_time`` (s, marked).
    truth_strokes : DataFrame, optional
        True strokes ``t_start, t_end`` (drawn as bars above the curve).
    window : (float, float), optional
        Time range (s) to show; default the whole trajectory.

    Returns
    -------
    Figure
    """
    fig = Figure(figsize=(12, 3.6), constrained_layout=True)
    ax = fig.subplots()
    t, speed = traj.t, traj.speed
    if window is not None:
        sel = (t >= window[0]) & (t <= window[1])
        t, speed = t[sel], speed[sel]
    ax.plot(t, speed, lw=0.8, color="k", label="|v| paddle origin")
    top = float(speed.max()) if len(speed) else 1.0
    in_view = lambda a, b: len(t) and b >= t[0] and a <= t[-1]
    first = True
    for row in segments.itertuples(index=False):
        if not in_view(row.t_start, row.t_end):
            continue
        ax.axvspan(row.t_start, row.t_end, color="tab:green", alpha=0.25, lw=0,
                   label="detected stroke" if first else None)
        if hasattr(row, "hit_time"):
            ax.axvline(row.hit_time, color="tab:green", lw=0.8, ls=":")
        first = False
    if truth_strokes is not None:
        first = True
        for a, b in truth_strokes[["t_start", "t_end"]].to_numpy(dtype=float):
            if in_view(a, b):
                ax.plot([a, b], [1.04 * top, 1.04 * top], color="tab:orange", lw=3,
                        label="true stroke" if first else None, solid_capstyle="butt")
                first = False
    ax.set_xlabel("t (s)")
    ax.set_ylabel("speed (m/s)")
    ax.set_title(f"Paddle speed and detected strokes ({len(segments)} in all)")
    ax.legend(loc="upper right", fontsize=8)
    if len(t):
        ax.set_xlim(t[0], t[-1])
    return fig


_TYPE_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink")


def plot_stroke_types(t: np.ndarray, activity: np.ndarray, segments: pd.DataFrame, rejected: pd.DataFrame | None = None,
                      window: tuple | None = None, unit: str = "rad/s") -> Figure:
    """Activity over time with the strokes shaded in the colour of their type, rejected bouts hatched.

    Parameters
    ----------
    t, activity : ndarray, shape (N,)
        Times (s) and the activity signal (gyro norm rad/s, or speed m/s).
    segments : DataFrame
        segments.csv with ``stroke_type`` (strokes without it are grey).
    rejected : DataFrame, optional
        rejected.csv (``t_start``, ``t_end``).
    window : (float, float), optional
        Time range (s) shown; default the first 30 s of strokes.
    unit : str
        Unit of ``activity`` for the axis label.
    """
    fig = Figure(figsize=(10, 3.2))
    ax = fig.add_subplot(111)
    if window is None:
        start = float(segments["t_start"].min()) - 1.0 if len(segments) else float(t[0])
        window = (start, start + 30.0)
    m = (t >= window[0]) & (t <= window[1])
    ax.plot(t[m], activity[m], color="k", lw=0.7)
    types = segments["stroke_type"].astype(str) if "stroke_type" in segments.columns else pd.Series([""] * len(segments))
    names = sorted(set(types) - {""})
    colors = {n: _TYPE_COLORS[i % len(_TYPE_COLORS)] for i, n in enumerate(names)}
    for (a, b), name in zip(segments[["t_start", "t_end"]].to_numpy(), types):
        ax.axvspan(a, b, color=colors.get(name, "0.6"), alpha=0.45, lw=0)
    if rejected is not None:
        for a, b in rejected[["t_start", "t_end"]].to_numpy():
            ax.axvspan(a, b, facecolor="none", edgecolor="0.4", hatch="///", lw=0)
    from matplotlib.patches import Patch
    handles = [Patch(color=colors[n], alpha=0.45, label=n) for n in names]
    if rejected is not None and len(rejected):
        handles.append(Patch(facecolor="none", edgecolor="0.4", hatch="///", label="rejected (no stroke)"))
    if handles:
        ax.legend(handles=handles, loc="upper right", fontsize=7, ncol=min(len(handles), 6))
    ax.set_xlim(*window)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(f"activity ({unit})")
    fig.tight_layout()
    return fig


def plot_type_confusion(matrix: np.ndarray, labels) -> Figure:
    """Confusion matrix of stroke types (rows true, columns predicted; counts annotated)."""
    matrix = np.asarray(matrix)
    fig = Figure(figsize=(5.2, 4.4))
    ax = fig.add_subplot(111)
    rows = np.maximum(matrix.sum(axis=1, keepdims=True), 1)
    ax.imshow(matrix / rows, cmap="Blues", vmin=0, vmax=1)
    for (i, j), v in np.ndenumerate(matrix):
        ax.text(j, i, str(int(v)), ha="center", va="center", fontsize=8,
                color="white" if v / rows[i, 0] > 0.5 else "black")
    ax.set_xticks(range(len(labels)), labels, rotation=35, ha="right", fontsize=8)
    ax.set_yticks(range(len(labels)), labels, fontsize=8)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    fig.tight_layout()
    return fig
