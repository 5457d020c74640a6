"""StrokePattern: a C2 spline through knot poses of one stroke, and its retargeting.

Frames and units: positions of the paddle origin in the world (table) frame (m); orientations as
``[w, x, y, z]`` quaternions rotating paddle → world; time in s, stroke-relative (the first knot is
at t = 0).

Orientation is interpolated without flips as a cubic spline of *rotation vectors relative to a
reference orientation* ``q_ref`` (the pattern's hitting orientation): a knot orientation ``q`` is
stored as ``r = log(q ⊗ q_ref*)`` (world frame, rad, ``|r| < π``) and the curve is
``q(t) = exp(r(t)) ⊗ q_ref``. Within one stroke the paddle turns much less than 180° away from its
hitting orientation, so ``r(t)`` is smooth and there is no double-cover sign flip. Angular velocity
follows from the left Jacobian of SO(3), ``ω = J_l(r) ṙ`` (world frame).

Each knot carries the pose and its first two time derivatives (velocity and acceleration, linear
and angular). Position and rotation vector are one 6-D piecewise *quintic Hermite* spline (scipy
``BPoly.from_derivatives``; each piece is the fifth-order polynomial that meets the position,
velocity and acceleration at both of its ends, as the paddle path of Matsushima, Hashimoto,
Takeuchi and Miyazaki, "A Learning Approach to Robotic Table Tennis", IEEE Trans. Robotics, 2005),
so the pattern is C2 in time and is clamped at both ends by the initial and final paddle poses with
their velocities and accelerations.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from mocap.base import rotations as quat
from mocap.base import QuinticSpline, Trajectory, exp_times_into, smoothstep_derivatives, step_rotvecs_into

from ._kernels import angular_from_rotvec_into, quintic_values_into, rotvec_from_angular_into

SPLINE_TYPE = "quintic-hermite-c2/rotvec-relative-to-hit"
"""Identifier of the interpolation written into patterns.json."""

KEPT_ROTVEC_ANGLE = 3.0
"""Largest knot rotation-vector angle (rad) up to which a retargeted pattern keeps the features it
was made from (:meth:`StrokePattern.retarget`); beyond it (near π, where the logarithm of the knot
orientation would wrap) they are recomputed from the knots."""


# --------------------------------------------------------------------------- rotation vectors
def to_rotvec(q: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    """Rotation vectors ``r`` with ``q = exp(r) ⊗ q_ref``.

    Parameters
    ----------
    q : ndarray, shape (..., 4)
        Orientations ``[w, x, y, z]`` (paddle → world).
    q_ref : ndarray, shape (4,)
        Reference orientation.

    Returns
    -------
    ndarray, shape (..., 3)
        World-frame rotation vectors (rad), angle in ``[0, π]``.
    """
    q, q_ref = np.asarray(q, dtype=float), np.asarray(q_ref, dtype=float)
    if q.shape == (4,) and q_ref.shape == (4,):
        return _one_rotvec(q, q_ref)
    return quat.log(quat.multiply(q, quat.conjugate(q_ref)))


def _one_rotvec(q: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    """:func:`to_rotvec` of one quaternion (4,), (3,): the compiled ``rotations.log`` of ``q ⊗ q_ref*``
    (:func:`mocap.base.step_rotvecs_into` from ``q_ref`` to ``q`` over 1 s) instead of some twenty
    numpy calls."""
    out = np.empty((1, 3))
    step_rotvecs_into(np.stack([q_ref, q]), 1.0, out)
    return out[0]


def from_rotvec(r: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    """Orientations ``exp(r) ⊗ q_ref``, shape (..., 4), from rotation vectors (..., 3) (unit, ``w ≥ 0``;
    compiled for a stack of vectors (N, 3) and one reference (4,), the same numbers to rounding)."""
    r, q_ref = np.asarray(r, dtype=float), np.asarray(q_ref, dtype=float)
    if r.ndim != 2 or q_ref.shape != (4,):
        return quat.normalize(quat.multiply(quat.exp(r), q_ref))
    out = np.empty((len(r), 4))
    exp_times_into(np.ascontiguousarray(r), np.ascontiguousarray(q_ref), out)
    return out


_EYE3 = np.eye(3)
_EYE3.flags.writeable = False


def left_jacobian(r: np.ndarray) -> np.ndarray:
    """Left Jacobian of SO(3), ``J_l(r)``, shape (..., 3, 3), so that ``ω = J_l(r) ṙ``."""
    r = np.asarray(r, dtype=float)
    theta = np.sqrt(np.add.reduce(r * r, axis=-1))[..., None, None]     # np.linalg.norm's arithmetic
    small = theta < 1e-5
    if small.any():
        th = np.where(small, 1.0, theta)
        a = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(th)) / th**2)
        b = np.where(small, 1.0 / 6.0 - theta**2 / 120.0, (th - np.sin(th)) / th**3)
    else:                                   # the same numbers without the series branch
        a = (1.0 - np.cos(theta)) / theta**2
        b = (theta - np.sin(theta)) / theta**3
    k = quat.skew(r)
    return _EYE3 + a * k + b * (k @ k)


def left_jacobian_rate(r: np.ndarray, rdot: np.ndarray, eps: float = 1e-6, at_r: bool = False):
    """Time derivative of ``J_l(r(t))`` along ``ṙ`` (central difference), shape (..., 3, 3).

    ``at_r``: also ``J_l(r)``, returned first (the three Jacobians in one call, the same numbers).
    """
    r = np.asarray(r, dtype=float)
    rdot = np.asarray(rdot, dtype=float)
    points = (r, r + eps * rdot, r - eps * rdot) if at_r else (r + eps * rdot, r - eps * rdot)
    *j, plus, minus = left_jacobian(np.stack(points))     # elementwise per row: as one call each
    rate = (plus - minus) / (2.0 * eps)
    return (j[0], rate) if at_r else rate


def _knot_rows(*arrays) -> list:
    """The (..., 3) arrays as C-contiguous float (K, 3) rows for the compiled conversions."""
    return [np.ascontiguousarray(np.asarray(a, dtype=float).reshape(-1, 3)) for a in arrays]


def angular_from_rotvec(r, rdot, rddot) -> tuple[np.ndarray, np.ndarray]:
    """World angular velocity ``ω = J_l ṙ`` and acceleration ``α = J_l r̈ + J̇_l ṙ`` (..., 3)
    (``J̇_l`` the central difference of :func:`left_jacobian_rate`; compiled, per knot)."""
    shape = np.shape(r)
    rows = _knot_rows(r, rdot, rddot)
    w, alpha = np.empty_like(rows[0]), np.empty_like(rows[0])
    angular_from_rotvec_into(*rows, w, alpha)
    return w.reshape(shape), alpha.reshape(shape)


def rotvec_from_angular(r, w, alpha) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`angular_from_rotvec`: ``ṙ`` and ``r̈`` (..., 3) from ω, α (world frame)."""
    shape = np.shape(r)
    rows = _knot_rows(r, w, alpha)
    rdot, rddot = np.empty_like(rows[0]), np.empty_like(rows[0])
    rotvec_from_angular_into(*rows, rdot, rddot)
    return rdot.reshape(shape), rddot.reshape(shape)


