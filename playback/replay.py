"""Replay a desired paddle trajectory on the simulated humanoid arm (pybullet, headless).

Pipeline of :func:`replay`:

1. resample the desired paddle pose (table frame) at the control rate (200 Hz = the paper's 5 ms
   servo);
2. clip targets the arm cannot reach (wrist centre outside the shoulder's reach shell) to the
   workspace, with a warning listing the times;
3. closed-loop inverse kinematics at each control step: ẋ = ẋ_d + K (x_d − x) with
   x the paddle pose of the commanded joints, W from :mod:`playback.weighting`, joint velocities from
   the :class:`~playback.lagrangian.LagrangianNetwork` (warm-started); a joint past its velocity
   limit runs at the limit with the others meeting the task where they can (else all are scaled
   down), joints kept inside their limits;
4. time scaling: if the joint velocities of step 3 exceed ``velocity_margin`` × the limits, the
   desired trajectory is slowed down uniformly (t → t0 + s (t − t0)) and step 3 is repeated;
5. dynamics: a second pybullet client steps the arm under gravity with position control of the
   7 joints (the target moves along the commanded segment at every physics step, with the
   segment's velocity as feed-forward; motor torques bounded by the URDF efforts); the paddle
   pose is read from pybullet's link state of the paddle link and the arm–body distance from
   ``getClosestPoints``.
"""
from __future__ import annotations

import json
import math
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from mocap.base import rotations as quat
from mocap.base import write_csv, write_text
from mocap.base import InputError
from mocap.base import Trajectory, smoothstep

from .arm import Arm, rotation_error
from .lagrangian import LagrangianNetwork, weighted_least_norm
from .weighting import BodyCollisionWeighting, JointLimitWeighting, Weighting

REPLAY_COLUMNS = (["t"] + [f"q{i}" for i in range(1, 8)]
                  + ["px_des", "py_des", "pz_des", "qw_des", "qx_des", "qy_des", "qz_des",
                     "px", "py", "pz", "qw", "qx", "qy", "qz", "pos_err", "rot_err", "body_dist"])
"""Columns of replay.csv, in order."""

READY_POSE = np.array([0.6, -0.1, 0.6, 1.6, 0.0, 0.0, 0.0])
"""Seed configuration (rad) for the first IK solve: upper arm forward, elbow bent, hand in front."""


# ----------------------------------------------------------------------------- helpers
def resample(desired: Trajectory, rate_hz: float) -> Trajectory:
    """The desired trajectory at ``rate_hz`` from its first to its last time, continuous quaternions."""
    if len(desired) < 2:
        raise InputError("desired trajectory needs at least 2 samples")
    dt = 1.0 / rate_hz
    n = int(np.floor(desired.duration / dt + 1e-9)) + 1
    t = desired.t[0] + dt * np.arange(n)
    out = desired.interpolate(t)
    out.q = quat.make_continuous(out.q)
    return out


def time_scaled(traj: Trajectory, scale: float) -> Trajectory:
    """Slow ``traj`` down by ``scale`` ≥ 1 about its start: t → t0 + s (t − t0), v, ω → v/s, ω/s."""
    t0 = traj.t[0]
    return Trajectory(t0 + scale * (traj.t - t0), traj.p.copy(), traj.q.copy(), traj.v / scale, traj.w / scale)


def clip_to_workspace(traj: Trajectory, arm: Arm, margin: float = 0.03) -> tuple[Trajectory, np.ndarray]:
    """Move unreachable paddle positions into the arm's workspace.

    The wrist centre implied by each paddle pose (paddle origin + R · wrist offset) must lie in the
    shell ``r_min + margin ≤ |wrist − shoulder| ≤ r_max − margin`` around the shoulder (r_max = arm
    straight, r_min = elbow at its limit); outside it, the paddle is translated (orientation kept) so
    the wrist lands on the shell.

    Returns
    -------
    clipped : Trajectory
        Same times and orientations, positions moved where needed (table frame, m).
    mask : ndarray of bool, shape (N,)
        Samples that were moved.
    """
    R = quat.to_matrix(traj.q)
    wrist = traj.p + R @ arm.wrist_offset
    rel = wrist - arm.shoulder
    dist = np.linalg.norm(rel, axis=1)
    r_min, r_max = arm.reach
    lo, hi = r_min + margin, r_max - margin
    target = np.clip(dist, lo, hi)
    mask = np.abs(target - dist) > 1e-12
    p = traj.p + rel * (target / np.maximum(dist, 1e-9) - 1.0)[:, None]
    return Trajectory(traj.t, p, traj.q, traj.v, traj.w), mask


