"""estimate_mount_rotation on a synthetic rotation with a large gyro bias (the bias enters the
preintegrated rotations to first order through their bias Jacobian)."""
from __future__ import annotations

import types

import numpy as np
import pytest

from mocap.base import rotations as quat
from mocap.fusion import estimate_mount_rotation
from mocap.inertial import chain


def _spin(seconds=30.0, rate=2000.0):
    """Paddle → world quaternions (N, 4) and paddle-frame rates (N, 3) rad/s of a tumbling motion."""
    t = np.arange(0.0, seconds, 1.0 / rate)
    w = np.stack([3.0 * np.sin(1.3 * t), 2.5 * np.sin(0.7 * t + 1.0), 2.0 * np.cos(1.1 * t)], axis=1)
    return t, chain(np.array([1.0, 0.0, 0.0, 0.0]), 0.5 * (w[:-1] + w[1:]) / rate), w


def test_mount_and_a_large_gyro_bias_are_recovered():
    t, q, w = _spin()
    R_true = quat.exp_matrix(np.array([0.3, -0.5, 0.2]))          # sensor → paddle
    bias = np.array([0.08, -0.05, 0.03])                          # rad/s, sensor frame
    imu = slice(None, None, 5)                                    # 400 Hz
    gyro = w[imu] @ R_true + bias                                 # R_trueᵀ ω_p + b
    frames = slice(None, None, 33)                                # ≈ 60 Hz
    obs = types.SimpleNamespace(t=t[frames], q=q[frames], pose_ok=np.ones(len(t[frames]), bool))
    est = estimate_mount_rotation(t[imu], gyro, obs, np.array([1.0, 0.0, 0.0, 0.0]))
    assert est["identified"]
    err = quat.angle_between(est["quaternion_estimated"], quat.from_matrix(R_true))
    assert np.rad2deg(err) < 1e-3                                # noise-free: 5e-6 deg
    np.testing.assert_allclose(est["gyro_bias_rad_s"], bias, atol=5e-5)              # 3e-6 rad/s
    assert est["angle_deg"] > 30.0 and est["rms_rad"] < 0.1 * est["rms_rad_stated"]


def _noisy_session(R_true, sigma=0.005, seed=0):
    """Gyro (400 Hz) of the tumbling motion through ``R_true`` and 60 Hz optical orientations with
    ``sigma`` rad of noise per axis."""
    t, q, w = _spin()
    imu, frames = slice(None, None, 5), slice(None, None, 33)
    rng = np.random.default_rng(seed)
    qo = quat.multiply(q[frames], quat.exp(rng.normal(0.0, sigma, (len(t[frames]), 3))))
    obs = types.SimpleNamespace(t=t[frames], q=qo, pose_ok=np.ones(len(qo), bool))
    return t[imu], w[imu] @ R_true, obs


def test_the_test_of_session_jsons_rotation_is_a_time_blocked_f_test_with_a_held_out_gain():
    R_true = quat.exp_matrix(np.array([0.3, -0.5, 0.2]))
    t, gyro, obs = _noisy_session(R_true)
    right = estimate_mount_rotation(t, gyro, obs, quat.from_matrix(R_true))
    # the stated mount is the true one: Hotelling's F(3, 17) does not reject it, and the held-out pairs are
    # predicted no better by the estimate than by session.json's
    assert right["identified"] and right["p_value"] > 1e-3
    assert right["held_out_gain"] < 2.0 * right["held_out_gain_sigma"]
    # the jackknife over time blocks covers the estimate's own error
    err = quat.log(quat.from_matrix(R_true.T @ quat.to_matrix(right["quaternion_estimated"])))
    assert np.all(np.abs(np.rad2deg(err)) < 4.0 * right["sigma_deg"])
    off = estimate_mount_rotation(t, gyro, obs, quat.from_matrix(R_true @ quat.exp_matrix(np.deg2rad([0.0, 0.7, 0.0]))))
    assert off["p_value"] < 1e-6 and off["held_out_gain"] > off["held_out_gain_sigma"] > 0.0
    assert off["angle_deg"] == pytest.approx(0.7, abs=0.1)
