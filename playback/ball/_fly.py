"""Integration of ball flights: :func:`fly` (table bounces, net and floor stops located inside
their RK4 step), the lean free flight of the trajectory fits (:func:`integrate_free`) and
:func:`propagate`; the net tests they share.

Model, frame and units as in :mod:`playback.ball._flight` (table frame; m, m/s, rad/s).
"""
from __future__ import annotations

import numpy as np

from ._flight import (DEFAULT_BALL, FLOOR_Z, FLYING, FLOOR, NET, NET_HALF_SPAN, NET_HEIGHT, NET_X, TABLE_LENGTH,
                      TABLE_WIDTH, BallParams, Flight, FlightField, as_rows, crossing_fraction, hermite, rk4_step,
                      flight_constants, table_bounce)
from ._fly_one import fly_one
from ._kernels import free_grid, to_plane


def over_table(p):
    """Mask (B,) of ball centres ``p`` (B, 3) over the playing surface (table frame)."""
    return (p[:, 0] >= 0) & (p[:, 0] <= TABLE_LENGTH) & (np.abs(p[:, 1]) <= TABLE_WIDTH / 2)


def crosses_net(p0, p1):
    """Mask (B,) of balls whose centre crosses the net plane ``x = NET_X`` in the step from ``p0``
    to ``p1`` (B, 3) (a start on the plane does not count)."""
    fx0, fx1 = p0[:, 0] - NET_X, p1[:, 0] - NET_X
    return (np.sign(fx0) != np.sign(fx1)) & (fx0 != 0)


def net_crossing(p0, v0, p1, v1, dt, r):
    """Net-plane crossings inside one step of B balls that cross ``x = NET_X`` in it.

    Returns the step fraction ``s (B,)``, the ball centre there ``(B, 3)`` (cubic Hermite of the
    step) and whether the net stops the ball ``(B,)`` (centre below the net top + r, within the
    posts, above the table's underside).
    """
    fx0, fx1 = p0[:, 0] - NET_X, p1[:, 0] - NET_X
    s = crossing_fraction(fx0, v0[:, 0], fx1, v1[:, 0], dt)
    pc, _ = hermite(p0, v0, p1, v1, dt, s[:, None])
    blocked = (pc[:, 2] < NET_HEIGHT + r) & (np.abs(pc[:, 1]) < NET_HALF_SPAN) & (pc[:, 2] > -r)
    return s, pc, blocked


def _net_first(p0, v0, p1, v1, dt, s_bounce, r):
    """Mask (B,) of balls bouncing at step fraction ``s_bounce (B,)`` that the net stops earlier in
    the same step (a ball hitting the net just above the table: the bounce must not be recorded)."""
    first = crosses_net(p0, p1)
    if first.any():
        j = np.flatnonzero(first)
        s, _, blocked = net_crossing(p0[j], v0[j], p1[j], v1[j], dt, r)
        first[j] = blocked & (s <= s_bounce[j])
    return first


def _field(w, params: BallParams, k_drag=None) -> FlightField:
    """The flight field of spins ``w`` (N, 3), with per-ball drag constants ``k_drag`` (N,) (1/m) if given."""
    field_ = FlightField(w, params)
    if k_drag is not None:
        field_.kd = np.asarray(k_drag, dtype=float).reshape(-1, 1)
        field_._single = False              # the per-ball path of FlightField.__call__
    return field_


class _FlightLog:
    """Table bounces and net/floor stops recorded while :func:`fly` integrates (the
    :attr:`Flight.bounces` and :attr:`Flight.stops` tables)."""

    BOUNCE_KEYS = ("ball", "step", "t", "p", "v_in", "v_out", "w_in", "w_out")
    STOP_KEYS = ("ball", "t", "p", "kind")

    def __init__(self):
        self.bounces = {k: [] for k in self.BOUNCE_KEYS}
        self.stops = {k: [] for k in self.STOP_KEYS}

    def add_bounce(self, ball, step, t, p, v_in, v_out, w_in, w_out) -> None:
        for key, value in zip(self.BOUNCE_KEYS, (ball, step, t, p.copy(), v_in.copy(), v_out.copy(), w_in.copy(),
                                                 w_out.copy())):
            self.bounces[key].append(value)

    def add_stop(self, ball, t, p, kind) -> None:
        for key, value in zip(self.STOP_KEYS, (ball, t, p.copy(), kind)):
            self.stops[key].append(value)

    def bounce_table(self) -> dict:
        """Bounces as arrays ordered by time (empty arrays of the right shapes when none)."""
        order = np.argsort(self.bounces["t"], kind="stable")
        return {key: (np.asarray(val)[order] if len(val) else
                      np.zeros((0, 3)) if key in ("p", "v_in", "v_out", "w_in", "w_out") else
                      np.zeros(0, dtype=int if key in ("ball", "step") else float))
                for key, val in self.bounces.items()}

    def stop_table(self) -> dict:
        """Stops as arrays in the order they happened."""
        return {key: (np.asarray(val) if len(val) else
                      np.zeros((0, 3)) if key == "p" else np.zeros(0, dtype=int if key != "t" else float))
                for key, val in self.stops.items()}


