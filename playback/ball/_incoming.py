"""Rally-like incoming flights with per-flight hitting planes, observed with noise and outliers.

Table frame, SI units as in :mod:`playback.ball`. The flights are drawn at their bounce (:data:`RALLY`):
a bounce point on the receiver's half, an incoming speed of 3.5-10 m/s descending 8-35 degrees,
topspin of N(150, 80^2) rad/s reversed into backspin for 35 % of the balls, sidespin; the flight is
integrated backwards to the opponent's hit 2.9-3.5 m from the receiver's end line (kept if that hit is
0.05-0.7 m above the table and the ball clears the net and the opponent's court), then forwards from
there through the bounce — no aiming, so any ball model can fly them. The ranges follow the 135 real
rally flights of issue 15 (incoming speeds 3-11 m/s, topspin and backspin, early hits over the table). Each flight gets a hitting plane:
over the table (drawn for four flights in five; the 20 ms minimum rejects some) or up to 1 m behind the end line, 20-455 ms after the bounce
and before any second bounce. The observations are a camera clock at ``rate_hz`` (random phase),
from the opponent's hit to ``follow`` s past the plane (the receiver's hit), Gaussian noise and
a fraction of outliers of a fixed size in a random direction.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._flight import DEFAULT_BALL, NET_HEIGHT, NET_X, TABLE_LENGTH, BallParams
from ._fly import fly, integrate_free, topspin_vector

RALLY = {"bounce_x": (0.15, 1.2), "bounce_y": (-0.6, 0.6), "speed": (3.5, 10.0), "descent_deg": (8.0, 35.0),
         "azimuth": (-0.25, 0.25), "spin": (150.0, 80.0), "backspin_fraction": 0.35, "sidespin_sd": 30.0,
         "launch_x": (2.9, 3.5), "launch_z": (0.05, 0.7)}
"""The incoming-flight distribution (see the module docstring): uniform ranges, spin N(mean, sd^2)."""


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


def launches(n: int, params: BallParams, rng, dist: dict = RALLY):
    """Launch states of flights drawn at their bounce (module docstring): ``p0, v0, w0`` (M, 3), M <= n,
    with the drawn bounce point ``(x, y)`` (M, 2) (m), topspin and sidespin (M,) (rad/s)."""
    u = lambda key: rng.uniform(*dist[key], n)
    speed, descent, azim = u("speed"), np.radians(u("descent_deg")), np.pi + u("azimuth")
    v_in = speed[:, None] * np.stack([np.cos(descent) * np.cos(azim), np.cos(descent) * np.sin(azim),
                                      -np.sin(descent)], axis=1)
    top = np.abs(rng.normal(*dist["spin"], n)) * np.where(rng.random(n) < dist["backspin_fraction"], -1, 1)
    side = rng.normal(0.0, dist["sidespin_sd"], n)
    w = topspin_vector(v_in, top, side)
    pb = np.stack([u("bounce_x"), u("bounce_y"), np.full(n, params.radius)], axis=1)
    with np.errstate(over="ignore", invalid="ignore"):             # backwards, drag grows fast balls' speed
        P, V = integrate_free(pb, v_in, w, -2e-3, 400, params)     # 0.8 s
        P[~np.isfinite(P)] = np.inf
    x_launch = u("launch_x")
    reached = P[:, :, 0] >= x_launch[:, None]
    k = np.argmax(reached, axis=1)
    ok = reached.any(axis=1)
    rows = np.arange(n)
    p0, v0 = P[rows, k], V[rows, k]
    ok &= (p0[:, 2] >= dist["launch_z"][0]) & (p0[:, 2] <= dist["launch_z"][1])
    before = np.arange(P.shape[1])[None] < k[:, None]
    over = before & (P[:, :, 0] > NET_X) & (P[:, :, 0] < TABLE_LENGTH)
    ok &= ~np.any(over & (P[:, :, 2] < params.radius), axis=1)          # clear of the opponent's court
    near_net = before & (np.abs(P[:, :, 0] - NET_X) < 0.03)
    ok &= ~np.any(near_net & (P[:, :, 2] < NET_HEIGHT + params.radius + 0.01), axis=1)
    return p0[ok], v0[ok], w[ok], pb[ok, :2], top[ok], side[ok]


def incoming_flights(n: int, params: BallParams = DEFAULT_BALL, seed=None, dist: dict = RALLY,
                     rate_hz: float = 179.0, noise: float = 0.001, outlier_rate: float = 0.05,
                     outlier_size: float = 0.02, over_table: float = 0.8, follow: float = 0.04,
                     pitcher=None) -> IncomingFlights:
    """Draw ``n`` incoming flights flown with ``params`` and observe them (see the module docstring);
    with a :class:`playback.ball.Pitcher`, its serves' launch states instead of :func:`launches` of ``dist``."""
    rng = np.random.default_rng(seed)
    keep_t, keep_p, keep_o, rows = [], [], [], []
    while len(rows) < n:
        m = 4 * (n - len(rows)) + 8
        if pitcher is None:
            p0, v0, w0 = launches(m, params, rng, dist)[:3]
        else:
            serves = pitcher.serve(m, seed=rng)
            p0, v0, w0 = serves.p0, serves.v0, serves.w0
        if not len(p0):
            continue
        fl = fly(p0, v0, w0, 1.3, dt=2e-3, params=params)
        tb, pb = fl.first_bounce(0.0, NET_X)
        ball, t_bounces = fl.bounces["ball"], fl.bounces["t"]
        t_end = np.array([np.min(t_bounces[(ball == i) & (t_bounces > tb[i])], initial=fl.t[-1])
                          for i in range(len(tb))])
        x_h, hit = np.full(len(tb), np.nan), np.zeros(len(tb), dtype=bool)
        for _ in range(8):                  # a plane for each ball that has none yet
            todo = np.isfinite(tb) & ~hit
            draw = np.where(rng.random(len(tb)) < over_table, rng.uniform(0.0, 1.0, len(tb)) * (pb[:, 0] - 0.05),
                            rng.uniform(-1.0, 0.0, len(tb)))
            x_h[todo] = draw[todo]
            tc, pc, vc = fl.crossing(np.nan_to_num(x_h, nan=-9.0), after=tb, before=t_end)
            hit |= todo & (tc - tb >= 0.02) & (tc - tb <= 0.455) & (pc[:, 2] > params.radius)
        tc, pc, vc = fl.crossing(np.nan_to_num(x_h, nan=-9.0), after=tb, before=t_end)
        for i in np.flatnonzero(hit):
            t_obs = np.arange(rng.uniform(0, 1 / rate_hz), min(tc[i] + follow, t_end[i]), 1 / rate_hz)
            truth = fl.state_at(t_obs)[0][i]
            out = rng.random(len(t_obs)) < outlier_rate
            d = rng.normal(size=(len(t_obs), 3))
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            keep_t.append(t_obs)
            keep_p.append(truth + rng.normal(0.0, noise, truth.shape) + out[:, None] * outlier_size * d)
            keep_o.append(out)
            rows.append((x_h[i], tb[i], tc[i], pc[i], vc[i]))
            if len(rows) == n:
                break
    hit_x, t_b, t_c, p_c, v_c = (np.array([r[k] for r in rows]) for k in range(5))
    return IncomingFlights(keep_t, keep_p, keep_o, hit_x, t_b, t_c, p_c, v_c)
