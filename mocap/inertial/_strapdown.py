"""Strapdown inertial navigation: Lai & Tsay's Eqs. 1–4 ("Stroke motion learning for a
humanoid robotic ping-pong player using a novel motion capture system"), vectorised.

Gyro rates are integrated into orientation (Eq. 1) with a fourth-order Magnus (commutation-
corrected rotation-vector) step per sample interval, the quaternion products are chained with a
parallel prefix scan (``log2 N`` vectorised products instead of a Python loop), specific force is
rotated into the world frame and gravity removed (Eq. 2), then integrated twice (Eqs. 3–4) with a
fourth-order rule (a cubic through four neighbouring samples, integrated exactly by two-point
Gauss–Legendre quadrature). All of it works on non-uniform sample times.

Frames: the IMU sensor frame S (the frame of ``gyro`` and ``accel``), the paddle frame P (pose of S
in P is ``imu_position``, ``imu_quaternion``) and the world frame W (z up).
"""
from __future__ import annotations

import numpy as np

from ..base import rotations as quat
from ..base import Trajectory
from ._preintegration_kernel import lagrange4, magnus_increments

_G1 = 0.5 - np.sqrt(3.0) / 6.0
_G2 = 0.5 + np.sqrt(3.0) / 6.0


def _stencil(n: int) -> np.ndarray:
    """First index of the 4-sample stencil around each of the ``n - 1`` intervals, shape (n-1,)."""
    start = np.arange(n - 1) - 1
    return np.clip(start, 0, max(n - 4, 0))


def _lagrange4(t: np.ndarray, y: np.ndarray, tq: np.ndarray, first: np.ndarray, compiled=True) -> np.ndarray:
    """Cubic Lagrange interpolation of ``y`` (N, D) at ``tq`` (M,) through samples ``first + 0..3``
    (compiled: :func:`mocap.inertial._preintegration_kernel.lagrange4`, same values to rounding)."""
    if compiled:
        out = np.empty((len(tq), y.shape[1]))
        # C-contiguous and writable, so the kernel compiles one signature (not one per layout / read-only flag)
        lagrange4(np.require(t, float, "CW"), np.require(y, float, "CW"), np.require(tq, float, "CW"),
                  np.require(first, np.int64, "CW"), out)
        return out
    idx = first[:, None] + np.arange(4)                      # (M, 4)
    tt = t[idx]                                              # (M, 4)
    w = np.ones_like(tt)
    for j in range(4):
        for m in range(4):
            if m != j:
                w[:, j] *= (tq - tt[:, m]) / (tt[:, j] - tt[:, m])
    return np.einsum("mj,mjd->md", w, y[idx])


