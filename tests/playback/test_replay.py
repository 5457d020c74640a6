"""Replay: tracking on a reachable stroke, time scaling, workspace clipping, outputs, joint export."""
import json

import numpy as np
import pandas as pd
import pytest

from mocap.base import rotations as quat
from mocap.sim import simulate_session
from mocap.base import Trajectory
from playback.robot import (READY_POSE, REPLAY_COLUMNS, BodyCollisionWeighting, IKController,
                            JointLimitWeighting, Replay, clip_to_workspace, joint_trajectory_yaml, replay, resample,
                            rotation_error, synthetic_stroke, time_scaled, weighted_least_norm, write_joint_csv)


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


def test_track_with_the_clip_rotations_is_the_track_without(arm, stroke):
    """clip_to_workspace(rotations=True) hands its rotation matrices to IKController.track, which then
    converts no quaternion: the same run, also resumed from a state, bit for bit."""
    target, mask, R = clip_to_workspace(stroke.slice(0, 40), arm, rotations=True)
    np.testing.assert_array_equal(R, quat.to_matrix(target.q))
    ik = IKController(arm)
    plain = ik.track(target, snapshot=25)
    given = ik.track(target, rotations=R)
    resumed = ik.track(target, start=plain.end, rotations=R[25:])
    for a, b in ((plain.q, given.q), (plain.p, given.p), (plain.q[25:], resumed.q[25:])):
        np.testing.assert_array_equal(a, b)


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
    assert list(frame.columns) == ["t_s"] + [f"{name}_rad" for name in replayed.info["joints"]]
    assert np.allclose(np.diff(frame["t_s"]), 0.005)
    text = joint_trajectory_yaml(replayed)
    assert "joint_names: [" + ", ".join(replayed.info["joints"]) + "]" in text
    assert text.count("positions:") == len(replayed.t)
    assert "time_from_start: {sec: 0, nanosec: 5000000}" in text


def test_weighting_keeps_joints_further_from_limits(arm):
    # a simulated human backhand (slowed down 5×) drives the wrist towards its limits; the
    # Chan–Dubey weighting (and its start posture) keeps a larger margin than W = I
    rec = simulate_session(n_strokes=3, seed=0)
    s = rec.strokes.iloc[1]
    desired = resample(time_scaled(Trajectory.from_frame(rec.truth).between(s.t_start, s.t_end), 5.0), 200)
    full = IKController(arm, "full").track(desired)
    ident = IKController(arm, "identity").track(desired)
    H = JointLimitWeighting(arm.lower, arm.upper)
    assert H.criterion(full.q[0]) < H.criterion(ident.q[0])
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


# rally start poses (table frame: position m, quaternion [w,x,y,z]) on which the former fixed-gain
# null-space descent ran to its 600-step cap, oscillating (the first also ended 3 mm off the pose)
OSCILLATING_POSES = [
    ([-0.35006730277029463, 0.39574109640977223, 0.15564994474019841],
     [0.5043843216155482, 0.10352371645858288, -0.8513526259955593, -0.10038925465153922]),
    ([-0.3392415686967905, 0.2827052824826572, 0.22916532371813997],
     [0.5544001570258522, 0.13162204777233913, -0.8126010103940191, -0.12245693257854284]),
    ([-0.3354726976834269, 0.30294212026145173, 0.23196502861960486],
     [0.5702184664345655, 0.1442481091706857, -0.7996160352285864, -0.12106849194984835]),
    ([-0.33504212594951793, 0.3242272237572177, 0.22349687488048472],
     [0.5569643036542328, 0.14177052549073518, -0.8102353162231238, -0.11493743907818361]),
]


@pytest.mark.parametrize("pose", range(len(OSCILLATING_POSES)))
def test_solve_pose_converges_where_the_fixed_gain_descent_oscillated(arm, pose):
    p_des = np.array(OSCILLATING_POSES[pose][0])
    R_des = quat.to_matrix(np.array([OSCILLATING_POSES[pose][1]]))[0]
    H = JointLimitWeighting(arm.lower, arm.upper)
    body = BodyCollisionWeighting(arm, tolerance=0.0)

    def criterion(q):
        o, a, _, _ = arm.frames(q)
        body.gradient(q, o, a)
        return H.criterion(q) + body.criterion_

    ik = IKController(arm, "limits")
    q = ik.solve_pose(p_des, R_des)
    assert ik.pose_iterations_ < 150                         # the cap is 600
    p, R = arm.fk_matrix(q)
    assert np.linalg.norm(p - p_des) < 1e-6 and np.linalg.norm(rotation_error(R_des, R)) < 1e-6
    assert np.all(q >= arm.lower + 0.02 - 1e-12) and np.all(q <= arm.upper - 0.02 + 1e-12)
    # the descent lowered C = H + P below the plain least-squares posture's
    plain = IKController(arm, "identity").solve_pose(p_des, R_des)
    assert criterion(q) < criterion(plain)
    # and ended at a (local) minimum along the self-motion: small moves either way do not lower C
    J = arm.kinematics(q)[2]
    n = np.linalg.svd(J)[2][-1]                                # null-space direction of J
    for s in (-1e-3, 1e-3):
        q2 = q + s * n
        assert criterion(q2) >= criterion(q) - 1e-6 * criterion(q)


