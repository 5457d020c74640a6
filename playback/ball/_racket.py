"""Racket parameters: paddle orientation and velocity at impact that return the ball to a target.

Table frame as in :mod:`playback.ball`; the opponent's court is ``x > 1.37`` m. Two steps:

1. **Racket parameter equations** of Li, Wu, Lou, Kühnlenz & Ravn (2012), *Ping-Pong Robotics
   with High-Speed Vision System* (:func:`ballistic_return`, :func:`frictionless_racket`): with gravity only, the outgoing velocity that crosses the net plane at a chosen height and lands
   on the target has a closed form; for a frictionless impact the paddle normal is along the
   velocity change ``v_out - v_in`` and the paddle's normal speed is
   ``(v_out·n + e v_in·n) / (1 + e)``.
2. **Inverse of the full ball model** (:func:`solve_racket`): Newton's method on the paddle normal
   (two angles) and, optionally, the paddle speed, through the impact model of
   :class:`PaddleModel` (restitution and Coulomb friction with spin, :func:`playback.ball.impact`)
   and the return flight with drag and Magnus force, starting from step 1's answer.

:class:`PaddleModel` can be fitted to observed impacts (e.g. pybullet's): map 2 of Matsushima,
Hashimoto, Takeuchi & Miyazaki (2005), *A Learning Approach to Robotic Table Tennis*, the ball
velocity change at the paddle.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.linalg import _umath_linalg

from ._flight import (DEFAULT_BALL, FLYING, NET_HALF_SPAN, NET_HEIGHT, NET_X, TABLE_LENGTH, TABLE_WIDTH, BallParams,
                      as_rows, flight_constants, impact)
from ._crossings import free_crossings
from ._impact import impact_rows
from ._kernels import crossing_fraction1, free_grid, hermite_one, rk4_one
from ._fly import crosses_net, fly, integrate_free


@dataclass
class PaddleModel:
    """Ball-paddle impact: normal restitution and Coulomb friction (thin-shell ball).

    Parameters
    ----------
    restitution : float
        Normal coefficient of restitution of the relative velocity.
    friction : float
        Coulomb friction coefficient ball-rubber.
    params : BallParams
        The ball.
    """

    restitution: float = 0.84
    friction: float = 0.30
    params: BallParams = field(default_factory=lambda: DEFAULT_BALL)

    def outgoing(self, v_in, w_in, normal, v_paddle):
        """Ball velocity and spin after the impact.

        Parameters
        ----------
        v_in, w_in : ndarray, shape (N, 3)
            Ball velocity (m/s) and spin (rad/s) before, table frame.
        normal : ndarray, shape (N, 3)
            Unit normal of the hitting face, pointing towards the incoming ball.
        v_paddle : ndarray, shape (N, 3)
            Paddle velocity at the contact point (m/s).

        Returns
        -------
        v_out, w_out : ndarray, shape (N, 3)
        """
        restitution, friction = self.coefficients
        return impact(v_in, w_in, normal, restitution, friction, surface_velocity=v_paddle, params=self.params)

    @property
    def coefficients(self) -> tuple[float, float]:
        """``(restitution, friction)`` the model uses: the fitted ``restitution_``, ``friction_``
        after :meth:`fit`, else the parameters."""
        return (getattr(self, "restitution_", self.restitution), getattr(self, "friction_", self.friction))

    def fit(self, v_in, w_in, normal, v_paddle, v_out) -> "PaddleModel":
        """Fit ``restitution`` and ``friction`` to observed impacts (all arrays shape (N, 3)).

        The restitution is the least-squares ratio of the relative normal velocities; the friction
        minimises the tangential velocity residual over a grid of values. Sets ``restitution_`` and
        ``friction_``, which :meth:`outgoing` uses from then on; the parameters ``restitution`` and
        ``friction`` stay as given (scikit-learn convention).
        """
        v_in, w_in, normal, v_paddle, v_out = (np.atleast_2d(np.asarray(a, float))
                                               for a in (v_in, w_in, normal, v_paddle, v_out))
        vn_in = np.sum((v_in - v_paddle) * normal, axis=1)
        vn_out = np.sum((v_out - v_paddle) * normal, axis=1)
        restitution = float(-np.sum(vn_in * vn_out) / np.sum(vn_in * vn_in))
        grid = np.linspace(0.0, 1.5, 151)
        cost = []
        for mu in grid:
            vo, _ = impact(v_in, w_in, normal, restitution, mu, surface_velocity=v_paddle, params=self.params)
            cost.append(np.sum((vo - v_out) ** 2))
        self.restitution_ = restitution
        self.friction_ = float(grid[int(np.argmin(cost))])
        return self


def ballistic_return(p_hit, target, net_height: float = 0.30, params: BallParams = DEFAULT_BALL):
    """Li et al. (2012)'s outgoing velocity: gravity-only flight over the net at ``net_height`` to ``target``.

    Parameters
    ----------
    p_hit : ndarray, shape (3,)
        Ball centre at the hit (m), table frame (``x < NET_X``).
    target : (float, float)
        Landing point (x, y) on the opponent's court (m).
    net_height : float
        Ball-centre height (m) when crossing the net plane ``x = 1.37``.

    Returns
    -------
    ndarray, shape (3,)
        Outgoing velocity (m/s), table frame.
    """
    g = -params.gravity[2]
    x0, y0, z0 = p_hit
    D = target[0] - x0
    alpha = (NET_X - x0) / D
    tl2 = 2 * (net_height - z0 - alpha * (params.radius - z0)) / (g * alpha * (1 - alpha))
    if tl2 <= 0:
        raise ValueError("net height below the straight line from the hit to the target")
    tl = np.sqrt(tl2)
    return np.array([D / tl, (target[1] - y0) / tl, (params.radius - z0 + 0.5 * g * tl2) / tl])


def frictionless_racket(v_in, v_out, restitution: float):
    """Frictionless racket parameters: unit normal (3,) along ``v_out - v_in`` and normal paddle speed."""
    d = np.asarray(v_out, float) - np.asarray(v_in, float)
    n = d / np.linalg.norm(d)
    speed = (np.dot(v_out, n) + restitution * np.dot(v_in, n)) / (1 + restitution)
    return n, float(speed)


PLAN_DT = 0.05
"""RK4 step (s) of the racket solve's return flights. The return flights are smooth (drag time
constant ~1.5 s), so this step lands within 1 um of the 1 ms integration (checked by
``tests/playback/test_racket.py``); the cost of a flight is its number of steps."""


def virtual_landing(p_hit, v_out, w_out, params: BallParams = DEFAULT_BALL, dt: float = PLAN_DT,
                    return_grid: bool = False):
    """Where returned balls come down to the table plane, ignoring the net and the table's edges.

    A continuous function of the outgoing state (for Newton's method), unlike the real landing.

    Parameters
    ----------
    p_hit : ndarray, shape (3,) or (N, 3)
    v_out, w_out : ndarray, shape (N, 3)
        Ball state just after the hit (m, m/s, rad/s), table frame.
    dt : float
        RK4 step (s).
    return_grid : bool
        Also return the integrated free flights (for :func:`return_landing`).

    Returns
    -------
    land : ndarray, shape (N, 2)
        (x, y) of the first descent of the ball centre to height r (m); NaN if not within 1.5 s.
    z_net : ndarray, shape (N,)
        Ball-centre height at the net plane (m).
    P, V : ndarray, shape (N, T, 3)
        Only with ``return_grid``: positions and velocities at ``dt * arange(T)`` (table frame),
        until every ball is below height r and descending (or 1.5 s).
    """
    v_out = np.atleast_2d(v_out)
    # writable C copies: a read-only broadcast view would make numba compile the integrators again
    p = np.array(np.broadcast_to(np.asarray(p_hit, float), v_out.shape))
    w = np.array(np.broadcast_to(np.asarray(w_out, float), v_out.shape))
    steps = int(1.5 / dt)
    out = _landing_rows(p, as_rows(v_out, v_out.shape), w, np.full(len(p), flight_constants(params)[0]), params, dt,
                        steps, dt * np.arange(steps + 1), _landing_planes(params))
    return out if return_grid else out[:2]


def _landing_planes(params: BallParams) -> np.ndarray:
    """The planes (2, 3) that :func:`virtual_landing` crosses, rows ``(value, direction, axis)`` of
    :func:`playback.ball._crossings.free_crossings`: the descent to height r, the net plane."""
    return np.array(((params.radius, -1, 2), (NET_X, +1, 0)), dtype=float)


def _landing_rows(p, v, w, kd, params: BallParams, dt: float, steps: int, t, planes) -> tuple:
    """:func:`virtual_landing` (with the grid) of writable C rows ``p, v, w`` (N, 3) and drag constants
    ``kd`` (N,), by the compiled integration and crossings directly (the numbers of
    :func:`~playback.ball.integrate_free` and of :meth:`playback.ball.Flight.crossing`'s arithmetic, in
    :func:`~playback.ball._crossings.free_crossings`, without their argument handling); ``t`` =
    ``dt * arange(steps + 1)`` and ``planes`` (:func:`_landing_planes`) made by the caller, once."""
    P = np.empty((len(p), steps + 1, 3))
    V = np.empty_like(P)
    m = free_grid(p, v, w, kd, flight_constants(params)[1], np.asarray(params.gravity, dtype=float), float(dt),
                  int(steps), float(params.radius), P, V)
    if m < steps + 1:
        P, V = np.ascontiguousarray(P[:, :m]), np.ascontiguousarray(V[:, :m])
    out = np.empty((2, len(P), 3))
    free_crossings(t[:m], P, V, planes, out)
    return out[0, :, :2], out[1, :, 2], P, V


def return_flight(p_hit, v_out, w_out, params: BallParams = DEFAULT_BALL, dt: float = 0.01):
    """Landing of returned balls on the opponent's side.

    Parameters
    ----------
    p_hit : ndarray, shape (N, 3) or (3,)
    v_out, w_out : ndarray, shape (N, 3)
        Ball state just after the hit, table frame.

    Returns
    -------
    land : ndarray, shape (N, 2)
        First bounce (x, y) on the table at ``x > NET_X`` (NaN if none: net, out, short).
    z_net : ndarray, shape (N,)
        Ball-centre height when crossing the net plane (NaN if it does not reach it).
    t_land : ndarray, shape (N,)
        Flight time to the landing (s).
    """
    v_out = np.atleast_2d(v_out)
    p = np.broadcast_to(np.asarray(p_hit, float), v_out.shape)
    fl = fly(p, v_out, w_out, 2.0, dt=dt, params=params, until_bounce=True)
    tb, pb = fl.first_bounce()
    land = pb[:, :2].copy()
    bad = ~(pb[:, 0] > NET_X) | (fl.status != FLYING)
    land[bad] = np.nan
    tn, pn, _ = fl.crossing(NET_X, direction=+1)
    return land, pn[:, 2], np.where(bad, np.nan, tb)


def return_landing(p_hit, v_out, w_out, params: BallParams = DEFAULT_BALL, dt: float = PLAN_DT, grid=None):
    """``return_flight(...)[0]`` of one ball, from the lean free-flight integration.

    Before its first table contact the ball flies free, so :func:`playback.ball.integrate_free`
    (the same RK4 steps as :func:`playback.ball.fly`) gives the same grid; the step holding the
    contact, the net test of each step before it and the contact point are computed as
    :func:`~playback.ball.fly` does (the same numbers). Where the two are not certain to agree
    (the net plane crossed in the contact step, no contact within the grid, a start below the
    table height) this falls back to :func:`return_flight`.

    Parameters
    ----------
    p_hit, v_out, w_out : ndarray, shape (3,)
        Ball state just after the hit (m, m/s, rad/s), table frame.
    dt : float
        RK4 step (s).
    grid : (ndarray, ndarray), optional
        The ball's free flight already integrated from this state at step ``dt``: positions and
        velocities ``(T, 3)`` at ``dt * arange(T)`` (e.g. a row of :func:`virtual_landing`'s grid,
        which may run past the descent); default: integrated here (up to 2 s).

    Returns
    -------
    ndarray, shape (2,)
        Landing (x, y) on the opponent's court (m), NaN if none.
    """
    r = params.radius
    p0, v0, w0 = (np.array(a, dtype=float).reshape(3) for a in (p_hit, v_out, w_out))
    if grid is None:
        steps = int(np.ceil(2.0 / dt - 1e-9))
        P, V = integrate_free(p0[None], v0[None], w0[None], dt, steps, params, stop_z=r)
        P, V = P[0], V[0]
    else:
        # cut where integrate_free(stop_z=r) of this ball alone would have stopped
        P, V = grid
        down = np.flatnonzero((P[1:, 2] < r) & (V[1:, 2] < 0))
        if len(down):
            P, V = P[:down[0] + 2], V[:down[0] + 2]
    k = len(P) - 2                                  # the step [k, k + 1] ends below r, descending
    net_steps = np.flatnonzero(crosses_net(P[:-1], P[1:]))
    if p0[2] < r or not (P[-1, 2] < r and V[-1, 2] < 0) or np.any(net_steps >= k):
        return return_flight(p_hit, np.reshape(v_out, (1, 3)), np.reshape(w_out, (1, 3)), params, dt)[0][0]
    # the net test of fly() for every crossing and the contact point, step by step with the compiled
    # scalar kernels of net_crossing, crossing_fraction and rk4_step (the same numbers)
    P, V = np.ascontiguousarray(P, dtype=float), np.ascontiguousarray(V, dtype=float)
    pc, vc = np.empty(3), np.empty(3)
    for j in net_steps:
        s = crossing_fraction1(P[j, 0] - NET_X, V[j, 0], P[j + 1, 0] - NET_X, V[j + 1, 0], dt)
        hermite_one(P[j], V[j], P[j + 1], V[j + 1], dt, s, pc, vc)
        if pc[2] < NET_HEIGHT + r and abs(pc[1]) < NET_HALF_SPAN and pc[2] > -r:
            return np.full(2, np.nan)
    s = crossing_fraction1(P[k, 2] - r, V[k, 2], P[k + 1, 2] - r, V[k + 1, 2], dt)
    kd, km = flight_constants(params)
    rk4_one(P[k], V[k], w0, kd, km, np.asarray(params.gravity, dtype=float), s * dt, pc, vc)
    if not (pc[0] > NET_X and pc[0] <= TABLE_LENGTH and abs(pc[1]) <= TABLE_WIDTH / 2):
        return np.full(2, np.nan)                   # no table contact (floor) or on our side
    return pc[:2].copy()


def _normal_from_angles(a):
    """Unit normals (N, 3) from (azimuth, elevation) angles (N, 2)."""
    az, el = a[:, 0], a[:, 1]
    n = np.empty((len(a), 3))
    ce = np.cos(el)
    np.multiply(ce, np.cos(az), out=n[:, 0])
    np.multiply(ce, np.sin(az), out=n[:, 1])
    np.sin(el, out=n[:, 2])
    return n


@dataclass
class RacketSolution:
    """Racket parameters at impact.

    Attributes
    ----------
    normal : ndarray, shape (3,)
        Unit normal of the hitting face (table frame), pointing towards the opponent.
    v_paddle : ndarray, shape (3,)
        Paddle velocity at impact (m/s).
    v_out, w_out : ndarray, shape (3,)
        Predicted ball velocity and spin after the impact.
    landing : ndarray, shape (2,)
        Predicted landing point (m); NaN if the ball would not land on the opponent's court.
    error : float
        Distance (m) from the predicted landing to the target.
    """

    normal: np.ndarray
    v_paddle: np.ndarray
    v_out: np.ndarray
    w_out: np.ndarray
    landing: np.ndarray
    error: float


def solve_racket(p_hit, v_in, w_in, target, model: PaddleModel | None = None, paddle_velocity=None,
                 paddle_direction=None, net_height: float = 0.30, iterations: int = 8,
                 params: BallParams = DEFAULT_BALL, initial: "RacketSolution | None" = None,
                 tolerance: float = 5e-4) -> RacketSolution:
    """Paddle normal (and speed) that send the ball from ``p_hit`` to ``target``.

    Parameters
    ----------
    p_hit, v_in, w_in : ndarray, shape (3,)
        Predicted ball position (m), velocity (m/s) and spin (rad/s) at the hit, table frame
        (NaN spin is taken as zero).
    target : (float, float)
        Landing point on the opponent's court (m).
    model : PaddleModel
    paddle_velocity : ndarray, shape (3,), optional
        If given, the paddle velocity is fixed and only the normal is solved (2 equations: landing
        x, y).
    paddle_direction : ndarray, shape (3,), or callable, optional
        Otherwise the paddle moves along this direction (a callable: a function of the candidate
        unit normal (3,) returning the direction; default: along the normal) with a speed
        solved together with the normal so that the ball also crosses the net at ``net_height``
        (3 equations).
    net_height : float
        Ball-centre height at the net plane (m) for the speed solve.
    initial : RacketSolution, optional
        Start Newton's method from this solution (e.g. the previous re-plan's) instead of the
        frictionless one of Li et al. (2012).
    tolerance : float
        Stop when every residual is below this (m).

    Returns
    -------
    RacketSolution
    """
    model = model or PaddleModel(params=params)
    p_hit, v_in = np.asarray(p_hit, float), np.asarray(v_in, float)
    w_in = np.asarray(w_in, float)
    w_in = w_in if np.isfinite(w_in).all() else np.nan_to_num(w_in)
    target = np.asarray(target, float)
    v_ball = ballistic_return(p_hit, target, net_height, params)
    n0, s0 = frictionless_racket(v_in, v_ball, model.coefficients[0])
    fixed = paddle_velocity is not None
    if paddle_direction is None:
        direction = None                            # along the normal
    elif callable(paddle_direction):
        direction = paddle_direction
    else:
        u = np.asarray(paddle_direction, float) / np.linalg.norm(paddle_direction)
        direction = lambda n: u
    along = (lambda n: n) if direction is None else direction
    s0 = s0 / max(np.dot(along(n0), n0), 0.2)
    if initial is not None:
        n0 = initial.normal
        s0 = float(np.linalg.norm(initial.v_paddle)) / max(np.dot(along(n0), n0), 0.2)
    x = np.array([np.arctan2(n0[1], n0[0]), np.arcsin(np.clip(n0[2], -1, 1))] + ([] if fixed else [s0]))
    problem = _ReturnProblem(p_hit, v_in, w_in, target, model, params, net_height,
                             None if not fixed else np.asarray(paddle_velocity, float), direction)
    best = _newton(problem, x, iterations, tolerance)
    land = return_landing(p_hit, best.v_out, best.w_out, params, grid=best.grid)
    err = float(np.linalg.norm(land - target)) if np.isfinite(land).all() else float("nan")
    return RacketSolution(best.normal, best.v_paddle, best.v_out, best.w_out, land, err)


@dataclass
class _Candidate:
    """Racket parameters of one candidate: face normal, paddle velocity, the ball's outgoing velocity
    and spin (3,) (table frame) and its free return flight ``grid`` ((T, 3), (T, 3))."""

    normal: np.ndarray
    v_paddle: np.ndarray
    v_out: np.ndarray
    w_out: np.ndarray
    grid: tuple


@dataclass
class _Candidates:
    """M candidates evaluated together: the residuals (M, equations) and their racket parameters."""

    residual: np.ndarray
    normal: np.ndarray
    v_paddle: np.ndarray
    v_out: np.ndarray
    w_out: np.ndarray
    P: np.ndarray
    V: np.ndarray

    def pick(self, j: int) -> _Candidate:
        return _Candidate(self.normal[j], self.v_paddle[j], self.v_out[j], self.w_out[j], (self.P[j], self.V[j]))


@dataclass
class _ReturnProblem:
    """The equations :func:`solve_racket` solves: the virtual landing (x, y) at ``target`` and, when
    the paddle speed is unknown (``paddle_velocity`` None), the ball-centre height ``net_height`` at
    the net plane. Unknowns: the face normal's azimuth and elevation (rad) and the paddle speed (m/s)."""

    p_hit: np.ndarray
    v_in: np.ndarray
    w_in: np.ndarray
    target: np.ndarray
    model: PaddleModel
    params: BallParams
    net_height: float
    paddle_velocity: np.ndarray | None
    direction: object                               # callable(normal) -> paddle direction, or None: the normal

    def __post_init__(self):
        steps = int(1.5 / PLAN_DT)
        self._grid = (steps, PLAN_DT * np.arange(steps + 1), _landing_planes(self.params))
        self._rows = (np.empty((0, 3)),)            # the kernels' constant input rows (_constant_rows)

    def _constant_rows(self, k: int) -> tuple:
        """Writable C rows of the inputs that no candidate changes, for a batch of ``k``: the incoming
        velocity and spin, the hit point (k, 3), restitution, friction and drag constant (k,) (views
        of rows made once for the largest batch of a Newton step, the candidates and their probes)."""
        rows = self._rows
        if len(rows[0]) < k:
            vectors, scalars = np.empty((3, max(k, 6), 3)), np.empty((3, max(k, 6)))
            vectors[:] = np.stack([self.v_in, self.w_in, self.p_hit])[:, None, :]
            scalars[:] = np.array(self.model.coefficients + (flight_constants(self.params)[0],), dtype=float)[:, None]
            self._rows = rows = tuple(vectors) + tuple(scalars)
        return tuple(a[:k] for a in rows)

    def evaluate(self, xs: np.ndarray) -> _Candidates:
        """The M candidates ``xs`` (M, 2 or 3), their flights integrated together (the compiled impact,
        flight and crossings called directly: the numbers of :meth:`PaddleModel.outgoing` and
        :func:`virtual_landing`)."""
        n = _normal_from_angles(xs[:, :2])
        if self.paddle_velocity is not None:
            vp = as_rows(self.paddle_velocity, n.shape)
        else:
            vp = xs[:, 2:3] * (n if self.direction is None else np.array([self.direction(ni) for ni in n]))
        k = len(xs)
        v_in, w_in, p, e, mu, kd = self._constant_rows(k)
        if type(self.model).outgoing is PaddleModel.outgoing:
            vo, wo = np.empty((k, 3)), np.empty((k, 3))
            mp = self.model.params
            impact_rows(v_in, w_in, n, vp, e, mu, float(mp.mass), float(mp.radius), float(mp.inertia_factor), vo, wo)
        else:
            vo, wo = (as_rows(a, (k, 3)) for a in self.model.outgoing(v_in, w_in, n, vp))
        land, z_net, P, V = _landing_rows(p, vo, wo, kd, self.params, PLAN_DT, *self._grid)
        f = land - self.target
        if self.paddle_velocity is None:
            f = np.column_stack([f, z_net - self.net_height])
        return _Candidates(f, n, vp, vo, wo, P, V)