def _ranges(times: np.ndarray, dt: float) -> str:
    """'0.100–0.250 s, 0.800 s' style summary of sample times."""
    if len(times) == 0:
        return ""
    parts, start, prev = [], times[0], times[0]
    for t in times[1:]:
        if t - prev > 1.5 * dt:
            parts.append((start, prev))
            start = t
        prev = t
    parts.append((start, prev))
    return ", ".join(f"{a:.3f} s" if b - a < 0.5 * dt else f"{a:.3f}–{b:.3f} s" for a, b in parts)


# ----------------------------------------------------------------------------- IK loop
@dataclass
class IKResult:
    """Commanded joint trajectory of the kinematic loop.

    Attributes
    ----------
    q : ndarray, shape (N, 7)
        Joint angles (rad) at the desired sample times.
    qdot : ndarray, shape (N, 7)
        Joint velocities (rad/s) used from sample k to k+1 (last row repeats the previous).
    p : ndarray, shape (N, 3)
        Paddle position of ``q`` (table frame, m).
    R : ndarray, shape (N, 3, 3)
        Paddle → table rotations of ``q``.
    body_distance : ndarray, shape (N,)
        Arm–body distance seen by the weighting (m; the influence distance when none nearer,
        NaN when the weighting does not look).
    step_us : float
        Mean CPU time of one IK step (µs, this process, one core): kinematics + weighting + solver.
    step_us_wall : float
        Mean wall time of one IK step (µs; inflated when the machine is shared).
    velocity_limited : int
        Steps whose joint velocities had to be scaled down to the limits.
    peak_velocity_ratio : float
        Largest max_i |q̇_i| / q̇_max,i the solver asked for, before limiting.
    network_iterations : float
        Mean network steps per control step (NaN for the closed-form solver).
    """

    q: np.ndarray
    qdot: np.ndarray
    p: np.ndarray
    R: np.ndarray
    body_distance: np.ndarray
    step_us: float
    velocity_limited: int
    peak_velocity_ratio: float = 0.0
    network_iterations: float = float("nan")
    step_us_wall: float = float("nan")