class _Balls:
    """State of the N balls :func:`fly` integrates: position, velocity, spin (N, 3) (table frame),
    status (N,), whether each has bounced, the flight field of their spins."""

    def __init__(self, p, v, w, params: BallParams, k_drag=None):
        self.p, self.v, self.w = p, v, w
        self.status = np.zeros(len(p), dtype=int)
        self.bounced = np.zeros(len(p), dtype=bool)
        self.field = _field(w, params, k_drag)
        self.any_stopped = False

    def live(self):
        """Mask (N,) of balls still flying, None while none has stopped."""
        return self.status == FLYING if self.any_stopped else None


def _table_bounces(balls: _Balls, p1, v1, k: int, t_k: float, dt: float, params: BallParams, net: bool, live,
                   log: _FlightLog, W) -> bool:
    """Bounce the balls whose centre crosses height r downwards over the table in step ``k``.

    The step is split at the crossing: ``p1``, ``v1`` (N, 3) (the step's end) are rewritten for the
    bounced balls, their spins in ``balls`` and in the spin grid ``W`` (N, T, 3) from step k + 1 on.
    A ball the net stops earlier in the same step does not bounce. Returns whether any bounced.
    """
    r = params.radius
    zb0, zb1 = balls.p[:, 2] - r, p1[:, 2] - r
    hit = (zb0 >= 0) & (zb1 < 0) & (v1[:, 2] < 0)
    if live is not None:
        hit &= live
    if not hit.any():
        return False
    idx = np.flatnonzero(hit)
    p, v = balls.p, balls.v
    s = crossing_fraction(zb0[idx], v[idx, 2], zb1[idx], v1[idx, 2], dt)
    h1 = (s * dt)[:, None]
    pe, ve = rk4_step(p[idx], v[idx], balls.field.subset(idx), h1)
    ok = over_table(pe)
    if net:                         # the net first if it stops the ball earlier in the step
        ok &= ~_net_first(p[idx], v[idx], p1[idx], v1[idx], dt, s, r)
    idx, pe, ve, h1 = idx[ok], pe[ok], ve[ok], h1[ok]
    if not len(idx):
        return False
    vo, wo = table_bounce(ve, balls.w[idx], params)
    pe[:, 2] = r
    for j, b in enumerate(idx):
        log.add_bounce(b, k, t_k + h1[j, 0], pe[j], ve[j], vo[j], balls.w[b], wo[j])
    balls.w[idx] = wo
    W[idx, k + 1:] = wo[:, None]
    balls.field.set_spin(idx, wo, params)
    balls.bounced[idx] = True
    p1[idx], v1[idx] = rk4_step(pe, vo, balls.field.subset(idx), dt - h1)
    return True


def _net_stops(balls: _Balls, p1, v1, t_k: float, dt: float, r: float, live, log: _FlightLog) -> bool:
    """Stop the balls whose centre crosses x = NET_X below the net top (+ r) within the posts in
    this step (``p1``, ``v1`` rewritten there). Returns whether any was stopped."""
    crossing = crosses_net(balls.p, p1)
    if live is not None:
        crossing &= live
    if not crossing.any():
        return False
    idx = np.flatnonzero(crossing)
    s, pc, blocked = net_crossing(balls.p[idx], balls.v[idx], p1[idx], v1[idx], dt, r)
    for j in np.flatnonzero(blocked):
        b = idx[j]
        balls.status[b] = NET
        balls.any_stopped = True
        p1[b], v1[b] = pc[j], 0.0
        log.add_stop(b, t_k + s[j] * dt, pc[j], NET)
    return bool(blocked.any())


