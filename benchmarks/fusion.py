"""IMU + optical fusion benchmark (issue 4): accuracy, fault tolerance and speed.

Run: ``python benchmarks/fusion.py [--strokes N] [--minutes M] [--quick]``.

1. Default simulated session (``mocap.sim.simulate_session()``, 50 strokes): RMSE of
   position (mm), orientation (deg), velocity (m/s), angular velocity (deg/s) against truth for
   inertial-only, optical-only, fused-causal and fused-smoothed, and the speed of each as a
   multiple of real time (CPU time of this process, one thread; optical tracking timed apart).
2. Faults: a 1 s total optical blackout in every stroke (smoothed error in the blackouts,
   reconvergence time of the causal filter after them); 2 % spurious blobs + 5 % missing markers
   against a clean session with the same motion; vigorous strokes that clip the IMU.
3. The two real BROAD trials in ../shared/data (Laidig et al. 2021, CC BY 4.0): the optical pose
   thinned to 30 Hz with a 2 s gap every 10 s is fused with the IMU and everything is scored
   against the full-rate optical pose (velocities of the reference by central differences).
4. With ``--minutes M``: a long session (M minutes) for the speed and memory targets.
5. With ``--rigs N`` (issue 14, sessions of N strokes, 90 ≈ 5 minutes): an exactly equilateral
   3-LED paddle, 3 cameras at 100 Hz, IMU at 1 kHz, 5 % marker dropouts (optical-only and fused
   smoothed errors, worst sample, ambiguous frames); 3 cameras at 60 Hz with staggered triggers
   (camera i offset by i/3 of a frame) against the same motion with synchronised triggers.

The machine is shared with other jobs: speed figures are rough.
"""
from __future__ import annotations

import argparse
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import resource  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from mocap.base import rotations as quat  # noqa: E402
from mocap.base import trajectory_errors  # noqa: E402
from mocap.fusion import fuse  # noqa: E402
from mocap.optical import optical_observations, optical_trajectory  # noqa: E402
from mocap.io import Recording  # noqa: E402
from mocap.sim import make_rig, offset_camera_clocks, simulate_session, stagger_offset  # noqa: E402
from mocap.base import Trajectory  # noqa: E402

SHARED = Path(__file__).resolve().parent.parent.parent / "shared" / "data"
COLS = ("position_mm", "orientation_deg", "velocity_mps", "angular_velocity_dps")


def _cpu(fn):
    c = time.process_time()
    out = fn()
    return out, time.process_time() - c


def _row(name, est, ref, cpu, duration):
    e = trajectory_errors(est, ref)
    rt = duration / cpu if cpu > 0 else float("inf")
    print(f"  {name:<16} {e['position_mm']:10.3f} {e['orientation_deg']:9.3f} {e['velocity_mps']:9.4f} "
          f"{e['angular_velocity_dps']:10.2f} {rt:10.0f}x")
    return e


def _header():
    print(f"  {'':<16} {'pos mm':>10} {'ori deg':>9} {'vel m/s':>9} {'angv dps':>10} {'speed':>11}")


def _four(rec, truth, obs, score_at=None):
    """Run the four estimators; returns {name: (errors, result)}."""
    duration = float(rec.imu["t"].iloc[-1] - rec.imu["t"].iloc[0])
    out = {}
    for name, kw in (("inertial-only", dict(mode="inertial")), ("optical-only", dict(mode="optical")),
                     ("fused-causal", dict(causal=True)), ("fused-smoothed", dict())):
        res, cpu = _cpu(lambda: fuse(rec, observations=obs, **kw))
        est = res.trajectory
        if score_at is not None:
            est = est.interpolate(score_at.t)
            ref = score_at
        else:
            ref = truth
        out[name] = (_row(name, est, ref, cpu, duration), res, cpu)
    return out