class IKController:
    """Closed-loop weighted least-norm IK, one control step at a time.

    Parameters
    ----------
    arm : Arm
    weighting : {"full", "limits", "identity"}
    solver : {"network", "closed"}
        The Lagrangian network or the closed-form weighted least-norm step (benchmark baseline).
    gain : float
        Task-space feedback K (1/s) as a fraction of the control rate: K = gain / dt.
    limit_margin : float
        Commanded joints are kept this far (rad) inside their limits (headroom for servo overshoot).
    network : LagrangianNetwork, optional
    velocity_limiting : {"sns", "scale"}
        A joint whose velocity exceeds its limit: "sns" runs it at the limit and re-solves the task
        with the other joints (uniform scaling only for what stays infeasible); "scale" scales all
        joint velocities down together (keeps the direction, loses task speed).
    body_gain, body_influence : float
        Gain and influence distance d₀ (m) of the body-collision term of the weighting
        (:class:`~playback.weighting.BodyCollisionWeighting`; d₀ is also the start posture's).

    Attributes
    ----------
    last_ratio_ : float
        max_i |q̇_i| / q̇_max,i the solver asked for at the last :meth:`step`.
    pose_iterations_, pose_rejections_ : int
        Kinematics evaluations and undone self-motion steps of the last :meth:`solve_pose`.
    """

    def __init__(self, arm: Arm, weighting: str = "full", solver: str = "network", gain: float = 0.8,
                 limit_margin: float = 0.01, network: LagrangianNetwork | None = None,
                 velocity_limiting: str = "sns", body_gain: float = 0.05, body_influence: float = 0.15):
        self.arm = arm
        self.weighting = Weighting(arm, mode=weighting, influence=body_influence, gain=body_gain)
        self.solver = solver
        self.gain = gain
        self.limit_margin = limit_margin
        self.network = network if network is not None else LagrangianNetwork()
        self._clamp_network = LagrangianNetwork(**self.network.get_params())
        self._lo = arm.lower + limit_margin
        self._hi = arm.upper - limit_margin
        self._inv_vmax = 1.0 / arm.velocity_limits
        if velocity_limiting not in ("sns", "scale"):
            raise ValueError(f"velocity_limiting must be 'sns' or 'scale', got {velocity_limiting!r}")
        self.velocity_limiting = velocity_limiting

    def reset(self):
        self.weighting.reset()
        self.network.reset()
        self._clamp_network.reset()

    def _solve(self, J, xdot, w):
        if self.solver == "network":
            return self.network.solve(J, xdot, w)
        return weighted_least_norm(J, xdot, w)

    def _clamp(self, u, J, xdot, w, u_lo, u_hi):
        """Joints whose velocity is outside [u_lo, u_hi] (7,) are held at the bound and the task
        ``J u = xdot`` is re-solved with the others (up to 3 rounds, while 6 joints stay free)."""
        over = (u > u_hi) | (u < u_lo)
        if not over.any():
            return u
        fixed = np.zeros(7, dtype=bool)
        u_fix = np.zeros(7)
        for _ in range(3):
            if not over.any() or np.count_nonzero(~(fixed | over)) < J.shape[0]:
                break
            u_fix[over] = np.minimum(np.maximum(u, u_lo), u_hi)[over]
            fixed |= over
            free = ~fixed
            rhs = xdot - J[:, fixed] @ u_fix[fixed]
            try:
                if self.solver == "network":     # a second network for the reduced problem
                    u_free = self._clamp_network.solve(J[:, free], rhs, w[free])
                else:
                    u_free = weighted_least_norm(J[:, free], rhs, w[free])
            except np.linalg.LinAlgError:
                break
            if not np.isfinite(u_free).all():
                self._clamp_network.reset()
                break
            u = u_fix.copy()
            u[free] = u_free
            over = ((u > u_hi) | (u < u_lo)) & ~fixed
        return u

    def step(self, q, p_des, R_des, xdot_ff, dt):
        """One control step: returns (q_next (7,), u (7,), p (3,), R (3,3), limited: bool)."""
        arm = self.arm
        p, R, J, origins, axes = arm.kinematics(q)
        w = self.weighting(q, origins, axes, arm.last_transforms_)
        k = self.gain / dt
        xdot = xdot_ff + k * np.concatenate([p_des - p, rotation_error(R_des, R)])
        u = self._solve(J, xdot, w)
        if not np.isfinite(u).all():
            u = np.zeros(7)
            self.network.reset()
        lo, hi = self._lo, self._hi
        # the peak ratio the solver asked for (drives the replay's time scaling)
        ratio = float((np.abs(u) * self._inv_vmax).max())
        self.last_ratio_ = ratio
        # joint clamping: a joint the step would carry past its position limit is stopped at the
        # limit and the task is re-solved with the others (the w_i → ∞ limit of the weighting)
        u = self._clamp(u, J, xdot, w, (lo - q) / dt, (hi - q) / dt)
        r_after = float((np.abs(u) * self._inv_vmax).max())
        limited = r_after > 1.0
        if limited and self.velocity_limiting == "sns":
            # saturation in the null space (Flacco et al. 2012): a joint over its velocity limit
            # runs at the limit and the others meet the task, if they can (not when the remaining
            # joints lose rank, e.g. with the elbow fixed); otherwise uniform scaling
            vmax = self.arm.velocity_limits
            u_sns = self._clamp(u, J, xdot, w, np.maximum((lo - q) / dt, -vmax), np.minimum((hi - q) / dt, vmax))
            ok = np.abs(u_sns) <= vmax * (1 + 1e-9)
            if ok.all() and np.abs(J @ u_sns - xdot).max() <= 1e-6 * max(np.abs(xdot).max(), 1e-9):
                u, r_after = u_sns, 1.0
        if r_after > 1.0:
            u = u / r_after
        q_next = np.minimum(np.maximum(q + u * dt, lo), hi)
        return q_next, (q_next - q) / dt, p, R, limited

    def solve_pose(self, p_des, R_des, q0=None, iterations: int = 600, tol: float = 1e-9,
                   xtol: float = 1e-7):
        """Start posture for a pose: joint angles (7,) reaching (``p_des``, ``R_des``).

        Follows the controller's weighting mode: with W = I (``"identity"``) it is plain damped
        least-squares IK from the seed, no secondary criterion; the weighted modes (``"limits"``,
        ``"full"``) start from a posture that also lowers C = H + P, H the Chan–Dubey joint-limit
        criterion and P the body criterion of :mod:`playback.weighting` (the start posture of both
        weighted modes keeps clear of the body; they differ in the tracking weights).

        1. **reach**: steps Δq = J⁺(½e) on the pose error e (6,) (J⁺ = Jᵀ(JJᵀ + 10⁻⁶I)⁻¹) from ``q0``
           (default :data:`READY_POSE`) until |e| < 10⁻³ or e has fallen by less than 1 % over 10
           steps (an unreachable pose); weighted modes add −0.05 N∇C (at most 0.05 rad per joint,
           N the exact null-space projector of J), so the arm is steered away from limits and body
           on its way;
        2. **polish**: Newton steps Δq = J⁺e while |e| at least halves, until |e| < ``tol``;
        3. **self-motion** (weighted modes): Δq = J⁺e − α N∇C (null-space part at most 0.05 rad per
           joint) with a backtracking gain α, followed by Newton steps back onto the pose (|e| ≤
           max(10⁻⁸, |e| at the start of this phase)): the move is taken only if it lowers C, then α
           grows 1.5×; otherwise it is undone and α halved (so the descent cannot oscillate).  The
           first step moves one joint 0.05 rad; it ends once the next null-space step is below
           ``xtol`` rad (or the null space is empty); then step 2 again.

        Every step is at most 0.1 rad per joint and stops where a joint reaches its bound 0.02 rad
        inside the limits; a joint at its bound that the step pushes outwards is held and the
        others solve the pose.  At most ``iterations`` kinematics evaluations in all;
        ``pose_iterations_`` reports how many were used, ``pose_rejections_`` the undone
        self-motion steps.
        """
        arm = self.arm
        weighted = self.weighting.mode != "identity"
        limits = JointLimitWeighting(arm.lower, arm.upper) if weighted else None
        # body contacts carried with the links between pybullet queries (a query after every 1 cm
        # of possible arm motion; the descent's last steps are far smaller), with the weighting's
        # influence distance. C = H + P: P at full weight (the weighting's gain 0.05 on P made the
        # rally's start postures closer to the body and its returns worse, 76 vs 78 of 80 balls)
        body = (BodyCollisionWeighting(arm, influence=self.weighting.body.influence, tolerance=0.01)
                if weighted else None)
        lo, hi = arm.lower + 0.02, arm.upper - 0.02
        eye6 = 1e-6 * np.eye(6)

        def evaluate(q):
            p, R, J, origins, axes = arm.kinematics(q)
            e = np.concatenate([p_des - p, rotation_error(R_des, R)])
            if not weighted:
                return e, math.sqrt(e @ e), J, 0.0, None
            g = limits.gradient(q) + body.gradient(q, origins, axes, arm.last_transforms_)
            return e, math.sqrt(e @ e), J, limits.criterion(q) + body.criterion_, g

        def task_step(q, J, e, gain, g=None, alpha=0.0, cap=0.05):
            """DLS step on the pose error, with the null-space step −α N g if ``g`` is given
            (at most ``cap`` rad per joint); joints at a bound the step pushes outwards are held
            (up to 3 rounds). Returns (dq (7,), null-space part (7,), the factor ≤ 1 the cap
            applied to α)."""
            free = np.ones(7, dtype=bool)
            for _ in range(3):
                Jf = J[:, free]
                Jp = Jf.T @ np.linalg.inv(Jf @ Jf.T + eye6)
                dq = np.zeros(7)
                dq[free] = Jp @ (gain * e)
                null = np.zeros(7)
                capped = 1.0
                if g is not None:
                    # −α N ∇C on the free joints, N = I − V Vᵀ the exact projector onto the null
                    # space of Jf (the damped inverse's I − J⁺J leaks into near-singular
                    # directions, where it would move the paddle)
                    _, sv, Vt = np.linalg.svd(Jf, full_matrices=False)
                    V = Vt[sv > 1e-9 * sv[0]]
                    gf = g[free]
                    null[free] = -alpha * (gf - V.T @ (V @ gf))
                    big = np.abs(null).max()
                    if big > cap:
                        capped = cap / big
                        null *= capped
                step = dq + null
                out = free & (((q >= hi - 1e-12) & (step > 0)) | ((q <= lo + 1e-12) & (step < 0)))
                if not out.any() or np.count_nonzero(free & ~out) < 6:
                    break
                free &= ~out
            return step, null, capped

        def move(q, dq, cap):
            """q + t dq, t ≤ 1 the largest factor keeping every joint within 0.1 rad of motion
            and inside [lo, hi] (the step stops where a joint reaches its bound)."""
            with np.errstate(divide="ignore", invalid="ignore"):
                room = np.where(dq > 0, (hi - q) / dq, np.where(dq < 0, (lo - q) / dq, np.inf))
            t = min(1.0, cap / max(np.abs(dq).max(), 1e-300), float(room.min()))
            return np.minimum(np.maximum(q + max(t, 0.0) * dq, lo), hi)

        budget = [iterations]

        def newton(q, state, gain, stop, descent=False):
            """Task steps from ``q`` until |e| < ``stop``, the budget is used, or e stops falling
            (by 1 % over 10 steps at gain ½, by half per step at gain 1); with ``descent``, plus
            the null-space step −0.05 N ∇C (at most 0.05 rad per joint)."""
            history = [state[1]]
            while budget[0] > 0 and state[1] >= stop:
                if descent and state[4] is not None:
                    dq, _, _ = task_step(q, state[2], state[0], gain, state[4], 0.05)
                else:
                    dq, _, _ = task_step(q, state[2], state[0], gain)
                q_try = move(q, dq, 0.1)
                trial = evaluate(q_try)
                budget[0] -= 1
                if gain == 1.0 and not trial[1] < 0.5 * state[1]:
                    if trial[1] < state[1]:
                        q, state = q_try, trial
                    break
                q, state = q_try, trial
                history.append(state[1])
                if len(history) > 10 and state[1] > 0.99 * history[-11]:
                    break
            return q, state

        q = np.minimum(np.maximum(np.array(READY_POSE if q0 is None else q0, dtype=float), lo), hi)
        state = evaluate(q)
        budget[0] -= 1
        rejected = 0
        # 1. reach, 2. polish
        q, state = newton(q, state, 0.5, 1e-3, descent=True)
        q, state = newton(q, state, 1.0, tol)
        # 3. self-motion: backtracking null-space descent of C, then 2. again
        if state[4] is not None:
            restore = max(state[1], 1e-8)
            # first step: 0.05 rad on the joint the projected gradient moves most
            _, null, _ = task_step(q, state[2], state[0], 1.0, state[4], 1.0, np.inf)
            alpha = 0.05 / max(np.abs(null).max(), 1e-300)
            while budget[0] > 0:
                e, _, J, C, g = state
                dq, null, capped = task_step(q, J, e, 1.0, g, alpha)
                alpha *= capped            # α of the step taken (growth beyond the cap is void)
                if np.abs(null).max() < xtol:
                    break
                q_try = move(q, dq, 0.1)
                trial = evaluate(q_try)
                budget[0] -= 1
                # back onto the pose (the null-space step leaves a second-order error), so C is
                # compared between postures that both reach it
                q_try, trial = newton(q_try, trial, 1.0, restore)
                if trial[3] < C and trial[1] <= restore:
                    q, state = q_try, trial
                    alpha *= 1.5
                else:                  # undone: q keeps its evaluation (e, J, C, g)
                    rejected += 1
                    alpha *= 0.5
            q, state = newton(q, state, 1.0, tol)
        self.pose_iterations_ = iterations - budget[0]
        self.pose_rejections_ = rejected
        self.reset()
        return q

    def track(self, desired: Trajectory, q0=None) -> IKResult:
        """Run the loop along ``desired`` (sampled at the control rate), starting at its first pose."""
        n = len(desired)
        dt = float(desired.t[1] - desired.t[0])
        R_des = quat.to_matrix(desired.q)
        # feed-forward task velocity from the samples themselves (consistent with any time scaling)
        v_ff = np.zeros((n, 3))
        w_ff = np.zeros((n, 3))
        v_ff[:-1] = np.diff(desired.p, axis=0) / dt
        w_ff[:-1] = quat.log(quat.multiply(desired.q[1:], quat.conjugate(desired.q[:-1]))) / dt
        q = self.solve_pose(desired.p[0], R_des[0], q0)
        Q = np.empty((n, 7))
        Qd = np.zeros((n, 7))
        P = np.empty((n, 3))
        RR = np.empty((n, 3, 3))
        dist = np.full(n, np.nan)
        limited = 0
        peak = 0.0
        iters = 0
        self.reset()
        t_start = time.perf_counter()
        c_start = time.process_time()
        for i in range(n):
            # CLIK: q̇ = W-weighted least norm of ẋ_d + K (x_d(t_k) − x(q_k)), ẋ_d the forward
            # difference to the next sample, so K = 1/dt would close the error in one tick
            ff = np.concatenate([v_ff[i], w_ff[i]])
            q_next, u, P[i], RR[i], lim = self.step(q, desired.p[i], R_des[i], ff, dt)
            if self.weighting.mode == "full":
                dist[i] = self.weighting.body.distance_      # last query (may be a few steps old)
            Q[i] = q
            Qd[i] = u
            limited += lim
            peak = max(peak, self.last_ratio_)
            iters += getattr(self.network, "n_iter_", 0)
            q = q_next
        step_us = (time.process_time() - c_start) / n * 1e6
        wall_us = (time.perf_counter() - t_start) / n * 1e6
        Qd[-1] = Qd[-2] if n > 1 else 0.0
        return IKResult(Q, Qd, P, RR, dist, step_us, limited, peak,
                        iters / n if self.solver == "network" else float("nan"), wall_us)