def interpolate_cubic(t: np.ndarray, y: np.ndarray, tq: np.ndarray) -> np.ndarray:
    """Cubic Lagrange interpolation of samples ``y (N, D)`` at ``t (N,)`` to times ``tq (M,)``.

    Uses the four samples around each query (linear with fewer than four samples); queries
    outside the span are extrapolated from the end stencils.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    tq = np.asarray(tq, dtype=float)
    if len(t) < 4:
        return np.column_stack([np.interp(tq, t, y[:, k]) for k in range(y.shape[1])])
    first = np.clip(np.searchsorted(t, tq) - 2, 0, len(t) - 4)
    return _lagrange4(t, y, tq, first)


def _interval_gauss_values(t: np.ndarray, y: np.ndarray) -> tuple:
    """Values of ``y`` (N, D) at the two Gauss points of each interval, each (N-1, D).

    With fewer than 4 samples, linear interpolation is used.
    """
    h = np.diff(t)
    g1 = t[:-1] + _G1 * h
    g2 = t[:-1] + _G2 * h
    if len(t) < 4:
        y0, y1 = y[:-1], y[1:]
        return y0 + _G1 * (y1 - y0), y0 + _G2 * (y1 - y0)
    first = _stencil(len(t))
    return _lagrange4(t, y, g1, first), _lagrange4(t, y, g2, first)


def rotation_increments(t: np.ndarray, gyro: np.ndarray) -> np.ndarray:
    """Rotation vector of each sample interval (4th-order Magnus), sensor frame.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Sample times (s), strictly increasing.
    gyro : ndarray, shape (N, 3)
        Angular rate of the sensor frame relative to the world, sensor frame (rad/s).

    Returns
    -------
    ndarray, shape (N-1, 3)
        ``theta_k`` such that ``q_{k+1} = q_k ⊗ exp(theta_k)`` (rad).
    """
    t = np.asarray(t, dtype=float)
    gyro = np.asarray(gyro, dtype=float)
    if len(t) >= 4 and gyro.shape[1:] == (3,):      # compiled, the same arithmetic
        out = np.empty((len(t) - 1, 3))
        magnus_increments(np.require(t, float, "CW"), np.require(gyro, float, "CW"), _stencil(len(t)), _G1, _G2,
                          np.sqrt(3.0) / 12.0, out)       # one signature: C-contiguous, writable
        return out
    h = np.diff(t)[:, None]
    w1, w2 = _interval_gauss_values(t, gyro)
    return 0.5 * h * (w1 + w2) + (np.sqrt(3.0) / 12.0) * h * h * np.cross(w1, w2)


def chain(q0: np.ndarray, increments: np.ndarray) -> np.ndarray:
    """Orientations ``q_k = q0 ⊗ exp(theta_0) ⊗ … ⊗ exp(theta_{k-1})``, shape (N, 4).

    A Hillis–Steele prefix scan: ``ceil(log2 N)`` vectorised quaternion products.

    Parameters
    ----------
    q0 : ndarray, shape (4,)
        Initial orientation (sensor → world).
    increments : ndarray, shape (N-1, 3)
        Body-frame rotation vectors (rad).
    """
    d = quat.exp(np.asarray(increments, dtype=float))
    shift = 1
    while shift < len(d):
        nxt = d.copy()
        nxt[shift:] = quat.multiply(d[:-shift], d[shift:])
        d = nxt
        shift *= 2
    q0 = quat.normalize(np.asarray(q0, dtype=float))
    q = np.vstack([q0[None], quat.multiply(q0[None], d)]) if len(d) else q0[None]
    return quat.make_continuous(q / np.linalg.norm(q, axis=1, keepdims=True))


def integrate_interval_values(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Integral of ``y`` (N, D) over each sample interval, 4th order, shape (N-1, D)."""
    h = np.diff(t)[:, None]
    y1, y2 = _interval_gauss_values(t, y)
    return 0.5 * h * (y1 + y2)


def sensor_to_paddle(p_s, v_s, q_s, w_world, imu_position, imu_quaternion) -> tuple:
    """Convert sensor-point states to paddle-origin states (all world frame).

    Parameters
    ----------
    p_s, v_s : ndarray, shape (N, 3)
        Position and velocity of the IMU origin (m, m/s).
    q_s : ndarray, shape (N, 4)
        Sensor → world orientation.
    w_world : ndarray, shape (N, 3)
        Angular velocity (rad/s).
    imu_position : ndarray, shape (3,)
        IMU origin in the paddle frame (m).
    imu_quaternion : ndarray, shape (4,)
        Sensor → paddle rotation.

    Returns
    -------
    p, v : ndarray (N, 3); q : ndarray (N, 4) paddle → world.
    """
    q_p = quat.normalize(quat.multiply(q_s, quat.conjugate(np.asarray(imu_quaternion, float))[None]))
    lever = quat.rotate(q_p, np.broadcast_to(np.asarray(imu_position, float), np.shape(p_s)))
    return p_s - lever, v_s - np.cross(w_world, lever), quat.make_continuous(q_p)


