"""Calibration of a predictor's uncertainty from its own scored predictions.

A prediction's covariance at the hitting plane (``cov`` of (y, z), m^2, table frame) and its time
variance ``t_sd^2`` (s^2) are *derived*: the fit's covariance (with a post-bounce prior, its sandwich,
:meth:`playback.ball.DragAwarePredictor._state_cov`) and the ball parameters' uncertainty,
propagated through the flight model. Their structure across flights comes from that derivation;
what is learned is their size, per *cell*: the phase (1 before the bounce was seen, 2 after) and the
lead (predicted crossing minus the time of the prediction, bins :data:`LEAD_EDGES`) or the time since
the bounce (:data:`SINCE_EDGES`). The size is learned per axis: a factor ``s_y`` of the lateral and
``s_z`` of the vertical variance, ``C -> D C D`` with ``D = diag(sqrt(s_y), sqrt(s_z))`` (the
correlation is the derivation's). The derivation gets the two axes' sizes wrong differently (on the
model-gap benchmark the lateral variance came out ~0.7x, the vertical ~1.0x of the truth's after the
bounce), and one factor for both puts the 95 % ellipse too wide in y and too narrow in z.

The predictor sees every flight in full after it ends and scores the predictions it would have
made on it (before learning from it): the error ``e`` at the plane against where the flight's own
observations cross the plane (:func:`local_crossing`, a model-free local fit, so the truth does
not carry the flight model's errors), the unscaled derived covariance ``C`` and the truth's ``C_t``
(independent of the prediction's data: it adds). A factor ``s_a`` of axis ``a`` makes
``d2 = e_a^2 / (s_a C_aa + C_t,aa)`` chi-square(1) distributed; it is estimated robustly and
efficiently by the scale M-estimator ``mean(min(d2(s), c)) = E min(X, c)``, ``X ~ chi2(1)``, ``c``
its 99 % quantile (an outlying score counts as ``c``, not as itself). A flight's replays within one
cell share its errors, so each flight weighs 1 per cell. The factors are shrunk in log,
normal-normal, with the variance the flights' scatter shows (:func:`_log_var`): a phase's towards 1
(``prior_sd``), a cell's towards its phase's (``cell_sd``). The priors are strong (sd 0.08 in log):
20 flights know a factor only to about +-25 % and the derivation is within about 10-20 % of the
factors the test flights would have fitted in most cells; a noisy factor costs coverage on
average (coverage is concave in the factor near 95 %). The time factor is the same with
``z2 = (dt / t_sd)^2`` and chi-square(1).
"""
from __future__ import annotations

import numpy as np

LEAD_EDGES = (0.075, 0.15)
"""Bin edges (s) of the lead of a prediction before the bounce (predicted crossing time minus the time
it is made)."""
SINCE_EDGES = (0.05, 0.1)
"""Bin edges (s) of the time since the bounce of a prediction after it (the span of its post-bounce
data: with little of it the prior carried through the bounce dominates, with much of it the fit)."""
_CAP = {1: 6.6349, 2: 9.2103}
"""99 % quantiles of chi-square(1) and (2): a score's d2 counts at most this much."""
_CAPPED_MEAN = {1: 0.98186, 2: 1.98}
"""``E min(X, cap)`` of X ~ chi-square(k): ``k F_{k+2}(cap) + cap (1 - F_k(cap))``."""


_LOG_GRID = np.linspace(-3.0 * np.log(10), 3.0 * np.log(10), 97)
"""Log factors (1e-3-1e3, steps of 0.144) on which the capped mean is evaluated at once."""


def _capped_mean_scale(d2_of, w: np.ndarray, k: int) -> float:
    """The factor ``s`` (1e-3-1e3) where the ``w``-weighted mean of ``min(d2_of(s), cap)`` equals its
    chi-square(k) expectation: ``d2_of(s)`` (G, n) for ``s`` (G, 1) decreases with s; evaluated on
    :data:`_LOG_GRID` and interpolated linearly in log s."""
    cap, target = _CAP[k], _CAPPED_MEAN[k] * np.sum(w)
    f = np.minimum(d2_of(np.exp(_LOG_GRID)[:, None]), cap) @ w - target         # (G,), decreasing
    j = int(np.argmax(f <= 0))
    if f[j] > 0 or j == 0:
        return float(np.exp(_LOG_GRID[-1 if f[j] > 0 else 0]))
    x0, x1, f0, f1 = _LOG_GRID[j - 1], _LOG_GRID[j], f[j - 1], f[j]
    return float(np.exp(x0 + (x1 - x0) * f0 / (f0 - f1)))


