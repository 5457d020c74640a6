"""Divergence detection: a fusion whose innovations or result show it lost the paddle stops.

Two checks after the filter and smoother:

- NIS: the normalised innovation squared per degree of freedom of the forward filter, averaged over
  windows of ``window`` s; far above 1 (its bound) for more than ``min_duration`` s in all means
  the filter's model does not fit the data (a wrong mount, clock or calibration);
- the result against the optical poses: the fused paddle origin farther than ``max_distance``
  from the optical pose in more than ``max_fraction`` of the frames.

Either raises :class:`FusionDiverged` (an :class:`mocap.base.InputError`: the CLI prints its one
line and exits 2) naming the likely cause, instead of writing a trajectory metres off; a NIS above
``warn_level`` for that long is a warning.
"""
from __future__ import annotations

import numpy as np

from ..base import InputError
from ._warnings import warn


class FusionDiverged(InputError):
    """The fusion diverged: its innovations or its result are far from the optical data."""


def windowed_nis(t, nis, dof, window=1.0) -> tuple:
    """NIS per degree of freedom over consecutive windows of ``window`` s.

    Returns (window start times (W,), NIS/dof (W,) NaN where no update).
    """
    t = np.asarray(t, float)
    k = np.floor((t - t[0]) / window).astype(int)
    W = int(k.max()) + 1 if len(k) else 0
    s = np.bincount(k, weights=np.asarray(nis, float), minlength=W)
    d = np.bincount(k, weights=np.asarray(dof, float), minlength=W)
    with np.errstate(invalid="ignore", divide="ignore"):
        return t[0] + window * np.arange(W), np.where(d > 0, s / np.where(d > 0, d, 1), np.nan)


def check_divergence(fwd, traj, obs, info, cause, window=1.0, min_duration=2.0, stop_level=25.0, warn_level=6.0,
                     max_distance=0.05, max_fraction=0.05) -> None:
    """Raise :class:`FusionDiverged` when the fusion diverged; add a warning when NIS is high.

    Parameters
    ----------
    fwd : ForwardPass
        Uses ``t``, ``nis``, ``dof``.
    traj : Trajectory
        The fused paddle trajectory (world frame).
    obs : OpticalObservations
        Uses ``t``, ``p``, ``pose_ok`` (optical paddle origin, world frame).
    info : dict
        fusion.json content: gets ``divergence_check``; warnings appended.
    cause : str
        The likely cause to name (see :func:`likely_cause`).
    """
    _, r = windowed_nis(fwd.t, fwd.nis, fwd.dof, window)
    high = float(np.sum(r > stop_level) * window)
    raised = float(np.sum(r > warn_level) * window)
    ok = np.asarray(obs.pose_ok, bool) & np.isfinite(obs.p).all(1) & (obs.t >= traj.t[0]) & (obs.t <= traj.t[-1])
    # positions only (linear, as Trajectory.interpolate): no slerp of the whole trajectory's orientations
    at = np.column_stack([np.interp(obs.t[ok], traj.t, traj.p[:, k]) for k in range(3)])
    dist = np.linalg.norm(at - obs.p[ok], axis=1) if ok.any() else np.zeros(0)
    far = float(np.mean(dist > max_distance)) if len(dist) else 0.0
    info["divergence_check"] = {"nis_per_dof_max_window": float(np.nanmax(r)) if np.isfinite(r).any() else None,
                                "seconds_nis_above_stop_level": high, "seconds_nis_above_warn_level": raised,
                                "fraction_frames_far_from_optical": far,
                                "median_distance_to_optical_m": float(np.median(dist)) if len(dist) else None}
    if high >= min_duration or far > max_fraction:
        what = (f"NIS per dof above {stop_level:g} for {high:.1f} s" if high >= min_duration else
                f"the fused paddle is more than {100 * max_distance:g} cm from the optical pose in "
                f"{100 * far:.0f} % of the frames")
        raise FusionDiverged(f"fusion diverged ({what}); likely cause: {cause}; nothing written")
    if raised >= min_duration:
        warn(info, "nis_out_of_bound", f"NIS per dof above {warn_level:g} for {raised:.1f} s: the filter's "
             f"model does not fit the data well (likely cause: {cause})", raised)


def likely_cause(info) -> str:
    """The most likely cause of a bad fit, from what the estimates before the filter found."""
    timing = info.get("imu_time_offset", {})
    mount = info.get("imu_mount_rotation", {})
    gs = info.get("gyro_scale", {})
    cams = info.get("camera_check", {})
    if cams.get("passed") is False:
        named = ", ".join(cams.get("refitted", {})) or "one of the cameras"
        return (f"the camera calibration in session.json ({named}: the camera check failed, "
                "fusion.json camera_check)")
    if timing and not timing.get("identified", True):
        return "an IMU-camera clock offset beyond the ±0.5 s searched, or no usable rotation in the session"
    if mount.get("angle_deg") is not None and not mount.get("applied") and mount["angle_deg"] > 1.0:
        return (f"the IMU mount rotation (session.json paddle.imu.quaternion) disagrees with the data by "
                f"{mount['angle_deg']:.1f} deg")
    if gs.get("rms_rad") is not None and gs["rms_rad"] > 0.02:
        return ("the gyro disagrees with the optical rotations (IMU mount rotation in session.json "
                "paddle.imu.quaternion, the gyro's units or axes)")
    return "the rig's calibration (camera extrinsics, IMU mount or ranges in session.json)"
