"""Replay: tracking on a reachable stroke, time scaling, workspace clipping, outputs, joint export."""
import json
import warnings

import numpy as np
import pandas as pd
import pytest

from mocap.trajectory import Trajectory
from playback.arm import Arm
from playback.joint_export import joint_trajectory_yaml, write_joint_csv
from playback.replay import (REPLAY_COLUMNS, IKController, Replay, clip_to_workspace, replay,
                             synthetic_stroke)


@pytest.fixture(scope="module")
def arm():
    a = Arm()
    yield a
    a.close()


@pytest.fixture(scope="module")
def stroke(arm):
    return synthetic_stroke(arm, duration=0.5)


@pytest.fixture(scope="module")
def replayed(arm, stroke):
    return replay(stroke, arm)


def test_tracks_a_reachable_stroke(replayed, arm):
    m = replayed.metrics
    assert m["pos_rmse_m"] <= 2e-3 and np.degrees(np.sqrt(np.mean(replayed.rot_err**2))) <= 1.0
    assert m["joint_limit_violations"] == 0 and m["body_contacts"] == 0
    assert np.isfinite(replayed.q).all()
    # never a joint step beyond what the velocity limits allow in one control period
    dt = replayed.t[1] - replayed.t[0]
    assert np.all(np.abs(np.diff(replayed.q_cmd, axis=0)) <= arm.velocity_limits * dt * (1 + 1e-9))
    # the actual pose is pybullet's paddle link frame: recompute it from the joint angles
    p, _ = arm.fk(replayed.q[-1])
    assert np.linalg.norm(p - replayed.p[-1]) < 1e-5


def test_fast_stroke_is_slowed_down(arm, stroke):
    fast = Trajectory(stroke.t / 4, stroke.p, stroke.q, stroke.v * 4, stroke.w * 4)
    r = replay(fast, arm)
    assert r.time_scale > 1.5
    assert r.t[-1] - r.t[0] == pytest.approx(r.time_scale * fast.duration, abs=0.01)
    assert r.metrics["max_velocity_ratio"] <= 1.05
    assert r.metrics["pos_rmse_m"] <= 2e-3


def test_unreachable_targets_are_clipped_with_a_warning(arm, stroke):
    far = stroke.slice(0, 60)
    far.p = far.p.copy()
    far.p[20:40] += np.array([1.0, 0.0, 0.0])        # 1 m beyond reach for 0.1 s
    clipped, mask = clip_to_workspace(far, arm)
    assert mask[20:40].all() and not mask[:15].any()
    with pytest.warns(UserWarning, match="unreachable targets clipped"):
        r = replay(far, arm)
    assert len(r.clipped_times) >= 20 and np.isfinite(r.q).all()
    dt = r.t[1] - r.t[0]
    assert np.all(np.abs(np.diff(r.q_cmd, axis=0)) <= arm.velocity_limits * dt * (1 + 1e-9))


def test_save_writes_the_contract(replayed, tmp_path):
    replayed.save(tmp_path)
    frame = pd.read_csv(tmp_path / "replay.csv")
    assert list(frame.columns) == REPLAY_COLUMNS
    info = json.loads((tmp_path / "replay.json").read_text())
    for key in ("urdf", "base_position", "base_orientation", "paddle_link", "joints", "weighting", "time_scale"):
        assert key in info
    assert len(info["joints"]) == 7 and len(info["base_orientation"]) == 4
    back = Replay.load(tmp_path)
    assert np.allclose(back.q, replayed.q, atol=1e-8)
    assert np.allclose(frame["pos_err"], np.linalg.norm(frame[["px", "py", "pz"]].to_numpy()
                                                          - frame[["px_des", "py_des", "pz_des"]].to_numpy(), axis=1),
                       atol=1e-8)


def test_joint_export(replayed, tmp_path):
    write_joint_csv(replayed, tmp_path / "joints.csv")
    frame = pd.read_csv(tmp_path / "joints.csv")
    assert list(frame.columns) == ["t"] + [f"q{i}" for i in range(1, 8)]
    assert np.allclose(np.diff(frame["t"]), 0.005)
    text = joint_trajectory_yaml(replayed)
    assert "joint_names: [" + ", ".join(replayed.info["joints"]) + "]" in text
    assert text.count("positions:") == len(replayed.t)
    assert "time_from_start: {secs: 0, nsecs: 5000000}" in text


