"""The gyro scale / misalignment refined from the filter's own innovations, once it has been found.

The estimate before the filter (:func:`mocap.fusion.estimate_gyro_scale`) compares the optical
rotations over 0.6 s chains of frames with the gyro's. The optical stage's orientations carry errors
that follow the angular rate (the pose solver's), the same in every stroke, so they do not average
out: on a fault-free 12-stroke session the estimate is off by [-0.39, 0.39, -0.39] % in the
directions the strokes pin least (its jackknife sigma 0.34-0.5 %). Corrected with that estimate, the
fused orientation was 2.3x the fault-free session's on each of the three gyro faults of
``benchmarks/faults.py``. The filter's innovations (pixels, not the optical poses; the
accelerometer against the optical positions pinning the sensor's orientation) pin the scale ten
times better: so, as for the mount (:mod:`mocap.fusion._mount_refinement`), the symmetric
correction ``M`` (6 entries, gyro ← ``(I + M) ω``) is refined by Gauss-Newton on the forward
filter's normalised innovations, with the mount rotation (3) as a nuisance (the innovations move it
with the scale), on the session's busiest window (:func:`mocap.fusion._mount_check.busiest_window`).
Run only when a gyro scale error was found (a fault-free session costs nothing), and not on
optical poses (poses.csv, loose coupling): their innovations carry the very pose errors the
refinement is to get past (on the real BROAD recording, whose mount and lever arm session.json
states a little off, it moved a 0.5 % correction away from the truth: 0.99x -> 1.08x nominal).
"""
from __future__ import annotations

import numpy as np

from ._gyro_scale import symmetric
from ._warnings import warn
from ._mount_check import busiest_window
from ._mount_refinement import _gauss_newton, _Innovations


def refine_gyro_scale(ekf, t, gyro, accel, obs, kind, rig, noise, length=15.0, iterations=2, rot_step=1e-3,
                      scale_step=1e-3, huber=3.0, max_error=0.02, scale_sigma=0.0005) -> dict:
    """Refine the gyro's symmetric scale / misalignment correction from the forward filter's innovations.

    Parameters
    ----------
    ekf : ErrorStateKF
        The filter with its calibrated noise.
    t : ndarray (N,)
        IMU times on the optical clock (s). gyro, accel (N, 3): rad/s (already corrected by the
        estimate before the filter), m/s², sensor frame.
    obs, kind, rig, noise
        As for :func:`mocap.fusion._mount_refinement.refine_mount`.
    length : float
        Window filtered (s): the busiest one of a session longer than 1.5 ``length``, else all.
    iterations : int
        Gauss-Newton steps at most (each 10 forward passes: the gyro's own preintegration each).
    rot_step, scale_step : float
        Forward-difference steps (rad; dimensionless).
    huber : float
        Huber threshold on the normalised innovations.
    max_error : float
        A refinement with an entry beyond this is not a refinement: not identified.

    Returns
    -------
    dict
        fusion.json ``gyro_scale.refinement``: ``identified`` (converged, the cost lower, within
        ``max_error``), ``matrix`` (3, 3) the correction on top of the estimate's (the gyro used is
        ``(I + matrix)`` times the corrected one) with its ``sigma`` (3, 3), ``rotation_rad`` (3,) the
        mount-rotation nuisance (sensor frame; not applied: the mount check after it decides),
        ``cost_before`` / ``cost_after``, ``innovations``, ``filter_runs``, ``window_s``.
    """
    t = np.asarray(t, float)
    window = busiest_window(t, gyro, accel, obs, length)
    window = window if window is not None else (t[0], t[-1])
    res = _Innovations(ekf, t, np.asarray(gyro, float), np.asarray(accel, float), obs, kind, rig, noise, [0, 1, 2],
                       0.0, scale_sigma, window, gyro_scale=True)
    steps = np.r_[np.full(3, rot_step), np.full(6, scale_step)]
    x, H, n, cost0, cost = _gauss_newton(res, steps, iterations, huber)
    out = {"identified": False, "filter_runs": res.runs, "cost_before": cost0, "cost_after": cost,
           "window_s": [float(window[0]), float(window[1])]}
    if H is None or not np.isfinite(x).all():
        return out
    try:
        sd = np.sqrt(np.maximum(np.diag(np.linalg.inv(H)), 0.0))
    except np.linalg.LinAlgError:
        return out
    M = symmetric(x[3:])
    out.update(matrix=M, sigma=symmetric(sd[3:]), rotation_rad=x[:3], innovations=n,
               identified=bool(cost < cost0 and np.abs(M).max() <= max_error))
    return out


def refined_gyro(ekf, t, gyro, accel, obs, kind, rig, noise, info):
    """The gyro (N, 3) rad/s with the correction found before the filter (fusion.json ``gyro_scale``
    ``applied``) refined from the innovations (:func:`refine_gyro_scale`, recorded as
    ``gyro_scale.refinement``, the whole correction as ``matrix_used``; warning ``gyro_scale_refined``),
    or None when not refined."""
    gs = info["gyro_scale"]
    est = refine_gyro_scale(ekf, t, gyro, accel, obs, kind, rig, noise)
    gs["refinement"] = est
    if not est["identified"]:
        return None
    total = (np.eye(3) + est["matrix"]) @ (np.eye(3) + np.asarray(gs["matrix"], float)) - np.eye(3)
    gs["matrix_used"] = total
    off = total[~np.eye(3, dtype=bool)]
    warn(info, "gyro_scale_refined", f"gyro scale correction refined from the filter's innovations by "
         f"{np.round(100 * np.diag(est['matrix']), 3).tolist()} ± {np.round(100 * np.diag(est['sigma']), 3).tolist()} % "
         f"(sensor axes); used the gyro times (I + M) with M's diagonal {np.round(100 * np.diag(total), 2).tolist()} % "
         f"and its off-diagonal {1e3 * np.sqrt(np.mean(off**2)):.1f} mrad RMS", np.diag(total))
    return gyro @ (np.eye(3) + est["matrix"]).T
