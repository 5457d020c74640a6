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

from ._crossings import crossing_fractions
from ._impact import impact_rows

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

    @classmethod
    def fit(cls, flights, prior: "BallParams | None" = None, **kw):
        """Fit drag, Magnus, restitution and friction to recorded flights (with uncertainty).

        ``flights``: iterable of ``(t (K,), p (K, 3))`` (s; m, table frame). Returns a
        :class:`playback.ball.BallFit` (see :func:`playback.ball.fit_ball_params`).
        """
        from ._ballfit import fit_ball_params     # the fit integrates flights: it needs this module first
        return fit_ball_params(flights, prior if prior is not None else cls(), **kw)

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
    kd, km = flight_constants(params)
    a = params.gravity - kd * speed * v
    if km:
        c = np.empty_like(a)
        c[..., 0] = w[..., 1] * v[..., 2] - w[..., 2] * v[..., 1]
        c[..., 1] = w[..., 2] * v[..., 0] - w[..., 0] * v[..., 2]
        c[..., 2] = w[..., 0] * v[..., 1] - w[..., 1] * v[..., 0]
        a += km * c
    return a


def acceleration_one(v, w, params: BallParams = DEFAULT_BALL) -> tuple:
    """:func:`acceleration` of one ball as Python floats ``(ax, ay, az)`` (m/s², table frame), the
    same numbers (its operations in its order), for loops that step one ball through pybullet.

    ``v`` (m/s) and ``w`` (rad/s): three floats each, table frame.
    """
    vx, vy, vz = map(float, v)
    wx, wy, wz = map(float, w)
    kd, km = flight_constants(params)
    gx, gy, gz = np.asarray(params.gravity, dtype=float).tolist()
    s = kd * math.sqrt(vx * vx + vy * vy + vz * vz)
    ax, ay, az = gx - s * vx, gy - s * vy, gz - s * vz
    if km:
        ax, ay, az = ax + km * (wy * vz - wz * vy), ay + km * (wz * vx - wx * vz), az + km * (wx * vy - wy * vx)
    return ax, ay, az


_COEF_CACHE: dict = {}


def flight_constants(params: BallParams):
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
    shape, rows = v.shape, v.shape[:1]
    v_out, w_out = np.empty(shape), np.empty(shape)
    impact_rows(as_rows(v, shape), as_rows(w, shape), as_rows(normal, shape),
                as_rows(0.0 if surface_velocity is None else surface_velocity, shape), as_rows(restitution, rows),
                as_rows(friction, rows), float(params.mass), float(params.radius), float(params.inertia_factor),
                v_out, w_out)
    return v_out, w_out


def as_rows(a, shape: tuple) -> np.ndarray:
    """``a`` broadcast to ``shape`` as a writable C-contiguous float array (for the compiled kernels:
    a read-only view, e.g. a broadcast of one row, would make numba compile them again; no copy when
    ``a`` already is one)."""
    a = np.asarray(a, dtype=float)
    if a.shape == shape:
        flags = a.flags
        if flags.c_contiguous and flags.writeable:
            return a                        # already one (np.require's answer, without its overhead)
    if a.ndim == 0:
        return np.full(shape, float(a))
    return np.require(a if a.shape == shape else np.broadcast_to(a, shape), requirements=("C", "W"))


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
    km = flight_constants(params)[1]
    w = np.asarray(w, dtype=float).reshape(-1, 3)
    M = np.zeros((len(w), 3, 3))
    M[:, 0, 1], M[:, 0, 2] = km * w[:, 2], -km * w[:, 1]
    M[:, 1, 0], M[:, 1, 2] = -km * w[:, 2], km * w[:, 0]
    M[:, 2, 0], M[:, 2, 1] = km * w[:, 1], -km * w[:, 0]
    return M


class FlightField:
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
        self.kd = flight_constants(params)[0]
        self.g = np.asarray(params.gravity, dtype=float)
        self.M = _magnus_matrix(w, params)
        self._single = len(self.M) == 1
        self._M0 = self.M[0] if self._single else None

    def set_spin(self, idx: np.ndarray, w: np.ndarray, params: BallParams):
        """Replace the spins of balls ``idx (B,)`` by ``w (B, 3)`` (after a bounce)."""
        self.M[idx] = _magnus_matrix(w, params)

    def subset(self, idx: np.ndarray) -> "FlightField":
        """The field of balls ``idx`` only (a copy)."""
        out = object.__new__(FlightField)
        out.kd, out.g, out.M = (self.kd[idx] if np.ndim(self.kd) else self.kd), self.g, self.M[idx]
        out._single = len(out.M) == 1 and not np.ndim(out.kd)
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


