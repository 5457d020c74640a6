"""Calibration of a predictor's uncertainty from its own scored predictions.

A prediction's covariance at the hitting plane (``cov`` of (y, z), m^2, table frame) and its time
variance ``t_sd^2`` (s^2) are *derived*: the fit's covariance (with a post-bounce prior, its sandwich,
:meth:`playback.ball.DragAwarePredictor._state_cov`) and the ball parameters' uncertainty,
propagated through the flight model. Their structure across lead times and phases comes from that
derivation; what is left to learn is their overall size, one scale factor per *phase* (1 before
the bounce was seen, 2 after) for the position and one for the time.

Why so few numbers: 20 training flights give ~100 scores per phase, but a flight's replays at
different leads share its errors (a few independent ones per flight), so a 95 % quantile from them
has a scale error of ~25 % — per lead bin much more. Pooling a phase's scores and shrinking the
factor towards 1 (the derived covariance, trusted until the data contradict it: in log, the data
weigh ``n / (n + prior_flights)`` for ``n`` flights scored) keeps the error of the factor small when
the derivation is right and still follows the data when it is not.

The position factor ``s`` of a phase matches the q-quantile of its scores ``d2 = e^T (s C + C_t)^-1 e``
(``C`` the unscaled derived covariance, ``C_t`` that of the truth the score is measured against, a
fit itself) to the chi-square's with 2 degrees of freedom: q = 95 % from 20 scores on, 90 % from 10,
the median below (none below 4). The time factor matches ``z2 = (dt / t_sd)^2`` likewise (1 degree,
not shrunk).
"""
from __future__ import annotations

import numpy as np

LEAD_EDGES = (0.075, 0.15)
"""Bin edges (s) of the lead of a prediction (predicted crossing time minus the time it is made): the
cells of :meth:`Calibration.summary` (reported, not fitted separately)."""
_CHI2 = {1: {50: 0.455, 90: 2.706, 95: 3.841}, 2: {50: 1.386, 90: 4.605, 95: 5.991}}
"""Quantiles of the chi-square distributions with 1 and 2 degrees of freedom."""


def _percentile(x: np.ndarray, q: float) -> float:
    """``numpy.percentile(x, q)`` (linear interpolation) of a short 1-D ``x``, without its overhead."""
    x = np.sort(x)
    pos = q / 100 * (len(x) - 1)
    lo = int(pos)
    hi = min(lo + 1, len(x) - 1)
    return float(x[lo] + (pos - lo) * (x[hi] - x[lo]))


def _quantile_level(n: int) -> int:
    return 95 if n >= 20 else 90 if n >= 10 else 50


def match_scale(err: np.ndarray, C: np.ndarray, Ct: np.ndarray, q: int) -> float:
    """The factor ``s`` for which a fraction ``q`` % of ``d2 = e^T (s C + Ct)^-1 e`` lies within the
    chi-square(2) q-quantile: ``err (n, 2)``, ``C``, ``Ct (n, 2, 2)`` (bisection in log s, 1e-3-1e3)."""
    lim, target = _CHI2[2][q], q / 100
    a0, b0, c0 = C[:, 0, 0], C[:, 0, 1], C[:, 1, 1]
    a1, b1, c1 = Ct[:, 0, 0], Ct[:, 0, 1], Ct[:, 1, 1]
    x, y = err[:, 0], err[:, 1]
    lo, hi = -3.0 * np.log(10), 3.0 * np.log(10)
    for _ in range(32):
        s = np.exp(0.5 * (lo + hi))
        a, b, c = s * a0 + a1, s * b0 + b1, s * c0 + c1
        det = np.maximum(a * c - b * b, 1e-300)
        d2 = (c * x * x - 2 * b * x * y + a * y * y) / det
        if np.mean(d2 <= lim) < target:
            lo = 0.5 * (lo + hi)
        else:
            hi = 0.5 * (lo + hi)
    return float(np.exp(0.5 * (lo + hi)))


class Calibration:
    """Per-phase scale factors of a predictor's covariance and time variance (module docstring).

    Parameters
    ----------
    memory : int
        Scores kept per phase (the most recent).
    floor : float
        Smallest factor (the derived uncertainty is never shrunk below this fraction).
    prior_flights : float
        Weight (in scored flights) of the prior that the derived covariance is right (factor 1).
    """

    def __init__(self, memory: int = 120, floor: float = 0.25, prior_flights: float = 20.0):
        self.memory, self.floor, self.prior_flights = memory, floor, prior_flights
        self._scores: dict = {}
        self._flights: dict = {}
        self._factors: dict = {}

    @staticmethod
    def cell(phase: int, lead: float) -> tuple:
        """The cell ``(phase, lead bin)`` of a prediction of ``phase`` made ``lead`` s before its crossing."""
        return phase, sum(lead >= edge for edge in LEAD_EDGES)

    def factors(self, cell: tuple) -> tuple:
        """``(position factor, time factor)`` of a cell: its phase's (1, 1 before any score)."""
        return self._factors.get(cell[0], (1.0, 1.0))

    def add(self, scores) -> None:
        """Add one flight's scores ``(cell, err (2,), C (2, 2), Ct (2, 2), z2)``: the error at the plane
        (m), the *unscaled* derived covariance, the truth's covariance and the unscaled time score;
        update the factors of the phases they fall in."""
        touched = set()
        for cell, err, C, Ct, z2 in scores:
            self._scores.setdefault(cell[0], []).append((cell, np.asarray(err, float), np.asarray(C, float),
                                                         np.asarray(Ct, float), float(z2)))
            touched.add(cell[0])
        for phase in touched:
            kept = self._scores[phase]
            del kept[:-self.memory]
            self._flights[phase] = self._flights.get(phase, 0) + 1
            if len(kept) >= 4:
                self._factors[phase] = self._match(kept, self._flights[phase])

    def _match(self, kept, flights: int) -> tuple:
        q = _quantile_level(len(kept))
        err = np.array([k[1] for k in kept])
        C, Ct = np.array([k[2] for k in kept]), np.array([k[3] for k in kept])
        s = max(match_scale(err, C, Ct, q), self.floor)
        n = min(flights, len(kept))
        s = float(np.exp(n * np.log(s) / (n + self.prior_flights)))
        z2 = _percentile(np.array([k[4] for k in kept]), q)
        return s, float(max(z2 / _CHI2[1][q], self.floor))

    def summary(self) -> dict:
        """``{phase: (position factor, time factor, scores, flights)}``."""
        return {k: (round(v[0], 3), round(v[1], 3), len(self._scores[k]), self._flights[k])
                for k, v in sorted(self._factors.items())}