def hermite5(tk: np.ndarray, y: np.ndarray, dy: np.ndarray, ddy: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Piecewise quintic Hermite interpolation (the StrokePattern spline), vectorised.

    Parameters
    ----------
    tk : ndarray, shape (K,)
        Knot times, increasing.
    y, dy, ddy : ndarray, shape (K, C)
        Values and first and second derivatives at the knots.
    t : ndarray, shape (N,)
        Evaluation times (clipped to the knot span).

    Returns
    -------
    ndarray, shape (N, C)
        Same curve as ``BPoly.from_derivatives(tk, [y, dy, ddy])(t)``, without its per-interval loop.
    """
    return QuinticSpline(tk, y, dy, ddy).evaluate(t, order=0)[0]


def _blend(t: np.ndarray, ta: float, tb: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quintic smoothstep b(t) rising from 0 at ``ta`` to 1 at ``tb`` (zero slope and curvature at
    both ends), and its first two time derivatives; all shape (N,)."""
    return smoothstep_derivatives(t, ta, tb)


def _parse_pose(pose, name: str) -> tuple:
    """``(position (3,) or None, unit quaternion (4,) or None)`` of a retarget pose argument (m,
    ``[w, x, y, z]``, world frame); ValueError naming ``name`` on NaN or inf."""
    if pose is None:
        return None, None
    pos, q = pose
    pos = None if pos is None else np.asarray(pos, dtype=float).reshape(3)
    q = None if q is None else quat.normalize(np.asarray(q, dtype=float).reshape(4))
    if (pos is not None and not np.isfinite(pos).all()) or (q is not None and not np.isfinite(q).all()):
        raise ValueError(f"{name} contains NaN or inf")
    return pos, q


# --------------------------------------------------------------------------- the pattern
@dataclass
class StrokePattern:
    """A stroke as knot states and the C2 quintic Hermite spline through them.

    Attributes
    ----------
    knot_times : ndarray, shape (K,)
        Stroke-relative knot times (s), strictly increasing, ``knot_times[0] == 0``.
    knot_positions : ndarray, shape (K, 3)
        Paddle-origin position at the knots, world frame (m).
    knot_quaternions : ndarray, shape (K, 4)
        Orientation at the knots ``[w, x, y, z]``, paddle → world.
    knot_velocities, knot_accelerations : ndarray, shape (K, 3)
        Paddle-origin velocity (m/s) and acceleration (m/s²), world frame.
    knot_angular_velocities, knot_angular_accelerations : ndarray, shape (K, 3)
        Angular velocity (rad/s) and angular acceleration (rad/s²), world frame.
    hit_knot : int
        Index of the knot at the hitting time (interior).
    t0 : float
        Absolute start time of the demonstration on the recording's clock (s), 0 if synthesised.
    source : str
        Where the pattern comes from (``"stroke 3"``, ``"synthesised (lwr+condition)"``, ...).
    """

    knot_times: np.ndarray
    knot_positions: np.ndarray
    knot_quaternions: np.ndarray
    knot_velocities: np.ndarray
    knot_accelerations: np.ndarray
    knot_angular_velocities: np.ndarray
    knot_angular_accelerations: np.ndarray
    hit_knot: int
    t0: float = 0.0
    source: str = ""

    def __post_init__(self):
        self.knot_times = np.asarray(self.knot_times, dtype=float).reshape(-1)
        k = len(self.knot_times)
        for name in ("knot_positions", "knot_velocities", "knot_accelerations",
                     "knot_angular_velocities", "knot_angular_accelerations"):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != (k, 3):
                raise ValueError(f"StrokePattern.{name} must have shape ({k}, 3), got {value.shape}")
            setattr(self, name, value)
        q = np.asarray(self.knot_quaternions, dtype=float)
        if q.shape != (k, 4):
            raise ValueError(f"StrokePattern.knot_quaternions must have shape ({k}, 4), got {q.shape}")
        self.knot_quaternions = quat.make_continuous(quat.normalize(q))
        self.hit_knot = int(self.hit_knot)
        if k < 3:
            raise ValueError(f"a pattern needs at least 3 knots (start, hit, end), got {k}")
        if not (0 < self.hit_knot < k - 1):
            raise ValueError(f"hit_knot must be an interior knot, got {self.hit_knot} of {k}")
        if np.any(np.diff(self.knot_times) <= 0):
            raise ValueError("knot times must strictly increase")
        if not np.isfinite(np.concatenate([getattr(self, n).reshape(-1) for n in self._ARRAYS])).all():
            raise ValueError("pattern contains NaN or inf")
        self._spline = self._rotvecs = self._features = None

    _ARRAYS = ("knot_times", "knot_positions", "knot_quaternions", "knot_velocities", "knot_accelerations",
               "knot_angular_velocities", "knot_angular_accelerations")

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_features(cls, t: np.ndarray, y: np.ndarray, dy: np.ndarray, ddy: np.ndarray, q_ref: np.ndarray,
                      knot_indices: np.ndarray, hit_index: int, t0: float | None = None,
                      source: str = "") -> "StrokePattern":
        """A pattern through samples ``knot_indices`` of a dense 6-D feature curve.

        Parameters
        ----------
        t : ndarray, shape (N,)
            Sample times (s); shifted so the first knot is at 0.
        y, dy, ddy : ndarray, shape (N, 6)
            ``[p (m), r (rad)]`` with ``q = exp(r) ⊗ q_ref`` (world frame), and their first and
            second time derivatives.
        q_ref : ndarray, shape (4,)
        knot_indices : ndarray of int, shape (K,)
            Increasing sample indices, first 0 and last N-1, ``hit_index`` among them.
        hit_index : int
            Sample index of the hit.
        """
        t = np.asarray(t, dtype=float)
        idx = np.asarray(knot_indices, dtype=int)
        if idx[0] != 0 or idx[-1] != len(t) - 1:
            raise ValueError("knots must include the first and the last sample")
        where = np.flatnonzero(idx == int(hit_index))
        if len(where) != 1:
            raise ValueError("the hit sample must be one of the knots")
        y, dy, ddy = (np.asarray(a, dtype=float)[idx] for a in (y, dy, ddy))
        w, alpha = angular_from_rotvec(y[:, 3:], dy[:, 3:], ddy[:, 3:])
        return cls(t[idx] - t[idx[0]], y[:, :3], from_rotvec(y[:, 3:], q_ref), dy[:, :3], ddy[:, :3], w, alpha,
                   int(where[0]), t0=float(t[0]) if t0 is None else float(t0), source=source)

    @classmethod
    def from_samples(cls, t: np.ndarray, p: np.ndarray, q: np.ndarray, knot_indices: np.ndarray,
                     hit_index: int, t0: float | None = None, source: str = "") -> "StrokePattern":
        """A pattern through samples of a dense stroke; derivatives from cubic splines of the samples.

        Parameters
        ----------
        t : ndarray, shape (N,)
            Sample times (s), increasing.
        p : ndarray, shape (N, 3)
            Positions, world frame (m).
        q : ndarray, shape (N, 4)
            Orientations ``[w, x, y, z]``.
        knot_indices, hit_index
            As in :meth:`from_features`.
        """
        q = quat.make_continuous(np.asarray(q, dtype=float))
        q_ref = q[int(hit_index)]
        y = np.concatenate([np.asarray(p, dtype=float), to_rotvec(q, q_ref)], axis=1)
        s = CubicSpline(t, y)
        return cls.from_features(t, y, s(t, 1), s(t, 2), q_ref, knot_indices, hit_index, t0, source)

    # ------------------------------------------------------------------ properties
    @property
    def duration(self) -> float:
        """Stroke duration (s)."""
        return float(self.knot_times[-1])

    @property
    def hit_time(self) -> float:
        """Stroke-relative hitting time (s)."""
        return float(self.knot_times[self.hit_knot])

    @property
    def n_knots(self) -> int:
        return len(self.knot_times)

    @property
    def reference_quaternion(self) -> np.ndarray:
        """The hitting orientation, reference of the rotation-vector spline, shape (4,)."""
        return self.knot_quaternions[self.hit_knot]

    def pose(self, which: str) -> tuple[np.ndarray, np.ndarray]:
        """``(position (3,), quaternion (4,))`` of the ``"start"``, ``"hit"`` or ``"end"`` knot."""
        i = {"start": 0, "hit": self.hit_knot, "end": self.n_knots - 1}[which]
        return self.knot_positions[i].copy(), self.knot_quaternions[i].copy()

    def knot_rotvecs(self) -> np.ndarray:
        """Knot rotation vectors ``r`` (K, 3) relative to the hitting orientation (:func:`to_rotvec`;
        computed once, like the spline: a pattern's knots are not changed after it is made)."""
        if self._rotvecs is None:
            self._rotvecs = to_rotvec(self.knot_quaternions, self.reference_quaternion)
        return self._rotvecs

    def knot_features(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Knot ``[p, r]`` (K, 6) relative to the hitting orientation and their two time derivatives
        (computed once, or kept from :meth:`retarget`, which made them; read-only)."""
        if self._features is None:
            r = self.knot_rotvecs()
            rdot, rddot = rotvec_from_angular(r, self.knot_angular_velocities, self.knot_angular_accelerations)
            self._keep_features(np.concatenate([self.knot_positions, r], axis=1),
                                np.concatenate([self.knot_velocities, rdot], axis=1),
                                np.concatenate([self.knot_accelerations, rddot], axis=1))
        return self._features

    def keep_rotvecs(self, r: np.ndarray) -> bool:
        """Keep ``r`` (K, 3) as the knot rotation vectors (:meth:`knot_rotvecs`) when the caller made
        the knot orientations from them, ``q = exp(r) ⊗ q_ref`` (they then equal the logarithm of
        the knots to rounding); not when an angle reaches :data:`KEPT_ROTVEC_ANGLE` (the logarithm
        could wrap there). Returns whether they are kept."""
        r = np.asarray(r, dtype=float)
        if not np.sqrt(np.add.reduce(r * r, axis=-1)).max() < KEPT_ROTVEC_ANGLE:
            return False
        self._rotvecs = r
        return True

    def _keep_features(self, y: np.ndarray, dy: np.ndarray, ddy: np.ndarray) -> None:
        """Keep the knot features ``[p, r]`` (K, 6) and their derivatives (read-only from here on)."""
        for a in (y, dy, ddy):
            a.flags.writeable = False
        self._features = (y, dy, ddy)

    # ------------------------------------------------------------------ evaluation
    def _get_spline(self) -> QuinticSpline:
        # the same piecewise quintic as BPoly.from_derivatives(knot_times, [y, dy, ddy]), built and
        # evaluated without scipy's per-interval loops (a new pattern per plan in the rally)
        if self._spline is None:
            y, dy, ddy = self.knot_features()
            self._spline = QuinticSpline(self.knot_times, y, dy, ddy)
        return self._spline

    def evaluate(self, t: np.ndarray, absolute: bool = False) -> Trajectory:
        """The pattern at stroke-relative times ``t`` (s), shape (N,), clipped to [0, duration].

        Velocities and angular velocities are the spline's analytic derivatives (world frame).
        ``absolute=True`` adds :attr:`t0` to the returned times.
        """
        t = np.asarray(t, dtype=float).reshape(-1)
        tc = np.clip(t, 0.0, self.duration)
        y, dy = self._get_spline().evaluate(tc, order=1)
        r = y[:, 3:]
        q = from_rotvec(r, self.reference_quaternion)
        w = (left_jacobian(r) @ dy[:, 3:, None])[..., 0]
        return Trajectory(t + (self.t0 if absolute else 0.0), y[:, :3], q, dy[:, :3], w)

    def poses(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The poses of :meth:`evaluate` at stroke-relative times ``t`` (s), shape (N,), without the
        velocities (the same numbers): positions (N, 3) (m) and orientations ``[w, x, y, z]`` (N, 4),
        world frame."""
        t = np.ascontiguousarray(np.asarray(t, dtype=float).reshape(-1))
        spline = self._get_spline()
        y = np.empty((len(t), 6))
        quintic_values_into(spline.t, spline.h, spline.coef, t, y)     # evaluate(t, order=0), compiled
        return y[:, :3], from_rotvec(y[:, 3:], self.reference_quaternion)

    def derivative(self, t: np.ndarray, order: int = 2) -> np.ndarray:
        """``order``-th time derivative (N, 6) of ``[p, r]`` at stroke-relative times (m, rad, s)."""
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        return self._get_spline().evaluate(t.reshape(-1), order)[order].reshape(t.shape + (6,))

    def acceleration(self, t: np.ndarray) -> np.ndarray:
        """Paddle-origin acceleration (m/s², world frame) at stroke-relative times, (N, 3)."""
        return self.derivative(t, 2)[:, :3]

    def sample(self, rate_hz: float = 200.0, absolute: bool = False) -> Trajectory:
        """The pattern sampled at ``rate_hz``: times ``i / rate_hz`` for ``i = 0 .. ⌊T·rate⌋``.

        The spacing is exactly ``1 / rate_hz`` (5 ms at the default servo rate); a last partial step
        shorter than one period is not sampled. Stroke-relative times from 0 unless ``absolute``.
        """
        rate_hz = float(rate_hz)
        if not np.isfinite(rate_hz) or rate_hz <= 0:
            raise ValueError(f"rate must be a positive number of Hz, got {rate_hz}")
        n = int(np.floor(self.duration * rate_hz + 1e-9))
        return self.evaluate(np.arange(n + 1) / rate_hz, absolute=absolute)

    # ------------------------------------------------------------------ retargeting
    def retarget(self, start_pose=None, hit_pose=None, hit_time: float | None = None,
                 duration: float | None = None, end_pose=None) -> "StrokePattern":
        """A new pattern with the requested start pose, hitting pose, hitting time and duration.

        The shape is kept: knot times are scaled separately before and after the hit (velocities
        divided by the scale, accelerations by its square); the whole stroke is moved rigidly so its
        hit lands on ``hit_pose`` (translation, and rotation of the orientations about the hit);
        knots before the hit additionally get the start correction weighted by ``1 − b(t)``, a quintic
        smoothstep ``b`` from 0 at the start to 1 at the hit (zero slope and curvature at both ends),
        and knots after the hit the end correction weighted by a smoothstep from the hit to the end;
        the blends' derivatives enter the knot velocities and accelerations. The hit is a knot, so
        the new pattern passes exactly through ``hit_pose`` at ``hit_time``; it stays C2.

        Parameters
        ----------
        start_pose, hit_pose, end_pose : (position (3,), quaternion (4,) or None) or None
            World frame (m, ``[w, x, y, z]``). A quaternion of None keeps the pattern's orientation
            there; a pose of None keeps the pattern's pose (after the rigid move to the hit).
        hit_time : float, optional
            Stroke-relative hitting time (s), ``0 < hit_time < duration``.
        duration : float, optional
            New stroke duration (s).
        """
        k, h = self.n_knots, self.hit_knot
        hit_time = self.hit_time if hit_time is None else float(hit_time)
        duration = self.duration if duration is None else float(duration)
        if not (np.isfinite(hit_time) and np.isfinite(duration) and 0.0 < hit_time < duration):
            raise ValueError(f"need 0 < hit_time < duration, got hit_time={hit_time}, duration={duration}")
        pre = np.arange(k) <= h
        scale = np.where(pre, hit_time / self.hit_time,
                         (duration - hit_time) / (self.duration - self.hit_time))
        times = np.where(pre, self.knot_times * scale, hit_time + (self.knot_times - self.hit_time) * scale)
        times[h], times[-1] = hit_time, duration

        # the knot features [p, r] (K, 6) and their derivatives, worked on in place: the columns
        # get the same operations, in the same order, as separate position and rotation arrays
        y, dy, ddy = self.knot_features()
        s1 = scale[:, None]
        y, dy, ddy = y.copy(), dy / s1, ddy / s1 ** 2
        p_s, q_s = _parse_pose(start_pose, "start_pose")
        p_h, q_h = _parse_pose(hit_pose, "hit_pose")
        p_e, q_e = _parse_pose(end_pose, "end_pose")
        # rigid move of the whole stroke onto the hit pose
        q_ref = self.reference_quaternion if q_h is None else q_h
        rot = quat.multiply(q_ref, quat.conjugate(self.reference_quaternion))
        y[:, 3:], dy[:, 3:], ddy[:, 3:] = quat.rotate(rot, np.stack([y[:, 3:], dy[:, 3:], ddy[:, 3:]]))
        if p_h is not None:
            y[:, :3] += p_h - y[h, :3]
        # start / end corrections, blended out towards the hit
        for target_p, target_q, i, end in ((p_s, q_s, 0, False), (p_e, q_e, k - 1, True)):
            if target_p is None and target_q is None:
                continue                    # no correction at this end: its weights are not needed
            if end:
                mask, (w0, w1, w2) = ~pre, _blend(times, hit_time, duration)
            else:
                b0, db0, ddb0 = _blend(times, 0.0, hit_time)
                mask, w0, w1, w2 = pre, 1.0 - b0, -db0, -ddb0
            wgt, dw, ddw = (np.where(mask, c, 0.0)[:, None] for c in (w0, w1, w2))
            for cols, d in ((slice(0, 3), None if target_p is None else target_p - y[i, :3]),
                            (slice(3, 6), None if target_q is None else to_rotvec(target_q, q_ref) - y[i, 3:])):
                if d is not None:
                    y[:, cols] += wgt * d
                    dy[:, cols] += dw * d
                    ddy[:, cols] += ddw * d
        r = y[:, 3:]
        r[h] = 0.0
        w, alpha = angular_from_rotvec(r, dy[:, 3:], ddy[:, 3:])
        q = from_rotvec(r, q_ref)
        q[h] = q_ref
        for target_p, target_q, i in ((p_s, q_s, 0), (p_h, None, h), (p_e, q_e, k - 1)):
            if target_p is not None:
                y[i, :3] = target_p
            if target_q is not None:
                q[i] = target_q
        new = StrokePattern(times, y[:, :3].copy(), q, dy[:, :3].copy(), ddy[:, :3].copy(), w, alpha, h,
                            t0=self.t0, source=(self.source + " retargeted").strip())
        if new.keep_rotvecs(r):
            # the new pattern's spline features are the ones made here: its own (log of its knot
            # orientations, rates back through the left Jacobian) equal them to rounding only
            new._keep_features(y, dy, ddy)
        return new

    # ------------------------------------------------------------------ persistence
    def to_dict(self) -> dict:
        """JSON-ready dict (see docs/patterns-format.md)."""
        return {
            "source": self.source,
            "t0": float(self.t0),
            "duration": self.duration,
            "hit_time": self.hit_time,
            "hit_knot": self.hit_knot,
            "knots": [{"t": float(self.knot_times[i]),
                       "position": self.knot_positions[i].tolist(),
                       "quaternion": self.knot_quaternions[i].tolist(),
                       "velocity": self.knot_velocities[i].tolist(),
                       "acceleration": self.knot_accelerations[i].tolist(),
                       "angular_velocity": self.knot_angular_velocities[i].tolist(),
                       "angular_acceleration": self.knot_angular_accelerations[i].tolist()}
                      for i in range(self.n_knots)],
        }

    @classmethod
    def from_dict(cls, d: dict) -> "StrokePattern":
        """Inverse of :meth:`to_dict` (raises KeyError / ValueError on malformed content)."""
        knots = d["knots"]
        col = lambda key: np.array([kn[key] for kn in knots], dtype=float)
        return cls(col("t"), col("position"), col("quaternion"), col("velocity"), col("acceleration"),
                   col("angular_velocity"), col("angular_acceleration"), int(d["hit_knot"]),
                   t0=float(d.get("t0", 0.0)), source=str(d.get("source", "")))
