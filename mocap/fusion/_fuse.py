"""The paddle trajectory from a recording: IMU + optical fusion, optical only, or inertial only.

:func:`fuse` is the stage's entry point (``strokelab fuse`` calls it):

- ``mode="fused"`` (default): the error-state Kalman filter (:class:`mocap.fusion.ErrorStateKF`;
  tightly coupled pixel updates for markers.csv, 3-D marker updates for markers3d.csv, pose
  updates for poses.csv) followed by the RTS smoother (:func:`mocap.fusion.smooth`;
  ``causal=True``: the forward filter alone, what a real-time controller would see). Without an
  optical stream it is IMU-only (strapdown); without imu.csv it is optical only.
- ``mode="optical"``: :func:`mocap.optical.optical_trajectory` at the optical frame times.
- ``mode="inertial"``: strapdown integration (:func:`mocap.inertial.integrate`) from the initial
  state (first optical pose, resting accelerometer and gyro).

First the camera check (markers.csv): a camera whose extrinsics in session.json are off is found
by a session bundle adjustment with the paddle's markers as calibration object, named and refined,
and the optical stage run again (:func:`mocap.fusion.repair_cameras`). An optical stream that
then gives no paddle pose at all is an :class:`mocap.base.InputError` naming the likely cause (no
silent fall-back to an inertial trajectory that drifts metres). Then, before filtering, four
estimates are made on the (repaired) data and used only when clearly identified, each reported
in fusion.json: time-offset estimation (``imu_time_offset``: offset within ±0.5 s and linear
drift, refined from the filter's innovations on short sessions and after a drift or before a mount correction on long ones; :mod:`mocap.fusion._clock`), mount-rotation estimation (``imu_mount_rotation``: the sensor → paddle rotation), lever-arm (mount) estimation
(``lever_arm``: a tracker whose body origin is not the paddle origin the session assumes) and
gyro-scale estimation (``gyro_scale``: the gyro's scale-factor / misalignment matrix, refined from the filter's
innovations once found: ``gyro_scale.refinement``). A mount rotation or lever arm
corrected there is refined from the filter's own innovations (``mount_refinement``;
:mod:`mocap.fusion._mount_refinement`); one not corrected there is checked against them on a
window (``imu_mount_rotation.stated_check``), and corrected when they identify a difference
(:mod:`mocap.fusion._mount_correction`). A refined lever arm that is session.json's IMU position
turned by a symmetry of the marker layout means the mount rotation is typed off by that turn and the
markers were labelled in the turned frame: the recording is fused again from the optical stage with
the rotation turned back (fusion.json ``layout_turn``).

Every correction applied and every estimate not identified is an entry of fusion.json
``warnings`` (:func:`mocap.fusion.warn`); a fusion that diverged raises
:class:`mocap.fusion.FusionDiverged` (an InputError) instead of returning a trajectory.

Measurement noise that the recording does not state is estimated from the data
(:mod:`mocap.fusion._noise`): the IMU white noise from the initial rest, the optical noise by
covariance matching on the innovations of filter passes over the busiest windows.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path

import numpy as np

from ..base import InputError, Trajectory, write_text
from ..io import stream_arrays
from ..optical import optical_observations, optical_trajectory
from ._camera_check import camera_residuals, forget_raw_blobs, no_pose_cause, raw_blobs, repair_cameras
from ._clock import coarse_times, innovation_times, refined_times, timing_warnings
from ._camera_offsets import camera_clock_offsets, camera_imu_offsets, onto_imu_clock, with_camera_clocks
from ._divergence import check_divergence, likely_cause
from ._filter import MODELS, ErrorStateKF, SharedPreintegration
from ._heap import large_arrays_mapped, release_freed_memory
from ._gyro_scale_refinement import refined_gyro
from ._initialisation import initial_state, rest_mask
from ._mount import estimate_mount, untested_warnings
from ._mount_correction import LayoutTurn, layout_turn_warning, mount_check_pending, refined_rig, settled_mount_check
from ._mount_refinement import stated_rotation_fits
from ._mount_rotation import estimate_mount_rotation, prefilter_correction_message
from ._noise import estimate_measurement_noise, imu_noise
from ._passes import add_output, before_first_pose, inertial_trajectory, run_pass
from ._report import filter_report
from ._warnings import warn, warn_optical_gaps

MODES = ("fused", "optical", "inertial")
TIMING_PASSES = 4   # innovation timing passes at most: again while a pass moves the IMU times (mocap.fusion._clock)


@dataclass
class FusionResult:
    """A fused paddle trajectory and what the fusion learnt on the way.

    Attributes
    ----------
    trajectory : Trajectory
        Paddle origin, world frame, at the IMU sample times (optical frame times for mode optical).
    info : dict
        The fusion.json content: mode, estimated biases, noise, innovation / NIS statistics, gated
        outliers, optical gaps, clipped samples, timing.
    observations : mocap.optical.OpticalObservations or None
        The optical observations ``fuse`` tracked again itself when it turned session.json's mount
        rotation back by the marker layout's symmetry (fusion.json ``layout_turn``: the markers are
        labelled through the mount); None otherwise (it used the ones it was given or tracked once).
    checked_observations : mocap.optical.OpticalObservations or None
        Mode fused, when ``fuse`` was given ``observations``: those after the camera check (with a
        biased camera's extrinsics refined), what mode optical turns into its trajectory
        (:func:`mocap.optical.optical_trajectory`); None otherwise.
    """

    trajectory: Trajectory
    info: dict
    observations: object = None
    checked_observations: object = None

    def save(self, out_dir, overwrite: bool = False) -> Path:
        """Write ``out_dir/trajectory.csv`` and ``out_dir/fusion.json`` atomically.

        ``out_dir`` is created if missing; an existing trajectory.csv raises FileExistsError
        unless ``overwrite``.
        """
        out = Path(out_dir)
        if (out / "trajectory.csv").exists() and not overwrite:
            raise FileExistsError(f"{out / 'trajectory.csv'}: already exists (use --force to overwrite)")
        out.mkdir(parents=True, exist_ok=True)
        self.trajectory.to_csv(out / "trajectory.csv")
        write_text(out / "fusion.json", json.dumps(_jsonable(self.info), indent=2) + "\n")
        return out


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def _imu_arrays(rec):
    # C-contiguous and writable (pandas may hand out read-only views): the compiled kernels then get
    # one array layout (a read-only array compiles a second signature or is copied at every call);
    # the reader's own arrays where imu.csv was read (no second copy of the stream), never written
    t, gyro, accel = stream_arrays(rec.imu, "t", ("gx", "gy", "gz"), ("ax", "ay", "az"))
    if len(t) < 4:
        raise InputError("imu.csv needs at least 4 samples", file=rec.path / "imu.csv" if rec.path else None)
    return t, gyro, accel


def _measurement_kind(obs, coupling, rig) -> str:
    src = getattr(obs, "source", "markers")
    if coupling not in ("auto", "tight", "loose"):
        raise ValueError("coupling must be auto, tight or loose")
    if coupling == "loose" or src == "poses":
        return "pose"
    if src == "markers" and len(getattr(obs, "pix_frame", [])) and len(rig.cameras):
        return "pixels"
    if len(rig.paddle.markers) and np.isfinite(obs.markers3d).any():
        return "markers3d"
    return "pose"


def fuse(rec, mode: str = "fused", causal: bool = False, progress=None, observations=None,
         coupling: str = "auto", calibration_window: float = 18.0, estimate_offset: bool = True,
         estimate_lever: bool = True, estimate_gyro_scale: bool = True, estimate_mount_rotation: bool = True,
         check_cameras: bool = True, **filter_params) -> FusionResult:
    """Estimate the paddle trajectory of a recording.

    Parameters
    ----------
    rec : Recording
    mode : {"fused", "optical", "inertial"}
    causal : bool
        Fused mode: the forward filter only (no RTS smoothing).
    progress : callable, optional
        ``progress(done, total)``, in percent (``total = 100``), never going back: a second pass
        after a layout turn fills what the first left of the bar.
    observations : OpticalObservations, optional
        Precomputed :func:`mocap.optical.optical_observations` of ``rec``.
    coupling : {"auto", "tight", "loose"}
        ``auto``/``tight``: pixel updates for markers.csv, marker updates for markers3d.csv;
        ``loose``: always the optical pose.
    calibration_window : float
        Total length (s) of the measurement-noise estimation windows (the three with the most
        motion; each at most 10 % of the session, at least 4 s); 0 = use the filter's defaults.
    estimate_offset : bool
        Time-offset estimation: estimate the IMU–optical time offset
        (:func:`mocap.fusion.estimate_time_offset`) and apply it when it is clearly identified.
    estimate_lever : bool
        Lever-arm (mount) estimation: estimate the IMU lever arm (the IMU origin relative to the
        optical body origin; :func:`mocap.fusion.estimate_mount`) from the optical poses and the IMU, and use
        it instead of the session's ``paddle.imu.position`` when it is clearly identified
        (fusion.json ``lever_arm``).
    estimate_gyro_scale : bool
        Gyro-scale estimation: estimate the gyro scale-factor / misalignment matrix ``M`` from the
        optical rotations between frames (:func:`mocap.fusion.estimate_gyro_scale`) and correct the
        readings to ``(I + M) ω`` when it is clearly identified (fusion.json ``gyro_scale``).
    estimate_mount_rotation : bool
        Mount-rotation estimation: the sensor → paddle rotation from gyro vs optical rotations
        (:func:`mocap.fusion.estimate_mount_rotation`), used instead of the session's
        ``paddle.imu.quaternion`` when they disagree clearly (fusion.json ``imu_mount_rotation``).
    check_cameras : bool
        Camera self-check (markers.csv, two or more cameras), first of all the estimates: a session
        bundle adjustment (:func:`mocap.fusion.repair_cameras`) names a camera with biased
        extrinsics (warning ``camera_bias``), refines them and runs the optical stage again, so that
        the time-offset, mount and lever-arm estimates see repaired optical data (not applied when
        the check fails); after the fusion the per-camera reprojection residuals of the fused poses
        are reported (fusion.json ``camera_check``).
    **filter_params
        Passed to :class:`mocap.fusion.ErrorStateKF` (override noise, gate, ...).

    Returns
    -------
    FusionResult
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}")
    reported = [0.0]                # the fraction reported last: a second pass carries on from it

    def first(done, total):
        reported[0] = done / total
        progress(done, total)

    run = partial(_fuse, mode=mode, causal=causal, started=(time.process_time(), time.perf_counter()),
                  settings=_Settings(coupling, calibration_window, estimate_offset, estimate_lever, estimate_gyro_scale,
                                     filter_params, estimate_mount_rotation, check_cameras))
    try:
        return run(rec, observations, progress=None if progress is None else first)
    except LayoutTurn as turn:      # the markers were labelled in a turned paddle frame: again, with the mount turned back
        turned = turn.recording(rec)
        obs = optical_observations(turned)
        f0 = reported[0]            # the second pass fills the rest of the bar (monotone over the whole fuse)
        rest = None if progress is None else lambda done, total: progress(round(100 * (f0 + (1 - f0) * done / total)), 100)
        result = run(turned, obs, progress=rest, layout_turn=(turn, np.asarray(rec.rig.paddle.imu_quaternion, float)))
        return replace(result, observations=obs)


