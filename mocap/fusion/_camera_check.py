"""Camera self-check: a camera with biased extrinsics found, named and refined from the session.

Two checks, both with the paddle's markers as a calibration object of known geometry:

- before the fusion, on the optical data alone (:func:`repair_cameras`): a session bundle
  adjustment (:func:`mocap.optical.refine_extrinsics`) of every camera but the first (camera 0 is
  the reference of the world frame, as the calibration defines it) against all the others. A
  camera whose refined extrinsics differ from session.json's by far more than their uncertainty,
  and lower the pixel residuals clearly, is named (warning ``camera_bias``), its extrinsics
  replaced by the refinement and the optical stage run again (``camera_refined``). When the stated
  calibration lets labelling find (almost) no pose, the labelling is first run with wide gates
  (tens of pixels) to get labelled pixels for the adjustment. The IMU mount, lever-arm and
  gyro-scale estimates then see repaired optical data; when the check fails they are not applied.
- after the fusion (:func:`camera_residuals`): the per-camera reprojection residuals of the fused
  poses and a ``cv2.solvePnP`` refit of each camera to them, reported in fusion.json
  ``camera_check.fused`` (a camera still biased there is a warning).
"""
from __future__ import annotations

import weakref
from dataclasses import replace

import cv2

import numpy as np

from ..base import even_indices, row_norms
from ..base import rotations as quat
from ..optical import (OpticalTracker, associated_observations, blob_table, optical_observations, refine_extrinsics,
                       with_extrinsics)
from ._warnings import warn

WIDE_GATES = (dict(epipolar_gate=12.0, reprojection_gate=12.0, max_rms=8.0, outlier_px=8.0, pixel_gate=8.0,
                   distance_gate=0.02),
              dict(epipolar_gate=30.0, reprojection_gate=30.0, max_rms=20.0, outlier_px=20.0, pixel_gate=20.0,
                   distance_gate=0.03))
"""Tracker gates (px, m) of the wide labelling tried when the stated calibration gives (almost) no pose."""

SCORE_MARGIN = 4.0
"""The check's bundle adjustment stops after one Gauss-Newton step of the cameras when every camera's
χ² is below the bias threshold divided by this (:func:`mocap.optical.refine_extrinsics`'s
``score_test``): converged, it moves by a few per cent on a camera that close to its stated place."""


def _points(traj, obs, markers, rows):
    """World points of the labelled pixel observations, from the fused poses: a function of
    ``rows`` (K,) giving (K, 3), for rows among ``rows`` (K₀,) (the trajectory interpolated once,
    at their frames)."""
    frames = np.unique(np.asarray(obs.pix_frame)[rows])
    p, q = traj.poses_at(np.asarray(obs.t, float)[frames])
    m = np.asarray(markers, float)

    def points(k):
        i = np.searchsorted(frames, np.asarray(obs.pix_frame)[k])
        return p[i] + quat.rotate(q[i], m[np.asarray(obs.pix_marker)[k]])
    return points


def _spread(rows, n):
    """At most ``n`` of ``rows``, evenly spread over them (all when there are fewer)."""
    if len(rows) <= n:
        return rows
    return rows[even_indices(len(rows), n)]


