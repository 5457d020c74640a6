"""Feature vectors of the stopping detector (the paper's Eq. 5 and its 3-D feature vector).

Every feature set is built from one non-negative *activity signal* ``s_t`` sampled at the
trajectory (or IMU) times: the paddle-origin speed ``|v_t|`` (m/s, Eq. 5) for a trajectory, the
gyro norm ``|ω_t|`` (rad/s) for an IMU-only recording. The paper's feature vector is

    x_t = [s_t, s_{t-1}, s_t - s_{t-1}]

(``s_{-1} := s_0``). Its third component is an exact linear combination of the first two, so the
class covariances of Eq. 8 are singular by construction; :class:`segment.detector.StoppingDetector`
fits in the column space of the data, which is exact for such features (see its docstring).

Optional extra columns: the angular speed ``|ω_t|`` (rad/s, world frame) for a trajectory (a pure
rotation barely moves the paddle centre), and ``|f_t| - |g|`` (m/s², specific force magnitude minus
gravity) for the IMU set.

Column 0 of every feature matrix is the activity signal itself; the detector initialises its
unsupervised fit from quantiles of that column.
"""
from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.ndimage import uniform_filter1d

from mocap.base import rotations as quat
from mocap.base import InputError
from mocap.base import Trajectory

SPEED_FEATURES = ["speed", "speed_prev", "speed_diff"]
"""Names of the columns of :func:`speed_features` (``angular=True`` appends ``angular_speed``)."""

IMU_FEATURES = ["gyro", "gyro_prev", "gyro_diff", "specific_force_excess"]
"""Names of the columns of :func:`imu_features`."""


def _check_finite(values: np.ndarray, field: str, source=None) -> None:
    """Raise InputError naming the first non-finite row (1-based) of ``values`` (N, ...)."""
    if np.isfinite(np.sum(values)):            # fast path: a sum is finite only if all terms are
        return
    bad = ~np.isfinite(values)
    if bad.ndim > 1:
        bad = bad.reshape(len(bad), -1).any(axis=1)
    if bad.any():
        row = int(np.argmax(bad)) + 1
        raise InputError(f"{field} is NaN or infinite ({int(bad.sum())} samples)", file=source,
                         row=row, field=field)


def finite_columns(frame: pd.DataFrame, cols: list) -> np.ndarray:
    """``frame[cols]`` as a float array (N, len(cols)); InputError on a missing column or a NaN."""
    for c in cols:
        if c not in frame.columns:
            raise InputError("missing column", field=c)
    values = frame[cols].to_numpy(dtype=float)
    for k, c in enumerate(cols):
        _check_finite(values[:, k], c)
    return values


def lagged_features(signal: np.ndarray) -> np.ndarray:
    """The paper's feature vector of a 1-D activity signal.

    Parameters
    ----------
    signal : ndarray, shape (N,)
        Activity signal ``s_t`` (e.g. speed, m/s).

    Returns
    -------
    ndarray, shape (N, 3)
        ``[s_t, s_{t-1}, s_t - s_{t-1}]`` with ``s_{-1} := s_0`` (so row 0 has difference 0).
    """
    s = np.asarray(signal, dtype=float).reshape(-1)
    out = np.empty((len(s), 3))
    out[:, 0] = s
    return _lag_into(out)


def _lag_into(out: np.ndarray) -> np.ndarray:
    """Fill columns 1, 2 of ``out`` (N, ≥3) with ``s_{t-1}`` and ``s_t - s_{t-1}`` of column 0."""
    if len(out):
        out[0, 1] = out[0, 0]
        out[1:, 1] = out[:-1, 0]
    np.subtract(out[:, 0], out[:, 1], out=out[:, 2])
    return out


def speed_features(traj: Trajectory, angular: bool = False) -> np.ndarray:
    """Speed features of a trajectory (Eq. 5 and the 3-D feature vector).

    Parameters
    ----------
    traj : Trajectory
        Paddle trajectory; ``traj.v`` (N, 3) velocity (m/s, world frame), ``traj.w`` (N, 3)
        angular velocity (rad/s, world frame).
    angular : bool
        Append the angular speed ``|ω_t|`` (rad/s) as a fourth column.

    Returns
    -------
    ndarray, shape (N, 3) or (N, 4)
        Columns :data:`SPEED_FEATURES` (+ ``angular_speed``).

    Raises
    ------
    InputError
        If a velocity (or, with ``angular``, an angular velocity) is NaN or infinite.
    """
    _check_finite(traj.v, "v")
    X = np.empty((len(traj.v), 4 if angular else 3))
    np.sqrt(np.einsum("ij,ij->i", traj.v, traj.v), out=X[:, 0])
    _lag_into(X)
    if angular:
        _check_finite(traj.w, "w")
        np.sqrt(np.einsum("ij,ij->i", traj.w, traj.w), out=X[:, 3])
    return X