def _fuse(rec, observations, mode, causal, progress, started, settings, layout_turn=None) -> FusionResult:
    """:func:`fuse` with its options in ``settings``; ``started`` (CPU s, wall s) when it was called;
    ``layout_turn`` (:class:`mocap.fusion._mount_correction.LayoutTurn`, session.json's rotation):
    the second pass of a mount rotation turned back by the marker layout's symmetry."""
    clock, wall = started
    info = {"format": "strokelab-fusion", "version": 1, "mode": mode, "causal": bool(causal), "warnings": []}
    if layout_turn is not None:
        layout_turn_warning(info, *layout_turn)
    settings = replace(settings, restart_on_turn=layout_turn is None)
    say = (lambda f: progress(round(100 * f), 100)) if progress is not None else (lambda f: None)
    has_imu = rec.imu is not None and len(rec.imu) > 0
    large_arrays_mapped()
    obs = observations
    if obs is None and rec.optical_kind is not None:
        obs = optical_observations(rec)
    say(0.1)
    rec, obs, cameras_ok = _checked_cameras(rec, obs, mode, settings.check_cameras, info)
    say(0.15)
    checked = obs if observations is not None else None     # the caller holds them: kept for its optical curve
    release_freed_memory()          # the optical stage's temporaries: not kept under the filter's history
    if obs is not None:             # frames whose labelling stayed ambiguous: no pose, bridged by the IMU
        info["ambiguous_frames"] = int(obs.info.get("ambiguous_frames", 0))
    mode = _usable_mode(mode, has_imu, obs, info, rec)
    if mode == "optical":
        if obs is None:
            raise InputError("mode optical needs an optical stream", file=rec.path)
        info["used_mode"] = "optical"
        info["optical"] = {"frames": len(obs.t), "frames_with_pose": int(np.sum(obs.pose_ok))}
        return _finish(optical_trajectory(obs), info, clock, wall, say)
    if not has_imu:
        raise InputError("mode inertial needs imu.csv", file=rec.path)
    t, gyro, accel = _imu_arrays(rec)
    rest = _rest(rec.rig, t, gyro, accel)          # once: the IMU noise and every start state use it
    noise = imu_noise(rec, t, gyro, accel, rest)
    info["imu"] = {"samples": len(t), "rate_hz": float((len(t) - 1) / (t[-1] - t[0]))}
    if mode == "inertial":
        info["used_mode"] = "inertial"
        traj = inertial_trajectory(rec, t, gyro, accel, obs, noise, info, rest)
        info["noise"] = {k: noise[k] for k in ("gyro_noise", "accel_noise")}
        return _finish(traj, info, clock, wall, say)
    if not cameras_ok:
        settings = replace(settings, estimate_lever=False, estimate_gyro_scale=False, estimate_mount_rotation=False)
        warn(info, "mount_estimates_skipped", "the camera check failed: the IMU mount rotation, lever-arm and "
             "gyro-scale estimates are not applied (a bad camera would make them fit its error)", 0)
    if observations is None and obs.pose_cov is not None and _measurement_kind(obs, settings.coupling, rec.rig) != "pose":
        obs = replace(obs, pose_cov=None)       # only the pose updates use it (64 MB an hour); obs is ours
    traj = _fused(rec, obs, t, gyro, accel, noise, causal, settings, info, clock, say, rest)
    if settings.check_cameras and info.get("measurement") == "pixels":
        _fused_camera_check(rec, obs, traj, info)
    return replace(_finish(traj, info, clock, wall, say), checked_observations=checked)


