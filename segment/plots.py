"""Figures of the segmentation stage (matplotlib, Agg backend; each function returns a Figure).

- :func:`plot_class_marginals`: the univariate marginals of both Gaussian classes of the
  stopping detector over the feature histograms (the paper's Fig. 7).
- :func:`plot_speed_segments`: speed over time with the detected strokes shaded and the true
  strokes marked (the paper's Fig. 8); :func:`plot_activity_segments` the same for any activity
  signal (e.g. the gyro norm of an IMU-only recording).
"""
from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle
from matplotlib.ticker import MaxNLocator, NullLocator

from mocap.base import Trajectory
from mocap.plotting import ENVELOPE_COLUMNS_PER_INCH, PlainScalarFormatter, envelope, fixed_margins, plain_log_axis

from .detector import StoppingDetector
from .features import SPEED_FEATURES

_LABELS = {
    "speed": "|v_t| (m/s)", "speed_prev": "|v_{t-1}| (m/s)", "speed_diff": "|v_t| − |v_{t-1}| (m/s)",
    "angular_speed": "|ω_t| (rad/s)",
    "gyro": "|ω_t| gyro (rad/s)", "gyro_prev": "|ω_{t-1}| gyro (rad/s)",
    "gyro_diff": "|ω_t| − |ω_{t-1}| (rad/s)", "specific_force_excess": "|f_t| − |g| (m/s²)",
}
_COLORS = ("tab:blue", "tab:red")
_CLASSES = ("static", "dynamic")
_DYNAMIC_RANGE = 1e-5
"""Lowest density shown on the log axes of the marginals, relative to the highest."""


def _predicted_classes(detector: StoppingDetector, X: np.ndarray, block: int = 1 << 16) -> np.ndarray:
    """Class (0 static, 1 dynamic) of every row of ``X`` (N, d' ≤ d), classified ``block`` rows at a
    time (the detector's temporaries of an hour at the IMU rate stay a few MB; each row's class is its own)."""
    if X.shape[1] == detector.means_.shape[1]:
        if len(X) <= block:
            return detector.predict(X)
        return np.concatenate([detector.predict(X[i:i + block]) for i in range(0, len(X), block)])
    # fewer columns: classify by the two classes' marginal densities of column 0
    mu = detector.means_[:, 0]
    sd = np.sqrt(np.maximum(detector.covariances_[:, 0, 0], 1e-300))
    logp = np.log(detector.priors_) - np.log(sd) - 0.5 * ((X[:, :1] - mu) / sd) ** 2
    return np.argmax(logp, axis=1)


