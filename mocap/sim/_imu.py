"""IMU model for the simulator (private to :mod:`mocap.sim`).

The ideal signals are derived exactly from the analytic paddle state:

* specific force at the IMU point, ``f = a + α × r + ω × (ω × r) − g`` (world frame, ``r`` the
  IMU offset rotated into the world frame), then rotated into the sensor frame;
* gyro = body angular velocity rotated into the sensor frame.

Errors added on top (all per axis, sensor frame): turn-on bias, bias random walk, white noise of
standard deviation ``density · √rate``, clipping at the full-scale range, 16-bit quantisation
(LSB = range / 32768, as the BMI160 / ICM-42688 class outputs), and Gaussian jitter of the
reported timestamps (the sensor samples on its regular clock; only the stamps jitter).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..base import rotations as quat
from ..io import ImuSpec

ADC_BITS = 16
"""Output resolution: full scale ± range is ± 2**(ADC_BITS - 1) counts."""


def ideal_imu(state: dict, gravity, imu_position, imu_quaternion) -> tuple:
    """Noise-free gyro and accelerometer in the sensor frame.

    Parameters
    ----------
    state : dict
        :meth:`mocap.sim.Motion.state` output at the sample times (N samples).
    gravity : ndarray, shape (3,)
        World frame (m/s²).
    imu_position : ndarray, shape (3,)
        IMU origin, paddle frame (m).
    imu_quaternion : ndarray, shape (4,)
        Sensor → paddle rotation.

    Returns
    -------
    gyro : ndarray, shape (N, 3)
        rad/s, sensor frame.
    accel : ndarray, shape (N, 3)
        Specific force (m/s²), sensor frame.
    """
    q = state["q"]
    r_w = quat.rotate(q, np.broadcast_to(np.asarray(imu_position, float), q[:, 1:].shape))
    w, alpha = state["w"], state["alpha"]
    a_imu = state["a"] + np.cross(alpha, r_w) + np.cross(w, np.cross(w, r_w))
    f_body = quat.rotate_inverse(q, a_imu - np.asarray(gravity, float))
    qs = np.broadcast_to(np.asarray(imu_quaternion, float), q.shape)
    return quat.rotate_inverse(qs, state["w_body"]), quat.rotate_inverse(qs, f_body)


@dataclass
class ImuErrors:
    """The error realisation of one simulated IMU (sensor frame).

    Attributes
    ----------
    gyro_bias, accel_bias : ndarray, shape (N, 3)
        Bias at each sample (turn-on bias + random walk), rad/s and m/s².
    gyro_bias0, accel_bias0 : ndarray, shape (3,)
        Turn-on biases.
    """

    gyro_bias: np.ndarray
    accel_bias: np.ndarray
    gyro_bias0: np.ndarray
    accel_bias0: np.ndarray


def add_errors(rng: np.random.Generator, t: np.ndarray, gyro: np.ndarray, accel: np.ndarray,
               spec: ImuSpec, noise: bool = True, bias: bool = True) -> tuple:
    """Apply the sensor error model.

    Parameters
    ----------
    rng : numpy Generator
    t : ndarray, shape (N,)
        True (regular) sample times (s).
    gyro, accel : ndarray, shape (N, 3)
        Ideal signals, sensor frame (rad/s, m/s²).
    spec : ImuSpec
    noise : bool
        White noise, bias random walk, quantisation and timestamp jitter (False: none of them).
    bias : bool
        Turn-on bias (drawn from ``spec`` sigmas; False: zero).

    Returns
    -------
    t_stamp : ndarray, shape (N,)
        Reported timestamps (s), strictly increasing.
    gyro, accel : ndarray, shape (N, 3)
        Measured, clipped at the ranges.
    errors : ImuErrors
    """
    n = len(t)
    dt = 1.0 / spec.rate_hz
    g0 = rng.normal(0, spec.gyro_bias_sigma, 3) if bias else np.zeros(3)
    a0 = rng.normal(0, spec.accel_bias_sigma, 3) if bias else np.zeros(3)
    if noise:
        gb = g0 + np.cumsum(rng.normal(0, spec.gyro_bias_walk * np.sqrt(dt), (n, 3)), axis=0)
        ab = a0 + np.cumsum(rng.normal(0, spec.accel_bias_walk * np.sqrt(dt), (n, 3)), axis=0)
        gn = rng.normal(0, spec.gyro_noise_density * np.sqrt(spec.rate_hz), (n, 3))
        an = rng.normal(0, spec.accel_noise_density * np.sqrt(spec.rate_hz), (n, 3))
        jitter = np.clip(rng.normal(0, spec.timestamp_jitter, n), -0.25 * dt, 0.25 * dt)
    else:
        gb, ab = np.tile(g0, (n, 1)), np.tile(a0, (n, 1))
        gn = an = 0.0
        jitter = 0.0
    g = np.clip(gyro + gb + gn, -spec.gyro_range, spec.gyro_range)
    a = np.clip(accel + ab + an, -spec.accel_range, spec.accel_range)
    if noise:
        full = 2.0 ** (ADC_BITS - 1)
        g = np.round(g / spec.gyro_range * full) * (spec.gyro_range / full)
        a = np.round(a / spec.accel_range * full) * (spec.accel_range / full)
    stamps = np.maximum(t + jitter, 0.0)          # the clock starts at 0
    return stamps, g, a, ImuErrors(gb, ab, g0, a0)
