"""The paddle trajectory from a recording: IMU + optical fusion, optical only, or inertial only.

:func:`fuse` is the stage's entry point (``strokelab fuse`` calls it):

- ``mode="fused"`` (default): the error-state Kalman filter of :mod:`mocap.eskf` (tightly coupled
  pixel updates for markers.csv, 3-D marker updates for markers3d.csv, pose updates for poses.csv)
  followed by the RTS smoother of :mod:`mocap.smoother` (``causal=True``: the forward filter alone,
  what a real-time controller would see). Without an optical stream it is IMU-only (strapdown);
  without imu.csv it is optical only.
- ``mode="optical"``: ``mocap.optical.optical_trajectory`` at the optical frame times.
- ``mode="inertial"``: strapdown integration (:mod:`mocap.strapdown`) from the initial state
  (first optical pose, resting accelerometer and gyro).

Before filtering, the IMU mount is checked against the optical poses
(:func:`mocap._fusion_lever.calibrate_mount`): a lever arm that differs from the session's
(e.g. a tracker whose body origin is not the paddle origin the session assumes) and the gyro's
scale-factor / misalignment matrix are estimated and used only when clearly identified; both
are reported in fusion.json (``lever_arm``, ``gyro_scale``).

Measurement noise that the recording does not state is estimated from the data: the IMU white
noise from the initial rest, the optical noise by covariance matching on the innovations of a
calibration pass over the first ``calibration_window`` seconds (robust: median absolute
deviation of the innovations minus the filter's predicted part ``H P⁻ Hᵀ``).
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from . import quaternion as quat
from ._fusion_init import initial_state, rest_mask
from ._fusion_lever import calibrate_mount
from ._fusion_timing import estimate_time_offset
from ._fusion_output import imu_rate_states, paddle_trajectory
from .atomic import write_text
from .errors import InputError
from .eskf import IBA, IBG, ErrorStateKF, InitialState
from .smoother import smooth
from .strapdown import integrate, integrate_backward
from .trajectory import Trajectory

MODES = ("fused", "optical", "inertial")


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
    """

    trajectory: Trajectory
    info: dict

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
    df = rec.imu
    t = df["t"].to_numpy(float)
    gyro = df[["gx", "gy", "gz"]].to_numpy(float)
    accel = df[["ax", "ay", "az"]].to_numpy(float)
    if len(t) < 4:
        raise InputError("imu.csv needs at least 4 samples", file=rec.path / "imu.csv" if rec.path else None)
    return t, gyro, accel


def _imu_noise(rec, t, gyro, accel) -> dict:
    """IMU noise parameters: session.json values, else estimated from the first rest, else defaults."""
    spec = rec.rig.imu
    given = rec.session.get("imu", {}) or {}
    out = {"gyro_noise": spec.gyro_noise_density, "accel_noise": spec.accel_noise_density,
           "gyro_walk": spec.gyro_bias_walk, "accel_walk": spec.accel_bias_walk,
           "gyro_bias_sigma": spec.gyro_bias_sigma, "accel_bias_sigma": spec.accel_bias_sigma,
           "source": {}}
    g_norm = float(np.linalg.norm(rec.rig.gravity))
    rest = rest_mask(t, gyro, accel, g_norm)
    rate = (len(t) - 1) / (t[-1] - t[0])
    for key, data, name in (("gyro_noise", gyro, "gyro_noise_density"), ("accel_noise", accel, "accel_noise_density")):
        if name in given:
            out["source"][key] = "session"
        elif rest.sum() >= max(50, int(0.3 * rate)):
            x = data[rest]
            # first differences remove the slowly varying part (bias, tilt sway): var(Δx) = 2 σ²
            sd = float(np.median(np.std(np.diff(x, axis=0), axis=0))) / np.sqrt(2.0)
            out[key] = max(sd / np.sqrt(rate), 1e-6)
            out["source"][key] = "rest"
        else:
            out["source"][key] = "default"
    return out


