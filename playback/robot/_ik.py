"""Closed-loop weighted least-norm inverse kinematics of the arm: one control step at a time
(:meth:`IKController.step`), along a trajectory (:meth:`IKController.track`), and the start posture
of a pose (:meth:`IKController.solve_pose`, in steps held by :class:`PoseSearch`).

Frames: poses and task velocities ``[v; ω]`` in the table frame; joint vectors in
:attr:`~playback.robot.Arm.joint_names` order (rad).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from mocap.base import rotations as quat
from mocap.base import Trajectory, step_rotvecs_into

from ._arm import Arm, rotation_error
from ._kernels import advance, task_command, velocity_check
from ._lagrangian import LagrangianNetwork, weighted_least_norm
from ._limiting import limit_velocities
from ._loop import CompiledLoop
from ._pose import PoseSearch
from ._weighting import Weighting

READY_POSE = np.array([0.6, -0.1, 0.6, 1.6, 0.0, 0.0, 0.0])
"""Seed configuration (rad) for the first IK solve: upper arm forward, elbow bent, hand in front."""



class ControlStep(NamedTuple):
    """One control step of :meth:`IKController.step`.

    Attributes
    ----------
    q_next : ndarray, shape (7,)
        Commanded joint angles for the next tick (rad).
    u : ndarray, shape (7,)
        Joint velocities taken over the step (rad/s).
    p : ndarray, shape (3,)
        Paddle position at the step's start ``q`` (table frame, m).
    R : ndarray, shape (3, 3)
        Paddle → table rotation at ``q``.
    limited : bool
        The joint velocities had to be limited.
    """

    q_next: np.ndarray
    u: np.ndarray
    p: np.ndarray
    R: np.ndarray
    limited: bool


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
    end : TrackState or None
        Where the run stopped (with :meth:`IKController.track`'s ``stop``), to resume it from.
    states : dict
        The states of :meth:`IKController.track`'s ``snapshot`` indices the run passed, by index.

    Rows of a run resumed or stopped early (:meth:`IKController.track`'s ``start`` / ``stop``) are
    those of the steps it ran; the others are NaN (``qdot``: 0) and the step figures count its steps.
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
    end: "TrackState | None" = None
    states: dict = field(default_factory=dict)


@dataclass
class TrackState:
    """Where a run of :meth:`IKController.track` stands before one of its steps.

    Attributes
    ----------
    index : int
        The next step (sample index of the desired trajectory).
    q : ndarray, shape (7,)
        Joint angles there (rad).
    memory : tuple
        The controller's state carried between steps (network neurons, the clamping network's,
        the weighting's; copies, see :meth:`IKController.memory`).
    """

    index: int
    q: np.ndarray
    memory: tuple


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
        The solver's network (implicit method; the reduced problems of joint clamping and SNS are
        solved by a second network with its parameters, :mod:`playback.robot._limiting`).
    velocity_limiting : {"sns", "scale"}
        A joint whose velocity exceeds its limit: "sns" runs it at the limit and re-solves the task
        with the other joints (uniform scaling only for what stays infeasible); "scale" scales all
        joint velocities down together (keeps the direction, loses task speed).
    body_gain, body_influence : float
        Gain and influence distance d₀ (m) of the body-collision term of the weighting
        (:class:`~playback.robot.BodyCollisionWeighting`; d₀ is also the start posture's).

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
        # the warm-start state of the network that re-solves the task with fewer joints (joint
        # clamping, SNS): neurons u (7,), v (6,), and the number of free joints they belong to (−1: none)
        self._clamp_state = (np.zeros(7), np.zeros(6), np.full(1, -1, dtype=np.int64))
        self._lo = arm.lower + limit_margin
        self._hi = arm.upper - limit_margin
        self._inv_vmax = 1.0 / arm.velocity_limits
        if velocity_limiting not in ("sns", "scale"):
            raise ValueError(f"velocity_limiting must be 'sns' or 'scale', got {velocity_limiting!r}")
        self.velocity_limiting = velocity_limiting

    def reset(self):
        self.weighting.reset()
        self.network.reset()
        self._clamp_state[2][0] = -1

    def memory(self) -> tuple:
        """The state carried from one control step to the next (copies): the network's neurons (None
        before the first solve), the clamping network's and the weighting's (:meth:`Weighting.memory`)."""
        net = self.network
        neurons = (net.u_.copy(), net.v_.copy()) if getattr(net, "u_", None) is not None else None
        return neurons, tuple(a.copy() for a in self._clamp_state), self.weighting.memory()

    def recall(self, memory: tuple) -> None:
        """Continue from a state of :meth:`memory` (copied in)."""
        neurons, clamp, weighting = memory
        self.network.reset()
        if neurons is not None:
            self.network.u_, self.network.v_ = neurons[0].copy(), neurons[1].copy()
        for a, b in zip(self._clamp_state, clamp):
            a[:] = b
        self.weighting.recall(weighting)

    def _solve(self, J, xdot, w):
        if self.solver == "network":
            return self.network.solve(J, xdot, w)
        return weighted_least_norm(J, xdot, w)

    def step(self, q, p_des, R_des, xdot_ff, dt) -> "ControlStep":
        """One control step from joint angles ``q`` (7,) towards the pose (``p_des``, ``R_des``) with
        the task-velocity feed-forward ``xdot_ff`` (6,) ``[v; ω]`` (table frame) over ``dt`` (s)."""
        arm = self.arm
        p, R, J, origins, axes = arm.kinematics(q, reuse=True)
        p, R = p.copy(), R.copy()            # returned; the work arrays are reused by the next step
        w = self.weighting(q, origins, axes, arm.last_transforms_)
        k = self.gain / dt
        xdot = np.empty(6)
        if not task_command(xdot_ff, k, p_des, p, R_des, R, xdot):   # rotation error beyond 3 rad
            xdot = xdot_ff + k * np.concatenate([p_des - p, rotation_error(R_des, R)])
        u = self._solve(J, xdot, w)
        lo, hi = self._lo, self._hi
        ratio, finite, inside = velocity_check(q, u, lo, hi, dt, self._inv_vmax)
        if not finite:
            u = np.zeros(7)
            self.network.reset()
            ratio, _, inside = velocity_check(q, u, lo, hi, dt, self._inv_vmax)
        # the peak ratio the solver asked for (drives the replay's time scaling)
        self.last_ratio_ = ratio
        limited = False
        if not inside or ratio > 1.0:
            # joint clamping (a joint the step would carry past its position limit is stopped at
            # the limit, the task re-solved with the others), then SNS or uniform velocity limiting
            u_cmd = np.empty(7)
            net = self.network
            limited = limit_velocities(q, u, J, xdot, w, lo, hi, dt, self._inv_vmax, self.arm.velocity_limits,
                                       ratio, inside, self.velocity_limiting == "sns", self.solver == "closed",
                                       net.warm_start, net.settle, net.max_iter, net.step / net.epsilon, net.atol,
                                       net.rtol, *self._clamp_state, u_cmd)
            u = u_cmd
        q_next, u_taken = np.empty(7), np.empty(7)
        advance(q, u, dt, lo, hi, q_next, u_taken)
        return ControlStep(q_next, u_taken, p, R, limited)

    def solve_pose(self, p_des, R_des, q0=None, iterations: int = 600, tol: float = 1e-9,
                   xtol: float = 1e-7, compiled: bool = True):
        """Start posture for a pose: joint angles (7,) reaching (``p_des``, ``R_des``).

        Follows the controller's weighting mode: with W = I (``"identity"``) it is plain damped
        least-squares IK from the seed, no secondary criterion; the weighted modes (``"limits"``,
        ``"full"``) start from a posture that also lowers C = H + P, H the Chan–Dubey joint-limit
        criterion and P the body criterion of :mod:`playback.robot._weighting` (the start posture of both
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
        ``compiled=False``: the task steps in numpy, not :func:`~playback.robot._pose_kernel.task_step`.
        """
        search = PoseSearch.for_controller(self, p_des, R_des, iterations, compiled)
        q = search.clip(np.array(READY_POSE if q0 is None else q0, dtype=float))
        state = search.evaluate(q)
        q, state = search.newton(q, state, 0.5, 1e-3, descent=True)        # 1. reach
        q, state = search.newton(q, state, 1.0, tol)                       # 2. polish
        rejected = 0
        if state.gradient is not None:                                     # 3. self-motion, then 2.
            q, state, rejected = search.self_motion(q, state, xtol)
            q, state = search.newton(q, state, 1.0, tol)
        self.pose_iterations_ = iterations - search.budget
        self.pose_rejections_ = rejected
        self.reset()
        return q

    def track(self, desired: Trajectory, q0=None, solve_start: bool = True, start: TrackState | None = None,
              stop: int | None = None, snapshot=None, rotations=None) -> IKResult:
        """Run the loop along ``desired`` (sampled at the control rate), starting at its first pose
        (:meth:`solve_pose` from the seed ``q0``; ``solve_start=False``: at ``q0`` itself).

        ``start`` resumes a run (``q0`` unused) from the state it reached at ``start.index`` along a
        trajectory whose samples up to that index equal ``desired``'s (the feed-forward of step i
        reads sample i + 1): the steps from there are those of the whole run.  ``stop``: the steps
        before sample ``stop`` only, the result's ``end`` the state there.  ``snapshot``: the run goes
        on to the end (or ``stop``), its ``end`` the state before step ``snapshot`` (the same steps
        as a run stopped there and one resumed from it); a sequence of indices: the states before each
        of them in ``states`` (``end`` the first one's).  ``rotations`` (N − a, 3, 3): the rotation
        matrices of ``desired.q[a:]`` (``a`` the first step, 0 unless resumed) if already made
        (:func:`~playback.robot.clip_to_workspace`'s), else computed here.
        """
        n = len(desired)
        dt = float(desired.t[1] - desired.t[0])
        a = 0 if start is None else start.index          # the rows before a resumed run are not read
        R_des = np.zeros((n, 3, 3))
        R_des[a:] = quat.to_matrix(desired.q[a:]) if rotations is None else rotations
        # feed-forward task velocity from the samples themselves (consistent with any time scaling)
        v_ff = np.zeros((n, 3))
        w_ff = np.zeros((n, 3))
        v_ff[a:-1] = np.diff(desired.p[a:], axis=0) / dt
        step_rotvecs_into(np.ascontiguousarray(desired.q[a:], dtype=float), dt, w_ff[a:-1])   # log(q₊ ⊗ q*) / dt
        if start is None:
            q = self.solve_pose(desired.p[0], R_des[0], q0) if solve_start else np.array(q0, dtype=float)
        q_cmd = np.full((n, 7), np.nan)
        qd_cmd = np.zeros((n, 7))
        p_paddle = np.full((n, 3), np.nan)
        R_paddle = np.full((n, 3, 3), np.nan)
        dist = np.full(n, np.nan)
        limited = 0
        peak = 0.0
        iters = 0
        if start is None:
            self.reset()
            i = 0
        else:
            self.recall(start.memory)
            i, q = start.index, start.q.copy()
        first = i
        n = n if stop is None else stop
        t_start = time.perf_counter()
        c_start = time.process_time()
        ff = np.hstack([v_ff, w_ff])
        out = (q_cmd, qd_cmd, p_paddle, R_paddle, dist)
        end = None
        states = {}
        points = (snapshot,) if isinstance(snapshot, (int, np.integer)) else tuple(snapshot or ())
        for point in sorted(int(p) for p in points if i <= p < n):
            i, q, peak, iters, limited = self._steps(i, q, point, desired, R_des, ff, dt, out, peak, iters, limited)
            states[point] = TrackState(point, q.copy(), self.memory())
        if points and int(points[0]) in states:
            end = states[int(points[0])]
        i, q, peak, iters, limited = self._steps(i, q, n, desired, R_des, ff, dt, out, peak, iters, limited)
        steps = max(n - first, 1)
        step_us = (time.process_time() - c_start) / steps * 1e6
        wall_us = (time.perf_counter() - t_start) / steps * 1e6
        if stop is not None and snapshot is None:
            end = TrackState(n, q.copy(), self.memory())
        if stop is None:
            qd_cmd[-1] = qd_cmd[-2] if n > 1 else 0.0
        return IKResult(q_cmd, qd_cmd, p_paddle, R_paddle, dist, step_us, limited, peak,
                        iters / steps if self.solver == "network" else float("nan"), wall_us, end, states)

    def _steps(self, i: int, q, n: int, desired, R_des, ff, dt: float, out, peak: float, iters: int, limited: int):
        """The loop's steps i … n − 1 of :meth:`track` (compiled where it can), into ``out`` =
        (q_cmd, qd_cmd, p, R, body_distance); returns ``(n, q, peak, iters, limited)``."""
        q_cmd, qd_cmd, p_paddle, R_paddle, dist = out
        loop = CompiledLoop(self, desired.p[:n], R_des[:n], ff[:n], dt) if CompiledLoop.supports(self) else None
        while i < n:
            if loop is not None and loop.ready():
                # the common steps compiled, in one call, up to the first one left to Python
                i, q, peak, iters, limited = loop.run(i, q, out, peak, iters, limited)
                if i == n:
                    break
            # CLIK: q̇ = W-weighted least norm of ẋ_d + K (x_d(t_k) − x(q_k)), ẋ_d the forward
            # difference to the next sample, so K = 1/dt would close the error in one tick
            q_next, u, p_paddle[i], R_paddle[i], lim = self.step(q, desired.p[i], R_des[i], ff[i], dt)
            if self.weighting.mode == "full":
                dist[i] = self.weighting.body.distance_      # last query (may be a few steps old)
            q_cmd[i] = q
            qd_cmd[i] = u
            limited += lim
            peak = max(peak, self.last_ratio_)
            iters += getattr(self.network, "n_iter_", 0)
            q = q_next
            i += 1
        return i, q, peak, iters, limited
