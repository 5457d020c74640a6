"""The start posture of a pose (:meth:`~playback.robot.IKController.solve_pose`): the search's
state and steps (:class:`PoseSearch`), its kinematics evaluations (:class:`PoseEvaluation`) and
task steps (:class:`TaskStep`, compiled in :func:`~playback.robot._pose_kernel.task_step`).

Frames: poses in the table frame; joint vectors in :attr:`~playback.robot.Arm.joint_names` order (rad).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ._arm import Arm, rotation_error
from ._kernels import bounded_move, task_command
from ._pose_kernel import DESCENT, NO_GRADIENT, SELF_MOTION, task_step
from ._weighting import BodyCollisionWeighting, JointLimitWeighting

_ALL_FREE = np.ones(7, dtype=bool)
_ALL_FREE.flags.writeable = False
"""The joint mask of a start-posture step that holds no joint (read-only, shared)."""
_NO_TWIST = np.zeros(6)
"""The zero feed-forward with which :func:`task_command` gives the pose error (never written)."""
_DAMPING = 1e-6 * np.eye(6)
_DAMPING.flags.writeable = False
"""The damping 10⁻⁶I of the start-posture search's inverse Jᵀ(JJᵀ + 10⁻⁶I)⁻¹ (read-only, shared)."""


@dataclass
class PoseEvaluation:
    """The pose error at one joint vector and what a step from there needs.

    Attributes
    ----------
    error : ndarray, shape (6,)
        ``[p_des − p; rotation_error(R_des, R)]`` (m, rad), table frame.
    norm : float
        |error|.
    J : ndarray, shape (6, 7)
        Geometric Jacobian of the paddle frame.
    cost : float
        C = H + P (joint-limit + body criteria; 0 with W = I).
    gradient : ndarray, shape (7,) or None
        ∂C/∂q (None with W = I: no secondary criterion).
    """

    error: np.ndarray
    norm: float
    J: np.ndarray
    cost: float
    gradient: np.ndarray | None
    factors: dict = field(default_factory=dict, repr=False, compare=False)

    def pinv(self, free: np.ndarray, null_space: bool):
        """``(J⁺, V)`` of the free joints' columns of ``J`` (``free`` (7,) bool): the damped inverse
        Jᵀ(JJᵀ + 10⁻⁶I)⁻¹ (k, 6) and, with ``null_space``, the right singular vectors of the nonzero
        singular values (r, k), else None. Computed once per mask (a rejected self-motion step retries
        from the same evaluation): the numbers of computing them at each step."""
        key = free.tobytes()
        got = self.factors.get(key)
        if got is None or (null_space and got[1] is None):
            J_free = self.J[:, free]
            J_pinv = J_free.T @ np.linalg.inv(J_free @ J_free.T + _DAMPING) if got is None else got[0]
            V = None
            if null_space:
                _, sv, Vt = np.linalg.svd(J_free, full_matrices=False)
                V = Vt[sv > 1e-9 * sv[0]]
            got = self.factors[key] = (J_pinv, V)
        return got


@dataclass
class TaskStep:
    """A damped least-squares step on the pose error with its null-space part.

    Attributes
    ----------
    dq : ndarray, shape (7,)
        The whole step (rad).
    null : ndarray, shape (7,)
        Its null-space part −α N ∇C (after the cap).
    capped : float
        Factor ≤ 1 the cap applied to α.
    """

    dq: np.ndarray
    null: np.ndarray
    capped: float


def _on_joints(values: np.ndarray, free: np.ndarray) -> np.ndarray:
    """The free joints' ``values`` as a (7,) joint vector, 0 on the others (``values`` itself when
    every joint is free: the same numbers without the copy)."""
    if free is _ALL_FREE:
        return values
    out = np.zeros(7)
    out[free] = values
    return out