def _matched_variance(nu, hph, floor, cap=25.0):
    """Measurement variance ``r`` with ``mean(min(ν² / (hph + r), cap)) = 1`` (bisection in log r).

    Normalising each innovation by its own predicted variance makes the estimate insensitive to how
    the filter's uncertainty varies over the windows; the cap trims outliers (spurious matches).
    """
    ok = np.isfinite(nu) & np.isfinite(hph)
    nu2, hph = nu[ok] ** 2, np.maximum(hph[ok], 0.0)
    if len(nu2) < 10:
        return None
    f = lambda r: np.mean(np.minimum(nu2 / (hph + r), cap)) - 1.0
    lo, hi = np.log(floor**2), np.log(max(float(np.max(nu2)), floor**2 * 4))
    if f(np.exp(lo)) <= 0:
        return floor**2
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(np.exp(mid)) > 0 else (lo, mid)
    return float(np.exp(0.5 * (lo + hi)))


def _matched_noise(records, floor) -> np.ndarray | None:
    """Covariance matching of the measurement noise, per component (standard deviations).

    ``records`` is a list of ``(nu, hph, settled)``, one per calibration window. Each window gives
    its own estimate; a window whose filter lost track (more than 10 % of its normalised
    innovations beyond the trimming cap) is dropped, and the median over the rest is returned.
    Everything the filter's process model leaves unexplained (IMU scale and alignment errors,
    timing) is attributed to the measurement, which keeps the filter consistent on real data.
    """
    per_window = []
    for nu_w, hph_w, settled in records:
        nu = nu_w[settled].reshape(-1, nu_w.shape[-1])
        hph = hph_w[settled].reshape(-1, hph_w.shape[-1])
        est = [_matched_variance(nu[:, k], hph[:, k], floor[k]) for k in range(nu.shape[1])]
        if any(e is None for e in est):
            continue
        est = np.array(est)
        with np.errstate(invalid="ignore", over="ignore"):
            z2 = nu**2 / (hph + est)
        if np.mean(~(z2 <= 25.0)) > 0.1:
            continue
        per_window.append(est)
    if not per_window:
        return None
    return np.sqrt(np.median(np.array(per_window), axis=0))


def _calibration_windows(t, gyro, accel, obs, t_start, length, count) -> list:
    """The ``count`` most active windows ``(t0, t1)`` of ``length`` s (most IMU motion: largest
    spread of gyro and accelerometer norms), each starting at an optical pose.

    Innovations are largest while the paddle moves (IMU scale, alignment and timing errors show
    there), so calibrating on the busiest windows keeps the filter consistent throughout.
    """
    ok = np.asarray(obs.pose_ok, bool) & np.isfinite(obs.p).all(1) & (obs.t >= t_start) & (obs.t <= t[-1])
    tp = obs.t[ok]
    if len(tp) == 0:
        return []
    edges = np.arange(tp[0], max(t[-1] - 0.5 * length, tp[0]) + 1e-9, length)
    gn = np.linalg.norm(gyro, axis=1)
    an = np.linalg.norm(accel, axis=1)
    scores = []
    for e in edges:
        m = (t >= e) & (t < e + length)
        scores.append(np.std(gn[m]) + np.std(an[m]) / 9.81 if m.sum() > 10 else -1.0)
    order = np.argsort(scores)[::-1][:count]
    wins = []
    for e in sorted(edges[order]):
        i = np.searchsorted(tp, e)
        if i < len(tp) and tp[i] < e + length:
            wins.append((float(tp[i]), float(min(tp[i] + length, t[-1]))))
    return wins


