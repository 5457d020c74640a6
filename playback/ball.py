"""Table-tennis ball flight: gravity, quadratic drag, Magnus force, table bounce and the net.

Frame (the table frame, used everywhere in this module): origin at the centre of the player's end
line on the table surface, ``x`` towards the opponent (net at ``x = 1.37`` m, far end at
``x = 2.74`` m), ``y`` to the player's left, ``z`` up. Table width 1.525 m, so the playing surface
is ``0 <= x <= 2.74``, ``|y| <= 0.7625``, ``z = 0``. Positions are of the ball centre (m),
velocities in m/s, spins (angular velocities) in rad/s, all in the table frame.

Model
-----
In flight (spin constant; no spin decay over the < 1.5 s flights simulated here)::

    dv/dt = g - k_d |v| v + k_m (w x v),   k_d = rho C_D A / (2 m),   k_m = rho C_M A r / (2 m)

with ``A = pi r^2``. Table and paddle contacts are instantaneous impulses (:func:`impact`): normal
restitution ``e`` and Coulomb friction ``mu`` with a rolling limit, for a thin spherical shell
(``I = 2/3 m r^2``), so a bounce changes spin as well as the tangential velocity. The net is a
vertical plane ``x = 1.37``, ``|y| <= 0.915`` (posts 15.25 cm outside the table), top at 15.25 cm;
a ball whose centre crosses it below ``net_height + r`` is stopped there (status ``NET``: a net
cord ball that rolls over is not modelled). A ball falling below the floor (``z <= -0.76``) stops
(status ``FLOOR``).

Integration is fixed-step classical RK4, vectorised over balls; a table bounce, a net or floor
crossing inside a step is located by a cubic Hermite interpolation of the step and the step is
split there, so event times are exact to the integration accuracy.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from mocap.base.rotations import cross

TABLE_LENGTH = 2.74
"""Table length (m) along x."""
TABLE_WIDTH = 1.525
"""Table width (m) along y."""
NET_X = TABLE_LENGTH / 2
"""Net plane x (m)."""
NET_HEIGHT = 0.1525
"""Net height above the table surface (m)."""
NET_HALF_SPAN = TABLE_WIDTH / 2 + 0.1525
"""Half length of the net along y (m): it overhangs the table by 15.25 cm on each side."""
FLOOR_Z = -0.76
"""Floor height in the table frame (m)."""
GRAVITY = np.array([0.0, 0.0, -9.81])
"""Gravity, table frame (m/s^2)."""

FLYING, NET, FLOOR = 0, 1, 2
"""Ball status codes."""


@dataclass(frozen=True)
class BallParams:
    """Physical parameters of the ball, the air and the table.

    Attributes
    ----------
    mass : float
        Ball mass (kg), 2.7 g.
    radius : float
        Ball radius (m), 20 mm.
    rho : float
        Air density (kg/m^3).
    drag_coefficient : float
        C_D of the quadratic drag.
    magnus_coefficient : float
        C_M in ``F = 1/2 rho C_M A r (w x v)``.
    inertia_factor : float
        ``I / (m r^2)``; 2/3 for a thin shell.
    table_restitution : float
        Normal coefficient of restitution of the table (ITTF: 30.5 cm drop → ~23-25 cm, e ≈ 0.89).
    table_friction : float
        Coulomb friction coefficient ball-table.
    gravity : ndarray, shape (3,)
        Gravity, table frame (m/s^2).
    """

    mass: float = 0.0027
    radius: float = 0.020
    rho: float = 1.204
    drag_coefficient: float = 0.45
    magnus_coefficient: float = 0.6
    inertia_factor: float = 2.0 / 3.0
    table_restitution: float = 0.89
    table_friction: float = 0.25
    gravity: np.ndarray = field(default_factory=lambda: GRAVITY.copy())

    @property
    def area(self) -> float:
        """Cross-section pi r^2 (m^2)."""
        return float(np.pi * self.radius ** 2)

    @property
    def k_drag(self) -> float:
        """``k_d`` (1/m): drag deceleration is ``k_d |v|^2``."""
        return self.rho * self.drag_coefficient * self.area / (2 * self.mass)

    @property
    def k_magnus(self) -> float:
        """``k_m`` (dimensionless): Magnus acceleration is ``k_m (w x v)``."""
        return self.rho * self.magnus_coefficient * self.area * self.radius / (2 * self.mass)

    def without_air(self) -> "BallParams":
        """The same ball in vacuum (no drag, no Magnus): flight is the parabola."""
        return replace(self, drag_coefficient=0.0, magnus_coefficient=0.0)


DEFAULT_BALL = BallParams()


def acceleration(v: np.ndarray, w: np.ndarray, params: BallParams = DEFAULT_BALL) -> np.ndarray:
    """Acceleration of the ball centre in flight.

    Parameters
    ----------
    v : ndarray, shape (..., 3)
        Velocity, table frame (m/s).
    w : ndarray, shape (..., 3)
        Spin, table frame (rad/s).

    Returns
    -------
    ndarray, shape (..., 3)
        ``g - k_d |v| v + k_m (w x v)`` (m/s^2), table frame.
    """
    speed = np.sqrt(np.sum(v * v, axis=-1, keepdims=True))
    kd, km = _coefficients(params)
    a = params.gravity - kd * speed * v
    if km:
        c = np.empty_like(a)
        c[..., 0] = w[..., 1] * v[..., 2] - w[..., 2] * v[..., 1]
        c[..., 1] = w[..., 2] * v[..., 0] - w[..., 0] * v[..., 2]
        c[..., 2] = w[..., 0] * v[..., 1] - w[..., 1] * v[..., 0]
        a += km * c
    return a


_COEF_CACHE: dict = {}


def _coefficients(params: BallParams):
    """``(k_d, k_m)`` of ``params`` (cached: the properties are recomputed otherwise)."""
    key = id(params)
    hit = _COEF_CACHE.get(key)
    if hit is None or hit[0] is not params:
        hit = (params, params.k_drag, params.k_magnus)
        _COEF_CACHE[key] = hit
    return hit[1], hit[2]


def impact(v: np.ndarray, w: np.ndarray, normal: np.ndarray, restitution, friction,
           surface_velocity: np.ndarray | None = None, params: BallParams = DEFAULT_BALL):
    """Instantaneous impulsive contact of the ball with a (moving) plane.

    The contact point is at ``-r n`` from the ball centre. The normal impulse gives the relative
    normal velocity ``-e`` times its incoming value; the tangential impulse opposes the slip of the
    contact point, with magnitude ``min(mu J_n, J_roll)`` where ``J_roll`` brings the contact point
    to rolling (no slip). Spin changes by the torque of the tangential impulse.

    Parameters
    ----------
    v, w : ndarray, shape (N, 3)
        Ball velocity (m/s) and spin (rad/s) before contact, table frame.
    normal : ndarray, shape (N, 3) or (3,)
        Unit normal of the surface pointing towards the ball, table frame.
    restitution, friction : float or ndarray, shape (N,)
        Normal coefficient of restitution and Coulomb friction coefficient.
    surface_velocity : ndarray, shape (N, 3) or (3,), optional
        Velocity of the surface at the contact (m/s), table frame; zero for the table.

    Returns
    -------
    v_out, w_out : ndarray, shape (N, 3)
        Velocity and spin after contact, table frame. Balls that are not approaching the surface
        are returned unchanged.
    """
    v = np.atleast_2d(np.asarray(v, dtype=float))
    w = np.atleast_2d(np.asarray(w, dtype=float))
    n = np.broadcast_to(np.asarray(normal, dtype=float), v.shape)
    u = np.zeros_like(v) if surface_velocity is None else np.broadcast_to(surface_velocity, v.shape)
    e = np.broadcast_to(np.asarray(restitution, dtype=float), v.shape[:1])[:, None]
    mu = np.broadcast_to(np.asarray(friction, dtype=float), v.shape[:1])[:, None]
    m, r, kappa = params.mass, params.radius, params.inertia_factor
    rel = v - u
    vn = np.sum(rel * n, axis=1, keepdims=True)
    approaching = vn < 0
    jn = np.where(approaching, -(1 + e) * m * vn, 0.0)                 # (N, 1), >= 0
    slip = rel - r * cross(w, n)                                     # contact-point velocity
    slip_t = slip - np.sum(slip * n, axis=1, keepdims=True) * n
    slip_speed = np.linalg.norm(slip_t, axis=1, keepdims=True)
    j_roll = m * slip_speed / (1 + 1 / kappa)
    jt_mag = np.minimum(mu * jn, j_roll)
    with np.errstate(invalid="ignore", divide="ignore"):
        direction = np.where(slip_speed > 1e-12, slip_t / slip_speed, 0.0)
    jt = -jt_mag * direction
    v_out = v + (jn * n + jt) / m
    w_out = w - cross(n, jt) / (kappa * m * r)
    return v_out, w_out


def table_bounce(v: np.ndarray, w: np.ndarray, params: BallParams = DEFAULT_BALL):
    """Bounce on the table surface (normal +z): :func:`impact` with the table's e and mu.

    Parameters
    ----------
    v, w : ndarray, shape (N, 3)
        Velocity (m/s) and spin (rad/s) just before the bounce, table frame.

    Returns
    -------
    v_out, w_out : ndarray, shape (N, 3)
    """
    return impact(v, w, np.array([0.0, 0.0, 1.0]), params.table_restitution, params.table_friction,
                  params=params)


def _magnus_matrix(w: np.ndarray, params: BallParams) -> np.ndarray:
    """Row-vector Magnus operator: ``k_m (w x v) = v @ M`` for each ball.

    Parameters
    ----------
    w : ndarray, shape (N, 3)
        Spin (rad/s), table frame.

    Returns
    -------
    M : ndarray, shape (N, 3, 3)
        ``M[n] = k_m [w_n]_x^T`` (1/s).
    """
    km = _coefficients(params)[1]
    w = np.asarray(w, dtype=float).reshape(-1, 3)
    M = np.zeros((len(w), 3, 3))
    M[:, 0, 1], M[:, 0, 2] = km * w[:, 2], -km * w[:, 1]
    M[:, 1, 0], M[:, 1, 2] = -km * w[:, 2], km * w[:, 0]
    M[:, 2, 0], M[:, 2, 1] = km * w[:, 1], -km * w[:, 0]
    return M


class _Field:
    """Flight acceleration of N balls with their (constant) spins folded into a linear operator.

    The same model as :func:`acceleration` with the per-call work cut to a few numpy calls (the
    integration loops call it four times per RK4 step): ``a = v @ M + g - k_d |v| v``.

    Parameters
    ----------
    w : ndarray, shape (N, 3)
        Spin (rad/s), table frame.
    params : BallParams
    """

    def __init__(self, w: np.ndarray, params: BallParams):
        self.kd = _coefficients(params)[0]
        self.g = np.asarray(params.gravity, dtype=float)
        self.M = _magnus_matrix(w, params)
        self._single = len(self.M) == 1
        self._M0 = self.M[0] if self._single else None

    def set_spin(self, idx: np.ndarray, w: np.ndarray, params: BallParams):
        """Replace the spins of balls ``idx (B,)`` by ``w (B, 3)`` (after a bounce)."""
        self.M[idx] = _magnus_matrix(w, params)

    def subset(self, idx: np.ndarray) -> "_Field":
        """The field of balls ``idx`` only (a copy)."""
        out = object.__new__(_Field)
        out.kd, out.g, out.M = self.kd, self.g, self.M[idx]
        out._single = len(out.M) == 1
        out._M0 = out.M[0] if out._single else None
        return out

    def __call__(self, v: np.ndarray) -> np.ndarray:
        """Acceleration (N, 3) (m/s^2, table frame) at velocities ``v (N, 3)`` (m/s)."""
        if self._single:
            a = v @ self._M0
            a += self.g
            if len(v) == 1:                 # one ball: the speed from Python floats (the same sum)
                x, y, z = v[0].tolist()
                a -= (self.kd * math.sqrt(x * x + y * y + z * z)) * v
                return a
        else:
            a = np.matmul(v[:, None, :], self.M)[:, 0]
            a += self.g
        a -= (self.kd * np.sqrt((v * v).sum(1, keepdims=True))) * v
        return a


def _rk4_field(p, v, field_, h):
    """One RK4 step of size ``h`` (scalar or (N, 1)) for positions/velocities (N, 3) in ``field_``."""
    hh = 0.5 * h
    a1 = field_(v)
    v2 = v + hh * a1
    a2 = field_(v2)
    v3 = v + hh * a2
    a3 = field_(v3)
    v4 = v + h * a3
    a4 = field_(v4)
    h6 = h / 6
    return p + h6 * (v + 2 * (v2 + v3) + v4), v + h6 * (a1 + 2 * (a2 + a3) + a4)


def hermite(p0, v0, p1, v1, h, s):
    """Cubic Hermite position at fraction ``s`` of a step of length ``h``.

    Parameters
    ----------
    p0, v0, p1, v1 : ndarray, shape (..., 3) or (...)
        Positions and velocities at the two ends of the step.
    h : float or ndarray
        Step length (s), broadcastable.
    s : ndarray
        Fraction in [0, 1], broadcastable.

    Returns
    -------
    position, velocity : ndarray
        Interpolated position and velocity (its derivative).
    """
    s2, s3 = s * s, s * s * s
    h00, h10, h01, h11 = 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2
    d00, d10, d01, d11 = 6 * s2 - 6 * s, 3 * s2 - 4 * s + 1, -6 * s2 + 6 * s, 3 * s2 - 2 * s
    pos = h00 * p0 + h10 * h * v0 + h01 * p1 + h11 * h * v1
    vel = (d00 * p0 + d01 * p1) / h + d10 * v0 + d11 * v1
    return pos, vel


def _crossing_fraction(f0, df0, f1, df1, h, iterations=6):
    """Fraction s in [0, 1] where the cubic Hermite of a scalar (N,) crosses zero (Newton + clamp).

    The Hermite of :func:`hermite` written as the cubic ``a + b s + c s^2 + d s^3`` once, so each
    Newton step is two Horner evaluations; the iteration ends early at a fixed point (the same
    result as all ``iterations`` steps).
    """
    hv0, hv1 = h * df0, h * df1
    b = hv0
    c = 3.0 * (f1 - f0) - 2.0 * hv0 - hv1
    d = 2.0 * (f0 - f1) + hv0 + hv1
    b2, d3 = 2.0 * c, 3.0 * d
    tiny = 1e-12 * np.abs(h)
    s = np.clip(f0 / np.where(f0 - f1 != 0, f0 - f1, 1.0), 0.0, 1.0)
    for _ in range(iterations):
        f = f0 + s * (b + s * (c + s * d))
        dfds = b + s * (b2 + s * d3)
        s_new = np.clip(s - f / np.where(np.abs(dfds) > tiny, dfds, 1e-12), 0.0, 1.0)
        if np.array_equal(s_new, s):        # a fixed point: the remaining iterations keep it
            break
        s = s_new
    return s


@dataclass
class Flight:
    """Simulated flights of N balls on a common time grid.

    Attributes
    ----------
    t : ndarray, shape (T,)
        Sample times (s).
    p, v : ndarray, shape (N, T, 3)
        Ball-centre position (m) and velocity (m/s), table frame. After a ball stops (net or
        floor) its last position is repeated and its velocity is zero.
    w : ndarray, shape (N, T, 3)
        Spin (rad/s), table frame.
    status : ndarray, shape (N,)
        Final status: ``FLYING``, ``NET`` or ``FLOOR``.
    bounces : dict of ndarray
        One entry per table bounce: ``ball (B,)``, ``step (B,)`` (the grid step ``[t[k], t[k+1]]``
        it falls in), ``t (B,)``, ``p (B, 3)``, ``v_in (B, 3)``, ``v_out (B, 3)``, ``w_in (B, 3)``,
        ``w_out (B, 3)``, ordered by time.
    stops : dict of ndarray
        ``ball, t, p (.., 3), kind`` of net/floor stops.
    """

    t: np.ndarray
    p: np.ndarray
    v: np.ndarray
    w: np.ndarray
    status: np.ndarray
    bounces: dict
    stops: dict

    @property
    def n_balls(self) -> int:
        return self.p.shape[0]

    def bounce_times(self, ball: int) -> np.ndarray:
        """Times (s) of the table bounces of one ball, shape (K,)."""
        return self.bounces["t"][self.bounces["ball"] == ball]

    def state_at(self, times: np.ndarray):
        """Interpolated position and velocity of every ball at ``times`` (s).

        Cubic Hermite inside each grid step; a step holding a bounce is split at the bounce.

        Parameters
        ----------
        times : ndarray, shape (M,)
            Query times inside ``[t[0], t[-1]]``.

        Returns
        -------
        p, v : ndarray, shape (N, M, 3)
            Table frame (m, m/s).
        """
        times = np.asarray(times, dtype=float).reshape(-1)
        k = np.clip(np.searchsorted(self.t, times, side="right") - 1, 0, len(self.t) - 2)
        t0, t1 = self.t[k], self.t[k + 1]
        h = (t1 - t0)[None, :, None]
        s = ((times - t0) / (t1 - t0))[None, :, None]
        p, v = hermite(self.p[:, k], self.v[:, k], self.p[:, k + 1], self.v[:, k + 1], h, s)
        b = self.bounces
        for i in range(len(b["t"])):
            ball, step, te = b["ball"][i], b["step"][i], b["t"][i]
            sel = np.flatnonzero(k == step)
            if not len(sel):
                continue
            tb, ta = self.t[step], self.t[step + 1]
            for mask, (pa, va, ta_, pb, vb, tb_) in (
                    (times[sel] <= te, (self.p[ball, step], self.v[ball, step], tb, b["p"][i], b["v_in"][i], te)),
                    (times[sel] > te, (b["p"][i], b["v_out"][i], te, self.p[ball, step + 1], self.v[ball, step + 1], ta))):
                idx = sel[mask]
                if not len(idx) or tb_ - ta_ <= 0:
                    continue
                hh = tb_ - ta_
                ss = ((times[idx] - ta_) / hh)[:, None]
                p[ball, idx], v[ball, idx] = hermite(pa, va, pb, vb, hh, ss)
        return p, v

    def crossing(self, x_plane: float, direction: int = -1, after: np.ndarray | None = None, axis: int = 0):
        """First time each ball's centre crosses the plane ``x = x_plane`` (or ``y``, ``z`` = value).

        Parameters
        ----------
        x_plane : float
            Plane position (m), table frame.
        direction : int
            -1: crossing while moving towards -x (towards the player); +1 towards +x.
        axis : int
            0, 1, 2: the plane is normal to x, y or z.
        after : ndarray, shape (N,), optional
            Only crossings later than these times (s) count (e.g. after the first bounce).

        Returns
        -------
        t : ndarray, shape (N,)
            Crossing time (s), NaN where the ball never crosses.
        p, v : ndarray, shape (N, 3)
            Position and velocity at the crossing (NaN where none).
        """
        f = direction * (self.p[..., axis] - x_plane)       # (N, T): crosses from < 0 to >= 0
        cross = (f[:, :-1] < 0) & (f[:, 1:] >= 0)
        if after is not None:
            cross &= self.t[None, 1:] > np.asarray(after, dtype=float)[:, None]
        has = cross.any(axis=1)
        k = np.argmax(cross, axis=1)
        n = self.n_balls
        t_out = np.full(n, np.nan)
        p_out = np.full((n, 3), np.nan)
        v_out = np.full((n, 3), np.nan)
        rows = np.flatnonzero(has)
        if not len(rows):
            return t_out, p_out, v_out
        kk = k[rows]
        h = self.t[kk + 1] - self.t[kk]
        s = _crossing_fraction(f[rows, kk], direction * self.v[rows, kk, axis],
                               f[rows, kk + 1], direction * self.v[rows, kk + 1, axis], h)
        tq = self.t[kk] + s * h
        t_out[rows] = tq
        for j, row in enumerate(rows):      # few balls; state_at handles a bounce inside the step
            pq, vq = self.state_at(tq[j:j + 1])
            p_out[row], v_out[row] = pq[row, 0], vq[row, 0]
        return t_out, p_out, v_out

    def first_bounce(self, x_min: float = -np.inf, x_max: float = np.inf, after: np.ndarray | None = None):
        """First table bounce of each ball with ``x_min <= x <= x_max`` (and later than ``after``).

        Returns
        -------
        t : ndarray, shape (N,)
            Bounce time (s), NaN where none.
        p : ndarray, shape (N, 3)
            Bounce position (m), NaN where none.
        """
        n = self.n_balls
        t_out = np.full(n, np.nan)
        p_out = np.full((n, 3), np.nan)
        b = self.bounces
        after = np.full(n, -np.inf) if after is None else np.asarray(after, dtype=float)
        for i in range(len(b["t"])):
            ball = b["ball"][i]
            if np.isnan(t_out[ball]) and x_min <= b["p"][i][0] <= x_max and b["t"][i] > after[ball]:
                t_out[ball], p_out[ball] = b["t"][i], b["p"][i]
        return t_out, p_out


def _over_table(p):
    return (p[:, 0] >= 0) & (p[:, 0] <= TABLE_LENGTH) & (np.abs(p[:, 1]) <= TABLE_WIDTH / 2)


def _crosses_net(p0, p1):
    """Mask (B,) of balls whose centre crosses the net plane ``x = NET_X`` in the step from ``p0``
    to ``p1`` (B, 3) (a start on the plane does not count)."""
    fx0, fx1 = p0[:, 0] - NET_X, p1[:, 0] - NET_X
    return (np.sign(fx0) != np.sign(fx1)) & (fx0 != 0)


def _net_crossing(p0, v0, p1, v1, dt, r):
    """Net-plane crossings inside one step of B balls that cross ``x = NET_X`` in it.

    Returns the step fraction ``s (B,)``, the ball centre there ``(B, 3)`` (cubic Hermite of the
    step) and whether the net stops the ball ``(B,)`` (centre below the net top + r, within the
    posts, above the table's underside).
    """
    fx0, fx1 = p0[:, 0] - NET_X, p1[:, 0] - NET_X
    s = _crossing_fraction(fx0, v0[:, 0], fx1, v1[:, 0], dt)
    pc, _ = hermite(p0, v0, p1, v1, dt, s[:, None])
    blocked = (pc[:, 2] < NET_HEIGHT + r) & (np.abs(pc[:, 1]) < NET_HALF_SPAN) & (pc[:, 2] > -r)
    return s, pc, blocked


def _net_first(p0, v0, p1, v1, dt, s_bounce, r):
    """Mask (B,) of balls bouncing at step fraction ``s_bounce (B,)`` that the net stops earlier in
    the same step (a ball hitting the net just above the table: the bounce must not be recorded)."""
    first = _crosses_net(p0, p1)
    if first.any():
        j = np.flatnonzero(first)
        s, _, blocked = _net_crossing(p0[j], v0[j], p1[j], v1[j], dt, r)
        first[j] = blocked & (s <= s_bounce[j])
    return first


def fly(p0, v0, w0, duration: float, dt: float = 1e-3, params: BallParams = DEFAULT_BALL,
        t0: float = 0.0, table: bool = True, net: bool = True, stop_x: float | None = None,
        until_bounce: bool = False) -> Flight:
    """Integrate the flights of N balls from a common start time.

    Parameters
    ----------
    p0, v0, w0 : ndarray, shape (N, 3) or (3,)
        Initial ball-centre position (m), velocity (m/s) and spin (rad/s), table frame.
    duration : float
        Time to simulate (s); the grid is ``t0 + dt * arange(ceil(duration / dt) + 1)``.
    dt : float
        RK4 step (s).
    params : BallParams
    t0 : float
        Start time (s).
    table, net : bool
        Model the table bounces / the net.
    stop_x : float, optional
        Stop integrating once every ball is at ``x < stop_x`` and moving towards -x, or stopped
        (saves time for incoming balls); the grid is truncated there.
    until_bounce : bool
        Stop once every ball has bounced on the table at least once or stopped.

    Returns
    -------
    Flight
    """
    p = np.atleast_2d(np.asarray(p0, dtype=float)).copy()
    v = np.atleast_2d(np.asarray(v0, dtype=float)).copy()
    w = np.atleast_2d(np.asarray(w0, dtype=float)).copy()
    n = max(len(p), len(v), len(w))
    p, v, w = (np.broadcast_to(a, (n, 3)).copy() for a in (p, v, w))
    steps = int(np.ceil(duration / dt - 1e-9))
    t = t0 + dt * np.arange(steps + 1)
    P = np.empty((n, steps + 1, 3))
    V = np.empty_like(P)
    W = np.empty_like(P)
    P[:, 0], V[:, 0] = p, v
    W[:] = w[:, None]                       # spin changes only at bounces (rows rewritten there)
    status = np.zeros(n, dtype=int)
    r = params.radius
    events = {k: [] for k in ("ball", "step", "t", "p", "v_in", "v_out", "w_in", "w_out")}
    stops = {k: [] for k in ("ball", "t", "p", "kind")}
    last = steps
    field_ = _Field(w, params)
    bounced = np.zeros(n, dtype=bool)
    any_stopped = False
    single = n == 1                         # one ball: scalar tests instead of reductions
    for k in range(steps):
        live = status == FLYING if any_stopped else None
        p1, v1 = _rk4_field(p, v, field_, dt)
        zmin = p1[0, 2] if single else p1[:, 2].min()
        # table bounce: centre height r crossed downwards over the table
        # each event's full mask is built only when a cheap necessary condition holds
        if table and zmin - r < 0:
            zb0, zb1 = p[:, 2] - r, p1[:, 2] - r
            hit = (zb0 >= 0) & (zb1 < 0) & (v1[:, 2] < 0)
            if live is not None:
                hit &= live
            if hit.any():
                idx = np.flatnonzero(hit)
                s = _crossing_fraction(zb0[idx], v[idx, 2], zb1[idx], v1[idx, 2], dt)
                h1 = (s * dt)[:, None]
                pe, ve = _rk4_field(p[idx], v[idx], field_.subset(idx), h1)
                ok = _over_table(pe)
                if net:                         # the net first if it stops the ball earlier in the step
                    ok &= ~_net_first(p[idx], v[idx], p1[idx], v1[idx], dt, s, r)
                idx, pe, ve, h1 = idx[ok], pe[ok], ve[ok], h1[ok]
                if len(idx):
                    vo, wo = table_bounce(ve, w[idx], params)
                    pe[:, 2] = r
                    for j, b in enumerate(idx):
                        events["ball"].append(b)
                        events["step"].append(k)
                        events["t"].append(t[k] + h1[j, 0])
                        events["p"].append(pe[j].copy())
                        events["v_in"].append(ve[j].copy())
                        events["v_out"].append(vo[j].copy())
                        events["w_in"].append(w[b].copy())
                        events["w_out"].append(wo[j].copy())
                    w[idx] = wo
                    W[idx, k + 1:] = wo[:, None]
                    field_.set_spin(idx, wo, params)
                    bounced[idx] = True
                    p1[idx], v1[idx] = _rk4_field(pe, vo, field_.subset(idx), dt - h1)
                    zmin = p1[:, 2].min()
        # net: centre crosses x = NET_X below the net top (+ r) within the posts
        if net and ((p[:, 0] - NET_X) * (p1[:, 0] - NET_X)).min() <= 0:
            crossing = _crosses_net(p, p1)
            if live is not None:
                crossing &= live
            if crossing.any():
                idx = np.flatnonzero(crossing)
                s, pc, blocked = _net_crossing(p[idx], v[idx], p1[idx], v1[idx], dt, r)
                for j in np.flatnonzero(blocked):
                    b = idx[j]
                    status[b] = NET
                    any_stopped = True
                    p1[b], v1[b] = pc[j], 0.0
                    stops["ball"].append(b)
                    stops["t"].append(t[k] + s[j] * dt)
                    stops["p"].append(pc[j].copy())
                    stops["kind"].append(NET)
                if blocked.any():
                    zmin = p1[:, 2].min()
        if zmin - r <= FLOOR_Z:
            floor = (status == FLYING) & (p1[:, 2] - r <= FLOOR_Z)
            if live is not None:
                floor &= live
        else:
            floor = ()
        for b in np.flatnonzero(floor):
            status[b] = FLOOR
            any_stopped = True
            v1[b] = 0.0
            stops["ball"].append(b)
            stops["t"].append(t[k + 1])
            stops["p"].append(p1[b].copy())
            stops["kind"].append(FLOOR)
        if live is not None:
            dead = ~live
            p1[dead], v1[dead] = p[dead], 0.0
        p, v = p1, v1
        P[:, k + 1], V[:, k + 1] = p, v
        if until_bounce and (bounced | (status != FLYING)).all():
            last = k + 1
            break
        if stop_x is not None:
            if single:
                done = status[0] != FLYING or (p[0, 0] < stop_x and v[0, 0] < 0)
            elif not any_stopped:
                done = p[:, 0].max() < stop_x and v[:, 0].max() < 0
            else:
                done = ((status != FLYING) | ((p[:, 0] < stop_x) & (v[:, 0] < 0))).all()
            if done:
                last = k + 1
                break
    t, P, V, W = t[:last + 1], P[:, :last + 1], V[:, :last + 1], W[:, :last + 1]
    order = np.argsort(events["t"], kind="stable")
    bounces = {key: (np.asarray(val)[order] if len(val) else
                     np.zeros((0, 3)) if key in ("p", "v_in", "v_out", "w_in", "w_out") else
                     np.zeros(0, dtype=int if key in ("ball", "step") else float))
               for key, val in events.items()}
    stops_out = {key: (np.asarray(val) if len(val) else
                       np.zeros((0, 3)) if key == "p" else np.zeros(0, dtype=int if key != "t" else float))
                 for key, val in stops.items()}
    return Flight(t, P, V, W, status, bounces, stops_out)


def integrate_free(p, v, w, dt: float, steps: int, params: BallParams = DEFAULT_BALL, stop_z: float | None = None):
    """Free flight (no table, no net) of N balls on a grid of ``steps`` RK4 steps of ``dt`` (may be < 0).

    The lean inner loop used by the trajectory fits.

    Parameters
    ----------
    p, v, w : ndarray, shape (N, 3)
        Start state, table frame (m, m/s, rad/s).
    stop_z : float, optional
        Stop early once every ball is below this height and descending (the grid is truncated).

    Returns
    -------
    P, V : ndarray, shape (N, steps + 1, 3)
        Positions and velocities at ``t0 + dt * arange(steps + 1)``.
    """
    p = np.asarray(p, dtype=float)
    v = np.asarray(v, dtype=float)
    w = np.asarray(w, dtype=float)
    P = np.empty((len(p), steps + 1, 3))
    V = np.empty_like(P)
    P[:, 0], V[:, 0] = p, v
    field_ = _Field(np.broadcast_to(w, p.shape), params)
    for k in range(steps):
        p, v = _rk4_field(p, v, field_, dt)
        P[:, k + 1], V[:, k + 1] = p, v
        if stop_z is not None and p[:, 2].max() < stop_z and v[:, 2].max() < 0:
            return P[:, :k + 2], V[:, :k + 2]
    return P, V


def propagate(p, v, w, duration, dt: float = 2e-3, params: BallParams = DEFAULT_BALL, table: bool = True):
    """Final state of N balls after ``duration`` (s) of flight (no grid stored; same model as :func:`fly`).

    Parameters
    ----------
    p, v, w : ndarray, shape (N, 3)
        Start state, table frame.
    duration : float
        May be negative (backwards in time; then no bounce is modelled).

    Returns
    -------
    p, v, w : ndarray, shape (N, 3)
    """
    if duration < 0:
        steps = max(1, int(np.ceil(-duration / dt)))
        h = duration / steps
        p, v = np.atleast_2d(np.array(p, dtype=float)), np.atleast_2d(np.array(v, dtype=float))
        field_ = _Field(np.broadcast_to(w, p.shape), params)
        for _ in range(steps):
            p, v = _rk4_field(p, v, field_, h)
        return p, v, np.array(w, dtype=float)
    fl = fly(p, v, w, duration, dt=min(dt, max(duration, 1e-6)), params=params, table=table, net=False)
    return fl.p[:, -1], fl.v[:, -1], fl.w[:, -1]


def topspin_vector(direction: np.ndarray, topspin, sidespin=0.0) -> np.ndarray:
    """Spin vector (rad/s, table frame) from topspin and sidespin about a horizontal travel direction.

    Parameters
    ----------
    direction : ndarray, shape (N, 3) or (3,)
        Travel direction (its horizontal part is used), table frame.
    topspin : float or ndarray, shape (N,)
        Positive = topspin (the top of the ball moves along the travel direction; Magnus force
        down), negative = backspin (rad/s).
    sidespin : float or ndarray, shape (N,)
        Spin about +z (rad/s); positive curves the ball to the left of its travel direction.

    Returns
    -------
    ndarray, shape (N, 3)
    """
    d = np.atleast_2d(np.asarray(direction, dtype=float)).copy()
    d[:, 2] = 0.0
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    axis = np.cross(np.array([0.0, 0.0, 1.0]), d)          # horizontal, left of travel
    top = np.asarray(topspin, dtype=float).reshape(-1, 1)
    side = np.asarray(sidespin, dtype=float).reshape(-1, 1)
    return top * axis + side * np.array([0.0, 0.0, 1.0])