def camera_residuals(traj, obs, rig, min_observations=200, min_gain=0.3, max_observations=20000) -> list:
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
    max_observations : int
        Observations per camera used by the check, evenly spread over the session (a long session's
        RMS and refit are those of a spread subset; all of them on sessions up to ~1 minute).

    Returns
    -------
    list of dict
        Per camera: ``camera`` (name), ``observations`` (all), ``used``, ``rms_px``, ``mean_px`` (2,),
        ``rms_px_refitted``, ``biased``, and (refitted cameras) ``R``, ``t`` (world → camera),
        ``shift_m`` (centre moved), ``angle_deg`` (rotation changed).
    """
    if not len(getattr(obs, "pix_frame", [])) or not len(rig.paddle.markers):
        return []
    t = np.asarray(obs.t, float)[obs.pix_frame]
    inside = (t >= traj.t[0]) & (t <= traj.t[-1])
    rows_all = [np.flatnonzero(inside & (obs.pix_camera == c)) for c in range(len(rig.cameras))]
    used = [_spread(rows, max_observations) if len(rows) >= min_observations else rows[:0] for rows in rows_all]
    points = _points(traj, obs, rig.paddle.markers, np.concatenate(used))
    out = []
    for c, cam in enumerate(rig.cameras):
        rows = used[c]
        entry = {"camera": cam.name, "observations": int(len(rows_all[c])), "biased": False}
        out.append(entry)
        if len(rows_all[c]) < min_observations:
            continue
        entry["used"] = int(len(rows))
        uv = np.asarray(obs.pix_uv, float)[rows]
        Xm = points(rows)
        r = uv - cam.project(Xm)
        good = np.isfinite(r).all(1)
        r, Xm, uv = r[good], Xm[good], uv[good]
        a = row_norms(r)
        keep = a <= 5 * np.median(a) + 1e-9
        entry.update({"rms_px": float(np.sqrt(np.mean(np.sum(r[keep] ** 2, axis=1)))), "mean_px": r[keep].mean(0)})
        if c == 0:
            continue
        Xm, uv = Xm[keep], uv[keep]
        rvec, _ = cv2.Rodrigues(cam.R)
        ok, rvec, tvec = cv2.solvePnP(Xm, uv, cam.K, cam.dist, rvec, cam.t.reshape(3, 1).copy(),
                                      useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE)
        if not ok:
            continue
        R = cv2.Rodrigues(rvec)[0]
        t = tvec.ravel()
        r1 = uv - cam.__class__(cam.name, cam.K, cam.dist, R, t).project(Xm)
        rms1 = float(np.sqrt(np.mean(np.sum(r1 ** 2, axis=1))))
        entry.update({"rms_px_refitted": rms1, "R": R, "t": t,
                      "shift_m": float(np.linalg.norm(-R.T @ t - cam.center)),
                      "angle_deg": float(np.rad2deg(np.linalg.norm(quat.log_matrix(R @ cam.R.T)))),
                      "biased": bool(rms1 < (1 - min_gain) * entry["rms_px"])})
    return out


def with_refitted_cameras(rig, entries):
    """The rig with the extrinsics of the cameras ``entries`` found biased replaced by their refit."""
    return with_extrinsics(rig, {c: (e["R"], e["t"]) for c, e in enumerate(entries) if e.get("biased")})


def _pose_fraction(obs) -> float:
    return float(np.mean(obs.pose_ok)) if len(obs.t) else 0.0


def _wide_observations(rec, obs, min_fraction):
    """Observations from the wide-gate labelling when the stated calibration posed too few frames
    (None when it did not pose clearly more)."""
    if _pose_fraction(obs) >= min_fraction:
        return None
    for gates in WIDE_GATES:
        wide = optical_observations(rec, tracker=OpticalTracker(**gates))
        if _pose_fraction(wide) >= min_fraction:
            return wide
    return None


def _biased(ba, free, min_significance, min_gain) -> list:
    """Cameras whose refined extrinsics differ significantly and lower the residual RMS clearly."""
    if not ba.get("cameras"):
        return []
    gain = 1.0 - ba["rms_px_refined"] / max(ba["rms_px_stated"], 1e-12)
    return [j for j in free if ba["significance"][j] > min_significance and gain > min_gain]


def _summary(ba, cams) -> dict:
    """The bundle adjustment's figures for fusion.json (per camera by name)."""
    keys = ("method", "frames", "observations", "sigma_px", "rms_px_stated", "rms_px_refined", "chi2_gain")
    out = {k: ba[k] for k in keys if k in ba}
    for j in ba.get("cameras", {}):
        out.setdefault("cameras", {})[cams[j].name] = {
            "shift_m": ba["shift_m"][j], "angle_deg": ba["angle_deg"][j], "significance": ba["significance"][j],
            "sigma_centre_m": ba["sigma_centre_m"][j], "sigma_rotation_deg": ba["sigma_rotation_deg"][j]}
    return out