def _gauss(x: np.ndarray, mu: float, sd: float) -> np.ndarray:
    return np.exp(-0.5 * ((x - mu) / sd) ** 2) / (sd * np.sqrt(2 * np.pi))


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
        Column names (e.g. :data:`segment.features.IMU_FEATURES`); default the speed features
        (+ angular speed).
    bins : int
        Histogram bins.

    Returns
    -------
    Figure
        Top row, one panel per feature (the only axes with an x label): density histogram of the
        samples of each predicted class, scaled by the class share, and the class's Gaussian
        marginal ``P(ω_i) N(μ_ij, Σ_ijj)``, log density. Bottom row: the same feature zoomed on
        the static class (±5 σ, linear density), which is far narrower than the dynamic one.
    """
    X = np.asarray(X, dtype=float)
    d = X.shape[1]
    if d > detector.means_.shape[1]:
        raise ValueError(f"X has {d} features, the detector {detector.means_.shape[1]}")
    if feature_names is None:
        feature_names = (SPEED_FEATURES + ["angular_speed"])[:d] if d <= 4 else [f"x{j}" for j in range(d)]
    labels = _predicted_classes(detector, X)
    fig = Figure(figsize=(3.6 * d + 0.4, 5.6))
    axes = fig.subplots(2, d, squeeze=False, height_ratios=(3, 2))
    # margins for the suptitle, the panels' two-line titles, tick and axis labels and the legend
    # below (a layout engine would lay every text out twice more on every draw)
    fixed_margins(fig, left=0.62, right=0.12, top=0.78, bottom=0.7, wspace=0.5, hspace=0.72)
    for j in range(d):
        _marginal_panel(axes[0, j], detector, X[:, j], labels, j, bins)
        _static_zoom_panel(axes[1, j], detector, X[:, j], labels, j)
        axes[0, j].set_xlabel(_LABELS.get(feature_names[j], feature_names[j]))
    axes[0, 0].set_ylabel("P(ω) p(x | ω)")
    axes[1, 0].set_ylabel("p(x | static)")
    handles = [Patch(color=_COLORS[i], alpha=0.35, label=f"{name}: histogram of its samples")
               for i, name in enumerate(_CLASSES)]
    handles += [Line2D([], [], color=_COLORS[i], lw=1.6, label=f"{name}: Gaussian marginal")
                for i, name in enumerate(_CLASSES)]
    fig.legend(handles=handles, loc="lower center", ncol=4, fontsize=8, frameon=False)
    pri = detector.priors_
    fig.suptitle(f"Stopping detector: univariate marginals of the two Gaussian classes "
                 f"(P(static) = {pri[0]:.2f}, P(dynamic) = {pri[1]:.2f}); bottom: zoom on the static class")
    return fig


def _marginal_panel(ax, detector, x, labels, j, bins) -> None:
    """Both classes' scaled histograms and Gaussian marginals of feature ``j``, log density."""
    lo, hi = np.percentile(x, [0.1, 99.9])
    span = max(hi - lo, 1e-9)
    grid = np.linspace(lo - 0.05 * span, hi + 0.05 * span, 600)
    edges = np.linspace(grid[0], grid[-1], bins + 1)
    top, params = 0.0, []
    for i, name in enumerate(_CLASSES):
        sel = x[labels == i]
        mu = detector.means_[i, j]
        sd = np.sqrt(max(detector.covariances_[i, j, j], 1e-300))
        pdf = detector.priors_[i] * _gauss(grid, mu, sd)
        if len(sel):
            hist, _ = np.histogram(sel, bins=edges, density=True)
            hist = hist * len(sel) / len(x)
            top = max(top, hist.max())
            ax.stairs(np.where(hist > 0, hist, np.nan), edges, color=_COLORS[i], alpha=0.35, fill=True)
        ax.plot(grid, pdf, color=_COLORS[i], lw=1.6)
        top = max(top, pdf.max())
        params.append(f"{name}: μ={mu:.2g}, σ={sd:.2g}")
    ax.set_yscale("log")
    ax.yaxis.set_minor_locator(NullLocator())        # decades only: readable, and the layout is 40 % faster
    plain_log_axis(ax.yaxis, minor=False)            # 10⁻³ as text, not mathtext (parsing it is slow)
    ax.set_ylim(top * _DYNAMIC_RANGE, top * 3)
    ax.set_xlim(grid[0], grid[-1])
    ax.xaxis.set_major_locator(MaxNLocator(5))
    ax.set_title("\n".join(params), fontsize=7, loc="left")
    ax.grid(alpha=0.3, which="major")


def _static_zoom_panel(ax, detector, x, labels, j) -> None:
    """Feature ``j`` around the static class (±5 σ): its samples and its Gaussian, linear density."""
    mu0 = detector.means_[0, j]
    sd0 = np.sqrt(max(detector.covariances_[0, j, j], 1e-300))
    zoom = np.linspace(mu0 - 5 * sd0, mu0 + 5 * sd0, 200)
    sel = x[(labels == 0) & (x >= zoom[0]) & (x <= zoom[-1])]
    if len(sel):           # one filled step patch, as ax.hist's 40 bars draw it
        hist, edges = np.histogram(sel, bins=40, density=True)
        ax.stairs(hist, edges, color=_COLORS[0], alpha=0.35, fill=True, lw=0)
    ax.plot(zoom, _gauss(zoom, mu0, sd0), color=_COLORS[0])
    ax.set_xlim(zoom[0], zoom[-1])
    ax.xaxis.set_major_locator(MaxNLocator(5))
    ax.xaxis.set_major_formatter(PlainScalarFormatter())     # the ×10⁻² offset as text, not mathtext
    ax.yaxis.set_major_formatter(PlainScalarFormatter())
    ax.ticklabel_format(axis="both", style="sci", scilimits=(-2, 3))
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)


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
    return plot_activity_segments(traj.t, traj.speed, segments, truth_strokes, window)


