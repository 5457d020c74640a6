"""mocap.plotting: the envelope keeps every column's extremes; plain tick labels say what mathtext said."""
import numpy as np
import pandas as pd
import pytest
from matplotlib.figure import Figure
from matplotlib.ticker import LogFormatterSciNotation

from mocap.plotting import PlainLogFormatter, envelope, fixed_margins, plain_text, thin_ticks


@pytest.mark.parametrize("n", [50, 5000, 60001])
def test_envelope_keeps_first_last_lowest_highest_of_every_column(n):
    rng = np.random.default_rng(n)
    x = np.sort(rng.uniform(0.0, 10.0, n))
    y = rng.normal(size=n)
    y[::7] = 0.5                                           # ties: the first of them is kept
    xe, ye = envelope(x, y, 1000)
    if n <= 4000:
        assert np.array_equal(xe, x) and np.array_equal(ye, y)
        return
    col = np.minimum(((x - x[0]) * (1000 / (x[-1] - x[0]))).astype(int), 999)
    groups = pd.Series(y).groupby(col)
    first = pd.Series(np.arange(n)).groupby(col)
    ref = np.unique(np.concatenate([groups.idxmin(), groups.idxmax(), first.min(), first.max()]))
    assert np.array_equal(xe, x[ref]) and np.array_equal(ye, y[ref])
    assert ye.max() == y.max() and ye.min() == y.min() and len(xe) <= 4000


def test_envelope_leaves_curves_with_gaps_alone():
    x = np.linspace(0, 1, 10_000)
    y = np.sin(x)
    y[5] = np.nan
    xe, ye = envelope(x, y, 10)
    assert np.array_equal(xe, x) and np.array_equal(ye, y, equal_nan=True)


@pytest.mark.parametrize("label, text", [
    (r"$\mathdefault{10^{-3}}$", "10⁻³"), (r"$\mathdefault{2\times10^{-1}}$", "2×10⁻¹"),
    (r"$\mathdefault{0.5}$", "0.5"), (r"$\times\mathdefault{\mathdefault{10^{-2}}}\mathdefault{}$", "×10⁻²"),
    (r"$\mathdefault{-1.5}$", "−1.5"), ("plain", "plain"), (r"$\alpha$", r"$\alpha$")])
def test_plain_text_of_mathtext_tick_labels(label, text):
    assert plain_text(label) == text


def test_plain_log_formatter_labels_the_same_ticks():
    fig = Figure()
    ax = fig.subplots()
    ax.set_yscale("log")
    ax.set_ylim(1e-4, 30)
    fixed_margins(fig, left=0.6, right=0.1, top=0.3, bottom=0.4)
    locs = ax.yaxis.get_majorticklocs()
    ref, plain = LogFormatterSciNotation(10), PlainLogFormatter(10)
    for f in (ref, plain):
        f.set_axis(ax.yaxis)
    assert [plain_text(s) for s in ref.format_ticks(locs)] == plain.format_ticks(locs)
    assert "10⁻⁴" in plain.format_ticks(locs) and ax.get_position().x0 == pytest.approx(0.6 / fig.get_figwidth())


def test_minor_log_grid_one_collection_when_no_minor_label_shows():
    from matplotlib.collections import LineCollection
    from matplotlib.ticker import NullLocator

    from mocap.plotting import minor_log_grid
    fig = Figure()
    wide, narrow = fig.subplots(2)
    for ax, top in ((wide, 1e2), (narrow, 5e-3)):
        ax.set_yscale("log")
        ax.plot([0, 1], [1e-3, top])
        minor_log_grid(ax)
    lines = [c for c in wide.collections if isinstance(c, LineCollection)]
    lo, hi = wide.get_ylim()
    minor = [k * 10.0 ** e for e in range(-5, 4) for k in range(2, 10) if lo < k * 10.0 ** e < hi]
    assert isinstance(wide.yaxis.get_minor_locator(), NullLocator)
    np.testing.assert_allclose(sorted(seg[0, 1] for seg in lines[0].get_segments()), minor)
    assert not narrow.collections and not isinstance(narrow.yaxis.get_minor_locator(), NullLocator)


def test_thin_ticks_caps_default_linear_axes_and_leaves_chosen_locators():
    from matplotlib.ticker import MaxNLocator

    fig = Figure(figsize=(12, 3))
    ax, log = fig.subplots(1, 2)
    ax.plot(np.linspace(0, 97, 50), np.linspace(-3.1, 41, 50))
    log.semilogy([1, 2, 3], [1e-3, 1.0, 1e3])
    log.xaxis.set_major_locator(MaxNLocator(9, integer=True))
    before = len(ax.xaxis.get_major_locator()())
    thin_ticks(fig, nbins=4)
    inside = [t for t in ax.xaxis.get_major_locator()() if 0 <= t <= 97]
    assert before > 6 and len(inside) <= 5
    assert len(log.yaxis.get_major_locator()()) > 5            # the log axis keeps its decades
    assert log.xaxis.get_major_locator()._nbins == 9           # a plot's own locator is kept
