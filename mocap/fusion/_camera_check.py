"""Camera self-check: per-camera reprojection residuals of the fused poses, and extrinsics refit.

The paddle's markers are a calibration object whose geometry is known: with the fused paddle
poses, every labelled pixel observation gives a 3-D point (world frame) and its pixel. For each
camera the residuals ``uv_observed − project(X)`` are summarised (RMS, mean), and the camera's
extrinsics are refitted to them (``cv2.solvePnP`` from the stated pose, all observations of the
session). A camera whose residual RMS the refit lowers well beyond its noise has biased
extrinsics: it is named, and its refitted extrinsics can replace the stated ones (camera 0 stays
the reference of the world frame, so only the others are refitted).
"""
from __future__ import annotations

import cv2
import numpy as np

from ..base import rotations as quat


def _points(traj, obs, markers):
    """World points (K, 3) of the labelled pixel observations from the fused poses."""
    t = np.asarray(obs.t, float)[obs.pix_frame]
    inside = (t >= traj.t[0]) & (t <= traj.t[-1])
    at = traj.interpolate(t)
    X = at.p + quat.rotate(at.q, np.asarray(markers, float)[obs.pix_marker])
    return X, inside


def camera_residuals(traj, obs, rig, min_observations=200, min_gain=0.3) -> list:
    """Per-camera reprojection check of the fused poses.

    Parameters
    ----------
    traj : Trajectory
        Fused paddle trajectory (world frame).
    obs : OpticalObservations
        Uses ``t``, ``pix_frame``, ``pix_camera``, ``pix_marker``, ``pix_uv``.
    rig : Rig
        Cameras and the paddle's markers (paddle frame).
    min_gain : float
        The refit must lower the residual RMS by this fraction for the camera to count as biased.

    Returns
    -------
    list of dict
        Per camera: ``camera`` (name), ``observations``, ``rms_px``, ``mean_px`` (2,),
        ``rms_px_refitted``, ``biased``, and (refitted cameras) ``R``, ``t`` (world → camera),
        ``shift_m`` (centre moved), ``angle_deg`` (rotation changed).
    """
    if not len(getattr(obs, "pix_frame", [])) or not len(rig.paddle.markers):
        return []
    X, inside = _points(traj, obs, rig.paddle.markers)
    out = []
    for c, cam in enumerate(rig.cameras):
        m = inside & (obs.pix_camera == c)
        entry = {"camera": cam.name, "observations": int(m.sum()), "biased": False}
        out.append(entry)
        if m.sum() < min_observations:
            continue
        uv = np.asarray(obs.pix_uv, float)[m]
        r = uv - cam.project(X[m])
        good = np.isfinite(r).all(1)
        r, Xm, uv = r[good], X[m][good], uv[good]
        keep = np.linalg.norm(r, axis=1) <= 5 * np.median(np.linalg.norm(r, axis=1)) + 1e-9
        entry.update({"rms_px": float(np.sqrt(np.mean(np.sum(r[keep] ** 2, axis=1)))), "mean_px": r[keep].mean(0)})
        if c == 0:
            continue
        rvec, _ = cv2.Rodrigues(cam.R)
        ok, rvec, tvec = cv2.solvePnP(Xm[keep], uv[keep], cam.K, cam.dist, rvec, cam.t.reshape(3, 1).copy(),
                                      useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE)
        if not ok:
            continue
        R = cv2.Rodrigues(rvec)[0]
        t = tvec.ravel()
        r1 = uv[keep] - cam.__class__(cam.name, cam.K, cam.dist, R, t).project(Xm[keep])
        rms1 = float(np.sqrt(np.mean(np.sum(r1 ** 2, axis=1))))
        entry.update({"rms_px_refitted": rms1, "R": R, "t": t,
                      "shift_m": float(np.linalg.norm(-R.T @ t - cam.center)),
                      "angle_deg": float(np.rad2deg(np.linalg.norm(quat.log_matrix(R @ cam.R.T)))),
                      "biased": bool(rms1 < (1 - min_gain) * entry["rms_px"])})
    return out


def with_refitted_cameras(rig, entries):
    """The rig with the extrinsics of the cameras ``entries`` found biased replaced by their refit."""
    cams = list(rig.cameras)
    for c, e in enumerate(entries):
        if e.get("biased"):
            cams[c] = cams[c].__class__(cams[c].name, cams[c].K, cams[c].dist, e["R"], e["t"], cams[c].width,
                                        cams[c].height, cams[c].rate_hz)
    return rig.__class__(rig.paddle, rig.imu, cams, rig.optical_rate_hz, rig.gravity)