def _checked_cameras(rec, obs, mode, check_cameras, info) -> tuple:
    """The camera check before everything else (:func:`mocap.fusion.repair_cameras`): the recording
    and observations with a biased camera's extrinsics refined, and whether the check passed."""
    if not check_cameras or obs is None or mode == "inertial":
        return rec, obs, True
    return repair_cameras(rec, obs, info)


def _fused_camera_check(rec, obs, traj, info) -> None:
    """Per-camera reprojection residuals of the fused poses (fusion.json ``camera_check.fused``); a
    camera still biased against them is a warning."""
    strip = lambda es: [{k: v for k, v in e.items() if k not in ("R", "t")} for e in es]
    checks = camera_residuals(traj, obs, rec.rig)
    info.setdefault("camera_check", {})["fused"] = strip(checks)
    for e in checks:
        if e["biased"]:
            warn(info, "camera_residuals_biased", f"camera {e['camera']}: reprojection residuals of the fused poses "
                 f"{e['rms_px']:.2f} px RMS drop to {e['rms_px_refitted']:.2f} px when its extrinsics move "
                 f"{1e3 * e['shift_m']:.1f} mm / {e['angle_deg']:.2f} deg: its calibration may be off", e["camera"])


def _usable_mode(mode, has_imu, obs, info, rec) -> str:
    """The mode the data allow: fused falls back to optical (no imu.csv) or inertial (no optical
    stream); an optical stream without a single pose is an error naming the likely cause."""
    if mode == "inertial":
        return mode
    if mode == "fused" and not has_imu:
        info["note"] = "no imu.csv: optical only"
        return "optical"
    if obs is None:
        if mode == "fused":
            info["note"] = "no optical stream: inertial only"
            return "inertial"
        return mode
    if not np.any(np.asarray(obs.pose_ok, bool)):
        raise InputError(f"no optical frame gave a paddle pose, nothing written; likely cause: {no_pose_cause(obs, rec, info)}",
                         file=rec.path)
    return mode