def plot_activity_segments(t: np.ndarray, signal: np.ndarray, segments: pd.DataFrame,
                           truth_strokes: pd.DataFrame | None = None, window: tuple | None = None,
                           label: str = "|v| paddle origin", ylabel: str = "speed (m/s)",
                           what: str = "Paddle speed") -> Figure:
    """An activity signal over time with the detected strokes shaded.

    Parameters
    ----------
    t, signal : ndarray, shape (N,)
        Times (s) and the activity signal the strokes were cut from (e.g. speed, m/s, or the
        gyro norm, rad/s).
    segments, truth_strokes, window
        As in :func:`plot_speed_segments`.
    label, ylabel, what : str
        Legend entry of the curve, its y label, and the start of the title.

    Returns
    -------
    Figure
    """
    fig = Figure(figsize=(12, 3.6))
    ax = fig.subplots()
    fixed_margins(fig, left=0.72, right=0.12, top=0.32, bottom=0.5)     # no layout pass per draw
    t, speed = np.asarray(t, dtype=float), np.asarray(signal, dtype=float)
    if window is not None:
        sel = (t >= window[0]) & (t <= window[1])
        t, speed = t[sel], speed[sel]
    # the curve as drawn at up to 300 dpi (every peak kept), not every sample
    ax.plot(*envelope(t, speed, int(fig.get_figwidth() * ENVELOPE_COLUMNS_PER_INCH)), lw=0.8, color="k",
            label=label)
    top = float(speed.max()) if len(speed) else 1.0
    spans = segments[["t_start", "t_end"]].to_numpy(dtype=float)
    shown = _in_view(spans, t)
    for i, (a, b) in enumerate(spans[shown]):
        _span(ax, a, b, color="tab:green", alpha=0.25, lw=0, label=None if i else "detected stroke")
    if "hit_time" in segments.columns and shown.any():        # one collection, not a line per stroke
        ax.vlines(segments["hit_time"].to_numpy(dtype=float)[shown], 0, 1, transform=ax.get_xaxis_transform(),
                  color="tab:green", lw=0.8, ls=":", label="peak (hit time)")
    if truth_strokes is not None:
        bars = truth_strokes[["t_start", "t_end"]].to_numpy(dtype=float)
        bars = bars[_in_view(bars, t)]
        if len(bars):
            ax.hlines(np.full(len(bars), 1.04 * top), bars[:, 0], bars[:, 1], color="tab:orange", lw=3,
                      label="true stroke", capstyle="butt")
    ax.set_xlabel("t (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(f"{what} and detected strokes ({len(segments)} in all)")
    ax.legend(loc="upper right", fontsize=8)
    if len(t):
        ax.set_xlim(t[0], t[-1])
    return fig


def _span(ax, a: float, b: float, **style) -> Rectangle:
    """``ax.axvspan(a, b, **style)`` (a full-height rectangle from ``a`` to ``b`` s) without its
    data-limit update, a large part of the figure's time with hundreds of strokes (the callers set
    the x limits themselves)."""
    return ax.add_artist(Rectangle((a, 0.0), b - a, 1.0, transform=ax.get_xaxis_transform(which="grid"), **style))


def _in_view(spans: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Which of the ``(k, 2)`` time spans (s) overlap the samples ``t`` (bool, (k,))."""
    if not len(t):
        return np.zeros(len(spans), dtype=bool)
    return (spans[:, 1] >= t[0]) & (spans[:, 0] <= t[-1])


IMU_SIGNAL = dict(label="|ω| gyro norm", ylabel="gyro norm (rad/s)", what="IMU activity (gyro norm)")
"""Keyword arguments of :func:`plot_activity_segments` for strokes cut from IMU features
(:data:`segment.features.IMU_FEATURES`, column 0 is the gyro norm)."""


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
        _span(ax, a, b, color=colors.get(name, "0.6"), alpha=0.45, lw=0)
    if rejected is not None:
        for a, b in rejected[["t_start", "t_end"]].to_numpy():
            _span(ax, a, b, facecolor="none", edgecolor="0.4", hatch="///", lw=0)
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