# ----------------------------------------------------------------------------- dynamics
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
    pb = arm._pb
    c = arm.client
    pb.resetSimulation(physicsClientId=c)
    arm.body = pb.loadURDF(str(arm.urdf), arm.base_position.tolist(),
                           arm.base_orientation[[1, 2, 3, 0]].tolist(), useFixedBase=True, physicsClientId=c)
    pb.setGravity(0, 0, -9.81, physicsClientId=c)
    pb.setTimeStep(dt / substeps, physicsClientId=c)
    efforts = [pb.getJointInfo(arm.body, j, physicsClientId=c)[10] for j in arm.joint_indices]
    n = len(q_cmd)
    arm.set_joints(q_cmd[0])
    for j, v in zip(arm.joint_indices, qd_cmd[0]):
        pb.resetJointState(arm.body, j, float(pb.getJointState(arm.body, j, physicsClientId=c)[0]), float(v),
                           physicsClientId=c)
    Q = np.empty((n, 7))
    QD = np.empty((n, 7))
    P = np.empty((n, 3))
    QQ = np.empty((n, 4))
    D = np.empty(n)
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
        Q[i], QD[i] = arm.joint_states()
        P[i], QQ[i] = arm.paddle_state()
        D[i] = arm.body_distance(None, max_distance=1.0)
    return Q, QD, P, QQ, D