@dataclass
class PoseSearch:
    """State of one :meth:`IKController.solve_pose`: the target (``p_des`` (3,) m, ``R_des`` (3, 3),
    table frame), the criteria, the joint bounds ``lo``, ``hi`` (7,) (rad), the kinematics
    evaluations left (``budget``) and whether the task steps are compiled (``compiled``)."""

    arm: Arm
    p_des: np.ndarray
    R_des: np.ndarray
    limits: JointLimitWeighting | None
    body: BodyCollisionWeighting | None
    lo: np.ndarray
    hi: np.ndarray
    budget: int
    compiled: bool = True

    @classmethod
    def for_controller(cls, controller: "IKController", p_des, R_des, iterations: int,
                       compiled: bool = True) -> "PoseSearch":
        """The search of ``controller``'s weighting mode: C = H + P for the weighted modes, none for W = I.

        Body contacts are carried with the links between distance queries (a query after every 1 cm
        of possible arm motion; the descent's last steps are far smaller), with the weighting's
        influence distance. P at full weight (the weighting's gain 0.05 on P made the rally's start
        postures closer to the body and its returns worse, 76 vs 78 of 80 balls).
        """
        arm = controller.arm
        weighted = controller.weighting.mode != "identity"
        limits = JointLimitWeighting(arm.lower, arm.upper) if weighted else None
        body = (BodyCollisionWeighting(arm, influence=controller.weighting.body.influence, tolerance=0.01,
                                       distances=controller.weighting.body.distances) if weighted else None)
        return cls(arm, np.ascontiguousarray(p_des, dtype=float), np.ascontiguousarray(R_des, dtype=float), limits,
                   body, arm.lower + 0.02, arm.upper - 0.02, iterations, compiled)

    def clip(self, q: np.ndarray) -> np.ndarray:
        """``q`` (7,) inside the search's joint bounds."""
        return np.minimum(np.maximum(q, self.lo), self.hi)

    def evaluate(self, q: np.ndarray) -> PoseEvaluation:
        """The pose error and criterion at ``q`` (uses one evaluation of the budget)."""
        self.budget -= 1
        p, R, J, origins, axes = self.arm.kinematics(q)
        e = np.empty(6)             # [p_des − p; log(R_des Rᵀ)] by the control step's kernel (≤ 3 rad)
        if not task_command(_NO_TWIST, 1.0, self.p_des, p, self.R_des, R, e):
            e = np.concatenate([self.p_des - p, rotation_error(self.R_des, R)])
        if self.limits is None:
            return PoseEvaluation(e, math.sqrt(e @ e), J, 0.0, None)
        g = self.limits.gradient(q) + self.body.gradient(q, origins, axes, self.arm.last_transforms_)
        return PoseEvaluation(e, math.sqrt(e @ e), J, self.limits.criterion(q) + self.body.criterion_, g)

    def task_step(self, q, state: PoseEvaluation, gain: float, gradient=None, alpha: float = 0.0,
                  cap: float = 0.05, self_motion: bool = False) -> TaskStep:
        """DLS step Δq = J⁺(gain e) (J⁺ = Jᵀ(JJᵀ + 10⁻⁶I)⁻¹), plus the null-space step −α N ∇C if
        ``gradient`` is given (at most ``cap`` rad per joint; ``self_motion``: a self-motion step);
        joints at a bound the step pushes outwards are held, the others solve the pose (up to 3 rounds).
        Compiled (:func:`~playback.robot._pose_kernel.task_step`) unless :attr:`compiled` is False or
        the kernel asks for :meth:`numpy_step`."""
        if self.compiled:
            kind = NO_GRADIENT if gradient is None else (SELF_MOTION if self_motion else DESCENT)
            step, null = np.empty(7), np.empty(7)
            capped = task_step(q, state.error, state.J, float(gain), np.zeros(7) if gradient is None else gradient,
                               kind, float(alpha), float(cap), self.lo, self.hi, step, null)
            if capped >= 0:
                return TaskStep(step, null, capped)
        return self.numpy_step(q, state, gain, gradient, alpha, cap)

    def numpy_step(self, q, state: PoseEvaluation, gain: float, gradient=None, alpha: float = 0.0,
                   cap: float = 0.05) -> TaskStep:
        """:meth:`task_step` in numpy (its inverse and SVD by LAPACK)."""
        free = _ALL_FREE
        # joints at a bound (a step can only be held there): none in most steps, one round
        at_hi, at_lo = q >= self.hi - 1e-12, q <= self.lo + 1e-12
        held = at_hi.any() or at_lo.any()
        for _ in range(3):
            J_pinv, V = state.pinv(free, gradient is not None)
            dq = _on_joints(J_pinv @ (gain * state.error), free)
            null = np.zeros(7)
            capped = 1.0
            if gradient is not None:
                # −α N ∇C on the free joints, N = I − V Vᵀ the exact projector onto the null space
                # of J_free (the damped inverse's I − J⁺J leaks into near-singular directions,
                # where it would move the paddle)
                g_free = gradient if free is _ALL_FREE else gradient[free]
                null = _on_joints(-alpha * (g_free - V.T @ (V @ g_free)), free)
                big = np.abs(null).max()
                if big > cap:
                    capped = cap / big
                    null *= capped
            step = dq + null
            if not held:
                break
            out = free & ((at_hi & (step > 0)) | (at_lo & (step < 0)))
            if not out.any() or np.count_nonzero(free & ~out) < 6:
                break
            free = free & ~out
        return TaskStep(step, null, capped)

    def move(self, q, dq, cap: float = 0.1) -> np.ndarray:
        """q + t dq, t ≤ 1 the largest factor keeping every joint within ``cap`` rad of motion and
        inside the bounds (the step stops where a joint reaches its bound)."""
        out = np.empty(7)
        bounded_move(q, dq, self.lo, self.hi, cap, out)
        return out

    def newton(self, q, state: PoseEvaluation, gain: float, stop: float, descent: bool = False):
        """Task steps from ``q`` until |e| < ``stop``, the budget is used, or e stops falling (by 1 %
        over 10 steps at gain ½, by half per step at gain 1); with ``descent``, plus the null-space
        step −0.05 N ∇C (at most 0.05 rad per joint). Returns ``(q, state)``."""
        history = [state.norm]
        while self.budget > 0 and state.norm >= stop:
            if descent and state.gradient is not None:
                step = self.task_step(q, state, gain, state.gradient, 0.05)
            else:
                step = self.task_step(q, state, gain)
            q_try = self.move(q, step.dq)
            trial = self.evaluate(q_try)
            if gain == 1.0 and not trial.norm < 0.5 * state.norm:
                if trial.norm < state.norm:
                    q, state = q_try, trial
                break
            q, state = q_try, trial
            history.append(state.norm)
            if len(history) > 10 and state.norm > 0.99 * history[-11]:
                break
        return q, state

    def self_motion(self, q, state: PoseEvaluation, xtol: float):
        """Backtracking null-space descent of C (step 3 of :meth:`IKController.solve_pose`).

        Returns ``(q, state, rejected)``, ``rejected`` the undone steps.
        """
        restore = max(state.norm, 1e-8)
        # first step: 0.05 rad on the joint the projected gradient moves most
        first = self.task_step(q, state, 1.0, state.gradient, 1.0, np.inf, self_motion=True)
        alpha = 0.05 / max(np.abs(first.null).max(), 1e-300)
        rejected = 0
        while self.budget > 0:
            step = self.task_step(q, state, 1.0, state.gradient, alpha, self_motion=True)
            alpha *= step.capped            # α of the step taken (growth beyond the cap is void)
            if np.abs(step.null).max() < xtol:
                break
            q_try = self.move(q, step.dq)
            trial = self.evaluate(q_try)
            # back onto the pose (the null-space step leaves a second-order error), so C is
            # compared between postures that both reach it
            q_try, trial = self.newton(q_try, trial, 1.0, restore)
            if trial.cost < state.cost and trial.norm <= restore:
                q, state = q_try, trial
                alpha *= 1.5
            else:                           # undone: q keeps its evaluation
                rejected += 1
                alpha *= 0.5
        return q, state, rejected
