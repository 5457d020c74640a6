"""The rally's fast dynamics path side by side with the per-tick loop it replaced: the same numbers."""
import numpy as np

from playback.robot import simulate_dynamics


def _per_tick(arm, q_cmd, qd_cmd, dt, substeps=5):
    """The former loop: a fresh URDF load, then per control tick the motor commands and steps and
    the arm's own per-sample queries (joint states, paddle state, body distance)."""
    pb, c = arm.pybullet, arm.client
    pb.resetSimulation(physicsClientId=c)
    arm.body = pb.loadURDF(str(arm.urdf), arm.base_position.tolist(), arm.base_orientation[[1, 2, 3, 0]].tolist(),
                           useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c)
    pb.setGravity(0, 0, -9.81, physicsClientId=c)
    pb.setTimeStep(dt / substeps, physicsClientId=c)
    arm._dynamics = None
    efforts = [pb.getJointInfo(arm.body, j, physicsClientId=c)[10] for j in arm.joint_indices]
    arm.set_joints(q_cmd[0])
    for j, v in zip(arm.joint_indices, qd_cmd[0]):
        pb.resetJointState(arm.body, j, float(pb.getJointState(arm.body, j, physicsClientId=c)[0]), float(v),
                           physicsClientId=c)
    frac = (np.arange(substeps) + 1.0) / substeps
    out = []
    for i in range(len(q_cmd)):
        if i > 0:
            path = q_cmd[i - 1] + frac[:, None] * (q_cmd[i] - q_cmd[i - 1])
            for s in range(substeps):
                pb.setJointMotorControlArray(arm.body, arm.joint_indices, pb.POSITION_CONTROL,
                                             targetPositions=path[s].tolist(), targetVelocities=qd_cmd[i - 1].tolist(),
                                             forces=efforts, positionGains=[0.6] * 7, velocityGains=[1.0] * 7,
                                             physicsClientId=c)
                pb.stepSimulation(physicsClientId=c)
        out.append((*arm.joint_states(), *arm.paddle_state(), arm.body_distance(None, max_distance=1.0)))
    return tuple(np.array([o[k] for o in out]) for k in range(5))


def _swing(arm, seed, n=60, dt=0.005):
    rng = np.random.default_rng(seed)
    q0 = np.array([0.3, 0.5, 0.8, 1.7, -0.6, 0.3, 0.0]) + rng.normal(0, 0.1, 7)
    q1 = q0 + rng.normal(0, 0.4, 7)
    s = 0.5 - 0.5 * np.cos(np.pi * np.arange(n) / (n - 1))
    q = np.clip(q0 + s[:, None] * (q1 - q0), arm.lower + 0.05, arm.upper - 0.05)
    return q, np.gradient(q, dt, axis=0), dt


def test_dynamics_equal_the_per_tick_loop_and_a_kept_body_equals_a_fresh_load(arm):
    sim, ref = arm.clone(), arm.clone()
    try:
        for seed in (0, 1, 2):                  # the body loaded by the first call is kept for the next
            q, qd, dt = _swing(arm, seed)
            fast = simulate_dynamics(sim, q, qd, dt)
            slow = _per_tick(ref, q, qd, dt)
            for a, b in zip(fast, slow):
                np.testing.assert_array_equal(a, b)
    finally:
        sim.close()
        ref.close()


def test_body_distances_equal_the_per_posture_query(arm):
    rng = np.random.default_rng(5)
    Q = rng.uniform(arm.lower, arm.upper, size=(200, 7))
    d = arm.body_distances(Q, max_distance=0.1)
    np.testing.assert_array_equal(d, [arm.body_distance(q, max_distance=0.1) for q in Q])
    assert (d < 0).any() and (d == 0.1).any() and ((d > 0) & (d < 0.1)).any()