@dataclass
class _Settings:
    """The fused mode's options of :func:`fuse`."""

    coupling: str
    calibration_window: float
    estimate_offset: bool
    estimate_lever: bool
    estimate_gyro_scale: bool
    filter_params: dict
    estimate_mount_rotation: bool = True
    check_cameras: bool = True
    restart_on_turn: bool = False


def _filter_for(rig, obs, noise, imu_rate, filter_params) -> tuple:
    """The filter with the session's IMU noise and ranges, and the optical frame period (s)."""
    params = dict(gyro_noise=noise["gyro_noise"], accel_noise=noise["accel_noise"],
                  gyro_walk=noise["gyro_walk"], accel_walk=noise["accel_walk"],
                  gyro_range=rig.imu.gyro_range, accel_range=rig.imu.accel_range)
    period = float(np.median(np.diff(obs.t))) if len(obs.t) > 1 else 1.0 / rig.optical_rate_hz
    params["max_steps"] = int(max(8, np.ceil(imu_rate * period) + 2))
    params["recover_after"] = int(max(3, round(0.1 / period)))      # 0.1 s of fully rejected frames
    params.update(filter_params)
    return ErrorStateKF(**params), period


def _mount_rotation(t, gyro, obs, rig, info, check=None, min_angle_deg=0.5, alpha=1e-3, confirm_below_deg=2.0,
                    significance=5.0):
    """The rig with the IMU mount rotation estimated from the data when the session's disagrees
    clearly: by more than ``min_angle_deg``, significantly (Hotelling's test of the time-blocked
    jackknife at p < ``alpha``, and predicting the pairs it was not fitted on better than session.json's
    mount by more than the standard error of that gain: :func:`mocap.fusion.estimate_mount_rotation`)
    and, with ``check``, still after the estimate is refined from the filter's innovations
    (:func:`mocap.fusion._mount_refinement.stated_rotation_fits`; an estimate the refinement cannot
    confirm, not converging within its reach, only beyond ``significance`` jackknife sigmas: else
    session.json's rotation is checked on the settled times, :func:`mocap.fusion._mount_check.check_stated_mount`).

    A correction under ``confirm_below_deg`` (within reach of the refinement from the innovations,
    :func:`mocap.fusion._mount_refinement.refine_mount`) is only provisional (``provisional``): the
    estimate is 0.1-1.3° off on fault-free simulated sessions (the optical orientations' own errors,
    which follow the angular rate), and ``check`` runs before the innovation timing, when a clock
    drift still looks like a mount error. It is announced (or quietly withdrawn) once it has been refined
    on the settled times (:func:`mocap.fusion._mount_correction.refined_rig`)."""
    est = estimate_mount_rotation(t, gyro, obs, rig.paddle.imu_quaternion)
    info["imu_mount_rotation"] = est
    est["applied"] = bool(est["identified"] and est["angle_deg"] > min_angle_deg and est["p_value"] < alpha
                          and est["held_out_gain"] > est["held_out_gain_sigma"])
    if est["applied"] and check is not None:
        est["innovation_check"] = check(est["quaternion_estimated"])
        # refined from the innovations, the estimate still differs from session.json's; a refinement that
        # does not converge within its reach (the estimate is off, e.g. by a clock offset the coarse timing
        # left, or the markers were labelled in a frame the layout's symmetry turned) confirms nothing:
        # then the estimate must stand out of its own uncertainty by ``significance`` sigmas
        check_ = est["innovation_check"]
        est["applied"] = not check_["agrees"] and (check_["identified"] or
                                                  est["angle_deg"] > significance * np.max(est["sigma_deg"]))
    if est["applied"]:
        est["provisional"] = bool(est["angle_deg"] < confirm_below_deg)
        if not est["provisional"]:
            warn(info, "imu_mount_rotation_corrected", prefilter_correction_message(est), est["angle_deg"])
        return replace(rig, paddle=replace(rig.paddle, imu_quaternion=est["quaternion_estimated"]))
    if not est["identified"]:
        warn(info, "imu_mount_rotation_unidentified", f"the IMU mount rotation could not be checked against the data "
             f"({est['pairs']} rotating frame pairs, axis spread {est.get('spread', 0.0):.3f})", est["pairs"])
    return rig