def simulated(n_strokes):
    print(f"\n== simulated default session ({n_strokes} strokes, seed 0) ==")
    rec = simulate_session(n_strokes=n_strokes, seed=0)
    truth = Trajectory.from_frame(rec.truth)
    obs, cpu_opt = _cpu(lambda: optical_observations(rec))
    print(f"  duration {truth.duration:.1f} s; optical tracking (markers.csv → labelled pixels) "
          f"{cpu_opt:.2f} s CPU = {truth.duration / cpu_opt:.0f}x real time (optical engineer's stage)")
    _header()
    r = _four(rec, truth, obs)
    sm, ca, op = r["fused-smoothed"][0], r["fused-causal"][0], r["optical-only"][0]
    res = r["fused-smoothed"][1]
    print("  targets: smoothed ≤ 1.0 mm / 0.3°  -> %s; causal ≤ 1.5 mm / 0.5° -> %s; "
          "smoothed ≤ 0.6 × optical -> %.2f × %s; velocity ≤ 0.05 m/s -> %s" % (
              _ok(sm["position_mm"] <= 1.0 and sm["orientation_deg"] <= 0.3),
              _ok(ca["position_mm"] <= 1.5 and ca["orientation_deg"] <= 0.5),
              sm["position_mm"] / op["position_mm"], _ok(sm["position_mm"] <= 0.6 * op["position_mm"]),
              _ok(sm["velocity_mps"] <= 0.05)))
    info = res.info
    print(f"  fused+smoothed CPU time by stage: " + ", ".join(
        f"{k[:-2]} {v:.2f} s" for k, v in info["timing_stages"].items()))
    print(f"  with optical tracking: {truth.duration / (r['fused-smoothed'][2] + cpu_opt):.0f}x real time")
    b = info["biases"]
    sim = rec.session.get("simulation", {})
    true_bias = sim.get("imu_turn_on_bias") if isinstance(sim, dict) else None
    print(f"  NIS/dof {info['innovations']['nis_per_dof']:.3f}, within 95% chi-square band "
          f"{100 * info['innovations']['nis_within_95']:.1f}% of updates; gated {info['gating']['rejected']} of "
          f"{info['gating']['observations']} pixel observations; labelled by the filter "
          f"{info['gating']['labelled_by_filter']}; pixel sigma estimated {info['noise']['pixel_sigma_px']:.3f} px")
    _mount(info)
    print(f"  estimated gyro bias {np.round(np.rad2deg(b['gyro_rad_s']), 4)} deg/s, "
          f"accel bias {np.round(b['accel_m_s2'], 4)} m/s²")
    if true_bias:
        print(f"  simulated turn-on bias    {np.round(np.rad2deg(true_bias['gyro']), 4)} deg/s, "
              f"accel bias {np.round(true_bias['accel'], 4)} m/s² (plus a random walk)")
    return r


def _ok(flag):
    return "OK" if flag else "MISSED"


def blackout(n_strokes):
    print(f"\n== fault: 1 s total optical blackout in every stroke ({n_strokes} strokes) ==")
    rec = simulate_session(n_strokes=n_strokes, seed=1, occlusion=1.0)
    truth = Trajectory.from_frame(rec.truth)
    obs = optical_observations(rec)
    sm = fuse(rec, observations=obs)
    ca = fuse(rec, observations=obs, causal=True)
    gaps = [g for g in sm.info["optical_gaps"] if g["duration_s"] >= 0.9]
    worst_s, worst_c, reconv = 0.0, 0.0, []
    for res, which in ((sm, "s"), (ca, "c")):
        tr = res.trajectory
        err = np.linalg.norm(tr.p - truth.interpolate(tr.t).p, axis=1) * 1e3
        for g in gaps:
            inside = (tr.t >= g["t_start"]) & (tr.t <= g["t_end"])
            if which == "s":
                worst_s = max(worst_s, float(err[inside].max()))
            else:
                worst_c = max(worst_c, float(err[inside].max()))
                after = (tr.t > g["t_end"]) & (tr.t < g["t_end"] + 1.0)
                ta, ea = tr.t[after], err[after]
                # reconverged: error below 2 mm and staying there for 0.1 s
                bad = ea > 2.0
                last_bad = ta[bad].max() if bad.any() else g["t_end"]
                reconv.append(float(last_bad - g["t_end"]))
    e = trajectory_errors(sm.trajectory, truth)
    print(f"  {len(gaps)} blackouts ≥ 0.9 s; smoothed max error inside {worst_s:.1f} mm (target ≤ 15) -> "
          f"{_ok(worst_s <= 15)}; causal max error inside {worst_c:.1f} mm")
    print(f"  causal reconvergence (error < 2 mm) after the blackout: median {np.median(reconv):.3f} s, "
          f"max {np.max(reconv):.3f} s (target ≤ 0.2) -> {_ok(np.max(reconv) <= 0.2)}")
    print(f"  whole-session smoothed RMSE {e['position_mm']:.2f} mm, {e['orientation_deg']:.3f} deg")


