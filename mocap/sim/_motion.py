"""Human-like table-tennis stroke kinematics for the simulator (private to :mod:`mocap.sim`).

The paddle motion is a pair of piecewise quintic Hermite splines through via poses:

* position ``p(t)`` of the paddle origin, world (table) frame (m);
* orientation ``q(t) = q_ref ⊗ exp(r(t))`` where ``r(t)`` is a rotation vector (rad, in the body
  frame of the constant reference orientation ``q_ref``).

Each spline segment matches position, first and second derivative at both knots, so the path is
C2 by construction. All derivatives (velocity, acceleration, angular velocity, angular
acceleration) are evaluated analytically from the spline coefficients — the IMU model never uses
finite differences.

A session is a series of strokes separated by rests. One stroke is the knot sequence

``ready (rest pose, v = 0) → backswing → hit (peak speed) → follow-through → next rest pose (v = 0)``

and a rest is a few knots of small random sway around the rest pose. The rest (ready) pose is the
player's neutral stance for the hitting area, drawn afresh for each rest; the stroke adapts to the
ball from the backswing on.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..base import QuinticSpline, Trajectory
from ..base import rotations as quat
from ._imu import ideal_imu


# Power series of c(u) = cos(√u / 2) and s(u) = sin(√u / 2) / √u, u = |r|²: entire functions, so
# exp(r) = [c, s r] and its derivatives are smooth at r = 0 (no special case).
_N_TERMS = 22
_k = np.arange(_N_TERMS)
_fact = np.array([float(np.prod(np.arange(1, n + 1))) for n in range(2 * _N_TERMS + 2)])
_S_COEF = (-1.0) ** _k / (2.0 * 4.0 ** _k * _fact[2 * _k + 1])
_C_COEF = (-1.0) ** _k / (4.0 ** _k * _fact[2 * _k])


def _series(coef, u, deriv=0):
    c = coef.copy()
    for _ in range(deriv):
        c = c[1:] * np.arange(1, len(c))
    return np.polynomial.polynomial.polyval(u, c)


def exp_derivatives(r, dr, ddr):
    """Quaternion ``e = exp(r)`` and its first two time derivatives.

    Parameters
    ----------
    r, dr, ddr : ndarray, shape (N, 3)
        Rotation vector (rad) and its time derivatives.

    Returns
    -------
    e, de, dde : ndarray, shape (N, 4)
    """
    u = np.sum(r * r, axis=1)
    du = 2 * np.sum(r * dr, axis=1)
    ddu = 2 * (np.sum(dr * dr, axis=1) + np.sum(r * ddr, axis=1))
    s, s1, s2 = (_series(_S_COEF, u, d) for d in range(3))
    c = _series(_C_COEF, u)
    c1, c2 = -s / 4, -s1 / 4
    col = lambda z: z[:, None]
    e = np.column_stack([c, col(s) * r])
    de = np.column_stack([c1 * du, col(s1 * du) * r + col(s) * dr])
    dde = np.column_stack([c2 * du ** 2 + c1 * ddu,
                           col(s2 * du ** 2 + s1 * ddu) * r + col(2 * s1 * du) * dr + col(s) * ddr])
    return e, de, dde


class PaddleMotion:
    """A paddle motion known in closed form: a subclass gives :meth:`state`; the true trajectory
    and the exact IMU readings follow from it (the simulator's strokes, the tests' sinusoids)."""

    def state(self, t) -> dict:
        """Exact kinematic state at times ``t`` (s), shape (N,).

        Returns
        -------
        dict of ndarray
            ``p, v, a`` (N, 3): paddle-origin position (m), velocity (m/s), acceleration (m/s²),
            world frame; ``q`` (N, 4) paddle → world; ``w_body``, ``alpha_body`` (N, 3): angular
            velocity (rad/s) and angular acceleration (rad/s²) in the paddle frame; ``w``,
            ``alpha`` (N, 3) the same in the world frame.
        """
        raise NotImplementedError

    def truth(self, t) -> Trajectory:
        """The true paddle trajectory at times ``t``."""
        s = self.state(t)
        return Trajectory(np.asarray(t, float), s["p"], s["q"], s["v"], s["w"])

    def imu(self, t, gravity=(0.0, 0.0, -9.81), imu_position=(0, 0, 0), imu_quaternion=(1, 0, 0, 0)) -> tuple:
        """Exact gyro (rad/s) and specific force (m/s²), sensor frame, each (N, 3), of an IMU at
        ``imu_position`` (paddle frame) mounted with ``imu_quaternion`` (sensor → paddle)."""
        return ideal_imu(self.state(t), np.asarray(gravity, float), imu_position, imu_quaternion)


@dataclass
class Motion(PaddleMotion):
    """A simulated paddle motion (analytic).

    Attributes
    ----------
    position : QuinticSpline
        Paddle origin, world frame (m), D = 3.
    rotation : QuinticSpline
        Rotation vector relative to ``q_ref`` (rad, body frame of ``q_ref``), D = 3.
    q_ref : ndarray, shape (4,)
        Reference orientation, paddle → world.
    strokes : ndarray, shape (S, 2)
        ``[t_start, t_end]`` of each stroke (s): the knot where the stroke motion leaves the rest
        pose and the knot where it arrives at the next rest pose.
    hit_times : ndarray, shape (S,)
        Time of the hit knot of each stroke (s).
    hit_points : ndarray, shape (S, 3)
        Paddle-origin position at the hit (m, world frame).
    duration : float
        Session length (s); the motion is defined on ``[0, duration]``.
    """

    position: QuinticSpline
    rotation: QuinticSpline
    q_ref: np.ndarray
    strokes: np.ndarray
    hit_times: np.ndarray
    hit_points: np.ndarray
    duration: float

    def state(self, t) -> dict:
        """Exact kinematic state at times ``t`` (s) from the splines (see :meth:`PaddleMotion.state`)."""
        p, v, a = self.position.evaluate(t, 2)
        r, dr, ddr = self.rotation.evaluate(t, 2)
        e, de, dde = exp_derivatives(r, dr, ddr)
        q = quat.multiply(self.q_ref, e)
        q = q / np.linalg.norm(q, axis=1, keepdims=True)
        ec = quat.conjugate(e)
        w_body = 2 * quat.multiply(ec, de)[:, 1:]
        alpha_body = 2 * quat.multiply(ec, dde)[:, 1:]
        return {"p": p, "v": v, "a": a, "q": q, "w_body": w_body, "alpha_body": alpha_body,
                "w": quat.rotate(q, w_body), "alpha": quat.rotate(q, alpha_body)}


def _frame_quaternion(y_axis, z_axis) -> np.ndarray:
    """Paddle → world quaternion with paddle y along ``y_axis`` and z along ``z_axis`` (orthogonalised)."""
    z = np.asarray(z_axis, float) / np.linalg.norm(z_axis)
    y = np.asarray(y_axis, float)
    y = y - z * (y @ z)
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    return quat.from_matrix(np.column_stack([x, y, z]))


# Stroke styles for a right-handed player, table frame. Offsets are relative to the hitting point
# (m); rotations are world-frame rotation vectors (deg) applied to the hit orientation.
STYLES = {
    "backhand": dict(
        center=(-0.30, 0.15, 0.25),
        hit_y=(0.15, 0.80, 0.55),        # handle → tip: to the left and up
        hit_z=(-1.0, 0.0, 0.30),         # forehand face towards the player, backhand face closed
        ready=(-0.12, -0.05, -0.03),
        back=(-0.22, 0.26, -0.14),
        follow=(0.20, -0.28, 0.24),
        ready_rot=(0.0, 0.0, 18.0),
        tilt_back=(-12.0, 0.0, 0.0),
        tilt_follow=(18.0, -10.0, 0.0),
        swing_axis=(0.0, 0.25, -1.0),    # forward swing: tip swings from back to front
    ),
    "forehand": dict(
        center=(-0.30, -0.40, 0.25),
        hit_y=(0.20, -0.80, 0.45),       # tip to the right and up
        hit_z=(1.0, 0.0, -0.30),         # forehand face towards the opponent, closed
        ready=(-0.10, 0.15, -0.03),
        back=(-0.30, -0.22, -0.14),
        follow=(0.16, 0.36, 0.30),
        ready_rot=(0.0, 0.0, -15.0),
        tilt_back=(12.0, 0.0, 0.0),
        tilt_follow=(-15.0, 10.0, 0.0),
        swing_axis=(0.0, -0.25, 1.0),
    ),
}

LEVELS = {
    # peak (hit) speed range (m/s), distance scale, forward-swing rotation range (deg)
    "normal": dict(speed=(3.0, 7.5), scale=1.0, swing_deg=(30.0, 60.0)),
    "vigorous": dict(speed=(7.0, 15.0), scale=1.7, swing_deg=(60.0, 125.0)),
}

ADAPT_SIZE = np.array([0.3, 0.0, 0.95])   # a higher, further ball → a larger swing (unit vector)
ADAPT_SPEED = np.array([0.8, 0.0, -0.6])  # a ball met further forward and lower → a faster swing
SWAY_POS = 0.0015      # m, standard deviation of rest sway per axis
SWAY_ROT = np.deg2rad(0.25)  # rad, standard deviation of rest sway per axis
SWAY_STEP = (0.3, 0.6)     # s between sway knots
REST = (0.5, 3.0)            # s, rest between strokes
MAX_STROKE = 1.95            # s, longest stroke (the return is shortened to fit)


def _rest_knots(rng, t0, t1, x0, r0):
    """Sway knots strictly inside ``(t0, t1)`` around rest pose ``(x0, r0)``: times, x, r."""
    times = []
    t = t0 + rng.uniform(*SWAY_STEP)
    while t < t1 - SWAY_STEP[0]:
        times.append(t)
        t += rng.uniform(*SWAY_STEP)
    n = len(times)
    return (np.array(times), x0 + rng.normal(0, SWAY_POS, (n, 3)), r0 + rng.normal(0, SWAY_ROT, (n, 3)))


def _check_motion_arguments(n_strokes, style, level) -> None:
    if style not in STYLES:
        raise ValueError(f"style must be one of {sorted(STYLES)}, got {style!r}")
    if level not in LEVELS:
        raise ValueError(f"level must be one of {sorted(LEVELS)}, got {level!r}")
    if n_strokes < 1:
        raise ValueError("n_strokes must be at least 1")


class _Knots:
    """The knots of a session's position and rotation splines, in time order (zero acceleration)."""

    def __init__(self):
        self.t, self.x, self.v, self.r, self.dr = [], [], [], [], []

    def add(self, t, x, v, r, dr):
        """A knot at ``t``: position ``x``, velocity ``v`` (world), rotation vector ``r`` and its rate ``dr``."""
        self.t.append(t), self.x.append(x), self.v.append(v), self.r.append(r), self.dr.append(dr)

    def rest(self, rng, t0, t1, x0, r0):
        """The sway knots of a rest at ``x0``, ``r0`` between ``t0`` and ``t1`` (exclusive)."""
        tt, xx, rr = _rest_knots(rng, t0, t1, x0, r0)
        all_t = np.concatenate([[t0], tt, [t1]])
        all_x = np.vstack([x0, xx, x0])
        all_r = np.vstack([r0, rr, r0])
        for i in range(1, len(all_t) - 1):         # knot slope: half the central difference (rounder sway)
            dt = all_t[i + 1] - all_t[i - 1]
            self.add(all_t[i], all_x[i], (all_x[i + 1] - all_x[i - 1]) / dt * 0.5,
                     all_r[i], (all_r[i + 1] - all_r[i - 1]) / dt * 0.5)

    def splines(self) -> tuple:
        """The position and rotation :class:`mocap.base.QuinticSpline`."""
        t = np.array(self.t)
        zeros = np.zeros((len(t), 3))
        return (QuinticSpline(t, np.array(self.x), np.array(self.v), zeros),
                QuinticSpline(t, np.array(self.r), np.array(self.dr), zeros))