def _rest(rig, t, gyro, accel):
    """:func:`mocap.fusion.rest_mask` of the IMU samples (N,) bool."""
    return rest_mask(t, gyro, accel, float(np.linalg.norm(rig.gravity)))


def _start(t, gyro, accel, obs, rig, noise, rest):
    return initial_state(t, gyro, accel, obs, rig.paddle, rig.gravity, noise["gyro_bias_sigma"],
                         noise["accel_bias_sigma"], rest=rest)


def _mount_and_gyro_scale(t, gyro, accel, obs, rig, noise, init, init_info, settings, info, rest) -> tuple:
    """Lever-arm and gyro-scale estimation (one pass over the optical poses and the IMU), each
    applied only when clearly identified; returns the corrected gyro, rig, start state (and its
    info) and the corrected gyro's rest mask."""
    est = estimate_mount(t, gyro, accel, obs, rig.paddle, rig.gravity, init.bg, init.ba,
                         rotation_uncertain=bool(info.get("imu_mount_rotation", {}).get("applied")))
    gyro_scale, lever = est["gyro_scale"], est["lever_arm"]
    gyro_scale["applied"] = bool(settings.estimate_gyro_scale and gyro_scale["identified"])
    lever["applied"] = bool(settings.estimate_lever and lever["identified"])
    info["gyro_scale"], info["lever_arm"] = gyro_scale, lever
    untested_warnings(info, lever if settings.estimate_lever else None,
                      gyro_scale if settings.estimate_gyro_scale else None)
    if gyro_scale["applied"]:
        gyro = gyro @ (np.eye(3) + gyro_scale["matrix"]).T
    if lever["applied"]:
        imu_position = np.asarray(rig.paddle.imu_position, float) + lever["correction_paddle_m"]
        rig = replace(rig, paddle=replace(rig.paddle, imu_position=imu_position))
        lever["imu_position_used_m"] = rig.paddle.imu_position
        d = 1e3 * np.asarray(lever["correction_paddle_m"])
        warn(info, "lever_arm_corrected", f"the IMU lever arm in session.json (paddle.imu.position "
             f"{np.round(1e3 * (imu_position - lever['correction_paddle_m']), 1).tolist()} mm) disagrees with the data "
             f"by {np.round(d, 1).tolist()} ± {np.round(1e3 * np.asarray(lever['sigma_m']), 1).tolist()} mm; used "
             f"{np.round(1e3 * imu_position, 1).tolist()} mm", float(np.linalg.norm(d)) * 1e-3)
    if gyro_scale["applied"]:
        warn(info, "gyro_scale_corrected", f"gyro scale error {np.round(100 * gyro_scale['scale_error'], 2).tolist()} % "
             f"and misalignment {1e3 * gyro_scale['misalignment_rms_rad']:.1f} mrad RMS found and corrected",
             gyro_scale["scale_error"])
    if gyro_scale["applied"]:
        rest = _rest(rig, t, gyro, accel)
    if gyro_scale["applied"] or lever["applied"]:
        init, init_info = _start(t, gyro, accel, obs, rig, noise, rest)
    return gyro, rig, init, init_info, rest


