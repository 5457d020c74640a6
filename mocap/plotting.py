"""Drawing helpers shared by every stage's figures (matplotlib, Agg): cheaper figures, same pictures.

- :func:`envelope`: a long curve reduced to the first, last, lowest and highest sample of every
  thin time column (the M4 aggregation), so a line drawn at up to ``columns`` pixels across looks
  the same as the full curve, peaks included, at a fraction of the vertices.
- :class:`PlainLogFormatter`, :class:`PlainScalarFormatter`: matplotlib's log and scalar tick
  labels (``10⁻³``, ``2×10⁻¹``, the ``×10⁻²`` offset) as plain Unicode text instead of mathtext,
  whose parsing is a large share of drawing a figure; :func:`plain_log_axis` puts them on a
  log axis.
- :func:`fixed_margins`: the axes of a figure placed with margins given in inches, instead of a
  layout engine that lays every text out again on every draw.
- :func:`thin_ticks`: at most a few major ticks on the default linear axes (each tick is a label and
  two marks: most of drawing a small panel); :data:`FAST_RC`: titles at a fixed height instead of
  one measured against every panel's tick labels on each draw.
"""
from __future__ import annotations

import re

import numpy as np
import matplotlib as mpl
from matplotlib.collections import LineCollection
from matplotlib.ticker import AutoLocator, LogFormatterSciNotation, LogLocator, NullLocator, ScalarFormatter

ENVELOPE_COLUMNS_PER_INCH = 300
"""Time columns per inch of figure width kept by :func:`envelope` when the callers size it from
the figure: every column is narrower than a pixel up to 300 dpi (the report draws at 110 dpi)."""

FAST_RC = {"axes.titley": 1.0}
"""rcParams for figures drawn once: axes titles at the top of the axes (plus the usual pad) instead
of placed above the panel's top decorations, found by laying out its tick labels at every draw (the
figures here have no ticks or labels on top, so titles land where they did)."""