def _log_var(d2: np.ndarray, w: np.ndarray, group: np.ndarray, k: int) -> float:
    """Variance of the log of a capped-mean scale estimate from its scores' ``d2 (n,)`` at the estimate,
    weights ``w`` and flights ``group (n,)``: the scatter of the flights' capped means over their count
    (the flights, not the scores, are independent), at least ``1 / k`` per flight (chi-square(k) over k
    has variance 2 / k; about 2 independent scores a flight)."""
    m = np.minimum(d2, _CAP[k]) / _CAPPED_MEAN[k]
    _, inv = np.unique(group, return_inverse=True)
    n = inv.max() + 1
    per = np.bincount(inv, w * m, n) / np.bincount(inv, w, n)
    spread = float(np.var(per, ddof=1)) if n > 1 else np.inf
    return max(spread, 1.0 / k) / n


def local_crossing(t: np.ndarray, p: np.ndarray, hit_x: float, t_start: float, half: float = 0.035,
                   min_points: int = 6, reject: float = 4.0):
    """Where observations ``t (K,)`` (s), ``p (K, 3)`` (m, table frame) after ``t_start`` first cross
    ``x = hit_x`` moving to -x, model-free: a quadratic in time fitted to the observations within
    ``half`` s of the crossing (outliers beyond ``reject`` robust sds of the 3-D residual dropped).

    Returns
    -------
    (t_c, yz, cov) or None
        Crossing time (s), ``(y, z)`` there (m) and its covariance (2, 2) (m^2; the residuals' variance
        through the fit, with the crossing time's error carried along the velocity); None without a
        crossing or ``min_points`` observations around it.
    """
    keep = t >= t_start
    t, p = t[keep], p[keep]
    f = p[:, 0] - hit_x
    k = np.flatnonzero((f[:-1] > 0) & (f[1:] <= 0))
    if not len(k):
        return None
    k = k[0]
    t0 = t[k] + (t[k + 1] - t[k]) * f[k] / (f[k] - f[k + 1])
    near = np.abs(t - t0) <= half
    if near.sum() < min_points:
        return None
    s, q = t[near] - t0, p[near]
    A = np.column_stack([s * s, s, np.ones_like(s)])
    good = np.ones(len(s), dtype=bool)
    for _ in range(2):
        coef = np.linalg.lstsq(A[good], q[good], rcond=None)[0]           # (3 powers, 3 axes)
        r = np.linalg.norm(q - A @ coef, axis=1)
        inside = r <= reject * max(1.4826 * np.median(r[good]), 2e-4)
        if inside.sum() < min_points or (inside == good).all():
            break
        good = inside
    coef = np.linalg.lstsq(A[good], q[good], rcond=None)[0]
    n = int(good.sum())
    var = np.sum((q[good] - A[good] @ coef) ** 2) / max(3 * (n - 3), 1)      # per axis, pooled
    a, b, c = coef[:, 0]
    roots = np.roots([a, b, c - hit_x]) if abs(a) > 1e-12 else np.array([(hit_x - c) / b])
    roots = roots[np.isreal(roots)].real
    if not len(roots):
        return None
    sc = roots[np.argmin(np.abs(roots))]
    basis = np.array([sc * sc, sc, 1.0])
    pos, vel = basis @ coef, np.array([2 * sc, 1.0, 0.0]) @ coef
    var_at = var * basis @ np.linalg.solve(A[good].T @ A[good], basis)
    g = vel[1:] / vel[0]                                # (y, z) moved per metre of x error
    return float(t0 + sc), pos[1:], var_at * (np.eye(2) + np.outer(g, g))


def _shrink(s: float, var: float, toward: float, sd: float) -> float:
    """Normal-normal shrinkage in log: an estimate ``s`` whose log has variance ``var`` and a prior
    ``N(log toward, sd^2)``."""
    return float(np.exp((np.log(s) / var + np.log(toward) / sd ** 2) / (1 / var + 1 / sd ** 2)))