# ----------------------------------------------------------------------------- result
@dataclass
class Replay:
    """A replayed stroke.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Control-tick times (s) of the time-scaled desired trajectory.
    q : ndarray, shape (N, 7)
        Actual joint angles from the dynamics (rad), in ``info["joints"]`` order.
    q_cmd : ndarray, shape (N, 7)
        Commanded joint angles (rad).
    desired : Trajectory
        Time-scaled desired paddle pose at ``t`` (table frame), before workspace clipping.
    p : ndarray, shape (N, 3)
        Actual paddle position (table frame, m), pybullet link state.
    quat : ndarray, shape (N, 4)
        Actual paddle orientation ``[w,x,y,z]`` paddle → table.
    pos_err, rot_err : ndarray, shape (N,)
        |p − p_des| (m) and rotation angle between actual and desired (rad).
    body_dist : ndarray, shape (N,)
        Minimum arm–body distance (m).
    time_scale : float
        s ≥ 1 applied to the input trajectory's time axis.
    weighting : str
    clipped_times : ndarray
        Times (s, scaled) whose targets were moved into the workspace.
    info : dict
        Arm model and calibration (:meth:`Arm.info`).
    metrics : dict
        Summary figures (see :func:`replay_metrics`).
    """

    t: np.ndarray
    q: np.ndarray
    q_cmd: np.ndarray
    desired: Trajectory
    p: np.ndarray
    quat: np.ndarray
    pos_err: np.ndarray
    rot_err: np.ndarray
    body_dist: np.ndarray
    time_scale: float
    weighting: str
    clipped_times: np.ndarray
    info: dict
    metrics: dict = field(default_factory=dict)
    qd: np.ndarray | None = None

    def to_frame(self) -> pd.DataFrame:
        """replay.csv as a DataFrame (:data:`REPLAY_COLUMNS`)."""
        data = np.column_stack([self.t, self.q, self.desired.p, self.desired.q, self.p, self.quat,
                                self.pos_err, self.rot_err, self.body_dist])
        return pd.DataFrame(data, columns=REPLAY_COLUMNS)

    def to_json(self) -> dict:
        """replay.json content."""
        return {**self.info, "weighting": self.weighting, "time_scale": self.time_scale,
                "rate_hz": float(round(1.0 / (self.t[1] - self.t[0]), 6)) if len(self.t) > 1 else None,
                "clipped_times": [round(float(t), 6) for t in self.clipped_times],
                "metrics": self.metrics}

    def save(self, out_dir) -> tuple[Path, Path]:
        """Write ``replay.csv`` and ``replay.json`` into ``out_dir`` (atomically)."""
        out_dir = Path(out_dir)
        csv = write_csv(out_dir / "replay.csv", self.to_frame(), float_format="%.9g")
        js = write_text(out_dir / "replay.json", json.dumps(self.to_json(), indent=2) + "\n")
        return csv, js

    @classmethod
    def load(cls, out_dir) -> "Replay":
        """Read a saved replay (replay.csv + replay.json) back."""
        out_dir = Path(out_dir)
        csv, js = out_dir / "replay.csv", out_dir / "replay.json"
        for f in (csv, js):
            if not f.is_file():
                raise InputError("file not found", file=f)
        frame = pd.read_csv(csv)
        missing = [c for c in REPLAY_COLUMNS if c not in frame.columns]
        if missing:
            raise InputError("missing column", file=csv, field=missing[0])
        try:
            info = json.loads(js.read_text())
        except json.JSONDecodeError as exc:
            raise InputError(f"not valid JSON ({exc.msg})", file=js) from None
        a = frame[REPLAY_COLUMNS].to_numpy(float)
        t = a[:, 0]
        des = Trajectory(t, a[:, 8:11], a[:, 11:15], np.zeros((len(t), 3)), np.zeros((len(t), 3)))
        keys = ("urdf", "base_position", "base_orientation", "paddle_link", "joints")
        return cls(t, a[:, 1:8], a[:, 1:8].copy(), des, a[:, 15:18], a[:, 18:22], a[:, 22], a[:, 23], a[:, 24],
                   float(info.get("time_scale", 1.0)), str(info.get("weighting", "")),
                   np.array(info.get("clipped_times", [])), {k: info[k] for k in keys if k in info},
                   info.get("metrics", {}))


