"""Calibration of a predictor's uncertainty from its own scored predictions.

A prediction's covariance at the hitting plane (``cov`` of (y, z), m^2, table frame) and its time
variance ``t_sd^2`` (s^2) come from a linear propagation of the fit's uncertainty; they are right
in shape but not in size (model errors, outliers, the linearisation). :class:`Calibration` keeps,
per *cell* — the prediction's phase (1 before the bounce was seen, 2 after) and its lead, the
predicted time to the crossing, in bins (:data:`LEAD_EDGES`) — the normalised squared errors of
scored predictions, ``d2 = e^T C^-1 e`` (chi-square with 2 degrees of freedom when ``C`` is right)
and ``z2 = (dt / t_sd)^2`` (1 degree), and returns the factors that scale ``C`` and ``t_sd^2`` so
their 95 % regions hold 95 % of the recent scores: the scores' 95 % quantile matched to the
chi-square's from 20 scores on, the 90 % quantile from 10, the median below (a cell with fewer
than 4 scores uses its phase's pooled scores, none: 1). The time factor is always the phase's.
"""
from __future__ import annotations

import numpy as np

LEAD_EDGES = (0.075, 0.15)
"""Bin edges (s) of the lead of a prediction (predicted crossing time minus the time it is made)."""
_CHI2 = {1: {50: 0.455, 90: 2.706, 95: 3.841}, 2: {50: 1.386, 90: 4.605, 95: 5.991}}
"""Quantiles of the chi-square distributions with 1 and 2 degrees of freedom."""


def _percentile(x: np.ndarray, q: float) -> np.ndarray:
    """``numpy.percentile(x, q, axis=0)`` (linear interpolation) of ``x (n, m)``, without its overhead."""
    x = np.sort(x, axis=0)
    pos = q / 100 * (len(x) - 1)
    lo = int(pos)
    hi = min(lo + 1, len(x) - 1)
    return x[lo] + (pos - lo) * (x[hi] - x[lo])


class Calibration:
    """Per-cell scale factors of a predictor's covariance and time variance (module docstring).

    Parameters
    ----------
    memory : int
        Scores kept per cell (the most recent).
    floor : float
        Smallest factor (the propagated uncertainty is never shrunk below this fraction).
    """

    def __init__(self, memory: int = 120, floor: float = 0.25):
        self.memory, self.floor = memory, floor
        self._scores: dict = {}
        self._factors: dict = {}

    @staticmethod
    def cell(phase: int, lead: float) -> tuple:
        """The cell ``(phase, bin)`` of a prediction of ``phase`` made ``lead`` s before its crossing."""
        return phase, sum(lead >= edge for edge in LEAD_EDGES)

    def factors(self, cell: tuple) -> tuple:
        """``(position factor, time factor)`` of a cell (1, 1 before any score); the time factor is
        its phase's (the time errors of one flight's replays at different leads are too alike to
        split them by lead)."""
        phase = self._factors.get(cell[:1], (1.0, 1.0))
        return self._factors.get(cell, phase)[0], phase[1]

    def add(self, scores) -> None:
        """Add scores ``(cell, d2, z2)`` (``d2``, ``z2`` of the *unscaled* uncertainty) and update the
        factors of the cells they fall in."""
        touched = set()
        for cell, d2, z2 in scores:
            for key in (cell, cell[:1]):
                self._scores.setdefault(key, []).append((d2, z2))
                touched.add(key)
        for key in touched:
            kept = self._scores[key]
            del kept[:-self.memory]
            if len(kept) >= 4:
                self._factors[key] = self._match(np.array(kept))

    def _match(self, scores: np.ndarray) -> tuple:
        q = 95 if len(scores) >= 20 else 90 if len(scores) >= 10 else 50
        d2, z2 = _percentile(scores, q)
        return float(max(d2 / _CHI2[2][q], self.floor)), float(max(z2 / _CHI2[1][q], self.floor))

    def summary(self) -> dict:
        """``{cell: (position factor, time factor, scores)}`` of the cells with their own factors."""
        return {k: (round(self.factors(k)[0], 3), round(self.factors(k)[1], 3), len(self._scores[k]))
                for k in sorted(self._factors) if len(k) == 2}
