"""Features of the stopping detector: Eq. 5, the 3-D feature vector, IMU and pose features."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from mocap.base import rotations as quat
from mocap.base import InputError
from mocap.base import Trajectory
from segment.features import imu_features, lagged_features, speed_features, trajectory_from_poses


def _traj(v, w=None, t=None):
    v = np.asarray(v, dtype=float)
    n = len(v)
    t = np.arange(n) * 0.01 if t is None else t
    w = np.zeros((n, 3)) if w is None else w
    q = np.tile([1.0, 0, 0, 0], (n, 1))
    return Trajectory(t, np.zeros((n, 3)), q, v, w)


def test_lagged_features_closed_form():
    s = np.array([1.0, 3.0, 2.0, 7.0])
    X = lagged_features(s)
    np.testing.assert_array_equal(X[:, 0], s)
    np.testing.assert_array_equal(X[:, 1], [1.0, 1.0, 3.0, 2.0])    # s_{-1} := s_0
    np.testing.assert_array_equal(X[:, 2], [0.0, 2.0, -1.0, 5.0])


def test_speed_is_eq5_and_angular_column():
    v = np.array([[3.0, 4.0, 0.0], [1.0, 2.0, 2.0], [0.0, 0.0, 0.0]])
    w = np.array([[0.0, 0.0, 2.0], [1.0, 0.0, 0.0], [2.0, 3.0, 6.0]])
    X = speed_features(_traj(v, w), angular=True)
    assert X.shape == (3, 4)
    np.testing.assert_allclose(X[:, 0], [5.0, 3.0, 0.0])
    np.testing.assert_allclose(X[:, 3], [2.0, 1.0, 7.0])
    np.testing.assert_allclose(X[:, 2], X[:, 0] - X[:, 1])
    assert speed_features(_traj(v, w)).shape == (3, 3)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000))
def test_features_invariant_under_world_rotation(seed):
    """Speeds are norms: rotating the world frame changes no feature."""
    rng = np.random.default_rng(seed)
    v, w = rng.normal(size=(20, 3)), rng.normal(size=(20, 3))
    R = Rotation.random(random_state=seed)
    a = speed_features(_traj(v, w), angular=True)
    b = speed_features(_traj(R.apply(v), R.apply(w)), angular=True)
    np.testing.assert_allclose(a, b, atol=1e-12)


def test_nan_velocity_is_an_input_error_naming_the_row():
    v = np.zeros((5, 3))
    v[3, 1] = np.nan
    with pytest.raises(InputError, match="row 4"):
        speed_features(_traj(v))


def test_imu_features_at_rest_and_rotating():
    n = 50
    frame = pd.DataFrame({"t": np.arange(n) * 0.0025, "gx": 0.0, "gy": 0.0, "gz": 2.0,
                          "ax": 0.0, "ay": 9.81 * np.sin(0.3), "az": 9.81 * np.cos(0.3)})
    X = imu_features(frame, [0.0, 0.0, -9.81])
    assert X.shape == (n, 4)
    np.testing.assert_allclose(X[:, 0], 2.0)        # gyro norm (rad/s)
    np.testing.assert_allclose(X[:, 3], 0.0, atol=1e-12)   # |f| - g at rest, any orientation
    with pytest.raises(InputError, match="gz"):
        imu_features(frame.drop(columns="gz"), 9.81)


def test_trajectory_from_poses_recovers_circle_and_spin():
    """p on a circle of radius r at rate Ω, yaw = Ω t: v = rΩ tangent, w = (0, 0, Ω)."""
    r, omega = 0.5, 2.0
    t = np.arange(0, 4, 1 / 200.0)
    keep = np.ones(len(t), bool)
    keep[300:310] = False                                   # a gap of missing rows
    t = t[keep]
    p = np.column_stack([r * np.cos(omega * t), r * np.sin(omega * t), np.zeros_like(t)])
    q = quat.from_scipy(Rotation.from_euler("z", (omega * t)[:, None]))
    frame = pd.DataFrame(np.column_stack([t, p, q]), columns=["t", "px", "py", "pz", "qw", "qx", "qy", "qz"])
    traj = trajectory_from_poses(frame, smooth_s=0.02)
    inner = slice(20, -20)
    np.testing.assert_allclose(traj.speed[inner], r * omega, rtol=2e-3)
    np.testing.assert_allclose(traj.w[inner], np.tile([0, 0, omega], (len(t) - 40, 1)), atol=5e-3)
    with pytest.raises(InputError, match="qz"):
        trajectory_from_poses(frame.drop(columns="qz"))