def integrate(t, gyro, accel, p0, v0, q0, gravity=(0.0, 0.0, -9.81),
              imu_position=(0.0, 0.0, 0.0), imu_quaternion=(1.0, 0.0, 0.0, 0.0)) -> Trajectory:
    """Inertial-only paddle trajectory from a known initial state (Eqs. 1–4).

    Parameters
    ----------
    t : ndarray, shape (N,)
        IMU sample times (s), strictly increasing.
    gyro : ndarray, shape (N, 3)
        Angular rate, sensor frame (rad/s), biases already removed.
    accel : ndarray, shape (N, 3)
        Specific force, sensor frame (m/s²), biases already removed.
    p0 : ndarray, shape (3,)
        Paddle-origin position at ``t[0]``, world frame (m).
    v0 : ndarray, shape (3,)
        Paddle-origin velocity at ``t[0]``, world frame (m/s).
    q0 : ndarray, shape (4,)
        Paddle → world orientation at ``t[0]``.
    gravity : ndarray, shape (3,)
        Gravity, world frame (m/s²).
    imu_position : ndarray, shape (3,)
        IMU origin in the paddle frame (m) (the lever arm).
    imu_quaternion : ndarray, shape (4,)
        Sensor → paddle rotation of the IMU mount.

    Returns
    -------
    Trajectory
        Paddle origin, world frame, at ``t``; angular velocity in the world frame.
    """
    t = np.asarray(t, dtype=float)
    gyro = np.asarray(gyro, dtype=float).reshape(-1, 3)
    accel = np.asarray(accel, dtype=float).reshape(-1, 3)
    if len(t) != len(gyro) or len(t) != len(accel) or len(t) < 1:
        raise ValueError("t, gyro and accel must have the same non-zero length")
    if len(t) > 1 and np.any(np.diff(t) <= 0):
        raise ValueError("t must strictly increase")
    g = np.asarray(gravity, dtype=float)
    r_p = np.asarray(imu_position, dtype=float)
    q_ps = quat.normalize(np.asarray(imu_quaternion, dtype=float))
    q_s0 = quat.multiply(quat.normalize(np.asarray(q0, float)), q_ps)
    # Eq. 1: orientation of the sensor frame.
    q_s = chain(q_s0, rotation_increments(t, gyro)) if len(t) > 1 else q_s0[None]
    w_world = quat.rotate(q_s, gyro)
    # Initial state of the IMU point (lever arm).
    lever0 = quat.rotate(np.asarray(q0, float), r_p)
    p_s0 = np.asarray(p0, float) + lever0
    v_s0 = np.asarray(v0, float) + np.cross(w_world[0], lever0)
    # Eq. 2: world-frame acceleration of the IMU point, gravity removed.
    a_world = quat.rotate(q_s, accel) + g
    # Eqs. 3-4: double integration.
    if len(t) > 1:
        v_s = np.vstack([v_s0, v_s0 + np.cumsum(integrate_interval_values(t, a_world), axis=0)])
        p_s = np.vstack([p_s0, p_s0 + np.cumsum(integrate_interval_values(t, v_s), axis=0)])
    else:
        v_s, p_s = v_s0[None], p_s0[None]
    p, v, q = sensor_to_paddle(p_s, v_s, q_s, w_world, r_p, q_ps)
    return Trajectory(t, p, q, v, w_world)


def integrate_backward(t, gyro, accel, p_end, v_end, q_end, **kwargs) -> Trajectory:
    """Strapdown integration backwards in time from the state at ``t[-1]``.

    Time reversal ``τ = -t`` flips the body rate and the velocity and leaves the specific force as
    it is; the result is flipped back. Arguments as :func:`integrate` (``p_end``, ``v_end``,
    ``q_end`` at ``t[-1]``).
    """
    t = np.asarray(t, dtype=float)
    rev = integrate(-t[::-1], -np.asarray(gyro, float)[::-1], np.asarray(accel, float)[::-1],
                    p_end, -np.asarray(v_end, float), q_end, **kwargs)
    return Trajectory(t, rev.p[::-1], rev.q[::-1], -rev.v[::-1], -rev.w[::-1])