def imu_features(imu_frame: pd.DataFrame, gravity) -> np.ndarray:
    """IMU-only feature set, for recordings with no optical stream.

    Parameters
    ----------
    imu_frame : DataFrame
        The v1 ``imu`` stream: ``t`` (s), ``gx, gy, gz`` gyro (rad/s, sensor frame),
        ``ax, ay, az`` specific force (m/s², sensor frame).
    gravity : array_like, shape (3,) or float
        Gravity vector (m/s², world frame) or its magnitude.

    Returns
    -------
    ndarray, shape (N, 4)
        Columns :data:`IMU_FEATURES`: ``[|ω_t|, |ω_{t-1}|, |ω_t| - |ω_{t-1}|, |f_t| - |g|]``
        (rad/s, rad/s, rad/s, m/s²). Both norms are frame-independent.

    Raises
    ------
    InputError
        On a missing column or a NaN value.
    """
    values = finite_columns(imu_frame, ["gx", "gy", "gz", "ax", "ay", "az"])
    g = float(np.linalg.norm(np.atleast_1d(np.asarray(gravity, dtype=float))))
    gyro = np.sqrt(np.einsum("ij,ij->i", values[:, :3], values[:, :3]))
    force = np.sqrt(np.einsum("ij,ij->i", values[:, 3:], values[:, 3:])) - g
    return np.column_stack([lagged_features(gyro), force])


def _smooth(values: np.ndarray, t: np.ndarray, window_s: float) -> np.ndarray:
    """Moving average over about ``window_s`` seconds of samples (N, ...) along axis 0."""
    if window_s <= 0 or len(t) < 3:
        return values
    dt = float(np.median(np.diff(t)))
    size = int(round(window_s / dt))
    if size < 2:
        return values
    return uniform_filter1d(values, size=size | 1, axis=0, mode="nearest")


def trajectory_from_poses(poses: pd.DataFrame, smooth_s: float = 0.05) -> Trajectory:
    """A trajectory from a pose stream, velocities by smoothed differentiation.

    Parameters
    ----------
    poses : DataFrame
        The v1 ``poses`` stream ``t, px, py, pz, qw, qx, qy, qz`` (s, m, world frame, paddle →
        world). Gaps (absent rows) are allowed: differences use the real time steps.
    smooth_s : float
        Width (s) of the moving average applied to both derivatives (after differentiating
        with the real time steps, so gaps do not bias them).

    Returns
    -------
    Trajectory
        At the pose times; ``v`` (m/s, world frame) the smoothed central-difference
        derivative of the positions; ``w`` (rad/s, world frame) from central quaternion increments
        ``q_{k+1} ⊗ q_{k-1}*`` (world-frame rotation vectors), smoothed.
    """
    values = finite_columns(poses, ["t", "px", "py", "pz", "qw", "qx", "qy", "qz"])
    t = values[:, 0]
    if len(t) < 3:
        raise InputError(f"pose stream too short to differentiate ({len(t)} rows)")
    if (np.diff(t) <= 0).any():
        raise InputError("times must strictly increase", row=int(np.argmax(np.diff(t) <= 0)) + 2, field="t")
    p = values[:, 1:4]
    q = quat.make_continuous(values[:, 4:8] / np.linalg.norm(values[:, 4:8], axis=1, keepdims=True))
    v = _smooth(np.gradient(p, t, axis=0), t, smooth_s)
    w = np.empty((len(t), 3))
    inc = quat.log(quat.multiply(q[2:], quat.conjugate(q[:-2])))
    w[1:-1] = inc / (t[2:] - t[:-2])[:, None]
    w[0] = quat.log(quat.multiply(q[1], quat.conjugate(q[0]))) / (t[1] - t[0])
    w[-1] = quat.log(quat.multiply(q[-1], quat.conjugate(q[-2]))) / (t[-1] - t[-2])
    w = _smooth(w, t, smooth_s)
    return Trajectory(t, p, q, v, w)
