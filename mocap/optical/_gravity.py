"""The measured "up" direction in the paddle frame at rests, to tell apart labellings distances cannot.

With an exactly symmetric marker layout (an equilateral triangle, a square, ...) and LEDs that are
symmetric too, every relabelling in the layout's symmetry group fits the optical data equally
well: the paddle's turn about its face normal is not observable from the markers. At rest the
accelerometer measures the specific force ``−g``, i.e. "up", in the sensor frame; rotated into the
paddle frame by the IMU mount it tells which relabelling holds the paddle the right way up
(wherever the face is not horizontal).
"""
from __future__ import annotations

import numpy as np

from ..base import rotations as quat

REST_GYRO = 0.2
"""Largest angular rate (rad/s) of an IMU sample counted as at rest."""
REST_ACCEL = 0.3
"""Largest deviation (m/s²) of the specific force's magnitude from gravity's at rest."""


def rest_up_direction(rec, t: np.ndarray) -> np.ndarray | None:
    """Unit "up" direction (paddle frame) at the frame times ``t`` (s), NaN where not at rest.

    Parameters
    ----------
    rec : Recording
        Needs an ``imu`` stream (None is returned without one).
    t : ndarray, shape (F,)
        Frame times (s, the recording's clock).

    Returns
    -------
    ndarray, shape (F, 3), or None
    """
    imu = rec.imu
    if imu is None or len(imu) < 2 or len(t) == 0:
        return None
    ti = imu["t"].to_numpy(dtype=float)
    gyro = imu[["gx", "gy", "gz"]].to_numpy(dtype=float)
    accel = imu[["ax", "ay", "az"]].to_numpy(dtype=float)
    g = float(np.linalg.norm(rec.rig.gravity))
    na = np.linalg.norm(accel, axis=1)
    rest = (np.linalg.norm(gyro, axis=1) < REST_GYRO) & (np.abs(na - g) < REST_ACCEL)
    up = quat.rotate(rec.rig.paddle.imu_quaternion, accel / np.where(na > 0, na, 1.0)[:, None])   # paddle frame
    j = np.clip(np.searchsorted(ti, t), 1, len(ti) - 1)
    j = np.where(np.abs(ti[j - 1] - t) < np.abs(ti[j] - t), j - 1, j)
    near = np.abs(ti[j] - t) <= 1.5 * np.median(np.diff(ti))
    return np.where((near & rest[j])[:, None], up[j], np.nan)
