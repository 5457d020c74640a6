"""Rig faults (issue 19): found, fixed or reported, never silent."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from mocap.base import InputError, Trajectory, trajectory_errors
from mocap.base import rotations as quat
from mocap.fusion import FusionDiverged, fuse
from mocap.optical import optical_trajectory
from mocap.sim import make_rig, player, simulate_session


@pytest.fixture(scope="module")
def session():
    rec = simulate_session(n_strokes=6, seed=2)
    return rec, Trajectory.from_frame(rec.truth), fuse(rec)


def _shifted_imu(rec, fn):
    imu = rec.imu.copy()
    imu["t"] = fn(imu["t"].to_numpy(float))
    return replace(rec, streams={**rec.streams, "imu": imu})


def _mount(rec, rotvec):
    pad = rec.rig.paddle
    pad = replace(pad, imu_quaternion=quat.multiply(quat.exp(np.asarray(rotvec, float)), pad.imu_quaternion))
    return replace(rec, rig=replace(rec.rig, paddle=pad))


def test_clean_session_has_no_warnings_and_the_trajectory_without_the_estimates(session):
    rec, truth, clean = session
    assert clean.info["warnings"] == []
    bare = fuse(rec, estimate_offset=False, estimate_lever=False, estimate_gyro_scale=False,
                estimate_mount_rotation=False)
    np.testing.assert_array_equal(clean.trajectory.p, bare.trajectory.p)
    np.testing.assert_array_equal(clean.trajectory.q, bare.trajectory.q)


@pytest.mark.parametrize("lag", [0.3, -0.5])
def test_clock_offset_up_to_half_a_second_is_found_applied_and_named(session, lag):
    rec, truth, clean = session
    res = fuse(_shifted_imu(rec, lambda t: t + lag))
    codes = [w["code"] for w in res.info["warnings"]]
    assert "time_offset_applied" in codes
    assert res.info["imu_time_offset"]["offset_s"] == pytest.approx(-lag, abs=5e-4)
    e, e0 = trajectory_errors(res.trajectory.between(truth.t[0], truth.t[-1]), truth), \
        trajectory_errors(clean.trajectory, truth)
    assert e["position_mm"] < 2 * e0["position_mm"]


def test_wrong_mount_rotation_is_corrected_and_named(session):
    rec, truth, clean = session
    res = fuse(_mount(rec, [0.0, 0.0, np.pi / 2]))
    w = [w for w in res.info["warnings"] if w["code"] == "imu_mount_rotation_corrected"]
    assert len(w) == 1 and w[0]["value"] == pytest.approx(90.0, abs=1.0)
    e, e0 = trajectory_errors(res.trajectory, truth), trajectory_errors(clean.trajectory, truth)
    # the estimate before the filter is 0.1-0.4 deg off; refined from the innovations it is a few hundredths,
    # and a 90 deg slip of session.json's mount within them: exactly that
    refined = res.info["mount_refinement"]
    assert refined["applied"] and "imu_mount_rotation_refined" in [w["code"] for w in res.info["warnings"]]
    assert refined["axis_slip"]["found"] and refined["axis_slip"]["frame"] == "paddle"
    assert refined["orientation_sigma_deg"] is None          # the slip is exact: no mount uncertainty left
    np.testing.assert_allclose(refined["axis_slip"]["slip_rotvec_deg"], [0.0, 0.0, -90.0], atol=1e-9)
    angle = lambda q: np.rad2deg(np.linalg.norm(quat.log(quat.multiply(quat.conjugate(q), rec.rig.paddle.imu_quaternion))))
    assert angle(refined["quaternion_used"]) < 0.5 * angle(res.info["imu_mount_rotation"]["quaternion_estimated"])
    assert e["orientation_deg"] < 2 * e0["orientation_deg"] and e["position_mm"] < 2 * e0["position_mm"]


def test_a_right_mount_is_checked_against_the_innovations_and_reported_consistent(session):
    rec, _, clean = session
    check = clean.info["imu_mount_rotation"]["stated_check"]
    assert check["identified"] and check["consistent"] and not check["differs"]
    assert check["chi2"] < 25.0 and np.all(np.rad2deg(check["sigma_rad"]) < 0.05)
    assert "mount_refinement" not in clean.info


@pytest.mark.slow
def test_a_mount_error_under_half_a_degree_is_found_corrected_and_named(session):
    rec, truth, clean = session
    res = fuse(_mount(rec, [0.0, np.deg2rad(0.2), 0.0]))
    assert res.info["imu_mount_rotation"]["stated_check"]["differs"]
    w = [w for w in res.info["warnings"] if w["code"] == "imu_mount_rotation_corrected"]
    assert len(w) == 1 and w[0]["value"] == pytest.approx(0.2, abs=0.05)
    used = res.info["mount_refinement"]["quaternion_used"]
    off = np.rad2deg(np.linalg.norm(quat.log(quat.multiply(quat.conjugate(used), rec.rig.paddle.imu_quaternion))))
    assert off < 0.05
    # the mount's own uncertainty, which the fused orientation inherits, is reported and covers its error
    sigma = res.info["mount_refinement"]["orientation_sigma_deg"]
    assert 0.005 < sigma < 0.1 and off < 3 * sigma and f"{sigma:.3f} deg RMS" in w[0]["message"]
    e, e0 = trajectory_errors(res.trajectory, truth), trajectory_errors(clean.trajectory, truth)
    assert e["orientation_deg"] < 2 * e0["orientation_deg"] and e["position_mm"] < 2 * e0["position_mm"]


@pytest.mark.slow
def test_wrong_lever_arm_is_corrected_refined_and_named(session):
    rec, truth, clean = session
    pad = rec.rig.paddle
    res = fuse(replace(rec, rig=replace(rec.rig, paddle=replace(pad, imu_position=pad.imu_position + [0.03, 0.03, -0.03]))))
    codes = [w["code"] for w in res.info["warnings"]]
    assert "lever_arm_corrected" in codes and "lever_arm_refined" in codes
    used = res.info["mount_refinement"]["imu_position_used_m"]
    assert np.linalg.norm(used - pad.imu_position) < min(1e-3, np.linalg.norm(res.info["lever_arm"]["imu_position_used_m"]
                                                                                - pad.imu_position))
    e, e0 = trajectory_errors(res.trajectory, truth), trajectory_errors(clean.trajectory, truth)
    assert e["orientation_deg"] < 2 * e0["orientation_deg"] and e["position_mm"] < 2 * e0["position_mm"]


@pytest.mark.slow
def test_a_mount_typed_off_by_the_square_layouts_symmetry_is_turned_back_and_named():
    # the optical stage labels a square's markers by the IMU's up through the typed mount: a mount 90 deg
    # off about the face normal turns the tracked paddle frame with it, and only the lever arm shows it
    rec = simulate_session(rig=make_rig("square", n_cameras=3), n_strokes=4, seed=12, player=player("tall"))
    truth = Trajectory.from_frame(rec.truth)
    reports = []
    res = fuse(_mount(rec, [0.0, 0.0, np.pi / 2]), progress=lambda done, total: reports.append(done / total))
    turn = res.info["layout_turn"]
    # one bar over both passes: the second carries on from where the first stopped, it does not restart
    # (how many reports each pass gives depends on how its steps are chunked: only their order is checked)
    assert reports[-1] == 1.0 and np.all(np.diff(reports) >= 0) and len(set(reports)) > 3
    w = [w for w in res.info["warnings"] if w["code"] == "imu_mount_rotation_corrected"]
    assert len(w) == 1 and w[0]["value"] == pytest.approx(90.0, abs=1e-6) and "paddle.imu.position" in w[0]["message"]
    np.testing.assert_allclose(np.abs(quat.multiply(quat.conjugate(turn["quaternion_used"]),
                                                    rec.rig.paddle.imu_quaternion)[0]), 1.0, atol=1e-9)
    assert "lever_arm_corrected" not in [w["code"] for w in res.info["warnings"]]
    assert trajectory_errors(res.trajectory, truth)["orientation_deg"] < 0.1
    # the re-labelled observations come back for the caller (the report's optical-only curve)
    assert trajectory_errors(optical_trajectory(res.observations), truth)["orientation_deg"] < 1.0


def test_a_diverging_fusion_stops_with_an_input_error_naming_the_mount(session):
    rec, _, _ = session
    with pytest.raises(FusionDiverged, match="mount rotation") as exc:
        fuse(_mount(rec, [0.0, 0.0, np.pi / 2]), estimate_mount_rotation=False)
    assert isinstance(exc.value, InputError)


def test_a_clock_offset_too_small_for_the_coarse_search_is_found_by_the_fine_estimate(session):
    rec, truth, clean = session
    res = fuse(_shifted_imu(rec, lambda t: t + 0.002))
    timing = res.info["imu_time_offset"]
    assert timing["rms_rad"] >= 0.7 * timing["rms_rad_at_zero"]           # the coarse rule would not apply it
    w = [w for w in res.info["warnings"] if w["code"] == "time_offset_applied"]
    assert len(w) == 1 and w[0]["value"] == pytest.approx(-0.002, abs=5e-4)
    e, e0 = trajectory_errors(res.trajectory.between(truth.t[0], truth.t[-1]), truth), \
        trajectory_errors(clean.trajectory, truth)
    assert e["position_mm"] < 2 * e0["position_mm"]


def test_a_small_drift_on_a_short_session_is_found_from_the_innovations_and_named(session):
    # 60 ppm over 20 s is 1.2 ms by the end: too little for the rotation to pin (issue 19)
    rec, truth, clean = session
    res = fuse(_shifted_imu(rec, lambda t: t + 60e-6 * (t - t[0])))
    timing = res.info["imu_time_offset"]
    assert timing["innovations"]["applied"]
    w = [w for w in res.info["warnings"] if w["code"] == "clock_drift_applied"]
    assert len(w) == 1 and w[0]["value"] == pytest.approx(-60.0, abs=10.0)
    e, e0 = trajectory_errors(res.trajectory.between(truth.t[0], truth.t[-1]), truth), \
        trajectory_errors(clean.trajectory, truth)
    assert e["position_mm"] < 1.5 * e0["position_mm"] and e["orientation_deg"] < 1.5 * e0["orientation_deg"]


@pytest.mark.slow
@pytest.mark.parametrize("name, seed, ppm", [("left-forehand", 1, -200.0), ("fast-forehand", 3, 50.0)])
def test_a_drift_the_rotation_leaves_unapplied_is_found_from_the_innovations_within_2x_nominal(name, seed, ppm):
    # left-forehand: the rotation finds +194 +- 146 ppm at -200 ppm (not applied), the blocks' offsets span
    # 0.3-4.3 ms, beyond the innovation timing's +-1 ms rounds (issue 19: 13.3x nominal, not named);
    # fast-forehand +50 ppm: the first timing pass, on a filter prepared for the uncorrected times, is
    # 0.17 ms off (2.3x nominal in orientation), the second on the corrected ones finds the rest
    rec = simulate_session(n_strokes=6, seed=seed, player=player(name))
    truth = Trajectory.from_frame(rec.truth)
    res, clean = fuse(_shifted_imu(rec, lambda t: t + ppm * 1e-6 * (t - t[0]))), fuse(rec)
    w = [w for w in res.info["warnings"] if w["code"] == "clock_drift_applied"]
    assert len(w) == 1 and w[0]["value"] == pytest.approx(-ppm, abs=max(10.0, 0.05 * abs(ppm)))
    e, e0 = trajectory_errors(res.trajectory.between(truth.t[0], truth.t[-1]), truth), \
        trajectory_errors(clean.trajectory.between(truth.t[0], truth.t[-1]), truth)
    assert e["position_mm"] < 1.5 * e0["position_mm"] and e["orientation_deg"] < 1.5 * e0["orientation_deg"]


def _gyro_pairs(seed, M, T=40.0, rate=30.0, sigma=np.deg2rad(0.3)):
    """Frame pairs of strokes (1 s bursts about random axes, 2 s apart): the optical rotations from
    orientations with ``sigma`` rad of noise, the gyro's read through the calibration ``M`` (it reads
    ``(I + M)⁻¹ ω``); (th_opt, th_gyro, h)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, T, 1.0 / rate)
    axis = rng.standard_normal((int(T / 3) + 1, 3))
    axis /= np.linalg.norm(axis, axis=1)[:, None]
    phase = t % 3.0
    speed = np.where(phase < 1.0, 10.0 * np.sin(np.pi * phase) ** 2, 0.0)
    th = (speed[:, None] * axis[(t // 3).astype(int)] + 0.2 * rng.standard_normal((len(t), 3)))[:-1] / rate
    q = [np.array([1.0, 0.0, 0.0, 0.0])]
    for d in th:
        q.append(quat.multiply(q[-1], quat.exp(d)))
    noisy = quat.multiply(np.array(q), quat.exp(sigma * rng.standard_normal((len(t), 3))))
    th_opt = quat.log(quat.multiply(quat.conjugate(noisy[:-1]), noisy[1:]))
    return th_opt, th @ np.linalg.inv(np.eye(3) + M).T, np.full(len(th), 1.0 / rate)


def test_gyro_scale_is_tested_against_enough_blocks_for_its_six_entries():
    """The gyro-scale test (F(6, blocks − 6) on a block jackknife, held-out gain) holds its level on
    sessions without a fault and finds a 1 % scale error with a few mrad of misalignment."""
    from mocap.fusion import estimate_gyro_scale
    none = [estimate_gyro_scale(*_gyro_pairs(seed, np.zeros((3, 3)))) for seed in range(8)]
    assert all(r["blocks"] >= 12 for r in none)
    assert not any(r["identified"] for r in none)
    assert np.mean([r["p_value"] < 0.05 for r in none]) <= 0.25
    M = np.array([[0.01, 0.003, 0.0], [0.003, -0.01, 0.002], [0.0, 0.002, 0.01]])
    for seed in range(2):
        r = estimate_gyro_scale(*_gyro_pairs(100 + seed, M))
        assert r["identified"] and r["p_value"] < 1e-3 and r["held_out_gain"] > r["held_out_gain_sigma"]
        assert np.all(np.abs(r["matrix"] - M) < 4 * r["sigma"] + 1e-4)


@pytest.mark.slow
def test_a_mount_error_of_a_degree_is_corrected_once_refined_and_named_once(session):
    rec, truth, clean = session
    res = fuse(_mount(rec, [np.deg2rad(1.0), 0.0, 0.0]))
    rot = res.info["imu_mount_rotation"]
    codes = [w["code"] for w in res.info["warnings"]]
    # under 2 deg the estimate before the filter is provisional: announced only once the innovations refined it
    assert rot["applied"] and rot["provisional"] and not rot["withdrawn"]
    assert codes.count("imu_mount_rotation_corrected") == 1 and "imu_mount_rotation_refined" not in codes
    w = [w for w in res.info["warnings"] if w["code"] == "imu_mount_rotation_corrected"][0]
    assert w["value"] == pytest.approx(1.0, abs=0.05)
    used = res.info["mount_refinement"]["quaternion_used"]
    assert np.rad2deg(quat.angle_between(used, rec.rig.paddle.imu_quaternion)) < 0.05
    e, e0 = trajectory_errors(res.trajectory, truth), trajectory_errors(clean.trajectory, truth)
    assert e["orientation_deg"] < 2 * e0["orientation_deg"] and e["position_mm"] < 2 * e0["position_mm"]


@pytest.mark.slow
def test_a_gyro_scale_error_is_refined_from_the_innovations_to_within_2x_nominal():
    rec = simulate_session(n_strokes=12, seed=0)
    truth = Trajectory.from_frame(rec.truth)
    imu = rec.imu.copy()
    imu[["gx", "gy", "gz"]] = imu[["gx", "gy", "gz"]].to_numpy(float) * 1.005        # 0.5 % on every axis
    res, clean = fuse(replace(rec, streams={**rec.streams, "imu": imu})), fuse(rec)
    codes = [w["code"] for w in res.info["warnings"]]
    assert "gyro_scale_corrected" in codes and "gyro_scale_refined" in codes
    assert not any(c.startswith("imu_mount_rotation") for c in codes)      # the scale is not taken for a mount
    # the optical chains' estimate is 0.4 % off in the directions the strokes pin least; refined, 0.1 %
    M = res.info["gyro_scale"]["matrix_used"]
    np.testing.assert_allclose(np.diag(M), -0.005 / 1.005, atol=1.5e-3)
    e, e0 = trajectory_errors(res.trajectory, truth), trajectory_errors(clean.trajectory, truth)
    assert e["orientation_deg"] < 1.5 * e0["orientation_deg"] and e["position_mm"] < 1.5 * e0["position_mm"]


@pytest.mark.slow
def test_the_fine_drift_is_applied_on_its_own_only_beyond_its_blocks_doubt():
    # fault-free left-forehand seed 0 (6 strokes): the rotation's fine drift -271 +- 78 ppm (3.5 jackknife
    # sigmas) rests on about 4 effective blocks (p 0.04): not applied, no drift named
    res = fuse(simulate_session(n_strokes=6, seed=0, player=player("left-forehand")))
    fine = res.info["imu_time_offset"]["refinement"]
    assert fine["drift_blocks_effective"] < 6 and fine["drift_p_value"] > 0.01
    assert not [w for w in res.info["warnings"] if w["code"].startswith(("clock_drift", "time_offset"))]


@pytest.mark.slow
@pytest.mark.parametrize("seed, ppm", [(0, 50.0), (0, 200.0), (3, 50.0), (3, 60.0)])
def test_a_drift_applied_on_a_long_session_is_pinned_by_the_innovations(seed, ppm):
    # left-forehand, 20 strokes (63 s, beyond the innovation timing's 60 s for a session whose stamps are used
    # as they are): seed 0 +50 ppm, the fine drift -65 +- 17 ppm on 10 effective blocks, is applied (p 0.004);
    # +200, -214.6 +- 18.6 ppm, 0.46 ms off at the ends: 5.5x nominal before the innovations refined it, 1.01x
    # after; seed 3 +60 ppm: -89 +- 28 ppm (p 0.013) not applied, only the offset (9.7x), screened at p < 0.05
    # (seed 3 +50 ppm: -77 +- 28 ppm, p 0.02, screened; without the innovations the mount check took it for a
    # 0.33 deg mount error, 12.7x)
    rec = simulate_session(n_strokes=20, seed=seed, player=player("left-forehand"))
    truth = Trajectory.from_frame(rec.truth)
    res, clean = fuse(_shifted_imu(rec, lambda t: t + ppm * 1e-6 * (t - t[0]))), fuse(rec)
    assert clean.info["warnings"] == [] and "innovations" not in clean.info["imu_time_offset"]
    assert res.info["imu_time_offset"]["innovations"]["applied"]
    w = [w for w in res.info["warnings"] if w["code"] == "clock_drift_applied"]
    assert len(w) == 1 and w[0]["value"] == pytest.approx(-ppm, abs=3.0)
    e, e0 = (trajectory_errors(r.trajectory.between(truth.t[0], truth.t[-1]), truth) for r in (res, clean))
    assert e["position_mm"] < 1.2 * e0["position_mm"] and e["orientation_deg"] < 1.2 * e0["orientation_deg"]


@pytest.mark.slow
def test_the_innovation_timing_runs_again_while_a_pass_moves_the_times():
    # tall seed 4, 6 strokes, +200 ppm: the fine drift is -297 +- 39 ppm; the first innovation pass, on the
    # filter prepared for those times, moves them part way, the second leaves the offset 0.15 ms off (1.57x
    # nominal), a third pins it and a fourth confirms it (moves nothing)
    rec = simulate_session(n_strokes=6, seed=4, player=player("tall"))
    truth = Trajectory.from_frame(rec.truth)
    res, clean = fuse(_shifted_imu(rec, lambda t: t + 200e-6 * (t - t[0]))), fuse(rec)
    timing = res.info["imu_time_offset"]
    assert timing["innovation_passes_applied"] >= 3 and not timing["innovations_check"]["applied"]
    w = [w for w in res.info["warnings"] if w["code"] == "clock_drift_applied"]
    assert len(w) == 1 and w[0]["value"] == pytest.approx(-200.0, abs=3.0)
    e, e0 = (trajectory_errors(r.trajectory.between(truth.t[0], truth.t[-1]), truth) for r in (res, clean))
    assert e["position_mm"] < 1.2 * e0["position_mm"] and e["orientation_deg"] < 1.2 * e0["orientation_deg"]