def generate_motion(rng: np.random.Generator, n_strokes: int, style: str = "backhand",
                    level: str = "normal", hit_center=None, hit_spread: float = 0.03,
                    level_overrides: dict | None = None) -> Motion:
    """Draw a session of ``n_strokes`` strokes with rests in between.

    Parameters
    ----------
    rng : numpy Generator
    n_strokes : int
    style : {"backhand", "forehand"}
    level : {"normal", "vigorous"}
    hit_center : array-like (3,), optional
        Centre of the hitting area (m, world frame); default per style.
    hit_spread : float
        Standard deviation of the hitting point per axis (m); clipped at ±2.5 σ.
    level_overrides : dict, optional
        Entries replacing those of ``LEVELS[level]`` (a player's stroke size and speed,
        :class:`mocap.sim.Player`).
    """
    _check_motion_arguments(n_strokes, style, level)
    S, L = STYLES[style], {**LEVELS[level], **(level_overrides or {})}
    center = np.asarray(S["center"] if hit_center is None else hit_center, dtype=float)
    q_ref = _frame_quaternion(S["hit_y"], S["hit_z"])
    axis = np.asarray(S["swing_axis"], float)
    axis /= np.linalg.norm(axis)
    rot_ref = lambda q: quat.log(quat.multiply(quat.conjugate(q_ref), q))   # world q → r

    def world_rot(deg, q):
        return quat.multiply(quat.exp(np.deg2rad(np.asarray(deg, float))), q)

    knots = _Knots()

    def ready_pose():
        # the ready pose is the player's neutral stance for the hitting area, not for the next ball:
        # a stroke returns to it before the opponent has played the ball the next stroke meets
        x = center + np.asarray(S["ready"]) + rng.normal(0, 0.005, 3)
        q = world_rot(np.asarray(S["ready_rot"]) + rng.normal(0, 1.5, 3), q_ref)
        return x, rot_ref(q)

    hits = center + np.clip(rng.normal(0, hit_spread, (n_strokes, 3)), -2.5 * hit_spread, 2.5 * hit_spread)
    q_hits = quat.multiply(quat.exp(rng.normal(0, np.deg2rad(4.0), (n_strokes, 3))), q_ref)
    t = 0.0
    x_rest, r_rest = ready_pose()
    knots.add(t, x_rest, np.zeros(3), r_rest, np.zeros(3))
    t_rest = rng.uniform(1.0, 1.5)
    strokes, hit_times = [], []
    for i in range(n_strokes):
        knots.rest(rng, t, t + t_rest, x_rest, r_rest)
        t += t_rest
        t_start = t
        knots.add(t, x_rest, np.zeros(3), r_rest, np.zeros(3))
        hit, q_hit = hits[i], q_hits[i]
        # The player adapts the stroke to the ball: where it is met, relative to the centre of the
        # hitting area, sets the swing's size, speed and timing; what is left is the small
        # variation between repetitions of the same stroke.
        u = (hit - center) / max(hit_spread, 1e-9)               # offset in spreads, |u| ≲ 2.5
        a = float(np.clip(0.4 * (u @ ADAPT_SIZE) + rng.normal(0, 0.1), -1.0, 1.0))
        sc = L["scale"] * (1.0 + 0.12 * a)
        back = hit + sc * np.asarray(S["back"]) - 0.5 * (hit - center) + rng.normal(0, 0.004, 3)
        follow = hit + sc * np.asarray(S["follow"]) + 0.4 * (hit - center) + rng.normal(0, 0.004, 3)
        lo, hi = L["speed"]
        speed = 0.5 * (lo + hi) + 0.5 * (hi - lo) * float(
            np.clip(0.4 * (u @ ADAPT_SPEED) + rng.normal(0, 0.1), -1.0, 1.0))
        d_f, d_ft = np.linalg.norm(hit - back), np.linalg.norm(follow - hit)
        h_f, h_ft = 2 * d_f / speed, 2 * d_ft / speed          # smoothstep speed profile durations
        direction = (follow - back) / np.linalg.norm(follow - back)
        # Angular: the face turns about the swing axis, peak rate at the hit.
        lo, hi = L["swing_deg"]
        swing = np.deg2rad(0.5 * (lo + hi) + 0.5 * (hi - lo) * float(np.clip(a + rng.normal(0, 0.1), -1, 1)))
        omega = 2 * swing / h_f                                  # rad/s at the hit
        q_back = world_rot(np.rad2deg(-axis * swing) + np.asarray(S["tilt_back"]) * sc, q_hit)
        q_follow = world_rot(np.rad2deg(axis * omega * h_ft / 2) + np.asarray(S["tilt_follow"]) * sc, q_hit)
        r_hit = rot_ref(q_hit)
        dr_hit = quat.rotate_inverse(q_hit, axis * omega)        # ≈ body rate (r_hit is small)
        # backswing: the paddle keeps drifting sideways / downwards while it reverses (no full stop)
        lateral = np.cross(direction, [0.0, 0.0, 1.0])
        lateral = np.cross(lateral, direction)
        lateral *= -(0.35 + 0.1 * a + rng.normal(0, 0.02)) / np.linalg.norm(lateral)
        t_back = t + (0.45 + 0.08 * a + rng.normal(0, 0.015)) * sc ** 0.25
        knots.add(t_back, back, lateral, rot_ref(q_back), np.zeros(3))
        t_hit = t_back + h_f
        knots.add(t_hit, hit, direction * speed, r_hit, dr_hit)
        t_follow = t_hit + h_ft
        x_next, r_next = ready_pose()
        back_dir = (x_next - follow) / np.linalg.norm(x_next - follow)
        knots.add(t_follow, follow, back_dir * (0.3 + 0.05 * a + rng.normal(0, 0.01)), rot_ref(q_follow), np.zeros(3))
        t_return = (0.65 + 0.1 * a + rng.normal(0, 0.02)) * sc ** 0.25
        t = t_follow + min(t_return, max(0.4, MAX_STROKE - (t_follow - t_start)))
        knots.add(t, x_next, np.zeros(3), r_next, np.zeros(3))
        strokes.append((t_start, t))
        hit_times.append(t_hit)
        x_rest, r_rest = x_next, r_next
        t_rest = rng.uniform(*REST)
    t_rest = rng.uniform(1.0, 1.5)
    knots.rest(rng, t, t + t_rest, x_rest, r_rest)
    t += t_rest
    knots.add(t, x_rest, np.zeros(3), r_rest, np.zeros(3))
    position, rotation = knots.splines()
    return Motion(position, rotation, q_ref, np.array(strokes), np.array(hit_times), hits, float(t))