def repair_cameras(rec, obs, info, min_fraction=0.5, min_significance=100.0, min_gain=0.05,
                   check_frames=300) -> tuple:
    """The camera check before the fusion (module docstring): returns ``(rec, obs, passed)``.

    Parameters
    ----------
    rec : Recording
        Its rig's cameras are checked (markers.csv input with two or more cameras; otherwise
        nothing is done).
    obs : OpticalObservations
        The optical stage's result with the stated calibration.
    info : dict
        fusion.json content: gets ``camera_check``; warnings appended.
    min_fraction : float
        Fewer posed frames than this fraction: the wide-gate labelling is tried.
    min_significance, min_gain : float
        A camera is biased when its refinement's χ² (6 dof) exceeds ``min_significance`` and the
        residual RMS drops by more than ``min_gain`` (fraction).
    check_frames : int
        Frames used by the check (spread over the session); the refinement uses all.

    Returns
    -------
    rec : Recording
        With the refined extrinsics of the biased cameras (else unchanged).
    obs : OpticalObservations
        The optical stage run again with them (else unchanged).
    passed : bool
        False when a camera stays biased after the refinement or the wide labelling was needed
        and did not help.
    """
    cams = rec.rig.cameras
    if getattr(obs, "source", None) != "markers" or len(cams) < 2:
        return rec, obs, True
    blobs = raw_blobs(rec, obs)
    wide = _wide_observations(rec, obs, min_fraction)
    tried = _pose_fraction(obs) < min_fraction
    check = info["camera_check"] = {"wide_labelling": ("used" if wide is not None else "tried, too few poses")
                                    if tried else "not needed"}
    start = _session_obs(rec, wide if wide is not None else obs, blobs)
    limits = (min_significance, min_gain)
    ba, biased = _find_biased(rec.rig, start, None if wide is not None else check_frames, limits, check)
    check["stated"] = _summary(ba, cams)
    if not biased:
        check["passed"] = bool(_pose_fraction(obs) >= min_fraction or wide is None)
        return rec, obs, check["passed"]
    if wide is None:        # the check used a subset: refine on all frames
        ba = refine_extrinsics(rec.rig, start, biased)
    for _ in range(2):      # re-label with the refined cameras, refine again on the new labels
        rec = replace(rec, rig=with_extrinsics(rec.rig, {j: ba["cameras"][j] for j in biased}))
        obs = optical_observations(rec)
        ba = refine_extrinsics(rec.rig, _session_obs(rec, obs, blobs), biased)
    check["refined"] = _summary(ba, cams)
    check["refitted"] = {cams[j].name: {"R": rec.rig.cameras[j].R, "t": rec.rig.cameras[j].t} for j in biased}
    passed = check["passed"] = bool(ba.get("cameras")) and not _biased(ba, biased, *limits)
    _bias_warnings(check, [(cams[j], rec.rig.cameras[j]) for j in biased], wide is not None, passed, info)
    return rec, obs, passed


_LAST_TABLE: list = [None, None]
"""The last blob table built (a weak reference to its markers.csv frame, the table): the camera
check and the filter both need it, and building it is a sort of every blob."""


def forget_raw_blobs() -> None:
    """Drop the cached blob table (:func:`raw_blobs`; 36 MB an hour of two cameras): ``fuse`` calls
    it once the filter no longer needs the blobs."""
    _LAST_TABLE[:] = [None, None]


def raw_blobs(rec, obs):
    """Raw blobs (F, C, B, 2) of every optical frame of ``obs`` (None if they do not line up)."""
    if rec.markers is None:
        return None
    ref, table = _LAST_TABLE
    if ref is None or ref() is not rec.markers:
        table = blob_table(rec)
        _LAST_TABLE[:] = [weakref.ref(rec.markers), table]
    t_blobs, blobs, _ = table
    if len(t_blobs) != len(obs.t) or not np.allclose(t_blobs, obs.t, atol=1e-6):
        return None
    return blobs


def _session_obs(rec, obs, blobs):
    """The bundle adjustment's input: with three or more cameras every camera's blobs associated to
    the posed frames (:func:`mocap.optical.associated_observations`), since the tracker drops the
    pixels of a camera the others outvote; with two, the tracker's labels."""
    if blobs is None or len(rec.rig.cameras) < 3:
        return obs
    return associated_observations(rec.rig, obs, blobs)


def _find_biased(rig, start, max_frames, limits, check) -> tuple:
    """The bundle adjustment that names the biased camera(s), and their indices.

    All cameras but the first are refined together; if that finds a bias and there are three or
    more cameras, each camera is refined alone with all the others fixed (leave one camera out):
    the one whose refinement alone explains the residuals best is the biased one (it may be the
    first camera)."""
    C = len(rig.cameras)
    free = list(range(1, C))
    # a check: one Gauss-Newton step suffices when it stays far below the bias threshold
    ba = refine_extrinsics(rig, start, free, max_frames=max_frames, score_test=limits[0] / SCORE_MARGIN)
    biased = _biased(ba, free, *limits)
    if not biased or C < 3:
        return ba, biased
    check["joint"] = _summary(ba, rig.cameras)
    singles = {j: refine_extrinsics(rig, start, [j], max_frames=max_frames) for j in range(C)}
    singles = {j: s for j, s in singles.items() if s.get("cameras")}
    if not singles:
        return ba, biased
    j = min(singles, key=lambda j: singles[j]["rms_px_refined"])
    return singles[j], _biased(singles[j], [j], *limits)


