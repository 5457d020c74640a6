"""Dynamics of a commanded joint trajectory: the arm stepped under gravity in pybullet with position
control of its 7 joints (table frame; joints in :attr:`~playback.robot.Arm.joint_names` order)."""
from __future__ import annotations

import numpy as np

from mocap.base import rotations as quat

from ._arm import Arm


def _dynamics_world(arm: Arm, step: float) -> list:
    """Make ``arm``'s pybullet world the dynamics world (physics step ``step`` s) and return the
    joints' effort limits (N·m).

    The first call resets the simulation and loads the URDF with its inertias; later calls with
    the same step keep that body (its joint states are reset by the caller), which gives the same
    numbers as a fresh load (``tests/playback/test_replay.py``) without re-parsing the URDF.
    """
    pb, c = arm.pybullet, arm.client
    world = getattr(arm, "_dynamics", None)
    if world is not None and world[0] == arm.body and world[1] == step and world[2] == c:
        return world[3]
    pb.resetSimulation(physicsClientId=c)
    # the URDF's inertias (pybullet's default computes them from the collision shapes: the shoulder's
    # pitch and roll links have none, and with next to no inertia the shoulder's pitch and yaw motors
    # fought each other wherever the two axes line up at roll = π/2, up to 0.3 rad off the commands)
    arm.body = pb.loadURDF(str(arm.urdf), arm.base_position.tolist(),
                           arm.base_orientation[[1, 2, 3, 0]].tolist(), useFixedBase=True,
                           flags=pb.URDF_USE_INERTIA_FROM_FILE,
                           physicsClientId=c)
    pb.setGravity(0, 0, -9.81, physicsClientId=c)
    pb.setTimeStep(step, physicsClientId=c)
    # the arm is the world's only body and loaded without self-collision, so no pair can ever
    # collide: leave its links out of the broadphase (the same numbers, ~7 % less time per step)
    for link in range(-1, pb.getNumJoints(arm.body, physicsClientId=c)):
        pb.setCollisionFilterGroupMask(arm.body, link, 0, 0, physicsClientId=c)
    efforts = [pb.getJointInfo(arm.body, j, physicsClientId=c)[10] for j in arm.joint_indices]
    arm._dynamics = (arm.body, step, c, efforts)
    return efforts


def _body_distances(arm: Arm, q: np.ndarray, distances: bool) -> np.ndarray:
    """Minimum arm–body distances (N,) (m) of the joint angles ``q`` (N, 7), NaN if not ``distances``."""
    return arm.body_distances(q, max_distance=1.0) if distances else np.full(len(q), np.nan)


def simulate_dynamics(arm: Arm, q_cmd: np.ndarray, qd_cmd: np.ndarray, dt: float, substeps: int = 5,
                      position_gain: float = 0.6, velocity_gain: float = 1.0, interpolate: bool = True,
                      distances: bool = True):
    """Step the arm under gravity with position control; returns actual states per control tick.

    The loop makes only the pybullet calls (one motor command per physics step, one joint-state and
    one paddle-link query per control tick); the arrays, the quaternion normalisation and the
    body distances (:meth:`~playback.robot.Arm.body_distances`, one compiled call) are computed from
    the collected states afterwards.

    Parameters
    ----------
    arm : Arm
        Its pybullet client is used for the simulation (reset to ``q_cmd[0]`` first; the body is
        loaded on the first call and kept for later ones).
    q_cmd, qd_cmd : ndarray, shape (N, 7)
        Commanded joint angles (rad) and velocities (rad/s) at the control ticks.
    dt : float
        Control period (s); the physics runs ``substeps`` steps per period.
    interpolate : bool
        Move the position target along the commanded segment at every physics step (default);
        False holds the end-of-period target for the whole period (the former servo).
    distances : bool
        Compute the body distances (default); False: NaN (for callers that read none of them).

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
        Minimum arm–body distance (m; NaN without ``distances``).
    """
    q_act, qd_act, p_paddle, quat_paddle = _states(arm, q_cmd, qd_cmd, dt, substeps, position_gain, velocity_gain,
                                                   interpolate)
    return q_act, qd_act, p_paddle, quat_paddle, _body_distances(arm, q_act, distances)