class Calibration:
    """Per-cell scale factors of a predictor's covariance and time variance (module docstring).

    Parameters
    ----------
    memory : int
        Flights whose scores are kept (the most recent).
    floor : float
        Smallest factor (the derived uncertainty is never shrunk below this fraction).
    prior_sd : float
        Standard deviation of the log of a phase's factor about 1.
    cell_sd : float
        Standard deviation of the log of a cell's factor about its phase's.
    """

    def __init__(self, memory: int = 60, floor: float = 0.1, prior_sd: float = 0.08, cell_sd: float = 0.08):
        self.memory, self.floor, self.prior_sd, self.cell_sd = memory, floor, prior_sd, cell_sd
        self._flights: list = []
        self._factors: dict = {}

    @staticmethod
    def cell(phase: int, lead: float, since: float = 0.0) -> tuple:
        """The cell ``(phase, bin)`` of a prediction of ``phase`` made ``lead`` s before its crossing and, in
        phase 2, ``since`` s after the first observation past the bounce (:data:`LEAD_EDGES`,
        :data:`SINCE_EDGES`)."""
        value, edges = (lead, LEAD_EDGES) if phase == 1 else (since, SINCE_EDGES)
        return phase, sum(value >= edge for edge in edges)

    def factors(self, cell: tuple) -> tuple:
        """``(position factors (2,) of y and z, time factor)`` of a cell: its own, else its phase's, else
        ones."""
        return self._factors.get(cell, self._factors.get(cell[0], (np.ones(2), 1.0)))

    def scale_cov(self, cell: tuple, C: np.ndarray) -> np.ndarray:
        """The derived covariance ``C (2, 2)`` of (y, z) scaled by the cell's factors: ``D C D``."""
        d = np.sqrt(self.factors(cell)[0])
        return C * np.outer(d, d)

    def add(self, scores) -> None:
        """Add one flight's scores ``(cell, err (2,), C (2, 2), Ct (2, 2), z2)``: the error at the plane
        (m), the *unscaled* derived covariance, the truth's covariance (independent of the prediction's)
        and the unscaled time score; update the factors."""
        scores = list(scores)
        if not scores:
            return
        self._flights.append(scores)
        del self._flights[:-self.memory]
        rows = [(f, *s) for f, flight in enumerate(self._flights) for s in flight]
        cells = np.array([r[1] for r in rows])
        flight = np.array([r[0] for r in rows])
        err = np.array([r[2] for r in rows], float)
        C, Ct = np.array([r[3] for r in rows], float), np.array([r[4] for r in rows], float)
        z2 = np.array([r[5] for r in rows], float)
        key = cells[:, 0] * 10 + cells[:, 1]
        # each flight weighs 1 per cell: its replays in a cell share its errors
        _, inv, count = np.unique(key * 100000 + flight, return_inverse=True, return_counts=True)
        w = 1.0 / count[inv]
        self._factors = {}
        for phase in np.unique(cells[:, 0]):
            m = cells[:, 0] == phase
            sp, tp = self._estimate(err[m], C[m], Ct[m], z2[m], w[m], flight[m], 1.0, self.prior_sd)
            self._factors[int(phase)] = (sp, tp)
            for lead_bin in np.unique(cells[m, 1]):
                c = m & (cells[:, 1] == lead_bin)
                self._factors[(int(phase), int(lead_bin))] = self._estimate(
                    err[c], C[c], Ct[c], z2[c], w[c], flight[c], (sp, tp), self.cell_sd)

    def _estimate(self, err, C, Ct, z2, w, flight, toward, sd) -> tuple:
        """Shrunk ``(position (2,), time)`` factors of one group of scores (``toward``: 1 or a pair)."""
        tp, tt = (np.ones(2), toward) if np.isscalar(toward) else toward
        s = np.empty(2)
        for a in range(2):                              # y, z
            e2, ca, cta = err[:, a] ** 2, C[:, a, a], Ct[:, a, a]
            d2_of = lambda f: e2 / (f * ca + cta)      # noqa: E731
            sa = _capped_mean_scale(d2_of, w, 1)
            s[a] = max(_shrink(sa, _log_var(d2_of(sa), w, flight, 1), tp[a], sd), self.floor)
        t = _capped_mean_scale(lambda f: z2 / f, w, 1)
        t = _shrink(t, _log_var(z2 / t, w, flight, 1), tt, sd)
        return s, max(t, self.floor)

    def summary(self) -> dict:
        """``{cell: (y factor, z factor, time factor)}`` (phases as ``phase``, cells as ``(phase, lead bin)``)."""
        return {k: (*(round(float(x), 3) for x in v[0]), round(v[1], 3))
                for k, v in sorted(self._factors.items(), key=str)}