def rk4_step(p, v, field_, h):
    """One RK4 step of size ``h`` (scalar or (N, 1)) for positions/velocities (N, 3) in ``field_``."""
    half = 0.5 * h
    a1 = field_(v)
    v2 = v + half * a1
    a2 = field_(v2)
    v3 = v + half * a2
    a3 = field_(v3)
    v4 = v + h * a3
    a4 = field_(v4)
    sixth = h / 6
    return p + sixth * (v + 2 * (v2 + v3) + v4), v + sixth * (a1 + 2 * (a2 + a3) + a4)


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


def crossing_fraction(f0, df0, f1, df1, h):
    """Fraction s in [0, 1] where the cubic Hermite of a scalar (N,) crosses zero (Newton + clamp).

    The Hermite of :func:`hermite` written as the cubic ``a + b s + c s^2 + d s^3`` once, so each
    Newton step is two Horner evaluations, from the chord's zero; at most 6 steps, an element's
    iteration ends at a fixed point (the same result as all 6). Compiled, element by element
    (:func:`playback.ball._crossings.crossing_fractions`). ``h`` (s) is a scalar or (N,).
    """
    args = [np.asarray(a, dtype=float) for a in (f0, df0, f1, df1, h)]
    shape = np.broadcast_shapes(*(a.shape for a in args))
    flat = [as_rows(a, shape).reshape(-1) for a in args]
    out = np.empty(shape)
    crossing_fractions(*flat, out.reshape(-1))
    return out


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
            t_start, t_end = self.t[step], self.t[step + 1]
            # the step split at the bounce: (p, v, t) at the ends of the parts before and after it
            before = (self.p[ball, step], self.v[ball, step], t_start, b["p"][i], b["v_in"][i], te)
            after = (b["p"][i], b["v_out"][i], te, self.p[ball, step + 1], self.v[ball, step + 1], t_end)
            for mask, (pa, va, t_a, pb, vb, t_b) in ((times[sel] <= te, before), (times[sel] > te, after)):
                idx = sel[mask]
                if not len(idx) or t_b - t_a <= 0:
                    continue
                span = t_b - t_a
                frac = ((times[idx] - t_a) / span)[:, None]
                p[ball, idx], v[ball, idx] = hermite(pa, va, pb, vb, span, frac)
        return p, v

    def crossing(self, x_plane, direction: int = -1, after: np.ndarray | None = None, axis: int = 0,
                 before: np.ndarray | None = None):
        """First time each ball's centre crosses the plane ``x = x_plane`` (or ``y``, ``z`` = value).

        Parameters
        ----------
        x_plane : float or ndarray, shape (N,)
            Plane position (m), table frame (one per ball, or one for all).
        direction : int
            -1: crossing while moving towards -x (towards the player); +1 towards +x.
        axis : int
            0, 1, 2: the plane is normal to x, y or z.
        after : ndarray, shape (N,), optional
            Only crossings later than these times (s) count (e.g. after the first bounce).
        before : ndarray, shape (N,), optional
            Only crossings in a grid step that starts before these times (s) count (e.g. before a
            second bounce).

        Returns
        -------
        t : ndarray, shape (N,)
            Crossing time (s), NaN where the ball never crosses.
        p, v : ndarray, shape (N, 3)
            Position and velocity at the crossing (NaN where none).
        """
        plane = np.asarray(x_plane, dtype=float)
        f = direction * (self.p[..., axis] - (plane[:, None] if plane.ndim else plane))   # (N, T): < 0 to >= 0
        cross = (f[:, :-1] < 0) & (f[:, 1:] >= 0)
        if after is not None:
            cross &= self.t[None, 1:] > np.asarray(after, dtype=float)[:, None]
        if before is not None:
            cross &= self.t[None, :-1] < np.asarray(before, dtype=float)[:, None]
        has = cross.any(axis=1)
        k = np.argmax(cross, axis=1)
        n = self.n_balls
        t_out = np.full(n, np.nan)
        p_out = np.full((n, 3), np.nan)
        v_out = np.full((n, 3), np.nan)
        rows = np.flatnonzero(has)
        if not len(rows):
            return t_out, p_out, v_out
        k_row = k[rows]
        h = self.t[k_row + 1] - self.t[k_row]
        s = crossing_fraction(f[rows, k_row], direction * self.v[rows, k_row, axis],
                              f[rows, k_row + 1], direction * self.v[rows, k_row + 1, axis], h)
        tq = self.t[k_row] + s * h
        t_out[rows] = tq
        frac = ((tq - self.t[k_row]) / h)[:, None]
        p_out[rows], v_out[rows] = hermite(self.p[rows, k_row], self.v[rows, k_row], self.p[rows, k_row + 1],
                                           self.v[rows, k_row + 1], h[:, None], frac)
        split = set(zip(self.bounces["ball"].tolist(), self.bounces["step"].tolist()))
        for j, row in enumerate(rows):      # a step split by a bounce: state_at interpolates its parts
            if (int(row), int(k_row[j])) in split:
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