def windowed_dynamics(arm: Arm, q_cmd: np.ndarray, qd_cmd: np.ndarray, dt: float, needed: int, p_cmd: np.ndarray,
                  quat_cmd: np.ndarray, lead: int = 40, check: int | None = None, distances: bool = True, **kw):
    """:func:`simulate_dynamics` whose ticks from ``needed`` on are those of the whole run, the
    dynamics started ``lead`` ticks before ``needed`` only, where the start is seen to be forgotten.

    The position-controlled arm forgets its start state: runs of the rally's replays started at the
    commanded state 10 or more ticks before a tick gave that tick's state bit for bit as the run
    from the first tick. So the dynamics is run from ``needed − lead`` on, and a second run from
    ``needed − check`` up to ``needed``; when the two agree exactly at the last 3 ticks up to
    ``needed`` (both starts forgotten), the first run is kept and the ticks before its start are
    the commanded (kinematic) states; otherwise the whole run is made.

    Parameters
    ----------
    needed : int
        The first tick whose state must be the whole run's.
    p_cmd, quat_cmd : ndarray, shape (N, 3) and (N, 4)
        Paddle poses of the commanded joints (table frame, ``[w,x,y,z]``): the kinematic ticks'.
    lead : int
        Ticks the dynamics starts before ``needed``.
    check : int, optional
        Ticks the second run starts before ``needed``, 3 ≤ ``check`` < ``lead`` (default ``lead // 2``).
    distances : bool
        As for :func:`simulate_dynamics`.
    **kw
        Of :func:`simulate_dynamics`.

    Returns
    -------
    As :func:`simulate_dynamics`, and the first tick simulated (0 for the whole run).
    """
    n = len(q_cmd)
    check = lead // 2 if check is None else int(check)
    a, b = needed - lead, needed - check
    if a <= 0 or needed >= n or lead < 6 or not 3 <= check < lead:
        return (*simulate_dynamics(arm, q_cmd, qd_cmd, dt, distances=distances, **kw), 0)
    run = _states(arm, q_cmd[a:], qd_cmd[a:], dt, **kw)
    other = _states(arm, q_cmd[b:needed + 1], qd_cmd[b:needed + 1], dt, **kw)
    k = needed - a
    if not all(np.array_equal(x[k - 2:k + 1], y[-3:]) for x, y in zip(run[:2], other[:2])):
        return (*simulate_dynamics(arm, q_cmd, qd_cmd, dt, distances=distances, **kw), 0)
    q_act, qd_act = np.concatenate([q_cmd[:a], run[0]]), np.concatenate([qd_cmd[:a], run[1]])
    p_paddle, quat_paddle = np.concatenate([p_cmd[:a], run[2]]), np.concatenate([quat_cmd[:a], run[3]])
    return q_act, qd_act, p_paddle, quat_paddle, _body_distances(arm, q_act, distances), a


def _states(arm: Arm, q_cmd: np.ndarray, qd_cmd: np.ndarray, dt: float, substeps: int = 5,
            position_gain: float = 0.6, velocity_gain: float = 1.0, interpolate: bool = True):
    """The stepping of :func:`simulate_dynamics`: ``(q, qd, p, quats)`` per control tick."""
    pb = arm.pybullet
    c = arm.client
    efforts = _dynamics_world(arm, dt / substeps)
    body, joints, paddle = arm.body, arm.joint_indices, arm.paddle_index
    # joint angles and velocities at once (the former set_joints, then resetJointState of each
    # joint to its angle with the commanded velocity)
    pb.resetJointStatesMultiDof(body, joints, [[float(a)] for a in q_cmd[0]],
                                targetVelocities=[[float(v)] for v in qd_cmd[0]], physicsClientId=c)
    arm._pb_q = np.asarray(q_cmd[0], dtype=float).copy()
    kp, kd = [position_gain] * 7, [velocity_gain] * 7
    frac = (np.arange(substeps) + 1.0) / substeps
    # the position targets of every physics step (linear interpolation of the commanded segment
    # at the physics rate, velocity feed-forward = the segment's velocity): a target at the end of
    # the period would make the joint rush ahead and wait, so the velocity at any instant would
    # depend on its phase within the period
    q_cmd = np.asarray(q_cmd, dtype=float)
    if interpolate:
        paths = (q_cmd[:-1, None, :] + frac[None, :, None] * (q_cmd[1:] - q_cmd[:-1])[:, None, :]).tolist()
    else:
        paths = q_cmd[1:, None, :].repeat(1, axis=1).tolist()
    vels = np.asarray(qd_cmd, dtype=float)[:-1].tolist()
    control, step = pb.setJointMotorControlArray, pb.stepSimulation
    joint_states, link_state, mode = pb.getJointStates, pb.getLinkState, pb.POSITION_CONTROL
    states = [joint_states(body, joints, physicsClientId=c)]
    links = [link_state(body, paddle, computeForwardKinematics=True, physicsClientId=c)]
    for path, vel in zip(paths, vels):
        for s in range(substeps):
            if interpolate or s == 0:
                control(body, joints, mode, targetPositions=path[s if interpolate else 0], targetVelocities=vel,
                        forces=efforts, positionGains=kp, velocityGains=kd, physicsClientId=c)
            step(physicsClientId=c)
        states.append(joint_states(body, joints, physicsClientId=c))
        links.append(link_state(body, paddle, computeForwardKinematics=True, physicsClientId=c))
    js = np.array([[j[:2] for j in tick] for tick in states])             # (N, 7, 2)
    q_act = np.ascontiguousarray(js[:, :, 0])
    qd_act = np.ascontiguousarray(js[:, :, 1])
    p_paddle = np.array([s[4] for s in links])
    xyzw = np.array([s[5] for s in links])
    quat_paddle = quat.normalize(xyzw[:, [3, 0, 1, 2]])
    return q_act, qd_act, p_paddle, quat_paddle
