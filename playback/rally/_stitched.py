"""The stitched plans of one ball and the IK checks of its re-plans (:class:`StitchedPlan`).

Each re-plan is blended into the plans before it from its re-plan time on (:func:`blend_plan`), so
the desired trajectory before that time, and with it the closed-loop IK along it, is the one the
earlier checks already ran.  The checks therefore resume the IK from its state at the re-plan
(:meth:`playback.robot.IKController.track`'s ``start``) instead of running it from the stroke start,
and the plans are blended once each over the ball's grid.  Both give the numbers of the
from-scratch computation bit for bit (``tests/playback/test_rally.py``).

Table frame as in :mod:`playback.ball`; paddle orientations ``[w, x, y, z]`` paddle → table.
"""
from __future__ import annotations

import numpy as np

from mocap.base import Trajectory, geodesic_blend_into, smoothstep
from mocap.base import rotations as quat

from ..robot import clip_to_workspace


def blend_plan(P: np.ndarray, Q: np.ndarray, plan, t_start: float, t_replan: float, t_hit: float,
               t: np.ndarray) -> int:
    """Blend ``plan`` into the paddle poses ``P`` (N, 3) and ``Q`` (N, 4) at times ``t`` (N,), in place:
    nothing up to ``t_replan``, then a quintic smoothstep to the plan at ``t_hit`` (positions
    linearly, orientations along the geodesic), the plan from there on.

    ``plan`` (StrokePattern) runs in stroke-relative time from ``t_start`` (s). Returns the first
    sample changed (N when none is). ``P`` and ``Q`` must be C-contiguous float arrays.
    """
    if not (P.flags.c_contiguous and Q.flags.c_contiguous and P.flags.writeable and Q.flags.writeable):
        raise ValueError("blend_plan blends into C-contiguous, writable P and Q")
    i = int(np.searchsorted(t, t_replan, side="right"))     # the blend is 0 up to the re-plan time
    if i >= len(t):
        return len(t)
    p, q = plan.poses(t[i:] - t_start)
    b = smoothstep(t[i:], t_replan, t_hit)
    # P + b (p − P) and normalize(exp(b log(q ⊗ Q*)) ⊗ Q), compiled (in place: C-contiguous rows)
    geodesic_blend_into(P[i:], Q[i:], np.ascontiguousarray(p), np.ascontiguousarray(q), b)
    return i


