"""Scoring an estimated trajectory against ground truth."""
from __future__ import annotations

import numpy as np

from . import rotations as quat
from ._trajectory import Trajectory

BLOCK = 1 << 16
"""Estimate samples scored at a time by :func:`trajectory_errors` (truth interpolated at those only)."""


def trajectory_errors(estimate: Trajectory, truth: Trajectory, block: int = BLOCK) -> dict:
    """RMSE of an estimate against truth, at the estimate's times.

    Truth is interpolated (:meth:`Trajectory.interpolate`) at ``block`` estimate times at a time, so
    an hour at the IMU rate (1.4 M samples) never holds a second full-length trajectory: only the
    per-sample errors (4 × N floats) are kept, and the RMS is taken over them all at the end (the
    same values as interpolating all times at once).

    Parameters
    ----------
    estimate, truth : Trajectory
        The estimate and the ground truth (world frame; positions m, velocities m/s, angular
        velocities rad/s).
    block : int
        Estimate samples per interpolation block.

    Returns
    -------
    dict
        ``position_mm``, ``orientation_deg``, ``velocity_mps``, ``angular_velocity_dps``.
    """
    n = len(estimate)
    errors = {name: np.empty(n) for name in ("p", "q", "v", "w")}
    for start in range(0, n, block):
        part = estimate.slice(start, start + block)
        ref = truth.interpolate(part.t)
        at = slice(start, start + len(part))
        errors["p"][at] = np.linalg.norm(part.p - ref.p, axis=1)
        errors["q"][at] = quat.angle_between(part.q, ref.q)
        errors["v"][at] = np.linalg.norm(part.v - ref.v, axis=1)
        errors["w"][at] = np.linalg.norm(part.w - ref.w, axis=1)
    rms = lambda e: float(np.sqrt(np.mean(e ** 2)))
    return {
        "position_mm": rms(errors["p"]) * 1e3,
        "orientation_deg": float(np.rad2deg(rms(errors["q"]))),
        "velocity_mps": rms(errors["v"]),
        "angular_velocity_dps": float(np.rad2deg(rms(errors["w"]))),
    }
