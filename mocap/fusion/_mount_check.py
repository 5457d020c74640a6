"""The session's own IMU mount rotation checked against the filter's innovations.

The mount-rotation estimate before the filter (:func:`mocap.fusion.estimate_mount_rotation`) is
good to a few tenths of a degree, so it replaces session.json's mount only beyond 0.5°. A smaller
error still costs orientation accuracy (0.1° of mount error is several times the fused error of a
fast session). So the typed mount itself is refined from the forward filter's innovations
(:func:`mocap.fusion._mount_refinement.refine_mount`, rotation only, one Gauss–Newton
linearisation at the typed value) on one window — the session's busiest ``length`` s, or all of a
short session — and the step it predicts is tested against its own covariance (a score test, χ²
with 3 dof: ``gᵀ H⁻¹ g``). The window bounds the cost: ``1 + 3`` forward passes over ``length``
s, whatever the session's length; only when the data identify a difference is the mount refined
in full (:mod:`mocap.fusion._mount_correction`). The four passes share one preintegration
(:class:`mocap.fusion._filter.SharedPreintegration`).
"""
from __future__ import annotations

import numpy as np

from ._mount_refinement import refine_mount
from ._noise import busiest_windows


def busiest_window(t, gyro, accel, obs, length):
    """The busiest ``length`` s (t0, t1) of a session longer than 1.5 ``length`` (t (N,) s, gyro / accel
    (N, 3)), else None (all of it)."""
    if t[-1] - t[0] > 1.5 * length:
        wins = busiest_windows(t, gyro, accel, obs, t[0], length, 1)
        return wins[0] if wins else None
    return None


def check_stated_mount(ekf, t, gyro, accel, obs, kind, rig, noise, length=15.0, significance=25.0,
                       min_angle=np.deg2rad(0.02), lever=False) -> dict:
    """Does the session's mount rotation (``rig.paddle.imu_quaternion``) fit the innovations?

    Parameters
    ----------
    ekf, t, gyro, accel, obs, kind, rig, noise
        As for :func:`mocap.fusion._mount_refinement.refine_mount` (IMU times on the optical clock, s;
        gyro rad/s and accelerometer m/s², sensor frame).
    length : float
        Window filtered (s): the busiest one of a session longer than 1.5 ``length``, else all.
    significance : float
        Wald χ² (3 dof) beyond which the data identify a different mount (25: p ≈ 2e-5).
    min_angle : float
        Differences smaller than this (rad) are not corrected, however significant.
    lever : bool
        Linearise in the lever arm too (``1 + 6`` passes) and test the rotation's marginal: a
        lever arm still a little off would otherwise show as a rotation.

    Returns
    -------
    dict
        fusion.json ``imu_mount_rotation.stated_check``: ``window_s`` (t0, t1), ``filter_runs``,
        ``identified`` (the step is within 2°), and when tested ``difference_rad`` (3,) the
        refined mount relative to the typed one (``R_typed exp(d)``, sensor frame) with
        ``sigma_rad`` (3,), ``chi2``, ``angle_deg``; ``differs`` (the data identify a different mount) and
        ``consistent`` (the typed mount fits the data within the stated sigmas; False when untested).
    """
    t = np.asarray(t, float)
    window = busiest_window(t, gyro, accel, obs, length)
    est = refine_mount(ekf, t, gyro, accel, obs, kind, rig, noise, rotation=True, lever=lever, iterations=0,
                       max_span=0.0, window=window if window is not None else (t[0], t[-1]))
    out = {"window_s": list(window) if window is not None else [float(t[0]), float(t[-1])],
           "filter_runs": est["filter_runs"], "identified": bool(est["identified"]), "differs": False}
    if "covariance" in est:
        d, cov = est["rotation_correction_rad"], est["covariance"][:3, :3]
        try:
            chi2 = float(d @ np.linalg.solve(cov, d))
        except np.linalg.LinAlgError:
            chi2 = 0.0
        angle = float(np.linalg.norm(d))
        out.update(difference_rad=d, sigma_rad=est["rotation_sigma_rad"], chi2=chi2, angle_deg=np.rad2deg(angle),
                   differs=bool(chi2 >= significance and angle >= min_angle))
        out["consistent"] = not out["differs"]
    else:                                   # no linearisation (no informative innovations): not tested
        out["consistent"] = False
    return out