def replay_metrics(arm: Arm, q: np.ndarray, qd: np.ndarray, pos_err, rot_err, body_dist) -> dict:
    """Summary of a replay: tracking RMSE, joint-limit and body-distance figures."""
    margin = arm.limit_margin(q)
    span = arm.upper - arm.lower
    return {
        "pos_rmse_m": float(np.sqrt(np.mean(pos_err**2))),
        "pos_max_m": float(np.max(pos_err)),
        "rot_rmse_deg": float(np.degrees(np.sqrt(np.mean(rot_err**2)))),
        "rot_max_deg": float(np.degrees(np.max(rot_err))),
        "joint_limit_violations": int(np.sum(margin < -1e-6)),
        "min_limit_margin_rad": float(np.min(margin)),
        "mean_limit_margin_rad": float(np.mean(np.min(margin, axis=1))),
        "mean_min_normalised_margin": float(np.mean(np.min(margin / span, axis=1))),
        "min_body_distance_m": float(np.min(body_dist)),
        "mean_body_distance_m": float(np.mean(body_dist)),
        "body_contacts": int(np.sum(body_dist <= 0.0)),
        "max_velocity_ratio": float(np.max(np.abs(qd) / arm.velocity_limits)),
    }


# ----------------------------------------------------------------------------- API
def replay(desired: Trajectory, arm: Arm | None = None, weighting: str = "full", rate_hz: float = 200.0,
           progress=None, velocity_margin: float = 0.9, max_time_scale: float = 20.0,
           controller: IKController | None = None, dynamics_arm: Arm | None = None) -> Replay:
    """Replay a desired paddle trajectory on the humanoid arm.

    Parameters
    ----------
    desired : Trajectory
        Paddle pose in the table frame (any sampling; resampled at ``rate_hz``).
    arm : Arm, optional
        Model and calibration (default :class:`Arm` ()); its pybullet client serves the IK queries,
        a clone runs the dynamics.
    weighting : {"full", "limits", "identity"}
        IK weighting (see :mod:`playback.weighting`).
    rate_hz : float
        Control rate (Hz).
    progress : callable, optional
        ``progress(done, total)`` (the project's callback convention), called with ``total = 100``:
        0–60 while the time scale is searched, 70 before the dynamics, 100 at the end.
    velocity_margin : float
        Joint velocities of the kinematic plan must stay below this fraction of the limits; the
        trajectory is slowed down until they do.
    max_time_scale : float
        Refuse to slow down more than this (then the velocity-limited plan is used as it is).
    controller : IKController, optional
        The IK controller (default: a new one with ``weighting``).
    dynamics_arm : Arm, optional
        A clone of ``arm`` (:meth:`~playback.arm.Arm.clone`) whose pybullet client runs the
        dynamics, for reuse across replays (its simulation is reset first, so the result is that
        of a fresh clone); default: a fresh clone, closed afterwards.

    Returns
    -------
    Replay
    """
    report = progress or (lambda done, total: None)
    arm = arm if arm is not None else Arm()
    controller = controller or IKController(arm, weighting=weighting)
    dt = 1.0 / rate_hz
    base = resample(desired, rate_hz)
    # time scaling: grow the scale (at most 2× per attempt) until the plan's peak joint velocity is
    # below the margin, then bisect (geometrically) between the last failing and the passing scale
    scale, failing, best = 1.0, None, None
    for attempt in range(10):
        target = resample(time_scaled(base, scale), rate_hz) if scale != 1.0 else base
        clipped, mask = clip_to_workspace(target, arm)
        report(min(60, 5 + 6 * attempt), 100)
        ik = controller.track(clipped)
        peak = ik.peak_velocity_ratio
        if peak <= velocity_margin:
            best = (scale, target, mask, ik)
            if failing is None or scale / failing < 1.05:
                break
            scale = float(np.sqrt(scale * failing))
        else:
            failing = scale
            if best is not None:
                scale = float(np.sqrt(scale * best[0]))
            elif scale >= max_time_scale:
                break
            else:
                scale = min(max_time_scale, scale * min(2.0, peak / (0.95 * velocity_margin)))
    if best is not None:
        scale, target, mask, ik = best
    if mask.any():
        warnings.warn(f"{int(mask.sum())} unreachable targets clipped to the workspace at "
                      f"{_ranges(target.t[mask], dt)}", stacklevel=2)
    report(70, 100)
    sim = dynamics_arm if dynamics_arm is not None else arm.clone()
    try:
        Q, QD, P, QQ, D = simulate_dynamics(sim, ik.q, ik.qdot, dt)
    finally:
        if dynamics_arm is None:
            sim.close()
    QQ = quat.make_continuous(QQ)
    pos_err = np.linalg.norm(P - target.p, axis=1)
    rot_err = quat.angle_between(QQ, target.q)
    metrics = replay_metrics(arm, Q, QD, pos_err, rot_err, D)
    metrics.update({"time_scale": scale, "ik_us_per_step": ik.step_us, "ik_us_per_step_wall": ik.step_us_wall,
                    "network_iterations_per_step": ik.network_iterations,
                    "ik_velocity_limited_steps": ik.velocity_limited,
                    "clipped_samples": int(mask.sum()),
                    "cmd_min_limit_margin_rad": float(np.min(arm.limit_margin(ik.q))),
                    "cmd_min_body_distance_m": float(np.nanmin(ik.body_distance))
                    if np.isfinite(ik.body_distance).any() else None})
    report(100, 100)
    return Replay(target.t, Q, ik.q, target, P, QQ, pos_err, rot_err, D, scale, weighting,
                  target.t[mask], {**arm.info(), "weighting": weighting}, metrics, QD)


