"""fuse(rec) end to end on simulated sessions (accuracy targets, faults), the output files, the
CLI command, and a real BROAD trial (through the shared_data fixture)."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from mocap.base import TRAJECTORY_COLUMNS as COLUMNS, Trajectory, trajectory_errors
from mocap.fusion import FusionResult, estimate_mount, estimate_time_offset, fuse
from mocap.io import Recording, load_rig
from mocap.optical import optical_observations
from mocap.sim import simulate_session

from .synth import SinusoidMotion, observe


@pytest.fixture(scope="module")
def session():
    rec = simulate_session(n_strokes=3, seed=11)
    return rec, optical_observations(rec), Trajectory.from_frame(rec.truth)


@pytest.fixture(scope="module")
def results(session):
    rec, obs, truth = session
    return {name: fuse(rec, observations=obs, **kw) for name, kw in
            (("smoothed", {}), ("causal", {"causal": True}), ("optical", {"mode": "optical"}),
             ("inertial", {"mode": "inertial"}))}


def test_accuracy_targets_on_a_simulated_session(session, results):
    rec, obs, truth = session
    e = {k: trajectory_errors(r.trajectory, truth) for k, r in results.items()}
    assert e["smoothed"]["position_mm"] <= 1.0 and e["smoothed"]["orientation_deg"] <= 0.3
    assert e["causal"]["position_mm"] <= 1.5 and e["causal"]["orientation_deg"] <= 0.5
    assert e["smoothed"]["position_mm"] <= 0.6 * e["optical"]["position_mm"]
    assert e["smoothed"]["velocity_mps"] <= 0.05
    # fusing beats each sensor alone
    assert e["smoothed"]["position_mm"] < e["inertial"]["position_mm"]
    assert e["smoothed"]["angular_velocity_dps"] < e["optical"]["angular_velocity_dps"]


def test_output_at_imu_times_and_biases_converge(session, results):
    rec, obs, truth = session
    traj = results["smoothed"].trajectory
    assert np.allclose(traj.t, rec.imu["t"].to_numpy())
    info = results["smoothed"].info
    sim = rec.session["simulation"]["imu_turn_on_bias"]
    # turn-on bias plus a small random walk over ~10 s
    assert np.abs(np.asarray(info["biases"]["gyro_rad_s"]) - sim["gyro"]).max() < np.deg2rad(0.05)
    assert np.abs(np.asarray(info["biases"]["accel_m_s2"]) - sim["accel"]).max() < 0.02
    inn = info["innovations"]
    assert abs(inn["nis_per_dof"] - 1.0) < 0.15
    assert 0.85 < inn["nis_within_95"] < 0.99


def test_one_second_blackout():
    rec = simulate_session(n_strokes=2, seed=12, occlusion=1.0)
    truth = Trajectory.from_frame(rec.truth)
    obs = optical_observations(rec)
    sm = fuse(rec, observations=obs)
    ca = fuse(rec, observations=obs, causal=True)
    gaps = [{"t_start": a, "t_end": b} for a, b in rec.session["simulation"]["blackouts"]]
    assert len(gaps) == 2
    # fusion.json lists the blackouts among its optical gaps
    listed = [g for g in sm.info["optical_gaps"] if g["duration_s"] >= 0.9]
    assert any(abs(g["t_start"] - gaps[1]["t_start"]) < 0.05 for g in listed)
    t0 = ca.info["initialisation"]["t0"]
    for g in gaps:
        for res, limit in ((sm, 15.0), (ca, 60.0)):
            if res is ca and g["t_start"] < t0:
                continue            # the causal filter cannot know anything before it starts
            tr = res.trajectory
            err = np.linalg.norm(tr.p - truth.interpolate(tr.t).p, axis=1) * 1e3
            inside = (tr.t >= g["t_start"]) & (tr.t <= g["t_end"])
            assert err[inside].max() <= limit
        tr = ca.trajectory
        err = np.linalg.norm(tr.p - truth.interpolate(tr.t).p, axis=1) * 1e3
        after = (tr.t >= max(g["t_end"], t0) + 0.2) & (tr.t <= max(g["t_end"], t0) + 0.7)
        assert err[after].max() < 2.0                       # reconverged within 0.2 s


def test_spurious_blobs_and_missing_markers_change_rmse_little():
    r = {}
    for name, kw in (("clean", dict(spurious_rate=0.0, dropout_rate=0.0)),
                     ("faulty", dict(spurious_rate=0.06, dropout_rate=0.05))):
        rec = simulate_session(n_strokes=3, seed=13, **kw)
        r[name] = trajectory_errors(fuse(rec).trajectory, Trajectory.from_frame(rec.truth))["position_mm"]
    assert r["faulty"] < 1.2 * r["clean"]


def test_vigorous_clipping_strokes_do_not_diverge():
    rec = simulate_session(n_strokes=3, seed=3, level="vigorous")
    truth = Trajectory.from_frame(rec.truth)
    obs = optical_observations(rec)
    for causal in (True, False):
        res = fuse(rec, observations=obs, causal=causal)
        err = np.linalg.norm(res.trajectory.p - truth.interpolate(res.trajectory.t).p, axis=1)
        assert np.isfinite(err).all() and err.max() < 0.03
        assert res.info["clipped"]["samples"] > 0


def test_imu_only_and_optical_only_recordings(session):
    rec, obs, truth = session
    imu_only = Recording(rec.session, rec.rig, {"imu": rec.imu}, {}, None)
    res = fuse(imu_only)
    assert res.info["used_mode"] == "inertial" and len(res.trajectory) == len(rec.imu)
    # without optical data the start pose is unknown; the tilt comes from the resting accelerometer
    q_true = truth.interpolate(res.trajectory.t[:1]).q
    from mocap.base import rotations as quat
    up_est = quat.rotate_inverse(res.trajectory.q[0], [0, 0, 1.0])     # world up in the paddle frame
    up_true = quat.rotate_inverse(q_true[0], [0, 0, 1.0])
    # tilt error limited by the (unknown) accelerometer bias: asin(|b_a| / g)
    b_a = np.linalg.norm(rec.session["simulation"]["imu_turn_on_bias"]["accel"])
    tilt_err = np.degrees(np.arccos(np.clip(up_est @ up_true, -1, 1)))
    assert tilt_err <= np.degrees(np.arcsin(b_a / 9.81)) + 0.5
    opt_only = Recording(rec.session, rec.rig, {"markers": rec.markers}, {}, None)
    res = fuse(opt_only)
    assert res.info["used_mode"] == "optical"


def test_save_and_cli(tmp_path, session, results):
    from strokelab.cli import main
    rec, obs, truth = session
    out = tmp_path / "out"
    results["causal"].save(out)
    frame = pd.read_csv(out / "trajectory.csv")
    assert list(frame.columns) == COLUMNS
    info = json.loads((out / "fusion.json").read_text())
    for key in ("biases", "innovations", "gating", "optical_gaps", "noise"):
        assert key in info
    with pytest.raises(FileExistsError):
        results["causal"].save(out)
    folder = rec.save(tmp_path / "rec")
    assert main(["fuse", str(folder), "--out", str(out)]) == 2          # refuses to overwrite
    assert main(["fuse", str(folder), "--out", str(out), "--force", "--mode", "inertial"]) == 0
    assert json.loads((out / "fusion.json").read_text())["used_mode"] == "inertial"
    assert main(["fuse", str(tmp_path / "missing"), "--out", str(tmp_path / "o")]) == 2
    assert np.allclose(frame[["px", "py", "pz"]].to_numpy(), results["causal"].trajectory.p, atol=1e-6)


def test_real_broad_trial_with_thinned_optical(shared_data):
    """BROAD trial 14 (Laidig et al. 2021, CC BY 4.0), first 60 s of optical data: poses thinned to
    30 Hz with a 2 s gap, fused with the IMU, scored against the full-rate poses."""
    path = shared_data / "broad-14-slow-translation"
    if not (path / "session.json").is_file():
        pytest.skip("BROAD trial not present")
    rec = Recording.load(path)
    t_pose = rec.poses["t"].to_numpy()
    t0 = t_pose[0]
    imu = rec.imu[(rec.imu["t"] >= t0) & (rec.imu["t"] <= t0 + 60)].reset_index(drop=True)
    poses = rec.poses[(t_pose <= t0 + 60)].reset_index(drop=True)
    ref = optical_observations(Recording(rec.session, rec.rig, {"imu": imu, "poses": poses}, {}, None))
    tp = poses["t"].to_numpy()
    keep = np.unique(np.searchsorted(tp, np.arange(tp[0], tp[-1], 1 / 30.0)).clip(0, len(tp) - 1))
    keep = keep[~((tp[keep] > t0 + 30) & (tp[keep] < t0 + 32))]
    thin = Recording(rec.session, rec.rig, {"imu": imu, "poses": poses.iloc[keep].reset_index(drop=True)}, {}, None)
    fused = fuse(thin).trajectory.interpolate(ref.t)
    pos_err = np.linalg.norm(fused.p - ref.p, axis=1) * 1e3
    from mocap.base import rotations as quat
    ang_err = np.degrees(quat.angle_between(fused.q, ref.q))
    assert np.sqrt(np.mean(pos_err**2)) < 3.0
    assert np.sqrt(np.mean(ang_err**2)) < 1.0
    gap = (ref.t > t0 + 30) & (ref.t < t0 + 32)
    assert pos_err[gap].max() < 30.0


def test_time_offset_is_recovered_from_gyro_and_optical_rotations():
    m = SinusoidMotion()
    t_true = np.arange(0.0, 20.0, 1 / 400)
    gyro, _ = m.imu(t_true)
    obs = observe(m, np.arange(0.01, 20.0, 1 / 30), load_rig(), rot_sigma=np.deg2rad(0.05), seed=1)
    for lag in (0.0, 0.006, -0.004):
        est = estimate_time_offset(t_true - lag, gyro, obs)      # stamps late/early by ``lag``
        assert est["offset_s"] == pytest.approx(lag, abs=5e-4)


def test_clipped_runs_are_bridged_closer_to_the_truth():
    from mocap.inertial import reconstruct_clipped
    t = np.arange(0.0, 0.2, 1 / 400)
    x = np.column_stack([30 * np.sin(2 * np.pi * 5 * t), np.zeros_like(t), np.zeros_like(t)])
    limit = 25.0
    clipped = np.clip(x, -limit, limit)
    x_hat, sigma, mask = reconstruct_clipped(t, clipped, limit)
    assert mask.sum() > 10 and np.all(sigma[mask] > 0) and np.all(sigma[~mask] == 0)
    err_clip = np.abs(clipped - x)[mask, 0]
    err_hat = np.abs(x_hat - x)[mask, 0]
    assert np.sqrt(np.mean(err_hat**2)) < 0.3 * np.sqrt(np.mean(err_clip**2))
    # the stated uncertainty covers the remaining error
    assert np.mean(err_hat <= 3 * sigma[mask]) > 0.9


def test_lever_arm_and_gyro_scale_are_recovered_from_closed_form_motion():
    rig = load_rig()
    pad = rig.paddle
    m = SinusoidMotion()
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 30.0, 1 / 400)
    obs = observe(m, np.arange(0.004, 30.0, 1 / 60), rig, pos_sigma=2e-4, rot_sigma=np.deg2rad(0.03), seed=4)
    offset = np.array([0.006, -0.008, 0.004])                  # paddle frame: the session is wrong by this
    # symmetric: a rotation of the gyro's axes (the antisymmetric part) is the mount rotation's estimate
    M = np.array([[4e-3, 1e-3, 0.0], [1e-3, -3e-3, 2e-3], [0.0, 2e-3, 2e-3]])
    for true_offset, true_M in ((np.zeros(3), np.zeros((3, 3))), (offset, M)):
        gyro, accel = m.imu(t, rig.gravity, pad.imu_position + true_offset, pad.imu_quaternion)
        # the gyro reads (I + M)⁻¹ ω: a calibration M makes (I + M) gyro the true rate
        gyro = gyro @ np.linalg.inv(np.eye(3) + true_M).T + 1e-3 * rng.standard_normal(gyro.shape)
        accel = accel + 0.02 * rng.standard_normal(accel.shape)
        out = estimate_mount(t, gyro, accel, obs, pad, rig.gravity, np.zeros(3), np.zeros(3))
        lever, gs = out["lever_arm"], out["gyro_scale"]
        np.testing.assert_allclose(lever["correction_paddle_m"], true_offset, atol=7e-4)
        np.testing.assert_allclose(gs["matrix"], true_M, atol=7e-4)
        assert lever["identified"] == bool(true_offset.any())
        assert gs["identified"] == bool(true_M.any())
        # the jackknife spread covers the error
        assert np.all(np.abs(lever["correction_paddle_m"] - true_offset) < 5 * lever["sigma_m"] + 1e-4)


def test_a_wrong_lever_arm_in_the_session_is_found_and_corrected(session):
    from dataclasses import replace
    rec, obs, truth = session
    wrong = np.array([0.008, 0.005, -0.006])                      # paddle frame (m)
    rig = replace(rec.rig, paddle=replace(rec.rig.paddle, imu_position=rec.rig.paddle.imu_position + wrong))
    bad = Recording(rec.session, rig, dict(rec.streams), {}, None)
    res = fuse(bad, observations=obs)
    lever = res.info["lever_arm"]
    assert lever["applied"]
    np.testing.assert_allclose(lever["correction_paddle_m"], -wrong, atol=1.5e-3)
    e = trajectory_errors(res.trajectory, truth)
    uncorrected = trajectory_errors(fuse(bad, observations=obs, estimate_lever=False).trajectory, truth)
    assert e["position_mm"] < 1.0 and e["orientation_deg"] < 0.3
    assert e["position_mm"] < 0.5 * uncorrected["position_mm"]
    # a session that states its mount right is left alone
    assert not fuse(rec, observations=obs).info["lever_arm"]["applied"]
    json.dumps(FusionResult(res.trajectory, res.info).info, default=lambda x: None)   # serialisable shape


def test_fuse_progress_moves_through_the_estimates_before_the_filter(six_strokes):
    # the camera check, time offset, mount and noise calibration took 11 of 12 s on a BROAD recording
    # with the bar held at 10 %: each reports when it is done
    reports = []
    fuse(six_strokes, progress=lambda done, total: reports.append(done / total))
    before_filter = sorted({r for r in reports if r <= 0.5})
    assert reports[-1] == 1.0 and np.all(np.diff(reports) >= 0)
    assert len(before_filter) >= 5 and before_filter[-1] == 0.5, before_filter


def test_effective_blocks_count_the_blocks_that_carry_a_parameter():
    from mocap.fusion import effective_blocks
    A, w = np.ones((100, 3, 2)), np.ones(100)
    assert effective_blocks(A, w, 10, 0) == pytest.approx(10.0)
    A[10:, :, 1] = 0.0                                   # the second parameter only in the first block
    assert effective_blocks(A, w, 10, 1) == pytest.approx(1.0)
    w[:10] = 0.0
    assert effective_blocks(A, w, 10, 1) == 0.0


def test_fine_drift_is_tested_against_the_degrees_of_freedom_of_its_blocks():
    # rotation spread over 40 s: the drift's information spread over its blocks' lever arm (about 6
    # of 10 effective blocks); a true 100 ppm drift is found far beyond any level, none is not
    from mocap.fusion import refine_time_offset
    rig = load_rig()
    pad = rig.paddle
    m = SinusoidMotion()
    t = np.arange(0.0, 40.0, 1 / 400)
    gyro, _ = m.imu(t, rig.gravity, pad.imu_position, pad.imu_quaternion)
    obs = observe(m, np.arange(0.01, 40.0, 1 / 60), rig, rot_sigma=np.deg2rad(0.05), seed=2)
    none, true = (refine_time_offset(t - k * t, gyro, obs, pad.imu_quaternion, drift=True) for k in (0.0, 100e-6))
    assert true["drift_correction_ppm"] == pytest.approx(100.0, abs=3 * true["drift_sigma_ppm"])
    assert true["drift_blocks_effective"] > 4 and true["drift_p_value"] < 1e-6
    assert none["drift_p_value"] > 0.01