def _bias_warnings(check, pairs, wide, passed, info) -> None:
    """``camera_bias`` per biased camera (``pairs`` of stated and refined cameras): its name and
    offset; ``camera_refined`` once."""
    names = [stated.name for stated, _ in pairs]
    for stated, refined in pairs:
        name = stated.name
        e = check["stated"]["cameras"][name]
        total = (float(np.linalg.norm(refined.center - stated.center)),
                 float(np.rad2deg(np.linalg.norm(quat.log_matrix(refined.R @ stated.R.T)))))
        check["refitted"][name].update(shift_m=total[0], angle_deg=total[1])
        warn(info, "camera_bias", f"camera {name}: its extrinsics in session.json are off by "
             f"{1e3 * total[0]:.1f} mm / {total[1]:.2f} deg (session bundle adjustment with the paddle's markers, "
             f"χ² {e['significance']:.0f} on 6 dof; residuals {check['stated']['rms_px_stated']:.2f} px RMS "
             f"→ {check['refined']['rms_px_refined']:.2f} px)"
             + ("; with them optical labelling found almost no paddle pose" if wide else ""),
             [name, total[0], total[1]])
    warn(info, "camera_refined", f"extrinsics of {', '.join(names)} refined from the session and the optical "
         f"stage run again (fusion.json camera_check.refitted)" + ("" if passed else
         "; the refined camera still disagrees with the others: the camera check failed"), names)



def _ambiguity_cause(obs) -> str:
    """Why a symmetric layout's labelling stayed ambiguous: the up direction at rests, seen through the
    IMU mount, fit none of its labellings (a wrong mount rotation), there was no rest to give one, or
    none was given (no imu.csv)."""
    rests = obs.info.get("rest_up_frames")
    why = "the marker layout (session.json paddle.markers) is symmetric and its labellings are told apart by the "
    if rests:
        return why + (f"accelerometer's up at rests seen through the IMU mount: at {rests} resting frames it fits none "
                      "of them, so the IMU mount rotation in session.json (paddle.imu.quaternion) is likely wrong")
    if rests == 0:
        return why + "accelerometer's up at rests, and the recording has no rest (gyro and accelerometer quiet)"
    return why + "accelerometer's up at rests, which was not given"


def no_pose_cause(obs, rec, info) -> str:
    """The likely cause, in words, of an optical stream that gave no paddle pose at all."""
    if obs.source == "poses":
        return "poses.csv has no row with a finite pose"
    if obs.source == "markers3d":
        return ("markers3d.csv has no frame whose markers fit the paddle's layout (session.json paddle.markers; "
                "three finite markers needed)")
    cams = rec.markers["camera"].nunique() if rec.markers is not None else 0
    if cams < 2:
        return f"markers.csv has blobs of {cams} camera(s): triangulation needs two"
    seen, frames, posable = _markers_in_view(rec.markers)
    if posable == 0:
        return (f"the markers were hardly in view: {seen} blobs in {frames} frames, and in no frame did two cameras "
                "each see three (a pose needs them): the cameras (session.json cameras[] R, t) do not look where "
                "the paddle moved, or its LEDs were off")
    wide = info.get("camera_check", {}).get("wide_labelling") == "tried, too few poses"
    also = f" (also with gates of {WIDE_GATES[-1]['epipolar_gate']:g} px)" if wide else ""
    ambiguous = int(obs.info.get("ambiguous_frames", 0))
    if ambiguous:
        return f"the marker labelling stayed ambiguous ({ambiguous} frames): " + _ambiguity_cause(obs)
    if obs.info.get("candidates", 0) == 0:
        return (f"the cameras' blobs never meet on epipolar lines{also}: the camera calibration in session.json "
                "(cameras[].K, dist, R, t) is off, or the cameras did not see the markers at the same time")
    return (f"the triangulated points never match the paddle's marker layout{also}: session.json paddle.markers "
            "or the camera calibration (cameras[]) is off")


def _markers_in_view(markers) -> tuple:
    """markers.csv's finite blobs, its frames (distinct times) and the frames in which at least two
    cameras each have three blobs or more (a necessary condition for a paddle pose)."""
    finite = markers[np.isfinite(markers["u"].to_numpy(float)) & np.isfinite(markers["v"].to_numpy(float))]
    per_camera = finite.groupby(["t", "camera"], observed=True).size()
    posable = int(((per_camera >= 3).groupby(level=0).sum() >= 2).sum())
    return len(finite), int(markers["t"].nunique()), posable
