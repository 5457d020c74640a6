"""estimate_mount_rotation on a synthetic rotation with a large gyro bias (the bias enters the
preintegrated rotations to first order through their bias Jacobian)."""
from __future__ import annotations

import types

import numpy as np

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
