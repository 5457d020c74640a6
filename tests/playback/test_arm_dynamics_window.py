"""The replay's dynamics started shortly before the ticks that need it (windowed_dynamics) against
the whole run: the same states from those ticks on, bit for bit, the commanded ones before."""
import numpy as np

from mocap.base import rotations as quat
from playback.robot import simulate_dynamics, windowed_dynamics


def _swing(arm, n=110, dt=0.005):
    q0 = np.array([0.3, 0.5, 0.8, 1.7, -0.6, 0.3, 0.0])
    q1 = q0 + np.array([0.4, -0.3, 0.5, -0.6, 0.4, 0.3, -0.4])
    s = 0.5 - 0.5 * np.cos(np.pi * np.arange(n) / (n - 1))
    q = np.clip(q0 + s[:, None] * (q1 - q0), arm.lower + 0.05, arm.upper - 0.05)
    return q, np.gradient(q, dt, axis=0), dt


def test_windowed_dynamics_equal_the_whole_run_from_the_needed_tick(arm):
    q, qd, dt = _swing(arm)
    p_cmd = np.array([arm.fk(x)[0] for x in q])
    quat_cmd = np.array([arm.fk(x)[1] for x in q])
    sim = arm.clone()
    try:
        whole = simulate_dynamics(sim, q, qd, dt)
        *part, first = windowed_dynamics(sim, q, qd, dt, 80, p_cmd, quat_cmd, lead=40)
        *short, first_short = windowed_dynamics(sim, q, qd, dt, 80, p_cmd, quat_cmd, lead=4)
        # the rally's: no body distances
        *rally, first_rally = windowed_dynamics(sim, q, qd, dt, 80, p_cmd, quat_cmd, lead=20, check=18, distances=False)
    finally:
        sim.close()
    assert first == 40 and first_short == 0                 # lead 4: too short to be checked, the whole run
    assert first_rally == 60
    for a, b, c in zip(whole, part, short):
        np.testing.assert_array_equal(a[80:], b[80:])
        np.testing.assert_array_equal(a, c)
    for a, d in zip(whole[:4], rally[:4]):
        np.testing.assert_array_equal(a[80:], d[80:])
    assert np.isnan(rally[4]).all() and len(rally[4]) == len(q)
    np.testing.assert_array_equal(part[0][:40], q[:40])     # before the start: the commanded states
    np.testing.assert_array_equal(part[2][:40], p_cmd[:40])
    assert quat.angle_between(part[3][:40], quat_cmd[:40]).max() == 0.0


def test_replay_from_the_searched_start_posture_and_window_equal_the_plain_replay(arm):
    """replay(q_start=the search's own posture, dynamics_from=t) gives the plain replay's commands,
    and its dynamics from t on, bit for bit."""
    from playback.robot import IKController, clip_to_workspace, replay, resample, synthetic_stroke

    desired = synthetic_stroke(arm, duration=0.6)
    first, _ = clip_to_workspace(resample(desired, 200.0), arm)
    q0 = IKController(arm).solve_pose(first.p[0], quat.to_matrix(first.q[0]))
    plain = replay(desired, arm, max_time_scale=1.0)
    fast = replay(desired, arm, max_time_scale=1.0, q_start=q0, dynamics_from=0.45)
    np.testing.assert_array_equal(plain.q_cmd, fast.q_cmd)
    k = int(np.searchsorted(plain.t, 0.45 - 1e-9))
    assert fast.metrics["dynamics_from_tick"] == k - 40
    for a, b in ((plain.q, fast.q), (plain.p, fast.p), (plain.pos_err, fast.pos_err)):
        np.testing.assert_array_equal(a[k:], b[k:])