def synthetic_stroke(arm: Arm | None = None, duration: float = 1.0, rate_hz: float = 200.0,
                     amplitude: float = 0.5, seed: int = 0) -> Trajectory:
    """A smooth backhand-like paddle path near the hitting area, reachable by construction.

    The forward kinematics of a minimum-jerk joint-space swing from a back-swing to a follow-through
    configuration (perturbed by ``seed``); used by tests and benchmarks before human strokes exist.
    ``amplitude`` (rad) scales the swing. Table frame, times from 0.
    """
    arm = arm if arm is not None else Arm()
    rng = np.random.default_rng(seed)
    hit = np.array([0.3, 0.5, 0.8, 1.7, -0.6, 0.3, 0.0]) + rng.normal(0, 0.05, 7)
    swing = np.array([-0.6, 0.4, -0.8, 0.6, -0.9, 0.6, 0.3]) * amplitude
    t = np.arange(int(round(duration * rate_hz)) + 1) / rate_hz
    s = t / duration
    blend = smoothstep(s, 0.0, 1.0)
    Q = np.clip(hit - swing / 2 + blend[:, None] * swing[None, :], arm.lower + 0.05, arm.upper - 0.05)
    P = np.empty((len(t), 3))
    R = np.empty((len(t), 3, 3))
    for i, q in enumerate(Q):
        P[i], R[i] = arm.fk_matrix(q)
    return Trajectory.from_poses(t, P, quat.from_matrix(R))


def desired_from_patterns(patternset, pattern: int | None = None, hit=None, at: float | None = None,
                          rate_hz: float = 200.0) -> Trajectory:
    """The desired paddle trajectory for a replay from a :class:`patterns.patternset.PatternSet`.

    ``pattern`` picks ``patternset.patterns[pattern]``; ``hit`` (3,) m synthesises a stroke for that
    hitting point (``at`` = stroke-relative hitting time, s); neither = the representative pattern.
    With both, the chosen pattern is retargeted to hit ``hit`` (at ``at``). The selection is
    :func:`patterns.export.select_pattern`'s, so a replay and an export of the same arguments agree.
    """
    from patterns.export import select_pattern, servo_trajectory

    return servo_trajectory(select_pattern(patternset, pattern, hit, at), rate_hz)
