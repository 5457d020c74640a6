"""Dynamics of a commanded joint trajectory: the arm stepped under gravity in pybullet with position
control of its 7 joints (table frame; joints in :attr:`~playback.robot.Arm.joint_names` order)."""
from __future__ import annotations

import numpy as np

from ._arm import Arm


def simulate_dynamics(arm: Arm, q_cmd: np.ndarray, qd_cmd: np.ndarray, dt: float, substeps: int = 5,
                      position_gain: float = 0.6, velocity_gain: float = 1.0, interpolate: bool = True):
    """Step the arm under gravity with position control; returns actual states per control tick.

    Parameters
    ----------
    arm : Arm
        Its pybullet client is used for the simulation (reset to ``q_cmd[0]`` first).
    q_cmd, qd_cmd : ndarray, shape (N, 7)
        Commanded joint angles (rad) and velocities (rad/s) at the control ticks.
    dt : float
        Control period (s); the physics runs ``substeps`` steps per period.
    interpolate : bool
        Move the position target along the commanded segment at every physics step (default);
        False holds the end-of-period target for the whole period (the former servo).

    Returns
    -------
    q : ndarray, shape (N, 7)
        Actual joint angles (rad).
    qd : ndarray, shape (N, 7)
        Actual joint velocities (rad/s).
    p : ndarray, shape (N, 3)
        Paddle link frame origin from pybullet (table frame, m).
    quats : ndarray, shape (N, 4)
        Paddle link frame orientation ``[w,x,y,z]``.
    body_dist : ndarray, shape (N,)
        Minimum arm–body distance (m).
    """
    pb = arm.pybullet
    c = arm.client
    pb.resetSimulation(physicsClientId=c)
    # the URDF's inertias (pybullet's default computes them from the collision shapes: the shoulder's
    # pitch and roll links have none, and with next to no inertia the shoulder's pitch and yaw motors
    # fought each other wherever the two axes line up at roll = π/2, up to 0.3 rad off the commands)
    arm.body = pb.loadURDF(str(arm.urdf), arm.base_position.tolist(),
                           arm.base_orientation[[1, 2, 3, 0]].tolist(), useFixedBase=True,
                           flags=pb.URDF_USE_INERTIA_FROM_FILE,
                           physicsClientId=c)
    pb.setGravity(0, 0, -9.81, physicsClientId=c)
    pb.setTimeStep(dt / substeps, physicsClientId=c)
    efforts = [pb.getJointInfo(arm.body, j, physicsClientId=c)[10] for j in arm.joint_indices]
    n = len(q_cmd)
    arm.set_joints(q_cmd[0])
    for j, v in zip(arm.joint_indices, qd_cmd[0]):
        pb.resetJointState(arm.body, j, float(pb.getJointState(arm.body, j, physicsClientId=c)[0]), float(v),
                           physicsClientId=c)
    q_act = np.empty((n, 7))
    qd_act = np.empty((n, 7))
    p_paddle = np.empty((n, 3))
    quat_paddle = np.empty((n, 4))
    body_dist = np.empty(n)
    joints = arm.joint_indices
    kp, kd = [position_gain] * 7, [velocity_gain] * 7
    frac = (np.arange(substeps) + 1.0) / substeps
    for i in range(n):
        if i > 0:
            # the position target moves along the commanded segment within the control period
            # (linear interpolation at the physics rate, velocity feed-forward = the segment's
            # velocity): a target at the end of the period would make the joint rush ahead and
            # wait, so the velocity at any instant would depend on its phase within the period
            path = q_cmd[i - 1] + frac[:, None] * (q_cmd[i] - q_cmd[i - 1])
            vel = qd_cmd[i - 1].tolist()
            for s in range(substeps):
                if interpolate or s == 0:
                    pb.setJointMotorControlArray(arm.body, joints, pb.POSITION_CONTROL,
                                                 targetPositions=(path[s] if interpolate else q_cmd[i]).tolist(),
                                                 targetVelocities=vel, forces=efforts, positionGains=kp,
                                                 velocityGains=kd, physicsClientId=c)
                pb.stepSimulation(physicsClientId=c)
        q_act[i], qd_act[i] = arm.joint_states()
        p_paddle[i], quat_paddle[i] = arm.paddle_state()
        body_dist[i] = arm.body_distance(None, max_distance=1.0)
    return q_act, qd_act, p_paddle, quat_paddle, body_dist