def _calibrate(ekf, t, gyro, accel, obs, kind, rig, init, noise, length, count=3, iterations=2,
               settle=2.0) -> dict:
    """Estimate the optical measurement noise by covariance matching on the session's busiest windows.

    Each window is filtered from its own start (the first window from the session's initial state,
    the others from the optical pose there); the first ``settle`` s of each are not used.
    """
    wins = _calibration_windows(t, gyro, accel, obs, init.t, length, count)
    if not wins:
        return {"estimated": False}
    gate = ekf.gate_prob
    ekf.gate_prob = 1.0 - 1e-9          # keep (nearly) everything: outliers are trimmed instead
    est = None
    try:
        for _ in range(iterations):
            records = []
            for w0, w1 in wins:
                sel = (t >= w0 - 0.5) & (t <= w1)
                if sel.sum() < 10:
                    continue
                if abs(w0 - init.t) < 1e-9:
                    start = init
                else:
                    start, _ = initial_state(t[sel], gyro[sel], accel[sel], obs, rig.paddle, rig.gravity,
                                             noise["gyro_bias_sigma"], noise["accel_bias_sigma"])
                with np.errstate(over="ignore", invalid="ignore", divide="ignore"):   # a window may lose track
                    fwd = ekf.run(t[sel], gyro[sel], accel[sel], obs, kind, rig.paddle, rig.cameras, rig.gravity,
                                  start)
                inn = fwd.innov
                if kind == "pixels":
                    frame_t = obs.t[np.asarray(obs.pix_frame)[np.argsort(obs.pix_frame, kind="stable")]]
                else:
                    frame_t = obs.t
                settled = (frame_t >= start.t + settle) & (frame_t <= w1)
                records.append((inn["nu"], inn["hph"], settled))
            if not records:
                break
            if kind == "pixels":
                est = _matched_noise(records, [0.02, 0.02])
                if est is not None:
                    ekf.pixel_sigma = float(np.sqrt(np.mean(est**2)))
            elif kind == "markers3d":
                est = _matched_noise(records, [2e-5] * 3)
                if est is not None:
                    ekf.marker_sigma = est
            else:
                est = _matched_noise(records, [2e-5] * 3 + [1e-5] * 3)
                if est is not None:
                    ekf.pose_sigma = est
            if est is None:
                break
    finally:
        ekf.gate_prob = gate
    return {"estimated": est is not None, "windows": [list(w) for w in wins], "settle_s": settle}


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


def _optical_gaps(t_updates, nominal_period, t_first, t_last) -> list:
    """Intervals without an accepted optical update longer than 2.5 frame periods."""
    tu = np.concatenate([[t_first], np.asarray(t_updates, float), [t_last]])
    d = np.diff(tu)
    big = np.flatnonzero(d > 2.5 * nominal_period)
    return [{"t_start": float(tu[i]), "t_end": float(tu[i + 1]), "duration_s": float(d[i])} for i in big]


def _chi2_fraction(nis, dof, prob=0.95) -> float | None:
    from scipy.special import chdtri
    m = dof > 0
    if not m.any():
        return None
    lo = chdtri(dof[m], 1 - (1 - prob) / 2)
    hi = chdtri(dof[m], (1 - prob) / 2)
    return float(np.mean((nis[m] >= lo) & (nis[m] <= hi)))


def _paddle_state(init, paddle, gyro0):
    R_ps = quat.to_matrix(np.asarray(paddle.imu_quaternion, float))
    R_wp = init.R @ R_ps.T
    lever = R_wp @ np.asarray(paddle.imu_position, float)
    w = init.R @ (gyro0 - init.bg)
    return init.p - lever, init.v - np.cross(w, lever), quat.from_matrix(R_wp)


def _prefix(t, gyro, accel, t0, state, bg, ba, rig) -> Trajectory | None:
    """Backward strapdown over the IMU samples before the filter start ``t0``."""
    pre = t < t0 - 1e-9
    if not pre.any():
        return None
    g0 = np.array([np.interp(t0, t, gyro[:, k]) for k in range(3)])
    a0 = np.array([np.interp(t0, t, accel[:, k]) for k in range(3)])
    tt = np.append(t[pre], t0)
    gg = np.vstack([gyro[pre], g0]) - bg
    aa = np.vstack([accel[pre], a0]) - ba
    p, v, q = state
    tr = integrate_backward(tt, gg, aa, p, v, q, gravity=rig.gravity, imu_position=rig.paddle.imu_position,
                            imu_quaternion=rig.paddle.imu_quaternion)
    return tr.slice(0, len(tt) - 1)


def _concat(a: Trajectory | None, b: Trajectory) -> Trajectory:
    if a is None or len(a) == 0:
        return b
    q = quat.make_continuous(np.vstack([a.q, b.q]))
    return Trajectory(np.concatenate([a.t, b.t]), np.vstack([a.p, b.p]), q, np.vstack([a.v, b.v]),
                      np.vstack([a.w, b.w]))