def test_compiled_task_steps_take_the_numpy_search_s_steps(arm, stroke, near_body_stroke):
    # the start-posture search with its task steps compiled (playback.robot._pose_kernel: Cholesky
    # and Householder loops instead of numpy's inverse and SVD) makes the same evaluations and
    # undone self-motion steps as with numpy's steps, postures equal to rounding, in every weighting
    # mode, on the poses where the fixed-gain descent oscillated, along a stroke and near the body
    # (body queries, joints held at their bounds)
    near = near_body_stroke(0.35)
    poses = [(np.array(p), quat.to_matrix(np.array([q]))[0]) for p, q in OSCILLATING_POSES]
    poses += [(tr.p[k], quat.to_matrix(tr.q[k:k + 1])[0]) for tr in (stroke, near) for k in (0, 100, 200)
              if k < len(tr)]
    worst = 0.0
    for mode in ("full", "limits", "identity"):
        ik = IKController(arm, mode)
        for p_des, R_des in poses:
            fast = ik.solve_pose(p_des, R_des)
            steps = (ik.pose_iterations_, ik.pose_rejections_)
            slow = ik.solve_pose(p_des, R_des, compiled=False)
            assert steps == (ik.pose_iterations_, ik.pose_rejections_)
            worst = max(worst, np.abs(fast - slow).max())
    assert worst < 1e-10


def test_pose_evaluation_keeps_its_factors_per_joint_mask(arm):
    # the start-posture search's damped inverse and null-space basis, computed once per mask: the
    # numbers of computing them directly, the null space added to an entry made without it
    from playback.robot import PoseEvaluation
    J = arm.kinematics(READY_POSE + 0.1)[2]
    ev = PoseEvaluation(np.zeros(6), 0.0, J, 0.0, None)
    for free in (np.ones(7, dtype=bool), np.arange(7) != 3):
        Jf = J[:, free]
        pinv, none = ev.pinv(free, False)
        assert none is None
        np.testing.assert_array_equal(pinv, Jf.T @ np.linalg.inv(Jf @ Jf.T + 1e-6 * np.eye(6)))
        again, V = ev.pinv(free, True)
        assert again is pinv and ev.pinv(free, True)[1] is V
        _, sv, Vt = np.linalg.svd(Jf, full_matrices=False)
        np.testing.assert_array_equal(V, Vt[sv > 1e-9 * sv[0]])
    assert len(ev.factors) == 2


def test_identity_start_posture_is_plain_damped_least_squares(arm, stroke):
    # W = I has no secondary criterion: its start posture is damped least squares from READY_POSE
    # (½-gain steps of at most 0.1 rad to |e| < 1e-3, then full Newton steps), the same posture a
    # minimal independent implementation reaches
    for k in (0, 60, 100):
        p_des, R_des = stroke.p[k], quat.to_matrix(stroke.q[k:k + 1])[0]
        ik = IKController(arm, "identity")
        q = ik.solve_pose(p_des, R_des)
        assert ik.pose_rejections_ == 0
        ref = READY_POSE.copy()
        for _ in range(200):
            p, R, J, _, _ = arm.kinematics(ref)
            e = np.concatenate([p_des - p, rotation_error(R_des, R)])
            if np.linalg.norm(e) < 1e-12:
                break
            dq = J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(6), (0.5 if np.linalg.norm(e) >= 1e-3 else 1.0) * e)
            ref = ref + dq * min(1.0, 0.1 / np.abs(dq).max())
        assert np.all(ref > arm.lower + 0.02) and np.all(ref < arm.upper - 0.02)   # no bound involved
        np.testing.assert_allclose(q, ref, atol=1e-8)


def test_dynamics_follow_through_the_shoulder_gimbal(arm):
    """At shoulder roll π/2 the pitch and yaw axes line up; with the URDF's inertias (not pybullet's
    shape-derived ones, next to none for the shoulder's inner links) the servo still follows."""
    from playback.robot import simulate_dynamics
    dt = 1.0 / 200
    t = np.arange(0.0, 1.0, dt)
    s = 0.5 - 0.5 * np.cos(np.pi * t / t[-1])
    q0 = np.array([0.9, 1.5, 1.3, 1.6, -1.5, 0.7, 0.5])
    q1 = np.array([1.1, 1.64, 1.4, 1.7, -1.9, 0.75, 0.3])        # roll through π/2, slowly
    q = q0 + s[:, None] * (q1 - q0)
    qd = np.gradient(q, dt, axis=0)
    sim = arm.clone()
    try:
        q_act, *_ = simulate_dynamics(sim, q, qd, dt)
    finally:
        sim.close()
    assert np.abs(q_act - q).max() < 0.005                     # 0.034 rad with pybullet's inertias