def _fused(rec, obs, t, gyro, accel, noise, causal, settings, info, clock, say, rest) -> Trajectory:
    """Mode fused: estimates before the filter, the filter + smoother, the part before the first pose
    (``rest``: the IMU samples' rest mask)."""
    rig = rec.rig
    kind = _measurement_kind(obs, settings.coupling, rig)
    ekf, period = _filter_for(rig, obs, noise, info["imu"]["rate_hz"], settings.filter_params)
    clocks = None
    if settings.estimate_offset and obs.source == "markers" and len(rig.cameras) >= 3:   # cameras' own clocks
        clocks = camera_clock_offsets(obs, rig)
        rec, obs = with_camera_clocks(rec, obs, clocks)        # re-stamped and tracked again
    blobs = raw_blobs(rec, obs) if MODELS[kind].uses_raw_blobs else None
    if kind == "pixels" and obs.staggered:        # staggered triggers: each camera's pixels at its own time
        obs, blobs = obs.per_camera(blobs)
        info["optical_update_times"] = "per camera"
    t_stamp = t
    if settings.estimate_offset:
        t = coarse_times(t, gyro, accel, obs, rig.gravity, info)
    say(0.2)
    if settings.estimate_mount_rotation:
        check = partial(stated_rotation_fits, ekf, t, gyro, accel, obs, kind, rig, noise)
        rig = _mount_rotation(t, gyro, obs, rig, info, check)
    say(0.25)
    if settings.estimate_offset:
        # cameras moved onto their mean clock: no reason left to expect it on the IMU's, so no minimum offset
        own = clocks is not None and clocks["differ"]
        t = refined_times(t, t_stamp, gyro, obs, rig, info["imu_time_offset"], **({"min_offset": 0.0} if own else {}))
        if own:                                         # no one camera clock to put the result on: the IMU's
            obs, t = onto_imu_clock(obs, t_stamp, t), t_stamp
    stages = {"setup_s": time.process_time() - clock}   # optical observations, IMU noise, time offset
    first_warning = len(info["warnings"])                # the entries _prepared makes start here
    ekf_cal, gyro_used, rig_used, init = _prepared(t, gyro, accel, obs, kind, rig, noise, ekf, settings, info, stages,
                                                   first_warning, rest, defer_mount_check=settings.estimate_offset)
    say(0.4)
    share = None                    # the timing's run on the final times: its preintegration is the final pass's
    if settings.estimate_offset:
        c0 = time.process_time()
        share = SharedPreintegration()
        t_new = innovation_times(ekf_cal, t, t_stamp, gyro_used, accel, obs, kind, rig_used, init,
                                 info["imu_time_offset"], share=share)
        stages["innovation_timing_s"] = time.process_time() - c0
        if t_new is t:                  # the check of session.json's mount left for the settled times
            c0 = time.process_time()
            settled_mount_check(ekf_cal, t, gyro_used, accel, obs, kind, rig_used, noise, info)
            stages["noise_calibration_s"] += time.process_time() - c0
            if mount_check_pending(info) and "innovations" not in info["imu_time_offset"]:   # a long session's
                c0 = time.process_time()        # timing first: a clock error the rotation left looks like a mount error
                t_new = innovation_times(ekf_cal, t, t_stamp, gyro_used, accel, obs, kind, rig_used, init,
                                         info["imu_time_offset"], share=share, suspect=True)
                stages["innovation_timing_s"] += time.process_time() - c0
        moved = t_new is not t
        if moved or mount_check_pending(info):   # everything after the timing again, on the settled times
            t, share = t_new, None
            ekf_cal, gyro_used, rig_used, init = _prepared(t, gyro, accel, obs, kind, rig, noise, ekf, settings,
                                                           info, stages, first_warning, rest)
        for _ in range(TIMING_PASSES - 1):
            if not moved:
                break   # the timing again, on the filter prepared for its times (start state, noise and mount
            c0, share = time.process_time(), SharedPreintegration()     # fitted on the old ones bias it)
            t_new = innovation_times(ekf_cal, t, t_stamp, gyro_used, accel, obs, kind, rig_used, init,
                                     info["imu_time_offset"], share=share)
            stages["innovation_timing_s"] += time.process_time() - c0
            moved = t_new is not t
            if moved:
                t, share = t_new, None
                ekf_cal, gyro_used, rig_used, init = _prepared(t, gyro, accel, obs, kind, rig, noise, ekf,
                                                               settings, info, stages, first_warning, rest)
        _clock_report(info, clocks)
    ekf, gyro, rig = ekf_cal, gyro_used, rig_used
    release_freed_memory()
    say(0.5)
    early = init.t > t[0] + 1e-9     # IMU samples before the first optical pose: the same filter, run backwards
    before = (lambda d: before_first_pose(ekf, t, gyro, accel, obs, kind, rig, init, blobs, causal, d)) if early else None
    done = run_pass(ekf, t, gyro, accel, obs, kind, rig, init, blobs, causal,
                    lambda step, steps: say(0.5 + 0.3 * step / steps), before=before, output=False, share=share)
    blobs = before = share = None       # only the filter reads the raw blobs: not kept beside the output
    forget_raw_blobs()                  # (36 MB an hour)
    add_output(done, rig, init, causal)
    stages.update(ekf.timing_)
    stages["smoother_s"] = done.smoother_s
    stages["imu_rate_output_s"] = done.output_s
    say(0.85)
    traj = done.trajectory
    if early:
        info["before_first_pose"] = {
            "t_end": init.t, "method": "filter + RTS smoother run backwards in time from the smoothed start "
                                       "state (also in causal mode: nothing causal exists before the start)"}
        stages["before_first_pose_s"] = done.before_s
    if t is not t_stamp:        # back to the IMU's own time stamps
        traj = done.trajectory = traj.interpolate(t_stamp)    # the first one freed (167 MB an hour)
    info.update(filter_report(ekf, done.forward, done.states, noise, period, causal))
    check_divergence(done.forward, traj, obs, info, likely_cause(info))
    info["timing_stages"] = stages
    return traj