def test_weighting_keeps_joints_further_from_limits(arm):
    # a simulated human backhand (slowed down 5×) drives the wrist towards its limits; the
    # Chan–Dubey weighting keeps a larger margin than W = I from the same start posture
    from mocap.simulate import simulate_session
    from playback.replay import IKController, resample, time_scaled

    rec = simulate_session(n_strokes=3, seed=0)
    s = rec.strokes.iloc[1]
    desired = resample(time_scaled(Trajectory.from_frame(rec.truth).between(s.t_start, s.t_end), 5.0), 200)
    full = IKController(arm, "full").track(desired)
    ident = IKController(arm, "identity").track(desired)
    assert np.allclose(full.q[0], ident.q[0])
    assert arm.limit_margin(full.q).min() > 1.5 * arm.limit_margin(ident.q).min()


def test_progress_callback_convention(arm, stroke):
    calls = []
    replay(stroke.slice(0, 40), arm, progress=lambda done, total: calls.append((done, total)))
    assert calls and calls[-1] == (100, 100)
    assert all(0 <= d <= t for d, t in calls)


@pytest.mark.parametrize("solver", ["closed", "network"])
def test_velocity_saturation_in_the_null_space_keeps_the_task(arm, solver):
    # a task velocity whose least-norm joint velocities exceed one joint's limit by 20 %: uniform
    # scaling slows the whole twist by 1/1.2, saturation in the null space runs that joint at its
    # limit and meets the twist with the redundancy of the others
    from playback.lagrangian import weighted_least_norm
    from playback.replay import IKController

    q = np.array([0.5, 0.6, 0.9, 1.5, -0.4, 0.5, 0.1])
    p, R, J, _, _ = arm.kinematics(q)
    vmax = arm.velocity_limits
    rng = np.random.default_rng(4)
    for _ in range(50):                  # a direction where one saturated joint leaves a feasible rest
        xdot = rng.normal(size=6)
        u0 = weighted_least_norm(J, xdot, np.ones(7))
        xdot *= 1.2 / np.max(np.abs(u0) / vmax)
        u0 = weighted_least_norm(J, xdot, np.ones(7))
        i = int(np.argmax(np.abs(u0) / vmax))
        if i == 3:
            continue                     # the elbow: the other six lose rank (shoulder–wrist distance)
        free = np.arange(7) != i
        rest = weighted_least_norm(J[:, free], xdot - J[:, i] * np.sign(u0[i]) * vmax[i], np.ones(6))
        if np.all(np.abs(rest) < vmax[free]):
            break
    else:
        pytest.fail("no direction with a feasible saturated solution")
    dt = 0.005
    out = {}
    for mode in ("sns", "scale"):
        ctl = IKController(arm, "identity", solver=solver, velocity_limiting=mode)
        _, u, _, _, limited = ctl.step(q, p, R, xdot, dt)
        assert limited and np.all(np.abs(u) <= arm.velocity_limits * (1 + 1e-9))
        assert ctl.last_ratio_ == pytest.approx(1.2, rel=1e-6)
        out[mode] = np.linalg.norm(J @ u - xdot) / np.linalg.norm(xdot)
    assert out["scale"] == pytest.approx(1 - 1 / 1.2, rel=1e-3)
    assert out["sns"] < 1e-6


def test_a_reused_dynamics_arm_gives_the_fresh_clones_replay(arm, stroke, replayed):
    sim = arm.clone()
    try:
        other = synthetic_stroke(arm, duration=0.4, seed=3)
        replay(other, arm, weighting=replayed.weighting, dynamics_arm=sim)       # leaves its own state
        again = replay(stroke, arm, weighting=replayed.weighting, dynamics_arm=sim)
    finally:
        sim.close()
    for name in ("q", "p", "quat", "pos_err", "body_dist"):
        np.testing.assert_array_equal(getattr(again, name), getattr(replayed, name))


def test_solve_pose_stops_once_stalled_at_the_full_runs_posture(arm, stroke, monkeypatch):
    from mocap import quaternion as quat
    # a pose whose descent reaches a fixed point (others chatter within ~2e-3 rad and may run on)
    p_des, R_des = stroke.p[10], quat.to_matrix(stroke.q[10:11])[0]
    ik = IKController(arm)
    calls = []
    kinematics = arm.kinematics
    monkeypatch.setattr(arm, "kinematics", lambda q: calls.append(1) or kinematics(q))
    q_full = ik.solve_pose(p_des, R_des, stall=0.0)          # stall test off: all 600 steps
    n_full = len(calls)
    calls.clear()
    q_stop = ik.solve_pose(p_des, R_des)
    assert n_full == 600 and len(calls) < 300
    # the same posture (what the full run still moves is below the stall threshold per 10 steps)
    assert np.abs(q_stop - q_full).max() < 2e-4
    for q in (q_stop, q_full):
        p, _ = arm.fk(q)
        assert np.linalg.norm(p - p_des) < 1e-5