def _floor_stops(balls: _Balls, p1, v1, t_next: float, zmin: float, r: float, live, log: _FlightLog) -> None:
    """Stop the flying balls whose centre is at most r above the floor at the step's end."""
    if not zmin - r <= FLOOR_Z:
        return
    floor = (balls.status == FLYING) & (p1[:, 2] - r <= FLOOR_Z)
    if live is not None:
        floor &= live
    for b in np.flatnonzero(floor):
        balls.status[b] = FLOOR
        balls.any_stopped = True
        v1[b] = 0.0
        log.add_stop(b, t_next, p1[b], FLOOR)


def _finished(balls: _Balls, until_bounce: bool, stop_x: float | None) -> bool:
    """Whether :func:`fly` may stop after this step (``until_bounce`` / ``stop_x``)."""
    if until_bounce and (balls.bounced | (balls.status != FLYING)).all():
        return True
    if stop_x is None:
        return False
    p, v, status = balls.p, balls.v, balls.status
    if len(p) == 1:
        return status[0] != FLYING or (p[0, 0] < stop_x and v[0, 0] < 0)
    if not balls.any_stopped:
        return p[:, 0].max() < stop_x and v[:, 0].max() < 0
    return ((status != FLYING) | ((p[:, 0] < stop_x) & (v[:, 0] < 0))).all()


def fly(p0, v0, w0, duration: float, dt: float = 1e-3, params: BallParams = DEFAULT_BALL,
        t0: float = 0.0, table: bool = True, net: bool = True, stop_x: float | None = None,
        until_bounce: bool = False, k_drag=None, compiled: bool = True) -> Flight:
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
    k_drag : ndarray, shape (N,), optional
        Per-ball drag constant ``k_d`` (1/m) in place of the one of ``params``.
    compiled : bool
        One ball (without ``k_drag``) is flown by the compiled twin of the loop
        (:func:`playback.ball._fly_one.fly_one`, the same numbers); False: the numpy loop.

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
    if compiled and n == 1 and k_drag is None:      # one ball: the compiled twin of the loop below
        return _fly_compiled(p[0], v[0], w[0], t, dt, params, table, net, stop_x, until_bounce)
    P = np.empty((n, steps + 1, 3))
    V = np.empty_like(P)
    W = np.empty_like(P)
    P[:, 0], V[:, 0] = p, v
    W[:] = w[:, None]                       # spin changes only at bounces (rows rewritten there)
    r = params.radius
    balls = _Balls(p, v, w, params, k_drag)
    log = _FlightLog()
    last = steps
    single = n == 1                         # one ball: scalar tests instead of reductions
    for k in range(steps):
        live = balls.live()
        p1, v1 = rk4_step(balls.p, balls.v, balls.field, dt)
        zmin = p1[0, 2] if single else p1[:, 2].min()
        # each event's full mask is built only when a cheap necessary condition holds
        if table and zmin - r < 0 and _table_bounces(balls, p1, v1, k, t[k], dt, params, net, live, log, W):
            zmin = p1[:, 2].min()
        if net and ((balls.p[:, 0] - NET_X) * (p1[:, 0] - NET_X)).min() <= 0 \
                and _net_stops(balls, p1, v1, t[k], dt, r, live, log):
            zmin = p1[:, 2].min()
        _floor_stops(balls, p1, v1, t[k + 1], zmin, r, live, log)
        if live is not None:
            dead = ~live
            p1[dead], v1[dead] = balls.p[dead], 0.0
        balls.p, balls.v = p1, v1
        P[:, k + 1], V[:, k + 1] = p1, v1
        if _finished(balls, until_bounce, stop_x):
            last = k + 1
            break
    t, P, V, W = t[:last + 1], P[:, :last + 1], V[:, :last + 1], W[:, :last + 1]
    return Flight(t, P, V, W, balls.status, log.bounce_table(), log.stop_table())


