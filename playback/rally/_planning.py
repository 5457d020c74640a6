"""Stroke planning of the rally: a demonstrated pattern turned, scaled and retargeted to the racket
solution for a predicted hit (:func:`plan_stroke`), and successive plans blended into one desired
paddle trajectory (:func:`stitch_plans`).

Table frame as in :mod:`playback.ball`; paddle orientations ``[w, x, y, z]`` paddle → table.
"""
from __future__ import annotations

import numpy as np

from mocap.base import Trajectory
from mocap.base import rotations as quat

from ..ball import BallParams, HitPrediction, RacketSolution
from ..robot import clip_to_workspace, transform_pattern
from ._contact import PADDLE_THICKNESS
from ._stitched import StitchedPlan, blend_plan


def hitting_face(pattern) -> np.ndarray:
    """Hitting-face normal (3,) of a pattern at its hit: the paddle z axis or its opposite, whichever
    faces the paddle's direction of motion (table frame)."""
    tr = pattern.evaluate(np.array([pattern.hit_time]))
    z = quat.rotate(tr.q[0], np.array([0.0, 0.0, 1.0]))
    return z if np.dot(z, tr.v[0]) >= 0 else -z


def stitch_plans(plans, t: np.ndarray):
    """The desired paddle poses at times ``t`` from the successive plans of one ball.

    The first plan holds until the second's re-plan time; each later plan is blended in from its
    re-plan time to its predicted hit by a quintic smoothstep (zero velocity and acceleration
    change at the re-plan instant), positions linearly and orientations along the geodesic, and
    holds from the hit on.

    Parameters
    ----------
    plans : list of (StrokePattern, float, float, float)
        ``(plan, t_start, t_replan, t_hit)``: the plan with its stroke-relative time origin
        ``t_start``, the time (s) it was made and its predicted hitting time.
    t : ndarray, shape (N,)
        Times (s), increasing.

    Returns
    -------
    P : ndarray, shape (N, 3)
        Paddle positions (m), table frame.
    Q : ndarray, shape (N, 4)
        Paddle orientations ``[w,x,y,z]`` paddle → table.
    """
    first, t_start = plans[0][0], plans[0][1]
    P, Q = (np.ascontiguousarray(a) for a in first.poses(t - t_start))
    for new, t_start, t_replan, t_hit in plans[1:]:
        blend_plan(P, Q, new, t_start, t_replan, t_hit, t)
    return P, Q


def plan_stroke(pattern, face: np.ndarray, hit_velocity: np.ndarray, pred: HitPrediction, sol: RacketSolution,
                t0: float, start_pose, params: BallParams, post_hit: float | None = None):
    """The pattern retargeted to hit the predicted ball with the racket solution.

    The stroke's path is turned about the hit so the paddle moves along the required normal, then
    the blade is turned (about the hit) so its hitting face has that normal; the amplitude is scaled
    so the hit speed is the required one, and the result is retargeted
    (:meth:`patterns.pattern.StrokePattern.retarget`) to the hitting pose at the predicted time.

    Parameters
    ----------
    pattern : StrokePattern
    face, hit_velocity : ndarray, shape (3,)
        The pattern's hitting-face normal (:func:`hitting_face`) and paddle velocity at its hit
        (m/s), table frame.
    pred : HitPrediction
    sol : RacketSolution
        For ``pred``.
    t0 : float
        Stroke start (s): the stroke-relative time origin.
    start_pose : (ndarray (3,), ndarray (4,)) or None
        Start pose of the stroke (the first plan's), None to keep the pattern's.
    params : BallParams
        The ball (its radius places the blade centre).
    post_hit : float, optional
        Longest stroke duration after the hit (s).

    Returns
    -------
    StrokePattern
    """
    speed0 = np.linalg.norm(hit_velocity)
    path_rot = quat.rotation_between(hit_velocity, sol.normal)
    hit_rel = pred.t_hit - t0
    speed = np.linalg.norm(sol.v_paddle)
    amplitude = speed * hit_rel / (speed0 * pattern.hit_time)
    moved = transform_pattern(pattern, path_rot, amplitude)
    face_rot = quat.rotation_between(quat.rotate(path_rot, face), sol.normal)
    q_hit = quat.multiply(face_rot, moved.knot_quaternions[moved.hit_knot])
    p_pad = pred.p_hit - (params.radius + PADDLE_THICKNESS / 2) * sol.normal
    # the follow-through keeps the pattern's timing scale (a different scale after the hit
    # would change the speed right after the hit)
    post = (pattern.duration - pattern.hit_time) * hit_rel / pattern.hit_time
    if post_hit is not None:
        post = min(post, post_hit)
    return moved.retarget(start_pose=start_pose, hit_pose=(p_pad, q_hit), hit_time=hit_rel,
                          duration=hit_rel + post)