def spurious(n_strokes):
    print(f"\n== fault: 2 % spurious blobs + 5 % missing markers ({n_strokes} strokes, same motion) ==")
    out = {}
    for name, kw in (("clean", dict(spurious_rate=0.0, dropout_rate=0.0)),
                     ("faulty", dict(spurious_rate=0.06, dropout_rate=0.05))):
        rec = simulate_session(n_strokes=n_strokes, seed=2, **kw)
        truth = Trajectory.from_frame(rec.truth)
        res = fuse(rec)
        out[name] = trajectory_errors(res.trajectory, truth)
        out[name + "_info"] = res.info["gating"]
    for k in ("position_mm", "orientation_deg"):
        ch = out["faulty"][k] / out["clean"][k] - 1
        print(f"  {k}: clean {out['clean'][k]:.3f}, faulty {out['faulty'][k]:.3f} -> change {100 * ch:+.1f} % "
              f"(target: increase < 20 %) {_ok(ch < 0.2)}")
    print(f"  gated: clean {out['clean_info']['rejected']}, faulty {out['faulty_info']['rejected']} observations")


def vigorous(n_strokes):
    print(f"\n== fault: vigorous strokes clipping the IMU ({n_strokes} strokes) ==")
    rec = simulate_session(n_strokes=n_strokes, seed=3, level="vigorous")
    truth = Trajectory.from_frame(rec.truth)
    obs = optical_observations(rec)
    for causal in (True, False):
        res = fuse(rec, observations=obs, causal=causal)
        tr = res.trajectory
        err = np.linalg.norm(tr.p - truth.interpolate(tr.t).p, axis=1) * 1e3
        e = trajectory_errors(tr, truth)
        print(f"  {'causal' if causal else 'smoothed':<9} RMSE {e['position_mm']:.2f} mm, {e['orientation_deg']:.3f} deg,"
              f" max {err.max():.1f} mm; clipped samples {res.info['clipped']['samples']}; "
              f"covariance reopened {res.info['gating']['covariance_reopened']} -> "
              f"{_ok(err.max() < 50)} (no divergence)")


def _thin(rec, rate=30.0, gap=2.0, every=10.0):
    """poses.csv thinned to ``rate`` Hz with a ``gap`` s hole every ``every`` s."""
    df = rec.poses
    t = df["t"].to_numpy()
    grid = np.arange(t[0], t[-1], 1.0 / rate)
    idx = np.unique(np.clip(np.searchsorted(t, grid), 0, len(t) - 1))
    keep = idx[((t[idx] - t[0]) % every) < every - gap]
    streams = dict(rec.streams)
    streams["poses"] = df.iloc[keep].reset_index(drop=True)
    return Recording(rec.session, rec.rig, streams, {}, None)


def _causal_optical(obs, t: np.ndarray, extrapolate: bool) -> Trajectory:
    """What optics alone give a real-time controller at times ``t``: the last pose seen (hold), or
    that pose carried on at the velocity of the last two poses (constant-velocity extrapolation)."""
    ok = np.flatnonzero(obs.pose_ok)
    to, po, qo = obs.t[ok], obs.p[ok], obs.q[ok]
    i = np.clip(np.searchsorted(to, t, side="right") - 1, 1, len(to) - 1)
    h = (to[i] - to[i - 1])[:, None]
    v = (po[i] - po[i - 1]) / h
    w = quat.log(quat.multiply(qo[i], quat.conjugate(qo[i - 1]))) / h      # world frame
    dt = np.maximum(t - to[i], 0.0)[:, None] if extrapolate else np.zeros((len(t), 1))
    return Trajectory(t, po[i] + v * dt, quat.multiply(quat.exp(w * dt), qo[i]), v, w)