_SUPERSCRIPT = str.maketrans("0123456789-−+", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻⁻⁺")
_MATH = re.compile(r"^\$(.*)\$$")
_MATHDEFAULT = re.compile(r"\\mathdefault\{([^{}]*)\}")


def envelope(x: np.ndarray, y: np.ndarray, columns: int) -> tuple:
    """The vertices of a curve that draw it the same at up to ``columns`` pixels across.

    Parameters
    ----------
    x : ndarray, shape (N,)
        Increasing abscissae (e.g. time, s).
    y : ndarray, shape (N,)
        Values (any unit); a curve with non-finite values is returned as it is.
    columns : int
        Number of equal columns ``[x[0], x[-1]]`` is cut into.

    Returns
    -------
    (ndarray, ndarray)
        ``(x, y)`` of the first, lowest, highest and last sample of every column, in their
        order (at most ``4 * columns`` samples; the input when it is not longer than that).
    """
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    n = len(x)
    if n <= 4 * columns or columns < 1 or not (np.isfinite(y).all() and np.isfinite(x).all()) or x[-1] <= x[0]:
        return x, y
    col = np.minimum(((x - x[0]) * (columns / (x[-1] - x[0]))).astype(np.int64), columns - 1)
    starts = np.flatnonzero(np.r_[True, col[1:] != col[:-1]])        # x increasing: one run per column
    ends = np.r_[starts[1:], n] - 1
    run = np.repeat(np.arange(len(starts)), ends - starts + 1)
    keep = [starts, ends]
    for reduce in (np.minimum, np.maximum):                   # the first sample at each run's extreme
        at = np.flatnonzero(y == reduce.reduceat(y, starts)[run])
        keep.append(at[np.r_[True, run[at[1:]] != run[at[:-1]]]])
    keep = np.unique(np.concatenate(keep))
    return x[keep], y[keep]


def plain_text(label: str) -> str:
    """A matplotlib tick label in mathtext (``$\\mathdefault{2\\times10^{-1}}$``) as plain text
    (``2×10⁻¹``); a label it does not recognise is returned unchanged."""
    m = _MATH.match(label)
    if not m:
        return label
    s = re.sub(r"\^\{([-−+0-9]+)\}", lambda e: e.group(1).translate(_SUPERSCRIPT), m.group(1))
    s = s.replace(r"\times", "×")
    while True:                                           # \mathdefault{...}, innermost first
        s, found = _MATHDEFAULT.subn(r"\1", s)
        if not found:
            break
    s = s.replace("-", "−")
    return label if any(c in s for c in "\\${}^_") else s


class PlainLogFormatter(LogFormatterSciNotation):
    """:class:`~matplotlib.ticker.LogFormatterSciNotation` (same labels, same ticks labelled) as
    plain text (:func:`plain_text`)."""

    def __call__(self, x, pos=None):
        return plain_text(super().__call__(x, pos))


class PlainScalarFormatter(ScalarFormatter):
    """:class:`~matplotlib.ticker.ScalarFormatter` with ``useMathText`` (the ``×10⁻²`` offset) as
    plain text (:func:`plain_text`)."""

    def __init__(self, useOffset=None, useMathText=True, useLocale=None):
        super().__init__(useOffset=useOffset, useMathText=useMathText, useLocale=useLocale)

    def __call__(self, x, pos=None):
        return plain_text(super().__call__(x, pos))

    def get_offset(self):
        return plain_text(super().get_offset())


def plain_log_axis(axis, minor: bool = True) -> None:
    """Give a log-scale ``axis`` (``ax.yaxis``) the default log formatters as plain text.

    Parameters
    ----------
    axis : matplotlib.axis.Axis
        An axis already set to log scale (``set_yscale("log")`` resets its formatters).
    minor : bool
        Also the minor ticks' formatter (as the log scale's default: labels between the decades
        when the axis spans less than about one decade).
    """
    axis.set_major_formatter(PlainLogFormatter(10))
    if minor:
        axis.set_minor_formatter(PlainLogFormatter(10, labelOnlyBase=False))


def minor_log_grid(ax) -> None:
    """The minor grid lines of a log-scale y axis (``ax.grid(which="both")``) as one collection.

    Each minor tick is a full tick artist (marks, grid line, labels), most of the drawing time of
    a log axis spanning several decades; when the view spans more than one decade (so matplotlib
    labels no minor tick) the minor ticks are dropped and their grid lines drawn as one
    :class:`~matplotlib.collections.LineCollection` in the grid's style (the small minor tick
    marks on the spine are not drawn). Call it after the data are plotted; it fixes the y limits.
    """
    lo, hi = ax.get_ylim()
    if not (lo > 0 and hi / lo > 10.0):
        return
    ax.set_ylim(lo, hi)
    locs = LogLocator(10, subs=np.arange(2, 10)).tick_values(lo, hi)
    locs = locs[(locs > lo) & (locs < hi)]
    ax.yaxis.set_minor_locator(NullLocator())
    segments = np.stack([np.stack([np.zeros_like(locs), locs], 1), np.stack([np.ones_like(locs), locs], 1)], 1)
    ax.add_collection(LineCollection(segments, transform=ax.get_yaxis_transform(which="grid"), zorder=0.9,
                                     colors=mpl.rcParams["grid.color"], linewidths=mpl.rcParams["grid.linewidth"],
                                     linestyles=mpl.rcParams["grid.linestyle"], alpha=0.3), autolim=False)


def fixed_margins(fig, left: float, right: float, top: float, bottom: float, wspace: float = 0.0,
                  hspace: float = 0.0) -> None:
    """Place the figure's subplot grid with margins in inches (no layout engine).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    left, right, top, bottom : float
        Space (in) between the figure's edges and the outer axes, for tick labels, axis labels,
        titles and legends outside the axes.
    wspace, hspace : float
        Space (in) between columns / rows of axes.
    """
    w, h = fig.get_size_inches()
    fig.set_layout_engine("none")
    ncols, nrows = _grid_shape(fig)
    aw = (w - left - right - wspace * (ncols - 1)) / ncols
    ah = (h - top - bottom - hspace * (nrows - 1)) / nrows
    fig.subplots_adjust(left=left / w, right=1 - right / w, top=1 - top / h, bottom=bottom / h,
                        wspace=wspace / aw if ncols > 1 else 0.2, hspace=hspace / ah if nrows > 1 else 0.2)


def _grid_shape(fig) -> tuple:
    """``(ncols, nrows)`` of the grid the figure's first axes belongs to (1, 1 without axes)."""
    for ax in fig.axes:
        spec = ax.get_subplotspec()
        if spec is not None:
            nrows, ncols = spec.get_gridspec().get_geometry()
            return ncols, nrows
    return 1, 1


def thin_ticks(fig, nbins: int = 4) -> None:
    """At most ``nbins + 1`` major ticks on every default (``AutoLocator``) axis of ``fig``'s 2-D axes.

    matplotlib's default puts up to ~9 ticks on a wide axis; every tick is a full artist (a label
    and two marks), created and laid out when the figure is drawn. Axes with a locator of their own
    (log, integer, fixed ticks) and 3-D axes are left as they are. Call it before saving.
    """
    for ax in fig.axes:
        if ax.name != "rectilinear":
            continue
        for axis in (ax.xaxis, ax.yaxis):
            locator = axis.get_major_locator()
            if type(locator) is AutoLocator:
                locator.set_params(nbins=nbins)