class StitchedPlan:
    """The plans of one ball stitched over its control grid, and the closed-loop IK's error at the
    hit along them with a candidate re-plan (:meth:`error`).

    The poses are stitched lazily, up to the last grid sample asked for (:meth:`poses`): a sample
    depends only on the plans at its own time, so one stitched later has the values it would have
    had if stitched at once, and the part of the grid past the hit that no check and no replay
    reads is never computed (the poses are stitched ``lookahead`` past the sample asked for, so
    that the next checks, whose predicted hits move little, and the replay rarely stitch again:
    each stitching evaluates every plan once). The candidate of the last :meth:`error` is
    blended once: :meth:`add` of that candidate takes its blended samples.

    Parameters
    ----------
    grid : ndarray, shape (N,)
        Control-rate times (s) of the ball's replay, increasing.
    arm : playback.robot.Arm
    controller : playback.robot.IKController
        The IK that checks (the replay's weighting).
    q_start : ndarray, shape (7,), optional
        Start posture of the stroke (the plans of a ball share their start pose); default: searched
        (:meth:`~playback.robot.IKController.solve_pose`) at the first check.
    lookahead : float
        The poses are stitched this long (s) past the last sample asked for.
    replan_ticks : int
        Samples from one re-plan to the next (0: unknown). A check also keeps the IK's state that
        many samples past its re-plan: once its candidate is added, the stitched plans up to there
        are the ones it ran along, so the next check resumes there instead of re-running the
        steps between the two re-plans (the same numbers).

    Attributes
    ----------
    plans : list of (StrokePattern, float, float, float)
        ``(plan, t_start, t_replan, t_hit)`` as added.
    P, Q : ndarray, shape (N, 3) and (N, 4), or None
        The stitched paddle poses over the whole grid (table frame; None before the first plan).
    """

    def __init__(self, grid: np.ndarray, arm, controller, q_start=None, lookahead: float = 0.1,
                 replan_ticks: int = 0):
        self.grid = grid
        self.arm = arm
        self.controller = controller
        self.q_start = q_start
        self.plans = []
        self._P = self._Q = None       # the stitched poses, valid for the first _done samples
        self._done = 0
        self._ahead = int(round(lookahead / (grid[1] - grid[0]))) if len(grid) > 1 else 0
        self._state = None             # the IK's TrackState along the stitched plans (at a re-plan)
        self._next = None              # and one replan_ticks past the last re-plan (see replan_ticks)
        self._replan_ticks = int(replan_ticks)
        self._checked = None           # the last error()'s (plan, t_start, t_replan, t_hit, first, P, Q, state ahead)

    @property
    def P(self):
        return None if self._P is None else self.poses(len(self.grid))[0]

    @property
    def Q(self):
        return None if self._Q is None else self.poses(len(self.grid))[1]

    def poses(self, n: int):
        """The stitched poses ``(P, Q)`` of the first ``n`` grid samples (views, (n, 3) and (n, 4))."""
        if n > self._done:
            a, m = self._done, min(n + self._ahead, len(self.grid))
            t = self.grid[a:m]
            first, t_start = self.plans[0][0], self.plans[0][1]
            P, Q = self._P[a:m], self._Q[a:m]
            P[:], Q[:] = first.poses(t - t_start)
            for plan, t_start, t_replan, t_hit in self.plans[1:]:
                blend_plan(P, Q, plan, t_start, t_replan, t_hit, t)
            self._done = m
        return self._P[:n], self._Q[:n]

    def add(self, plan, t_start: float, t_replan: float, t_hit: float) -> None:
        """Stitch the next plan in (the first one holds until the second's re-plan time)."""
        self.plans.append((plan, t_start, t_replan, t_hit))
        if self._P is None:
            self._P, self._Q = np.empty((len(self.grid), 3)), np.empty((len(self.grid), 4))
            return
        done, checked = self._done, self._checked
        self._checked = None
        P, Q, t = self._P[:done], self._Q[:done], self.grid[:done]
        if (checked is not None and checked[0] is plan and checked[1:4] == (t_start, t_replan, t_hit)
                and len(checked[5]) <= done):
            # error() blended this candidate into the same poses: its samples, the rest blended here
            i, m = checked[4], len(checked[5])
            P[i:m], Q[i:m] = checked[5][i:], checked[6][i:]
            if m < done:
                blend_plan(P[m:], Q[m:], plan, t_start, t_replan, t_hit, t[m:])
        else:
            blend_plan(P, Q, plan, t_start, t_replan, t_hit, t)
        i = int(np.searchsorted(self.grid, t_replan, side="right"))     # the first sample changed
        if self._state is not None and self._state.index > i - 1:
            self._state = None          # (never with re-plans in time order) the IK state is stale
        # the check of this very candidate ran along the stitched plans as they are now
        self._next = checked[7] if checked is not None and checked[0] is plan and checked[1:4] == (
            t_start, t_replan, t_hit) else None

    def _target(self, n: int, P, Q, first: int = 0):
        """The desired and the workspace-clipped trajectories of the first ``n`` grid samples (poses
        as :meth:`~mocap.base.Trajectory.from_poses` makes them; the IK reads no velocities: zero),
        made from sample ``first`` on only: a run resumed there reads no sample before it (those
        are ``P`` and ``Q`` as given). The quaternions are made continuous from ``first`` on, so
        they may all differ from the whole run's by one sign, which changes no number of the IK
        (rotation matrices and the products of consecutive quaternions are even in it). Also returns
        the rotation matrices (n − first, 3, 3) of the clipped orientations from ``first`` on."""
        zeros = np.zeros((n, 3))
        Qc = quat.make_continuous(Q) if first == 0 else np.concatenate([Q[:first], quat.make_continuous(Q[first:])])
        desired = Trajectory(self.grid[:n], P, Qc, zeros, zeros)
        if first == 0:
            return (desired, *clip_to_workspace(desired, self.arm, rotations=True)[::2])
        rows = slice(first, n)
        tail, _, R = clip_to_workspace(Trajectory(self.grid[rows], P[rows], Qc[rows], zeros[rows], zeros[rows]),
                                       self.arm, rotations=True)
        return desired, Trajectory(self.grid[:n], np.concatenate([P[:first], tail.p]), Qc, zeros, zeros), R

    def error(self, candidate, t_start: float, t_replan: float, t_hit: float, resume: bool = True) -> float:
        """|p_IK − p_desired| (m) at the predicted hit ``t_hit`` along the stitched plans with
        ``candidate`` added (as :meth:`add` would), the replay's desired trajectory up to the hit;
        the IK resumed at the re-plan (``resume=False``: run from the stroke start)."""
        dt = self.grid[1] - self.grid[0]
        n = int(np.searchsorted(self.grid, t_hit + 2.0 * dt + 1e-9, side="right"))
        g = self.grid[:n]
        if not self.plans:
            (P, Q), first = candidate.poses(g - t_start), 0
        else:
            self.poses(n)              # and the lookahead past it, blended too (for add())
            P, Q = self._P[:self._done].copy(), self._Q[:self._done].copy()
            first = min(blend_plan(P, Q, candidate, t_start, t_replan, t_hit, self.grid[:self._done]), n)
            self._checked = (candidate, t_start, t_replan, t_hit, first, P, Q, None)
            P, Q = P[:n], Q[:n]
        # the feed-forward of step first − 1 reads the first changed sample: the IK's state before
        # it is that of the stitched plans, kept for the next checks; resumed from the last one kept
        # (or from the one the previous check kept at this re-plan's time, see replan_ticks)
        r = first - 1
        start = snapshot = ahead = None
        if self.plans and resume:
            kept = [s for s in (self._state, self._next) if s is not None and s.index <= r]
            start = max(kept, key=lambda s: s.index) if kept else None
            snapshot = r if r > 0 and (start is None or start.index < r) else None
            if start is not None and start.index == r:
                self._state = start
            ahead = r + self._replan_ticks if self._replan_ticks > 0 and r + self._replan_ticks < n else None
        made = 0 if start is None or self.q_start is None else start.index     # the target's first row made
        desired, target, R = self._target(n, P, Q, made)
        if self.q_start is None:
            self.q_start = self.controller.solve_pose(target.p[0], quat.to_matrix(target.q[0]))
        points = tuple(p for p in (snapshot, ahead) if p is not None)
        ik = self.controller.track(target, self.q_start, solve_start=False, start=start, snapshot=points or None,
                                   rotations=R[(0 if start is None else start.index) - made:])
        if snapshot is not None:
            self._state = ik.states[snapshot]
        if ahead is not None:
            self._checked = self._checked[:7] + (ik.states[ahead],)
        k = min(int(np.searchsorted(g, t_hit)), n - 1)
        return float(np.linalg.norm(ik.p[k] - desired.p[k]))