def _fly_compiled(p, v, w, t, dt: float, params: BallParams, table: bool, net: bool, stop_x, until_bounce: bool):
    """:func:`fly` of one ball by :func:`playback.ball._fly_one.fly_one` (the same numbers), as a Flight."""
    steps = len(t) - 1
    P, V, W = np.empty((steps + 1, 3)), np.empty((steps + 1, 3)), np.empty((steps + 1, 3))
    rows, stop = np.empty((max(steps, 1), 17)), np.empty(5)
    m, nb, status = _fly_one_into(p, v, w, float(t[0]), steps, dt, params, table, net, stop_x, until_bounce,
                                  P, V, W, rows, stop)
    b = rows[:nb]
    bounces = {"ball": np.zeros(nb, dtype=int), "step": b[:, 0].astype(int), "t": b[:, 1].copy(),
               "p": b[:, 2:5].copy(), "v_in": b[:, 5:8].copy(), "v_out": b[:, 8:11].copy(),
               "w_in": b[:, 11:14].copy(), "w_out": b[:, 14:17].copy()}
    k = int(stop[4])
    stops = {"ball": np.zeros(1 if k else 0, dtype=int), "t": stop[:1].copy() if k else np.zeros(0),
             "p": stop[None, 1:4].copy() if k else np.zeros((0, 3)), "kind": np.full(1 if k else 0, k, dtype=int)}
    return Flight(t[:m], P[None, :m], V[None, :m], W[None, :m], np.array([status], dtype=int), bounces, stops)


def _fly_one_into(p, v, w, t0: float, steps: int, dt: float, params: BallParams, table: bool, net: bool, stop_x,
                  until_bounce: bool, P, V, W, rows, stop):
    """One call of :func:`playback.ball._fly_one.fly_one` (its outputs ``P, V, W`` (steps + 1, 3),
    ``rows`` (steps, 17), ``stop`` (5,)); returns its ``(points written, bounces, status)``."""
    kd, km = flight_constants(params)
    return fly_one(p, v, w, kd, km, np.asarray(params.gravity, dtype=float), float(dt), float(t0), int(steps),
                   bool(table), bool(net), np.nan if stop_x is None else float(stop_x), bool(until_bounce),
                   params.radius, params.mass, params.inertia_factor, float(params.table_restitution),
                   float(params.table_friction), NET_X, NET_HEIGHT, NET_HALF_SPAN, TABLE_LENGTH,
                   TABLE_WIDTH / 2, FLOOR_Z, P, V, W, rows, stop)


def first_bounces(p0, v0, w0, duration: float, dt: float, params: BallParams = DEFAULT_BALL):
    """The first table bounce of N balls flown together until each has bounced or stopped, and
    whether each is still flying at the end: ``fly(p0, v0, w0, duration, dt, params,
    until_bounce=True)``'s :meth:`~playback.ball.Flight.first_bounce` and ``status == FLYING``, the
    same numbers, each ball by the compiled one-ball flight (no grid kept).

    Parameters
    ----------
    p0, v0, w0 : ndarray, shape (N, 3)
        Start states at time 0 (m, m/s, rad/s), table frame.
    duration, dt : float
        Longest flight and RK4 step (s).

    Returns
    -------
    p : ndarray, shape (N, 3)
        First bounce point (m), NaN where none.
    flying : ndarray of bool, shape (N,)
        The ball's status is ``FLYING`` when the last of the N has bounced or stopped (a ball that
        bounced before may meet the net or the floor until then, as in the joint flight).
    """
    # C-contiguous writable copies (the kernel's one signature)
    p, v, w = (np.array(np.broadcast_to(np.asarray(a, dtype=float), np.shape(v0)), order="C") for a in (p0, v0, w0))
    n, steps = len(v), int(np.ceil(duration / dt - 1e-9))
    P, V, W = np.empty((steps + 1, 3)), np.empty((steps + 1, 3)), np.empty((steps + 1, 3))
    rows, stop = np.empty((max(steps, 1), 17)), np.empty(5)
    out, ends, status = np.full((n, 3), np.nan), np.empty(n, dtype=int), np.empty(n, dtype=int)
    for i in range(n):
        ends[i], nb, status[i] = _fly_one_into(p[i], v[i], w[i], 0.0, steps, dt, params, True, True, None, True,
                                               P, V, W, rows, stop)
        if nb:
            out[i] = rows[0, 2:5]
    last = int(ends.max()) - 1 if n else 0             # the steps the joint flight takes
    for i in np.flatnonzero((status == FLYING) & (ends - 1 < last)):
        status[i] = _fly_one_into(p[i], v[i], w[i], 0.0, last, dt, params, True, True, None, False,
                                  P, V, W, rows, stop)[2]
    return out, status == FLYING