def broad():
    for name in ("broad-14-slow-translation", "broad-09-fast-rotation"):
        path = SHARED / name
        print(f"\n== real data: {name} (BROAD, Laidig et al. 2021, CC BY 4.0) ==")
        if not (path / "session.json").is_file():
            print("  not present, skipped")
            continue
        rec = Recording.load(path)
        ref_obs = optical_observations(rec)
        ref = optical_trajectory(ref_obs)          # full-rate optical pose, central differences
        thin = _thin(rec)
        obs = optical_observations(thin)
        print(f"  IMU {len(rec.imu)} samples; reference {len(ref)} poses; fused with {len(obs.t)} poses "
              f"(30 Hz, 2 s gap every 10 s); scored at the reference times")
        _header()
        r = _four(thin, None, obs, score_at=ref)
        for label, extra in (("hold last pose", False), ("extrapolate", True)):
            e = trajectory_errors(_causal_optical(obs, ref.t, extra), ref)
            print(f"  {'optical, causal':<16} {e['position_mm']:10.3f} {e['orientation_deg']:9.3f}   "
                  f"({label}: what optics alone give in real time; optical-only above interpolates across gaps)")
        info = r["fused-smoothed"][1].info
        print(f"  NIS/dof {info['innovations']['nis_per_dof']:.2f}; estimated pose noise "
              f"{np.round(np.asarray(info['noise']['pose_sigma']) * [1e3, 1e3, 1e3, 57.3, 57.3, 57.3], 3)} (mm, deg); "
              f"IMU noise {info['noise']['imu_noise_source']}")
        _mount(info)


def _mount(info):
    """The mount calibration of a fused run (lever arm, gyro scale / misalignment)."""
    la, gs = info.get("lever_arm", {}), info.get("gyro_scale", {})
    if "correction_paddle_m" in la:
        print(f"  lever-arm correction (paddle frame) {np.round(1e3 * np.asarray(la['correction_paddle_m']), 2)} mm "
              f"± {np.round(1e3 * np.asarray(la['sigma_m']), 2)} (jackknife), chi2 {la['chi2']:.0f}, residual RMS "
              f"{la['rms_m_s_at_zero']:.4f} -> {la['rms_m_s']:.4f} m/s: {'applied' if la['applied'] else 'not applied'}")
    if "scale_error" in gs:
        print(f"  gyro scale error {np.round(100 * np.asarray(gs['scale_error']), 2)} %, misalignment RMS "
              f"{1e3 * gs['misalignment_rms_rad']:.2f} mrad, chi2 {gs['chi2']:.0f}, rotation mismatch "
              f"{1e3 * gs['rms_rad']:.2f} -> {1e3 * gs['rms_rad_fitted']:.2f} mrad: "
              f"{'applied' if gs['applied'] else 'not applied'}")


def long_session(minutes):
    n = int(round(minutes * 60 / 3.2))
    print(f"\n== speed / memory: {minutes:g}-minute session ({n} strokes) ==")
    rec = simulate_session(n_strokes=n, seed=4)
    truth = Trajectory.from_frame(rec.truth)
    obs = optical_observations(rec)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    res, cpu = _cpu(lambda: fuse(rec, observations=obs))
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    e = trajectory_errors(res.trajectory, truth)
    print(f"  duration {truth.duration:.0f} s: fused+smoothed {cpu:.1f} s CPU = {truth.duration / cpu:.0f}x real time "
          f"(target ≥ 50x) -> {_ok(truth.duration / cpu >= 50)}; RMSE {e['position_mm']:.3f} mm")
    print("  stages: " + ", ".join(f"{k[:-2]} {v:.2f} s" for k, v in res.info["timing_stages"].items()))
    print(f"  peak RSS {peak / 1024:.0f} MB (before fusion {before / 1024:.0f} MB); "
          f"{res.info['epochs']} epochs")