def _lstsq(J: np.ndarray, f: np.ndarray) -> np.ndarray:
    """``np.linalg.lstsq(J, f, rcond=None)[0]`` for a (m, k) ``J`` and (m,) ``f``: the same LAPACK
    call (gelsd, rcond = eps max(m, k)) without numpy's argument handling (~30 us of a Newton step);
    numpy's own call where the result is not finite (it raises as before)."""
    rcond = np.finfo(float).eps * max(J.shape)
    x = _umath_linalg.lstsq(J, f[:, None], rcond, signature="ddd->ddid")[0][:, 0]
    return x if np.isfinite(x).all() else np.linalg.lstsq(J, f, rcond=None)[0]


def _norm(f: np.ndarray) -> float:
    """``np.linalg.norm`` of a 1-D float array, as numpy computes it: sqrt(f · f)."""
    return math.sqrt(f.dot(f))


def _newton(problem: _ReturnProblem, x: np.ndarray, iterations: int, tolerance: float) -> _Candidate:
    """Newton's method with a finite-difference Jacobian and a backtracking line search from ``x``;
    returns the last accepted candidate (the start if none is)."""
    eps = np.array([1e-4, 1e-4, 1e-3])[:len(x)]
    probes = np.diag(eps)
    # the start and its finite-difference probes in one flight integration
    ev = problem.evaluate(np.vstack([x, x + probes]))
    f0, cur = ev.residual[0], ev.pick(0)
    J = ((ev.residual[1:] - f0) / eps[:, None]).T if np.isfinite(ev.residual[1:]).all() else None    # (eq, m)
    for _ in range(iterations if J is not None else 0):         # none if a start probe did not land
        if not np.isfinite(f0).all() or np.abs(f0).max() < tolerance:
            break
        if J is None:
            fj = problem.evaluate(x + probes).residual
            if not np.isfinite(fj).all():
                break
            J = ((fj - f0) / eps[:, None]).T                        # (eq, m)
        step = _lstsq(J, f0)
        step = np.clip(step, -0.3, 0.3)
        # backtracking line search (steps 1, 1/2, ..., 1/32), evaluated in batches of three with
        # the finite-difference probes around the full step: one flight integration per Newton
        # iteration when the full step is taken (the usual case), the same iterates as one by one
        accepted = None
        norm0 = _norm(f0)
        for first_step in (0, 3):
            cand = x - step / (2.0 ** np.arange(first_step, first_step + 3))[:, None]
            ev = problem.evaluate(np.vstack([cand, cand[0] + probes]) if first_step == 0 else cand)
            F = ev.residual
            for j in range(3):
                if np.isfinite(F[j]).all() and _norm(F[j]) < norm0:
                    accepted = (first_step + j, j)
                    break
            if accepted is not None:
                break
        if accepted is None:
            break
        halvings, j = accepted
        x, f_new, cur = cand[j], F[j], ev.pick(j)
        if halvings == 0 and np.isfinite(F[3:]).all():
            J = ((F[3:] - f_new) / eps[:, None]).T
        else:
            J = None
        f0 = f_new
    return cur


def on_court(land) -> np.ndarray:
    """Mask (N,) of landing points (N, 2) on the opponent's court."""
    land = np.atleast_2d(land)
    return (land[:, 0] > NET_X) & (land[:, 0] <= TABLE_LENGTH) & (np.abs(land[:, 1]) <= TABLE_WIDTH / 2)