def _prepared(t, gyro, accel, obs, kind, rig, noise, ekf, settings, info, stages, first_warning: int, rest,
              defer_mount_check: bool = False) -> tuple:
    """The start state, the lever-arm and gyro-scale estimates and the noise calibration for the IMU
    times ``t``: (calibrated filter, corrected gyro, rig, start state). The warnings from index
    ``first_warning`` on are its own: run again after a timing correction, it replaces them (and the
    entries of its first run). ``rest``: the rest mask of ``gyro``, ``accel``. ``defer_mount_check``:
    a difference of session.json's mount found by the check is not corrected yet
    (:func:`mocap.fusion._mount_correction.refined_rig`)."""
    del info["warnings"][first_warning:]
    init, init_info = _start(t, gyro, accel, obs, rig, noise, rest)
    if settings.estimate_lever or settings.estimate_gyro_scale:
        gyro, rig, init, init_info, rest = _mount_and_gyro_scale(t, gyro, accel, obs, rig, noise, init, init_info,
                                                                 settings, info, rest)
    info["used_mode"] = "fused"
    info["measurement"] = kind
    info["initialisation"] = init_info
    user_noise = {"pixel_sigma", "marker_sigma", "pose_sigma"} & set(settings.filter_params)
    c0 = time.process_time()
    # the three busiest windows, together at most ~30 % of the session (at least 4 s each)
    length = min(settings.calibration_window / 3.0, max(4.0, 0.1 * (t[-1] - init.t)))
    calibrate = settings.calibration_window > 0 and not user_noise
    ekf_cal = ekf
    if calibrate:
        ekf_cal, info["noise_calibration"] = estimate_measurement_noise(ekf, t, gyro, accel, obs, kind, rig, init,
                                                                        noise, length)
    if info.get("gyro_scale", {}).get("applied") and kind != "pose":    # found: refined from the pixels' innovations
        refined_g = refined_gyro(ekf_cal, t, gyro, accel, obs, kind, rig, noise, info)
        if refined_g is not None:
            gyro, rest = refined_g, _rest(rig, t, refined_g, accel)
            init, info["initialisation"] = _start(t, gyro, accel, obs, rig, noise, rest)
    refined = refined_rig(ekf_cal, t, gyro, accel, obs, kind, rig, noise, info,   # a mount fault found: refined
                          defer_check=defer_mount_check, restart_on_turn=settings.restart_on_turn)
    if refined is not None:
        rig = refined
        init, info["initialisation"] = _start(t, gyro, accel, obs, rig, noise, rest)
        if calibrate:
            ekf_cal, info["noise_calibration"] = estimate_measurement_noise(ekf, t, gyro, accel, obs, kind, rig,
                                                                            init, noise, length)
    stages["noise_calibration_s"] = stages.get("noise_calibration_s", 0.0) + time.process_time() - c0
    return ekf_cal, gyro, rig, init


def _clock_report(info, clocks) -> None:
    """The timing warnings and, with the cameras' own clocks, their offsets to the IMU's."""
    timing_warnings(info["imu_time_offset"], info)
    if clocks is not None:
        info["camera_imu_time_offsets"] = camera_imu_offsets(clocks, info["imu_time_offset"])
        if clocks["differ"]:
            warn(info, "camera_clocks_applied", f"cameras' clocks differ by up to {1e3 * clocks['spread_s']:.2f} ± "
                 f"{1e3 * clocks['spread_sigma_s']:.2f} ms: each camera's pixels used at its corrected time",
                 clocks["spread_s"])


def _finish(traj, info, clock, wall, say) -> FusionResult:
    cpu = time.process_time() - clock
    elapsed = time.perf_counter() - wall
    info["duration_s"] = traj.duration
    warn_optical_gaps(info)
    info["timing"] = {"cpu_s": cpu, "wall_s": elapsed,
                      "realtime_factor_cpu": traj.duration / cpu if cpu > 0 else None}
    say(1.0)
    return FusionResult(traj, info)