def memory_per_second(r):
    res = r["fused-smoothed"][1]
    E = res.info["epochs"]
    dur = res.info["duration_s"]
    per_epoch = 15 * 15 * 4 + 15 * 4 + 36 * 4 + 15 * 8 + 5 * 3 * 8 + 9 * 8 + 4 * 8 + 3 * 8
    n_imu = res.info["imu"]["samples"]
    per_imu = 7 * 8 * 3 + 14 * 8 + 9 * 8 * 2
    total = (E * per_epoch + n_imu * per_imu) / dur * 3600
    print(f"\n  memory model: {per_epoch} B per epoch (RTS gain float32, covariance diagonal/pose block, "
          f"nominal state, correction) + ~{per_imu} B per IMU sample (readings, grid, IMU-rate states) "
          f"= {total / 1e9:.2f} GB per hour of this session (target < 2 GB)")


def _worst_deg(traj, truth):
    est = traj.interpolate(truth.t)
    return float(np.nanmax(np.rad2deg(quat.angle_between(est.q, truth.q))))


def rigs(n_strokes):
    print(f"\n== rigs (issue 14): sessions of {n_strokes} strokes ==")
    rig = make_rig("equilateral", n_cameras=3, camera_rate_hz=100, imu_rate_hz=1000)
    rec = simulate_session(rig, n_strokes=n_strokes, seed=14, dropout_rate=0.05)
    truth = Trajectory.from_frame(rec.truth)
    obs = optical_observations(rec)
    print(f"  equilateral 3-LED paddle, 3 cameras at 100 Hz, IMU 1 kHz, 5 % dropouts: {truth.duration / 60:.1f} min, "
          f"{len(obs.t)} frames, {obs.info['ambiguous_frames']} ambiguous frames left without a pose")
    _header()
    r = _four(rec, truth, obs)
    op, sm = r["optical-only"], r["fused-smoothed"]
    frame_err = np.rad2deg(quat.angle_between(obs.q[obs.pose_ok], truth.interpolate(obs.t[obs.pose_ok]).q))
    print(f"  optical frames > 5 deg off: {int((frame_err > 5).sum())} of {len(frame_err)} posed (target 0) -> "
          f"{_ok((frame_err > 5).sum() == 0)}; optical-only <= 1.0 mm / 0.7 deg -> "
          f"{_ok(op[0]['position_mm'] <= 1.0 and op[0]['orientation_deg'] <= 0.7)}")
    worst = _worst_deg(sm[1].trajectory, truth)
    print(f"  fused smoothed <= 0.3 mm / 0.05 deg -> {_ok(sm[0]['position_mm'] <= 0.3 and sm[0]['orientation_deg'] <= 0.05)}"
          f"; worst sample {worst:.3f} deg (target <= 2) -> {_ok(worst <= 2)}; fusion.json ambiguous_frames "
          f"{sm[1].info.get('ambiguous_frames')}")
    rig = make_rig("default", n_cameras=3, camera_rate_hz=60, imu_rate_hz=1000)
    out = {}
    for name, offset in (("synchronised", 0.0), ("staggered", stagger_offset(rig))):
        rec = simulate_session(rig, n_strokes=n_strokes, seed=15, camera_offset=offset)
        truth = Trajectory.from_frame(rec.truth)
        obs = optical_observations(rec)
        res, cpu = _cpu(lambda: fuse(rec, observations=obs))
        out[name] = trajectory_errors(res.trajectory, truth)
        offs = ", ".join(f"{k} {1e3 * v:+.2f} ms" for k, v in obs.info["camera_time_offsets_s"].items())
        print(f"  3 cameras 60 Hz {name:<12}: fused smoothed {out[name]['position_mm']:.3f} mm, "
              f"{out[name]['orientation_deg']:.4f} deg, worst {_worst_deg(res.trajectory, truth):.3f} deg; optical "
              f"found camera offsets {offs} (modulo one frame); frames without a pose (cameras moved apart) "
              f"{obs.info['stagger_dropped_frames']}; updates {res.info.get('optical_update_times', 'per frame')}")
    ratio = max(out["staggered"][k] / out["synchronised"][k] for k in ("position_mm", "orientation_deg"))
    print(f"  staggered / synchronised (worse of position, orientation): {ratio:.3f} (target <= 1.2) -> {_ok(ratio <= 1.2)}")
    camera_clocks(n_strokes)