def _inertial(rec, t, gyro, accel, obs, noise, info) -> Trajectory:
    rig = rec.rig
    init, init_info = initial_state(t, gyro, accel, obs, rig.paddle, rig.gravity, noise["gyro_bias_sigma"],
                                    noise["accel_bias_sigma"])
    info["initialisation"] = init_info
    sel = t >= init.t - 1e-12
    ts = t[sel]
    if ts[0] > init.t + 1e-9:  # start exactly at the initial time
        g0 = np.array([np.interp(init.t, t, gyro[:, k]) for k in range(3)])
        a0 = np.array([np.interp(init.t, t, accel[:, k]) for k in range(3)])
        ts = np.append(init.t, ts)
        gs, as_ = np.vstack([g0, gyro[sel]]), np.vstack([a0, accel[sel]])
        drop = 1
    else:
        gs, as_, drop = gyro[sel], accel[sel], 0
    state = _paddle_state(init, rig.paddle, gs[0])
    tr = integrate(ts, gs - init.bg, as_ - init.ba, *state, gravity=rig.gravity,
                   imu_position=rig.paddle.imu_position, imu_quaternion=rig.paddle.imu_quaternion)
    tr = tr.slice(drop, len(tr))
    info["biases"] = {"gyro_rad_s": init.bg, "accel_m_s2": init.ba, "source": "initial rest" if
                      init_info.get("rest_s", 0) > 0 else "none (zero)"}
    return _concat(_prefix(t, gyro, accel, init.t, state, init.bg, init.ba, rig), tr)


