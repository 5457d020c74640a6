"""Rally-like incoming flights with per-flight hitting planes, observed with noise and outliers.

Table frame, SI units as in :mod:`playback.ball`. :data:`RALLY_PITCHER` draws an opponent's hit
behind the far end (launch point spread over 0.2 m x 0.25 m x 0.08 m), speeds 3-11 m/s, topspin
N(150, 80^2) rad/s reversed into backspin for 35 % of the balls, a bounce spread over the receiver's
half — the ranges the 135 real rally flights of issue 15 showed. Each flight gets a hitting plane:
over the table (two flights in three) or up to 1 m behind the end line, 20-455 ms after the bounce
and before any second bounce. The observations are a camera clock at ``rate_hz`` (random phase),
from the opponent's hit to ``follow`` s past the plane (the receiver's hit), Gaussian noise and
a fraction of outliers of a fixed size in a random direction.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._flight import DEFAULT_BALL, NET_X, BallParams, Flight
from ._pitcher import Pitcher

RALLY_PITCHER = Pitcher(position=(3.0, 0.0, 0.30), position_sd=(0.2, 0.25, 0.08), speed=(5.0, 12.0),
                        target=(0.6, 0.0), placement_sd=(0.3, 0.3), topspin=(150.0, 80.0), sidespin=(0.0, 30.0),
                        backspin_fraction=0.35)
"""Opponent's hits of a rally between amateurs (see the module docstring)."""


@dataclass
class IncomingFlights:
    """N observed incoming flights and their truth.

    Attributes
    ----------
    t, p : list of ndarray, shapes (K_i,) and (K_i, 3)
        Observation times (s) and observed ball centres (m, table frame) of each flight.
    outlier : list of ndarray of bool, shape (K_i,)
    hit_x : ndarray, shape (N,)
        Each flight's hitting plane x (m).
    t_bounce, t_cross : ndarray, shape (N,)
        True bounce time and plane crossing time (s).
    p_cross, v_cross : ndarray, shape (N, 3)
        True ball centre (m) and velocity (m/s) at the crossing.
    flight : Flight
        The true flights (2 ms grid).
    """

    t: list
    p: list
    outlier: list
    hit_x: np.ndarray
    t_bounce: np.ndarray
    t_cross: np.ndarray
    p_cross: np.ndarray
    v_cross: np.ndarray

    def __len__(self) -> int:
        return len(self.t)


def _plane(fl: Flight, i: int, tb: float, x_h: float, t_end: float):
    """First crossing of ``x = x_h`` moving to -x after ``tb`` and before ``t_end``: (t, p, v) or None."""
    x = fl.p[i, :, 0]
    k = np.flatnonzero((x[:-1] >= x_h) & (x[1:] < x_h) & (fl.t[1:] > tb) & (fl.t[:-1] < t_end))
    if not len(k):
        return None
    k = k[0]
    s = (x[k] - x_h) / (x[k] - x[k + 1])
    p = fl.p[i, k] + s * (fl.p[i, k + 1] - fl.p[i, k])
    v = fl.v[i, k] + s * (fl.v[i, k + 1] - fl.v[i, k])
    return fl.t[k] + s * (fl.t[k + 1] - fl.t[k]), p, v


def incoming_flights(n: int, params: BallParams = DEFAULT_BALL, seed=None, pitcher: Pitcher = RALLY_PITCHER,
                     rate_hz: float = 179.0, noise: float = 0.001, outlier_rate: float = 0.05,
                     outlier_size: float = 0.02, over_table: float = 2 / 3, follow: float = 0.04) -> IncomingFlights:
    """Draw ``n`` incoming flights flown with ``params`` and observe them (see the module docstring)."""
    rng = np.random.default_rng(seed)
    keep_t, keep_p, keep_o, rows = [], [], [], []
    while len(rows) < n:
        serves = pitcher.serve(2 * (n - len(rows)) + 4, seed=rng)
        fl = serves.fly(1.3, dt=2e-3, params=params)
        tb, pb = fl.first_bounce(0.0, NET_X)
        for i in np.flatnonzero(np.isfinite(tb)):
            later = fl.bounces["t"][(fl.bounces["ball"] == i) & (fl.bounces["t"] > tb[i])]
            t_end = later[0] if len(later) else fl.t[-1]
            for _ in range(8):
                x_h = rng.uniform(0.0, pb[i, 0] - 0.05) if rng.random() < over_table else rng.uniform(-1.0, 0.0)
                hit = _plane(fl, i, tb[i], x_h, t_end)
                if hit is not None and 0.02 <= hit[0] - tb[i] <= 0.455 and hit[1][2] > params.radius:
                    break
            else:
                continue
            t_obs = np.arange(rng.uniform(0, 1 / rate_hz), min(hit[0] + follow, t_end), 1 / rate_hz)
            truth = fl.state_at(t_obs)[0][i]
            out = rng.random(len(t_obs)) < outlier_rate
            d = rng.normal(size=(len(t_obs), 3))
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            keep_t.append(t_obs)
            keep_p.append(truth + rng.normal(0.0, noise, truth.shape) + out[:, None] * outlier_size * d)
            keep_o.append(out)
            rows.append((x_h, tb[i], *hit))
            if len(rows) == n:
                break
    hit_x, t_b, t_c, p_c, v_c = (np.array([r[k] for r in rows]) for k in range(5))
    return IncomingFlights(keep_t, keep_p, keep_o, hit_x, t_b, t_c, p_c, v_c)
