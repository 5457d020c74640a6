"""Scoring an estimated trajectory against ground truth."""
from __future__ import annotations

import numpy as np

from . import rotations as quat
from ._trajectory import Trajectory


def trajectory_errors(estimate: Trajectory, truth: Trajectory) -> dict:
    """RMSE of an estimate against truth, at the estimate's times.

    Returns
    -------
    dict
        ``position_mm``, ``orientation_deg``, ``velocity_mps``, ``angular_velocity_dps``.
    """
    ref = truth.interpolate(estimate.t)
    rms = lambda e: float(np.sqrt(np.mean(e ** 2)))
    return {
        "position_mm": rms(np.linalg.norm(estimate.p - ref.p, axis=1)) * 1e3,
        "orientation_deg": float(np.rad2deg(rms(quat.angle_between(estimate.q, ref.q)))),
        "velocity_mps": rms(np.linalg.norm(estimate.v - ref.v, axis=1)),
        "angular_velocity_dps": float(np.rad2deg(rms(np.linalg.norm(estimate.w - ref.w, axis=1)))),
    }
