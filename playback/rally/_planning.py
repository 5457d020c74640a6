"""Stroke planning of the rally: a demonstrated pattern turned, scaled and retargeted to the racket
solution for a predicted hit (:func:`plan_stroke`), and successive plans blended into one desired
paddle trajectory (:func:`stitch_plans`).

Table frame as in :mod:`playback.ball`; paddle orientations ``[w, x, y, z]`` paddle → table.
"""
from __future__ import annotations

import numpy as np

from mocap.base import rotations as quat
from mocap.base import smoothstep

from ..ball import BallParams, HitPrediction, RacketSolution
from ..robot import transform_pattern
from ._contact import PADDLE_THICKNESS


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
    tr = first.evaluate(t - t_start)
    P, Q = tr.p, tr.q
    for new, t_start, t_replan, t_hit in plans[1:]:
        i = int(np.searchsorted(t, t_replan, side="right"))     # the blend is 0 up to the re-plan time
        if i >= len(t):
            continue
        tr = new.evaluate(t[i:] - t_start)
        b = smoothstep(t[i:], t_replan, t_hit)[:, None]
        P[i:] = P[i:] + b * (tr.p - P[i:])
        dq = quat.log(quat.multiply(tr.q, quat.conjugate(Q[i:])))
        Q[i:] = quat.normalize(quat.multiply(quat.exp(b * dq), Q[i:]))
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