#: Position error (m) of the IK at the hit up to which a plan counts as followed (the blade's
#: radius is 76 mm, but an error there also turns and slows the blade at the contact)
TRACK_TOLERANCE = 0.005


def trackability(plan, arm, controller, rate_hz: float) -> tuple[float, int, np.ndarray]:
    """How well the arm can follow a plan up to its hit: the closed-loop IK's paddle position error
    at the hit (m) and the number of samples outside the reach shell (and the start posture).

    The plan is sampled at the control rate up to just past the hit, clipped to the workspace
    (:func:`playback.robot.clip_to_workspace`) and tracked by ``controller`` from its start posture
    search, as the rally's replay does (no time scaling). A plan whose stroke asks more joint speed
    than the URDF allows for most of the swing ends its IK behind the stroke at the hit (the
    failures of the players benchmark were 2–23 cm, with a joint at its velocity limit for the
    whole last 300 ms), while the workspace count alone sees nothing.

    Parameters
    ----------
    plan : StrokePattern
        Stroke-relative times from 0, table frame.
    arm : playback.robot.Arm
    controller : playback.robot.IKController
    rate_hz : float
        Control rate (Hz).

    Returns
    -------
    error : float
        |p_IK − p_plan| at the hit (m).
    clipped : int
        Samples moved by the workspace clip, up to the hit.
    q_start : ndarray, shape (7,)
        The start posture the IK searched for the plan's first pose (rad).
    """
    n = int(np.floor(plan.hit_time * rate_hz)) + 2
    t = np.arange(n) / rate_hz
    zeros = np.zeros((n, 3))                    # the IK reads no velocities
    desired = Trajectory(t, *plan.poses(t), zeros, zeros)
    target, mask, R = clip_to_workspace(desired, arm, rotations=True)
    ik = controller.track(target, rotations=R)
    k = min(int(round(plan.hit_time * rate_hz)), n - 1)
    return float(np.linalg.norm(ik.p[k] - desired.p[k])), int(mask.sum()), ik.q[0].copy()


def stitched_error(stitch, grid: np.ndarray, t_hit: float, arm, controller, q_start=None) -> tuple[float, np.ndarray]:
    """The closed-loop IK's paddle position error (m) at the hit along the stitched plans of one
    ball (:func:`stitch_plans`), the replay's desired trajectory up to the hit, from the stroke
    start (:meth:`playback.rally.StitchedPlan.error` is the same check resumed at the re-plan).

    A re-plan is blended in over the time left before the hit; when the prediction it follows has
    moved far from the first one (the first usable prediction of the benchmark's failed balls was
    up to 27 cm off), the arm cannot follow the blend and its IK ends 4–17 cm behind at the hit,
    though each plan alone is followed within 0.2 mm.

    Parameters
    ----------
    stitch : list
        The plans, as for :func:`stitch_plans`; the last one's predicted hit is ``t_hit``.
    grid : ndarray, shape (N,)
        Control-rate times (s) from the stroke start.
    t_hit : float
        Predicted hitting time (s).
    arm, controller
        :class:`playback.robot.Arm` and the :class:`playback.robot.IKController` that tracks.
    q_start : ndarray, shape (7,), optional
        Start posture (the plans of a ball share their start pose); default: searched
        (:meth:`~playback.robot.IKController.solve_pose`).

    Returns
    -------
    error : float
    q_start : ndarray, shape (7,)
        The start posture used (for the ball's next check).
    """
    plans = StitchedPlan(grid, arm, controller, q_start)
    for plan in stitch[:-1]:
        plans.add(*plan)
    last, t_start, t_replan, _ = stitch[-1]
    return plans.error(last, t_start, t_replan, t_hit, resume=False), plans.q_start


def followed_plan(first, others, error, tolerance: float = TRACK_TOLERANCE):
    """The first plan whose tracking error is within ``tolerance``, else the one with the least.

    Parameters
    ----------
    first : (key, StrokePattern)
        The plan tried first (the ball's current pattern).
    others : iterable of (key, callable)
        The other candidates, in order; each callable makes its plan (and may raise ValueError or
        LinAlgError: skipped).
    error : callable
        ``error(plan)`` (m), e.g. :func:`stitched_error`'s.

    Returns
    -------
    (key, StrokePattern)
    """
    best_err, best = error(first[1]), first
    if best_err <= tolerance:
        return best
    for key, make in others:
        try:
            plan = make()
        except (ValueError, np.linalg.LinAlgError):
            continue
        err = error(plan)
        if err < best_err:
            best_err, best = err, (key, plan)
        if err <= tolerance:
            break
    return best