def integrate_free(p, v, w, dt: float, steps: int, params: BallParams = DEFAULT_BALL, stop_z: float | None = None,
                   k_drag=None):
    """Free flight (no table, no net) of N balls on a grid of ``steps`` RK4 steps of ``dt`` (may be < 0).

    The lean inner loop used by the trajectory fits, compiled (:func:`playback.ball._kernels.free_grid`:
    the same numbers as :func:`playback.ball.rk4_step` in :class:`playback.ball.FlightField`).

    Parameters
    ----------
    p, v, w : ndarray, shape (N, 3)
        Start state, table frame (m, m/s, rad/s).
    stop_z : float, optional
        Stop early once every ball is below this height and descending (the grid is truncated).
    k_drag : ndarray, shape (N,), optional
        Per-ball drag constant ``k_d`` (1/m) in place of the one of ``params`` (the parameter fits).

    Returns
    -------
    P, V : ndarray, shape (N, steps + 1, 3)
        Positions and velocities at ``t0 + dt * arange(steps + 1)``.
    """
    shape = np.shape(p)
    p, v, w = (as_rows(a, shape) for a in (p, v, w))
    kd = np.full(len(p), flight_constants(params)[0]) if k_drag is None else \
        as_rows(np.asarray(k_drag, dtype=float).reshape(-1), (len(p),))
    P = np.empty((len(p), steps + 1, 3))
    V = np.empty_like(P)
    m = free_grid(p, v, w, kd, flight_constants(params)[1], np.asarray(params.gravity, dtype=float), float(dt), int(steps),
                  np.nan if stop_z is None else float(stop_z), P, V)
    return P[:, :m], V[:, :m]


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
        field_ = FlightField(np.broadcast_to(w, p.shape), params)
        for _ in range(steps):
            p, v = rk4_step(p, v, field_, h)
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


def plane_crossings(p, v, w, t0, x_plane: float, dt: float, params: BallParams = DEFAULT_BALL, k_drag=None,
                    table: bool = True, bounce_x_max: float | None = None, duration: float = 2.0,
                    max_bounces: int = 10, restitution=None, friction=None):
    """First crossing of the plane ``x = x_plane`` towards -x by N balls, through their table bounces.

    The model of :func:`fly` without the net (RK4 steps of ``dt`` from each ball's start; a bounce is
    located inside its step and the ball restarts from it), compiled
    (:func:`playback.ball._kernels.to_plane`): the predictors' forward flight to the hitting plane.

    Parameters
    ----------
    p, v, w : ndarray, shape (N, 3)
        Start states (m, m/s, rad/s), table frame.
    t0 : float or ndarray, shape (N,)
        Start times (s).
    k_drag, restitution, friction : ndarray, shape (N,), optional
        Per-ball drag constants (1/m), table restitution and friction in place of those of ``params``.
    table : bool
        Model the table bounces.
    bounce_x_max : float, optional
        Only a crossing after a first bounce at ``x <= bounce_x_max`` counts (e.g. the receiver's
        half, ``NET_X``); default: any crossing.
    duration : float
        Longest flight (s) from each start.

    Returns
    -------
    t : ndarray, shape (N,)
        Crossing times (s), NaN where none.
    p, v, w : ndarray, shape (N, 3)
        State at the crossing (NaN where none).
    bounce : dict of ndarray
        The first bounce at ``x <= bounce_x_max`` (any without it): ``t (N,)``, ``p``, ``v_in``,
        ``w_in``, ``v_out``, ``w_out`` (N, 3); NaN where none.
    """
    p, v, w = (np.ascontiguousarray(a, dtype=float) for a in (p, v, w))
    n = len(p)
    kd, km = flight_constants(params)
    per_ball = lambda x, default: np.full(n, default) if x is None else np.ascontiguousarray(x, dtype=float)
    t0 = np.full(n, float(t0)) if np.ndim(t0) == 0 else np.ascontiguousarray(t0, dtype=float)
    cross, bounce = np.empty((n, 10)), np.empty((n, 16))
    to_plane(p, v, w, per_ball(k_drag, kd), per_ball(restitution, params.table_restitution),
             per_ball(friction, params.table_friction), t0, km, np.asarray(params.gravity, float),
             float(dt), float(duration), params.radius, params.mass, params.inertia_factor, float(x_plane),
             np.inf if bounce_x_max is None else float(bounce_x_max), bool(table and bounce_x_max is not None),
             bool(table), int(max_bounces), FLOOR_Z, TABLE_LENGTH / 2, TABLE_WIDTH / 2, cross, bounce)
    b = {"t": bounce[:, 0], "p": bounce[:, 1:4], "v_in": bounce[:, 4:7], "w_in": bounce[:, 7:10],
         "v_out": bounce[:, 10:13], "w_out": bounce[:, 13:16]}
    return cross[:, 0], cross[:, 1:4], cross[:, 4:7], cross[:, 7:10], b