def camera_clocks(n_strokes, offsets=None):
    """Cameras with clocks of their own: each camera's offset against the IMU, as fusion.json reports it."""
    offsets = offsets or {"ir0": 0.0, "ir1": 0.001, "ir2": -0.0015}
    rig = make_rig("default", n_cameras=3, camera_rate_hz=100, imu_rate_hz=1000)
    shared = simulate_session(rig, n_strokes=n_strokes, seed=31)
    truth = Trajectory.from_frame(shared.truth)
    rec = offset_camera_clocks(shared, offsets)
    res = fuse(rec)
    est = res.info["camera_imu_time_offsets"]
    e_own = trajectory_errors(res.trajectory, truth)
    e_shared = trajectory_errors(fuse(shared).trajectory, truth)
    print(f"  3 cameras 100 Hz, {truth.duration / 60:.1f} min: fused smoothed on shared clocks {e_shared['position_mm']:.3f} mm, "
          f"{e_shared['orientation_deg']:.4f} deg; on clocks of their own, each camera's pixels at its corrected time "
          f"{e_own['position_mm']:.3f} mm, {e_own['orientation_deg']:.4f} deg "
          f"(warnings {[w['code'] for w in res.info['warnings']]})")
    mean = np.mean(list(offsets.values()))
    print(f"  3 cameras 100 Hz on clocks of their own ({', '.join(f'{k} {1e3 * v:+.2f} ms' for k, v in offsets.items())}); "
          f"fusion.json camera_imu_time_offsets: common {1e3 * est['common_offset_s']:+.3f} ms"
          + (f" ± {1e3 * est['common_sigma_s']:.3f}" if est["common_sigma_s"] else " (not identified)"))
    for name, v in est["cameras"].items():
        rel, sd = v["relative_s"], v["relative_sigma_s"]
        print(f"    {name}: offset {1e3 * v['offset_s']:+.3f} ms"
              + (f" ± {1e3 * v['offset_sigma_s']:.3f}" if v["offset_sigma_s"] else "")
              + f"; against the others {1e3 * rel:+.3f}" + (f" ± {1e3 * sd:.3f}" if sd else "")
              + f" ms (truth {1e3 * (offsets[name] - mean):+.3f}); {v['observations']} pixel observations")
    print(f"    spread {1e3 * (est['spread_s'] or 0):.3f} ± {1e3 * (est['spread_sigma_s'] or 0):.3f} ms (truth "
          f"{1e3 * np.ptp(list(offsets.values())):.3f}); cameras differ: {est['differ']}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--strokes", type=int, default=50, help="strokes in the default session (default 50)")
    ap.add_argument("--minutes", type=float, default=0.0, help="also time a session of this many minutes")
    ap.add_argument("--quick", action="store_true", help="smaller fault sessions, no BROAD")
    ap.add_argument("--rigs", type=int, default=0, metavar="N",
                    help="also the issue-14 rigs, sessions of N strokes (90 ≈ 5 minutes)")
    ap.add_argument("--rigs-only", action="store_true", help="only the rigs section")
    args = ap.parse_args(argv)
    print("strokelab fusion benchmark (CPU times of one process on a shared machine: rough)")
    if args.rigs_only:
        rigs(args.rigs or 90)
        return 0
    r = simulated(args.strokes)
    memory_per_second(r)
    k = 4 if args.quick else 10
    blackout(k)
    spurious(k)
    vigorous(k)
    if not args.quick:
        broad()
    if args.minutes > 0:
        long_session(args.minutes)
    if args.rigs:
        rigs(args.rigs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