def fuse(rec, mode: str = "fused", causal: bool = False, progress=None, observations=None,
         coupling: str = "auto", calibration_window: float = 18.0, estimate_offset: bool = True,
         estimate_lever: bool = True, estimate_gyro_scale: bool = True, **filter_params) -> FusionResult:
    """Estimate the paddle trajectory of a recording.

    Parameters
    ----------
    rec : Recording
    mode : {"fused", "optical", "inertial"}
    causal : bool
        Fused mode: the forward filter only (no RTS smoothing).
    progress : callable, optional
        ``progress(done, total)``, in percent (``total = 100``).
    observations : OpticalObservations, optional
        Precomputed ``mocap.optical.optical_observations(rec)``.
    coupling : {"auto", "tight", "loose"}
        ``auto``/``tight``: pixel updates for markers.csv, marker updates for markers3d.csv;
        ``loose``: always the optical pose.
    calibration_window : float
        Total length (s) of the measurement-noise calibration windows (the three with the most
        motion; each at most 10 % of the session, at least 4 s); 0 = use the filter's defaults.
    estimate_offset : bool
        Estimate the IMU–optical time offset (:mod:`mocap._fusion_timing`) and apply it when it is
        clearly identified.
    estimate_lever : bool
        Estimate the IMU lever arm (the IMU origin relative to the optical body origin;
        :func:`mocap._fusion_lever.calibrate_mount`) from the optical poses and the IMU, and use
        it instead of the session's ``paddle.imu.position`` when it is clearly identified
        (fusion.json ``lever_arm``).
    estimate_gyro_scale : bool
        Estimate the gyro scale-factor / misalignment matrix ``M`` from the optical rotations
        between frames (:func:`mocap._fusion_lever.gyro_scale_check`) and correct the
        readings to ``(I + M) ω`` when it is clearly identified (fusion.json ``gyro_scale``).
    **filter_params
        Passed to :class:`mocap.eskf.ErrorStateKF` (override noise, gate, ...).

    Returns
    -------
    FusionResult
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}")
    clock = time.process_time()
    wall = time.perf_counter()
    rig = rec.rig
    info = {"format": "strokelab-fusion", "version": 1, "mode": mode, "causal": bool(causal)}
    has_imu = rec.imu is not None and len(rec.imu) > 0
    has_optical = rec.optical_kind is not None or observations is not None
    say = (lambda f: progress(round(100 * f), 100)) if progress is not None else (lambda f: None)
    obs = observations
    if has_optical and obs is None:
        from .optical import optical_observations
        obs = optical_observations(rec)
    say(0.1)
    if mode == "fused" and not has_imu:
        mode = "optical"
        info["note"] = "no imu.csv: optical only"
    if mode == "fused" and not has_optical:
        mode = "inertial"
        info["note"] = "no optical stream: inertial only"
    if mode == "fused" and not np.any(np.asarray(obs.pose_ok, bool)):
        mode = "inertial"
        info["note"] = "no optical frame gave a paddle pose to start the filter from: inertial only"
    if mode == "optical":
        if obs is None:
            raise InputError("mode optical needs an optical stream", file=rec.path)
        from .optical import optical_trajectory
        traj = optical_trajectory(obs)
        info["used_mode"] = "optical"
        info["optical"] = {"frames": len(obs.t), "frames_with_pose": int(np.sum(obs.pose_ok))}
        return _finish(traj, info, clock, wall, say)
    if not has_imu:
        raise InputError("mode inertial needs imu.csv", file=rec.path)
    t, gyro, accel = _imu_arrays(rec)
    noise = _imu_noise(rec, t, gyro, accel)
    info["imu"] = {"samples": len(t), "rate_hz": float((len(t) - 1) / (t[-1] - t[0]))}
    if mode == "inertial":
        info["used_mode"] = "inertial"
        traj = _inertial(rec, t, gyro, accel, obs, noise, info)
        info["noise"] = {k: noise[k] for k in ("gyro_noise", "accel_noise")}
        return _finish(traj, info, clock, wall, say)

    # ---- fused
    kind = _measurement_kind(obs, coupling, rig)
    params = dict(gyro_noise=noise["gyro_noise"], accel_noise=noise["accel_noise"],
                  gyro_walk=noise["gyro_walk"], accel_walk=noise["accel_walk"],
                  gyro_range=rig.imu.gyro_range, accel_range=rig.imu.accel_range)
    period = float(np.median(np.diff(obs.t))) if len(obs.t) > 1 else 1.0 / rig.optical_rate_hz
    rate_imu = info["imu"]["rate_hz"]
    params["max_steps"] = int(max(8, np.ceil(rate_imu * period) + 2))
    params["recover_after"] = int(max(3, round(0.1 / period)))      # 0.1 s of fully rejected frames
    params.update(filter_params)
    ekf = ErrorStateKF(**params)
    t_stamp = t
    if estimate_offset:
        timing = estimate_time_offset(t, gyro, obs)
        # applied only when clearly identified (it must explain the optical rotations much better)
        timing["applied"] = bool(timing["offset_s"] != 0.0 and timing["pairs"] >= 100
                                 and timing["rms_rad"] < 0.7 * timing["rms_rad_at_zero"])
        info["imu_time_offset"] = timing
        if timing["applied"]:
            t = t + timing["offset_s"]
    init, init_info = initial_state(t, gyro, accel, obs, rig.paddle, rig.gravity, noise["gyro_bias_sigma"],
                                    noise["accel_bias_sigma"])
    if estimate_lever or estimate_gyro_scale:
        # one pass over the optical poses and the IMU; each correction applied only when clearly
        # identified (see calibrate_mount and gyro_scale_check)
        cal = calibrate_mount(t, gyro, accel, obs, rig.paddle, rig.gravity, init.bg, init.ba)
        gcal, lever = cal["gyro_scale"], cal["lever_arm"]
        gcal["applied"] = bool(estimate_gyro_scale and gcal["identified"])
        lever["applied"] = bool(estimate_lever and lever["identified"])
        info["gyro_scale"], info["lever_arm"] = gcal, lever
        if gcal["applied"]:
            gyro = gyro @ (np.eye(3) + gcal["matrix"]).T
        if lever["applied"]:
            rig = replace(rig, paddle=replace(rig.paddle, imu_position=np.asarray(rig.paddle.imu_position, float)
                                              + lever["correction_paddle_m"]))
            lever["imu_position_used_m"] = rig.paddle.imu_position
        if gcal["applied"] or lever["applied"]:
            init, init_info = initial_state(t, gyro, accel, obs, rig.paddle, rig.gravity,
                                            noise["gyro_bias_sigma"], noise["accel_bias_sigma"])
    info["used_mode"] = "fused"
    info["measurement"] = kind
    info["initialisation"] = init_info
    user_noise = {"pixel_sigma", "marker_sigma", "pose_sigma"} & set(filter_params)
    stages = {"setup_s": time.process_time() - clock}   # optical observations, IMU noise, time offset, start
    c0 = time.process_time()
    if calibration_window > 0 and not user_noise:
        # the three busiest windows, together at most ~30 % of the session (at least 4 s each)
        length = min(calibration_window / 3.0, max(4.0, 0.1 * (t[-1] - init.t)))
        info["noise_calibration"] = _calibrate(ekf, t, gyro, accel, obs, kind, rig, init, noise, length)
    stages["noise_calibration_s"] = time.process_time() - c0
    say(0.2)
    blobs = None
    if kind == "pixels" and rec.markers is not None:
        from .optical import blob_table
        t_blobs, blobs, _ = blob_table(rec)
        if len(t_blobs) != len(obs.t) or not np.allclose(t_blobs, obs.t, atol=1e-6):
            blobs = None
    fwd, st, traj, tsm, tout = _run_pass(ekf, t, gyro, accel, obs, kind, rig, init, blobs, causal,
                                         lambda done, total: say(0.2 + 0.6 * done / total))
    stages.update(ekf.timing_)
    stages["smoother_s"] = tsm
    stages["imu_rate_output_s"] = tout
    say(0.85)
    c0 = time.process_time()
    if init.t > t[0] + 1e-9:
        # IMU samples before the first optical pose: the same filter, run backwards in time from
        # the start state (it still uses the pixels / blobs seen before the first pose)
        # start covariance: the filter's settled uncertainty (median over its first seconds); the
        # smoothed covariance at the start is not kept, and the initial prior is far too wide
        settled = (fwd.t >= init.t + 0.5) & (fwd.t <= init.t + 3.0)
        P0 = np.diag(np.median(fwd.P_diag[settled], axis=0).astype(float)) if settled.any() else init.P
        # (no causal estimate exists before the filter starts: this part is always smoothed)
        s0 = smooth(fwd) if causal else st
        start = InitialState(-init.t, s0["p"][0], -s0["v"][0], s0["R"][0], -s0["bg"][0], s0["ba"][0], P0)
        rev_ekf = ErrorStateKF(**ekf.get_params())
        near = t <= init.t + 0.05            # the samples before the start (+ a few for the stencils)
        tr_, gr_, ar_ = -t[near][::-1], -gyro[near][::-1], accel[near][::-1]
        _, _, pre, _, _ = _run_pass(rev_ekf, tr_, gr_, ar_, _reverse_obs(obs), kind, rig,
                                    start, None if blobs is None else blobs[::-1], False, None)
        info["before_first_pose"] = {
            "t_end": init.t, "method": "filter + RTS smoother run backwards in time from the smoothed start "
                                       "state (also in causal mode: nothing causal exists before the start)"}
        pre = pre.slice(1, len(pre)) if len(pre) and abs(pre.t[0] + init.t) < 1e-12 else pre
        rev = slice(None, None, -1)
        traj = _concat(Trajectory(-pre.t[rev], pre.p[rev], pre.q[rev], -pre.v[rev], -pre.w[rev]), traj)
        stages["before_first_pose_s"] = time.process_time() - c0

    if t is not t_stamp:        # back to the IMU's own time stamps
        traj = traj.interpolate(t_stamp)
    info.update(_filter_info(ekf, fwd, st, noise, period, causal))
    info["timing_stages"] = stages
    return _finish(traj, info, clock, wall, say)


def _run_pass(ekf, t, gyro, accel, obs, kind, rig, init, blobs, causal, progress):
    """Forward filter (+ smoother unless causal) and the IMU-rate paddle trajectory from ``init.t``."""
    fwd = ekf.run(t, gyro, accel, obs, kind, rig.paddle, rig.cameras, rig.gravity, init,
                  progress=progress, blobs=blobs)
    c0 = time.process_time()
    if causal:
        st = {"p": fwd.p, "v": fwd.v, "R": fwd.R, "bg": fwd.bg, "ba": fwd.ba}
    else:
        st = smooth(fwd)
    c1 = time.process_time()
    states = imu_rate_states(fwd.grid, st["p"], st["v"], st["R"], st["bg"], st["ba"], rig.gravity, blend=not causal)
    keep = fwd.grid.original & (fwd.grid.t >= init.t - 1e-12)
    traj = paddle_trajectory(fwd.grid.t, states, rig.paddle, keep)
    return fwd, st, traj, c1 - c0, time.process_time() - c1


def _reverse_obs(obs):
    """Optical observations on the reversed time axis ``τ = -t`` (frames in reverse order)."""
    from types import SimpleNamespace
    F = len(obs.t)
    r = slice(None, None, -1)
    pc = getattr(obs, "pose_cov", None)
    return SimpleNamespace(
        t=-np.asarray(obs.t)[r], p=np.asarray(obs.p)[r], q=np.asarray(obs.q)[r],
        pose_ok=np.asarray(obs.pose_ok)[r], markers3d=np.asarray(obs.markers3d)[r],
        pix_frame=F - 1 - np.asarray(obs.pix_frame), pix_camera=np.asarray(obs.pix_camera),
        pix_marker=np.asarray(obs.pix_marker), pix_uv=np.asarray(obs.pix_uv),
        pose_cov=None if pc is None else np.asarray(pc)[r], source=getattr(obs, "source", "markers"))


def _filter_info(ekf, fwd, st, noise, period, causal) -> dict:
    has = fwd.dof > 0
    sd = np.sqrt(fwd.P_diag[-1].astype(float))
    nu = fwd.innov.get("nu")
    rms = None
    if nu is not None:
        ok = fwd.innov["ok"]
        good = nu[ok] if ok.shape == nu.shape[:ok.ndim] else nu
        good = good.reshape(-1, nu.shape[-1])
        rms = np.sqrt(np.nanmean(good**2, axis=0)) if len(good) else None
    kind = fwd.innov.get("kind")
    unit = {"pixels": "px (u, v)", "markers3d": "m (x, y, z world)", "pose": "m (position), rad (rotation, world)"}
    n_obs, n_gated = int(fwd.n_obs.sum()), int(fwd.n_gated.sum())
    meas_noise = {"pixels": {"pixel_sigma_px": ekf.pixel_sigma},
                  "markers3d": {"marker_sigma_m": ekf.marker_sigma},
                  "pose": {"pose_sigma": ekf.pose_sigma}}.get(kind, {})
    return {
        "biases": {
            "gyro_rad_s": st["bg"][-1], "accel_m_s2": st["ba"][-1],
            "gyro_initial_rad_s": fwd.bg[0], "accel_initial_m_s2": fwd.ba[0],
            "gyro_sigma_rad_s": sd[IBG], "accel_sigma_m_s2": sd[IBA],
            "estimate": "forward filter (final)" if causal else "smoothed (final)",
        },
        "noise": {"gyro_noise_density": ekf.gyro_noise, "accel_noise_density": ekf.accel_noise,
                  "gyro_bias_walk": ekf.gyro_walk, "accel_bias_walk": ekf.accel_walk,
                  "imu_noise_source": noise["source"], **meas_noise},
        "innovations": {
            "kind": kind, "unit": unit.get(kind), "updates": int(has.sum()),
            "rms_accepted": rms,
            "nis_per_dof": float(fwd.nis[has].sum() / fwd.dof[has].sum()) if has.any() else None,
            "nis_mean": float(fwd.nis[has].mean()) if has.any() else None,
            "dof_mean": float(fwd.dof[has].mean()) if has.any() else None,
            "nis_within_95": _chi2_fraction(fwd.nis, fwd.dof),
        },
        "gating": {"observations": n_obs, "rejected": n_gated, "labelled_by_filter": fwd.associated,
                   "rejected_fraction": n_gated / n_obs if n_obs else 0.0,
                   "gate_probability": ekf.gate_prob, "covariance_reopened": fwd.recoveries},
        "optical_gaps": _optical_gaps(fwd.t[has], period, fwd.t[0], fwd.t[-1])[:1000],
        "clipped": {"samples": int(np.sum(fwd.grid.clipped & fwd.grid.original))},
        "epochs": len(fwd.t),
    }


def _finish(traj, info, clock, wall, say) -> FusionResult:
    cpu = time.process_time() - clock
    elapsed = time.perf_counter() - wall
    info["duration_s"] = traj.duration
    info["timing"] = {"cpu_s": cpu, "wall_s": elapsed,
                      "realtime_factor_cpu": traj.duration / cpu if cpu > 0 else None}
    say(1.0)
    return FusionResult(traj, info)
