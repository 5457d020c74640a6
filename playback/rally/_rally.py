"""The simulated rally: serve → perception → prediction → stroke planning → arm replay → contact.

A thin composition of :mod:`playback.ball` (flight, pitcher, tracker, predictor, racket) and
:mod:`playback.robot` (arm, replay), with the contact of :mod:`playback.rally._contact` and the
stroke planning of :mod:`playback.rally._planning`. Table frame as in :mod:`playback.ball` (the
pybullet world of the arm is the same). For each ball:

1. the :class:`~playback.ball.Pitcher` serves; its true flight is integrated by
   :func:`playback.ball.fly`, the :class:`~playback.ball.StereoTracker` observes it;
2. from the first usable prediction on, at every ``replan_period`` until ``last_replan_lead``
   before the predicted hit, the :class:`~playback.ball.DragAwarePredictor` predicts the hitting
   point, time, ball velocity and spin on the plane ``x = hit_x``;
3. :func:`playback.ball.solve_racket` gives the paddle normal and speed that send the ball to the
   target, with the paddle moving along the chosen pattern's own hit direction (rotated with the
   face);
4. the pattern (the demonstrated stroke whose hitting point is nearest the prediction) is rotated
   about its hit so its hitting face has that normal, scaled in amplitude so its hit speed is the
   required one, and retargeted (:meth:`patterns.pattern.StrokePattern.retarget`) to the hitting
   pose at the predicted time, starting at the first plan's time from the first plan's start pose;
5. each re-plan is blended into the previous desired trajectory from the re-plan time to the hit
   with a quintic smoothstep (zero velocity and acceleration change at the re-plan instant: no
   discontinuity, the adaptive quintic path planning of Li, Wu, Lou, Kühnlenz & Ravn, *Ping-Pong
   Robotics with High-Speed Vision System*), and at the hit the new plan holds;
6. the final desired paddle trajectory is replayed on the humanoid arm (:func:`playback.robot.replay`,
   no time scaling, so the timing is kept, from the plan checks' start posture), up to just past the
   contact window; its dynamics is simulated from shortly before the window, where that gives the
   states of the whole replay's dynamics bit for bit (:func:`playback.robot.windowed_dynamics`; the
   ticks before are the commanded ones, so the replay's figures over the whole stroke, e.g.
   ``BallResult.detail["replay_pos_rmse"]``, are the IK's there);
7. ball and paddle meet in pybullet (:class:`~playback.rally.ContactSimulator`): ``physics_hz`` ≥ 1 kHz,
   continuous collision detection for the ball, paddle restitution and friction, the actual replayed
   paddle motion imposed on a heavy blade body, pybullet's damping set to zero and gravity, drag and
   Magnus force applied by us as external forces each step;
8. after the contact window the ball flies on (:func:`playback.ball.fly`) to its landing.

The re-planning only depends on the ball observations (not on the arm's state), so the stitched
plan can be replayed once after the last re-plan: the arm sees exactly the trajectory it would have
been streamed.
"""
from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd

from mocap.base import Trajectory

from ..ball import (DEFAULT_BALL, HIT_X, NET_X, BallParams, DragAwarePredictor, Flight, HitPrediction, PaddleModel,
                    Pitcher, RacketSolution, StereoTracker, fly, on_court, solve_racket)
from ..robot import ROBOT_HITTING_AREA, Arm, EmbodimentMap, IKController, replay
from ._contact import ContactSimulator, calibrate_paddle
from ._planning import TRACK_TOLERANCE, followed_plan, hitting_face, plan_stroke, trackability
from ._result import RALLY_COLUMNS, RallyResult, miss_reason
from ._serve import SERVE_STOP_PAST_HIT, serve_flight
from ._stitched import StitchedPlan


#: Ticks before the contact window's first needed tick that the replay's dynamics and its check run
#: start (:func:`playback.robot.windowed_dynamics`; 40 and 20 by default there). On 40 balls of the
#: default rally, a run's states equal the whole run's from 8-16 ticks after its start (one ball 26),
#: so a check run of 18 ticks passes on 39 of 40 balls with any lead of 20 or more (40/20, 30/18 and
#: 20/18 alike: the one fallback is the same ball), and it never passed where the kept run differed;
#: 20 ticks of lead run 20 % fewer physics steps than 30. The ticks before the start are the commanded ones.
DYNAMICS_LEAD = (20, 18)


@dataclass
class RallyConfig:
    """Parameters of the simulated rally.

    Attributes
    ----------
    target : (float, float)
        Aimed landing point on the opponent's court (m).
    hit_x : float
        Hitting plane (m).
    net_height : float
        Ball-centre height over the net aimed at by the racket solve (m).
    replan_period : float
        Time between re-plans (s).
    last_replan_lead : float
        No re-plan later than this before the predicted hit (s): the last re-plan.
    post_hit : float or None
        Longest stroke duration after the hit (s); the follow-through is otherwise the pattern's,
        time-scaled like the stroke before the hit.
    rate_hz : float
        Arm control rate (Hz).
    physics_hz : float
        Contact physics rate (Hz).
    contact_window : float
        The contact simulation runs from this long before the predicted hit to this long after (s).
    weighting : str
        IK weighting of the replay (default "full": the body-collision term on).
    min_observations : int
        Observations needed before the first prediction is used (the stroke starts then).
    pattern_candidates : int
        The stroke pattern is chosen among this many nearest (by hitting point; all if none is
        followed) as the one whose first plan the arm's IK follows best (:meth:`Rally._choose_pattern`).
    serve_dt : float
        RK4 step (s) of the true serve's flight (see :func:`serve_flight`: positions within
        0.01 um, velocities within 1 um/s of the 1 ms integration).
    return_dt : float
        RK4 step (s) of the true flight of the returned ball after the contact window (its landing
        within 0.01 um of the 1 ms integration, ``tests/playback/test_rally.py``).
    synthesize : bool
        With a PatternSet, also synthesise a stroke for each ball's first usable prediction
        (:meth:`patterns.patternset.PatternSet.synthesize`, the paper's PCA + knots synthesis), the
        first of the ``pattern_candidates``. Off by default: it measured worse (docs/players.md).
    embodiment : bool
        Map the patterns onto the arm first (:meth:`playback.robot.EmbodimentMap.map_geometry`:
        mirror for a left hand, re-anchor the hitting area, scale into the workspace). The
        timing is the rally's own: each stroke is retargeted to the predicted hitting time.
    serves : str
        The pitcher's serve distribution, :data:`playback.ball.SERVE_DISTRIBUTIONS` (``nominal``, ``rally``).
    """

    target: tuple = (1.95, 0.0)
    hit_x: float = HIT_X
    net_height: float = 0.40
    replan_period: float = 0.08
    last_replan_lead: float = 0.06
    post_hit: float | None = None
    rate_hz: float = 200.0
    physics_hz: float = 2000.0
    contact_window: float = 0.04
    weighting: str = "full"
    min_observations: int = 12
    pattern_candidates: int = 3
    serve_dt: float = 1e-2
    return_dt: float = 1e-2
    embodiment: bool = True
    synthesize: bool = False
    serves: str = "nominal"


@dataclass
class BallResult:
    """Outcome of one ball (see :data:`RALLY_COLUMNS`) and its details."""

    row: dict
    plans: list = field(default_factory=list)
    replay: object = None
    detail: dict = field(default_factory=dict)


@dataclass
class _PatternChoice:
    """The pattern chosen for the first prediction of a ball, with the cold-started racket solution,
    the plan made for it and the IK's start posture for that plan when the choice needed them (else
    None)."""

    index: int
    sol: RacketSolution | None = None
    plan: object = None
    q_start: np.ndarray | None = None


@dataclass
class _BallPlan:
    """The re-planning of one ball while its observations arrive.

    Attributes
    ----------
    t0 : float or None
        Stroke start (s): the time of the first usable prediction.
    pattern : int or None
        The stroke pattern chosen then.
    start_pose : tuple or None
        Start pose of the first plan (every later plan starts there).
    grid : ndarray or None
        Control-rate times (s) of the replay, from ``t0`` to 0.5 s past the first plan's end.
    stitch : StitchedPlan or None
        The plans ``(plan, t0, re-plan time, predicted hit time)`` stitched over the grid, with the
        IK checks of the re-plans (:meth:`Rally._followed_replan`).
    plans : list of dict
        One summary per plan (``BallResult.plans``).
    last_pred : HitPrediction or None
    last_sol : RacketSolution or None
        The prediction and racket solution of the last plan.
    clock : dict
        CPU time (s) by phase.
    """

    t0: float | None = None
    pattern: int | None = None
    start_pose: tuple | None = None
    grid: np.ndarray | None = None
    stitch: StitchedPlan | None = None
    plans: list = field(default_factory=list)
    last_pred: HitPrediction | None = None
    last_sol: RacketSolution | None = None
    clock: dict = field(default_factory=lambda: {"predict": 0.0, "plan": 0.0, "replay": 0.0, "contact": 0.0})


class Rally:
    """The simulated rally (see the module docstring).

    Parameters
    ----------
    patterns : patterns.patternset.PatternSet or list of StrokePattern
    config : RallyConfig
    pitcher : Pitcher
    tracker : StereoTracker
    predictor : object with ``predict(t, p, t_now)``
    arm : playback.robot.Arm, optional
    params : BallParams
    paddle_model : PaddleModel, optional
        Default: calibrated on the contact simulator (:func:`~playback.rally.calibrate_paddle`).
    """

    def __init__(self, patterns, config: RallyConfig | None = None, pitcher: Pitcher | None = None,
                 tracker: StereoTracker | None = None, predictor=None, arm=None,
                 params: BallParams = DEFAULT_BALL, paddle_model: PaddleModel | None = None):
        self.patterns = list(getattr(patterns, "patterns", patterns if patterns is not None else []))
        if not self.patterns:
            raise ValueError("the rally needs at least one stroke pattern")
        self.config = config or RallyConfig()
        self.pitcher = pitcher or Pitcher.named(self.config.serves, params=params)
        self.tracker = tracker or StereoTracker()
        self.predictor = predictor or DragAwarePredictor(hit_x=self.config.hit_x, params=params)
        self.params = params
        self.arm = arm if arm is not None else Arm()
        self.contact = ContactSimulator(self.config.physics_hz, params=params)
        self.paddle_model = paddle_model or calibrate_paddle(self.contact)
        self.embodiment = None
        if self.config.embodiment:
            # the balls come to the hitting plane near the robot's backhand area (the pitcher's aim)
            self.embodiment = EmbodimentMap.for_patterns(self.patterns, self.arm,
                                                         robot_area=ROBOT_HITTING_AREA)
            self.patterns = [self.embodiment.map_geometry(p).pattern for p in self.patterns]
        at_hit = [p.evaluate(np.array([p.hit_time])) for p in self.patterns]
        self._hits = np.array([tr.p[0] for tr in at_hit])
        self._faces = [hitting_face(p) for p in self.patterns]
        self._hit_velocities = [tr.v[0] for tr in at_hit]
        # the synthesis needs the PatternSet; its stroke is the slot after the stored patterns
        self._patternset = patterns if self.config.synthesize and hasattr(patterns, "synthesize") else None
        self._n_stored = len(self.patterns)
        self._dynamics_arm = None                      # the arm clone running the replays' dynamics
        self._track_ik = None                          # the IK that checks the plans (_tracker)

    def close(self):
        self.contact.close()
        if self._dynamics_arm is not None:
            self._dynamics_arm.close()
            self._dynamics_arm = None

    # -- planning -----------------------------------------------------------------------------
    def _racket(self, pred, initial=None):
        cfg = self.config
        return solve_racket(pred.p_hit, pred.v_hit, pred.w_hit, cfg.target, model=self.paddle_model,
                            net_height=cfg.net_height, params=self.params, initial=initial)

    def _plan(self, k: int, pred, t0: float, start_pose, initial=None, sol=None):
        """Retargeted pattern ``k`` for prediction ``pred`` with the stroke starting at ``t0``, and
        the racket solution (``sol``: the solution if already solved for ``pred``; it does not
        depend on the pattern)."""
        if sol is None:
            sol = self._racket(pred, initial)
        new = plan_stroke(self.patterns[k], self._faces[k], self._hit_velocities[k], pred, sol, t0, start_pose,
                          self.params, self.config.post_hit)
        return new, sol

    def _synthesized(self, pred) -> int | None:
        """Index of the stroke synthesised (:meth:`~patterns.patternset.PatternSet.synthesize`) at the
        predicted hit taken back to the human's side and mapped onto the arm; None if none."""
        if self._patternset is None:
            return None
        emb = self.embodiment
        hit = emb.to_human(pred.p_hit) if emb is not None else pred.p_hit
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")             # extrapolation: the candidates' score judges
                pat = self._patternset.synthesize(hit)
            pat = emb.map_geometry(pat).pattern if emb is not None else pat
        except (ValueError, np.linalg.LinAlgError):
            return None
        k = self._n_stored
        tr = pat.evaluate(np.array([pat.hit_time]))
        del self.patterns[k:], self._faces[k:], self._hit_velocities[k:]
        self.patterns.append(pat)
        self._faces.append(hitting_face(pat))
        self._hit_velocities.append(tr.v[0])
        return k

    def _choose_pattern(self, pred, t0: float) -> _PatternChoice:
        """Among the ``pattern_candidates`` patterns nearest the prediction (by hitting point; all,
        nearest first, when none is followed within :data:`TRACK_TOLERANCE`), the one whose first
        plan the arm follows best (:func:`trackability`: the IK's error at the hit beyond the
        tolerance, then the samples outside the workspace); ties go to the nearest, so the search
        stops at the first candidate followed within the tolerance with no sample outside. The racket
        solution and plan of the choice (:class:`_PatternChoice`) are cold-started for ``pred``, so
        the first plan (also cold-started for it) reuses them."""
        order = np.argsort(np.linalg.norm(self._hits - pred.p_hit, axis=1), kind="stable")
        n_first = max(1, self.config.pattern_candidates)
        synth = self._synthesized(pred)
        if synth is not None:                               # the synthesised stroke first: it wins ties
            order = np.concatenate([[synth], order])
            n_first += 1
        if len(order) == 1:
            return _PatternChoice(int(order[0]))
        try:
            sol = self._racket(pred)
        except (ValueError, np.linalg.LinAlgError):
            return _PatternChoice(int(order[0]))
        if not np.isfinite(sol.error):
            return _PatternChoice(int(order[0]), sol)
        best, best_score, best_plan, best_q = int(order[0]), (np.inf, np.inf), None, None
        for i, k in enumerate(order):
            if i == n_first and best_score[0] == 0.0:
                break                                       # a near pattern is followed: done
            try:
                new, _ = self._plan(int(k), pred, t0, None, sol=sol)
            except (ValueError, np.linalg.LinAlgError):
                continue
            err, clipped, q_start = trackability(new, self.arm, self._tracker(), self.config.rate_hz)
            score = (max(err - TRACK_TOLERANCE, 0.0), clipped)
            if score < best_score:
                best, best_score, best_plan, best_q = int(k), score, new, q_start
            if best_score == (0.0, 0):
                break                                       # no later candidate can score lower
        return _PatternChoice(best, sol, best_plan, best_q)

    def _tracker(self) -> IKController:
        """The IK controller (the replay's weighting) that checks the plans."""
        self._track_ik = self._track_ik or IKController(self.arm, weighting=self.config.weighting)
        return self._track_ik

    def _followed_replan(self, plan: _BallPlan, pred, new, sol, t_now: float):
        """The re-plan ``new``, or when the arm would not follow the stitched plans with it, another
        pattern's from the ball's start pose (:func:`followed_plan`), which stays the ball's pattern."""
        def error(candidate):
            return plan.stitch.error(candidate, plan.t0, t_now, pred.t_hit)
        near = np.argsort(np.linalg.norm(self._hits - pred.p_hit, axis=1), kind="stable")
        plan.pattern, new = followed_plan((plan.pattern, new), ((int(k), lambda k=int(k): self._plan(
            k, pred, plan.t0, plan.start_pose, sol=sol)[0]) for k in near if int(k) != plan.pattern), error)
        return new

    def _replay(self, grid, P, Q, q_start=None, dynamics_from=None):
        """Replay the desired paddle poses (table frame) on the arm at the control rate, without
        time scaling (the hitting time must be kept), from the start posture ``q_start`` of the
        plan checks (searched if None); the states from ``dynamics_from`` (s) on are those of the
        whole replay's dynamics (:func:`playback.robot.replay`). The rally reads no arm–body distance
        of the replay: they are not computed (``body_dist`` NaN)."""
        cfg = self.config
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")          # clipping warnings: the metrics report them
            if self._dynamics_arm is None:
                self._dynamics_arm = self.arm.clone()
            return replay(Trajectory.from_poses(grid, P, Q), self.arm, weighting=cfg.weighting,
                          rate_hz=cfg.rate_hz, max_time_scale=1.0, dynamics_arm=self._dynamics_arm,
                          q_start=q_start, dynamics_from=dynamics_from, dynamics_lead=DYNAMICS_LEAD,
                          body_distances=False)

    # -- one ball -----------------------------------------------------------------------------
    def play_ball(self, serve, index: int = 0, seed=None) -> BallResult:
        """Play one served ball (a one-ball :class:`~playback.ball.Serves`)."""
        cfg = self.config
        rng = np.random.default_rng(seed)
        fl, t_flown = serve_flight(serve, 1.4, cfg.serve_dt, self.params, cfg.hit_x - SERVE_STOP_PAST_HIT)
        tb, _ = fl.first_bounce(x_max=NET_X)
        th, ph, vh = fl.crossing(cfg.hit_x, after=tb)
        row = {"ball": index, "hit": 0, "returned": 0, "land_x": np.nan, "land_y": np.nan,
               "target_x": cfg.target[0], "target_y": cfg.target[1], "pred_err_m": np.nan, "pred_err_s": np.nan,
               "reason": ""}
        if not np.isfinite(th[0]):
            row["reason"] = "serve short"
            return BallResult(row, detail={"reason": "serve does not reach the hitting plane"})
        t_hit_true, p_hit_true = th[0], ph[0]
        plan = self._replan(self.tracker.observe(fl, th, seed=rng), t_hit_true)
        if plan.last_pred is None:
            row["reason"] = "late"
            return BallResult(row, plan.plans, detail={"reason": "no prediction / plan in time"})
        row["pred_err_m"] = float(np.linalg.norm(plan.last_pred.p_hit - p_hit_true))
        row["pred_err_s"] = float(plan.last_pred.t_hit - t_hit_true)
        rep, res, t_end = self._strike(serve, fl, t_flown, plan, row)
        last_pred = plan.last_pred
        detail = {"t_hit_true": t_hit_true, "p_hit_true": p_hit_true, "contact": res, "t_end": t_end,
                  "racket": plan.last_sol, "prediction": last_pred, "timing": plan.clock,
                  "pattern": plan.pattern, "replay_pos_rmse": rep.metrics.get("pos_rmse_m"),
                  "paddle_at_hit_err": float(np.interp(last_pred.t_hit, rep.t, rep.pos_err)),
                  "paddle_at_hit_rot_err": float(np.interp(last_pred.t_hit, rep.t, rep.rot_err))}
        return BallResult(row, plan.plans, rep, detail)

    def _replan(self, observations, t_hit_true: float) -> _BallPlan:
        """Predict and re-plan as the observations become available, from the first frame on: every
        frame until a prediction is usable, then every ``replan_period`` until the last re-plan
        (``last_replan_lead`` before the predicted hit, once a prediction made after the bounce
        has been used)."""
        cfg = self.config
        valid = observations.valid()[0]
        t_obs, p_obs, avail = observations.t[valid], observations.p[0, valid], observations.available[0, valid]
        frame = 1.0 / self.tracker.rate_hz
        plan = _BallPlan()
        tic = time.process_time
        t_now = avail[0] if len(avail) else np.inf
        while t_now < t_hit_true:
            sel = avail <= t_now
            c0 = tic()
            pred = (self.predictor.predict(t_obs[sel], p_obs[sel], float(t_now))
                    if sel.sum() >= cfg.min_observations else None)
            if pred is not None and pred.p_hit[2] < self.params.radius:
                pred = None                             # an implausible hit below the table
            plan.clock["predict"] += tic() - c0
            late = pred is not None and pred.t_hit - t_now < cfg.last_replan_lead
            if late and plan.last_pred is not None and (pred.phase == 2 or plan.last_pred.phase == 2):
                break                                   # too late for another re-plan
            if pred is None or late:
                t_now += frame
                continue
            self._update_plan(plan, pred, float(t_now))
            # the last re-plan falls exactly last_replan_lead before the predicted hit, and
            # re-planning goes on until a prediction made after the bounce has been used
            if pred.phase == 2 and t_now >= pred.t_hit - cfg.last_replan_lead - 1e-9:
                break
            t_next = t_now + cfg.replan_period
            if pred.phase == 2:
                t_next = min(t_next, pred.t_hit - cfg.last_replan_lead)
            t_now = max(t_next, t_now + frame)
        return plan

    def _update_plan(self, plan: _BallPlan, pred: HitPrediction, t_now: float) -> None:
        """A new plan for prediction ``pred`` made at ``t_now`` (the first one also chooses the
        pattern and starts the stroke): the racket solve warm-started from the last plan's,
        cold-started if that fails; added to ``plan`` when it returns the ball."""
        tic = time.process_time
        choice = None
        if plan.t0 is None:
            plan.t0 = t_now
            c0 = tic()
            choice = self._choose_pattern(pred, plan.t0)
            plan.pattern = choice.index
            plan.clock["plan"] += tic() - c0
        c0 = tic()
        new = sol = None
        for initial in ((plan.last_sol, None) if plan.last_sol is not None else (None,)):
            try:
                if initial is None and choice is not None and choice.plan is not None:
                    new, sol = choice.plan, choice.sol          # the pattern choice's plan
                else:
                    cold = choice.sol if (initial is None and choice is not None) else None
                    new, sol = self._plan(plan.pattern, pred, plan.t0, plan.start_pose, initial=initial, sol=cold)
            except (ValueError, np.linalg.LinAlgError):
                new = None
            if new is not None and np.isfinite(sol.error):
                break
        if new is not None and np.isfinite(sol.error) and plan.stitch is not None:
            new = self._followed_replan(plan, pred, new, sol, t_now)
        plan.clock["plan"] += tic() - c0
        if new is None or not np.isfinite(sol.error):
            return
        if plan.start_pose is None:
            rate = self.config.rate_hz
            plan.start_pose = new.pose("start")
            end = plan.t0 + new.duration + 0.5
            plan.grid = plan.t0 + np.arange(int(np.ceil((end - plan.t0) * rate)) + 1) / rate
            # the choice's start posture is the first plan's when the choice made that plan
            q_start = choice.q_start if choice is not None and new is choice.plan else None
            plan.stitch = StitchedPlan(plan.grid, self.arm, self._tracker(), q_start,
                                       replan_ticks=int(round(self.config.replan_period * rate)))
        # the plans are stitched (blended) once, over the replayed part of the grid
        plan.stitch.add(new, plan.t0, t_now, pred.t_hit)
        plan.plans.append({"t": t_now, "t_hit": pred.t_hit, "p_hit": pred.p_hit.copy(), "normal": sol.normal,
                           "speed": float(np.linalg.norm(sol.v_paddle)), "predicted_landing": sol.landing})
        plan.last_pred, plan.last_sol = pred, sol

    def _strike(self, serve, fl: Flight, t_flown: float, plan: _BallPlan, row: dict):
        """Replay the stitched plan, meet the ball in pybullet and fly the return to its landing.

        Fills ``row`` (hit, returned, landing); returns ``(replay, contact result, t_end)`` with
        ``t_end`` the end (s) of the ball time simulated.
        """
        cfg, prm, clock, tic = self.config, self.params, plan.clock, time.process_time
        # the arm is replayed up to just after the contact window (two control periods past it, so
        # the commands and the arm's motion through the window are those of a longer replay: the
        # control loop is causal); the rest of the follow-through cannot change the ball
        t_hit = plan.last_pred.t_hit
        ta, tb = t_hit - cfg.contact_window, t_hit + cfg.contact_window
        keep = int(np.searchsorted(plan.grid, tb + 2.0 / cfg.rate_hz + 1e-9, side="right"))
        c0 = tic()
        P, Q = plan.stitch.poses(keep)
        clock["plan"] += tic() - c0
        c0 = tic()
        # the contact reads the replay from two samples before the window on (below)
        rep = self._replay(plan.grid[:keep], P, Q, plan.stitch.q_start, ta - 2.0 / cfg.rate_hz)
        clock["replay"] += tic() - c0
        c0 = tic()
        # actual paddle twist from the joint velocities (J q̇) at the samples the contact simulation
        # interpolates (those around the contact window)
        i0 = max(int(np.searchsorted(rep.t, ta, side="right")) - 2, 0)
        i1 = min(int(np.searchsorted(rep.t, tb, side="right")) + 2, len(rep.t))
        win = slice(i0, i1)
        qd = rep.qd if rep.qd is not None else np.gradient(rep.q, rep.t, axis=0)
        J = np.stack([self.arm.jacobian(q) for q in rep.q[win]])
        twist = np.einsum("nij,nj->ni", J, qd[win])
        if ta >= t_flown:                               # (never with sane predictions) the whole flight
            fl = serve.fly(1.4, dt=cfg.serve_dt, params=prm)
        p0, v0 = fl.state_at(np.array([ta]))
        w0 = fl.w[0, np.searchsorted(fl.t, ta)]
        res = self.contact.run(rep.t[win], rep.p[win], rep.quat[win], twist[:, :3], twist[:, 3:], p0[0, 0], v0[0, 0],
                               w0, ta, tb)
        clock["contact"] += tic() - c0
        row["hit"] = int(res["contact"])
        t_end = tb
        if not res["contact"]:
            near = np.abs(rep.t - t_hit) <= cfg.contact_window
            at_hit = float(np.interp(t_hit, rep.t, rep.pos_err))
            row["reason"] = ("unreachable" if rep.metrics.get("clipped_samples", 0) and
                             np.isin(rep.t[near], rep.clipped_times).any() or at_hit > 0.02 else "contact missed")
        else:
            after = fly(res["p"], res["v"], res["w"], 2.0, dt=cfg.return_dt, params=prm, t0=res["t"],
                        until_bounce=True)
            tl, pl = after.first_bounce()
            t_end = after.t[-1]
            if np.isfinite(tl[0]):
                t_end = float(tl[0])
                row["land_x"], row["land_y"] = float(pl[0, 0]), float(pl[0, 1])
                row["returned"] = int(on_court(pl[:, :2])[0] and after.status[0] == 0)
            row["reason"] = "" if row["returned"] else miss_reason(row["land_x"], row["land_y"])
        return rep, res, t_end

    def play(self, balls: int = 100, seed: int = 0, progress=None) -> RallyResult:
        """Serve and play ``balls`` balls; returns a :class:`RallyResult`."""
        rng = np.random.default_rng(seed)
        serves = self.pitcher.serve(balls, seed=rng)
        results = []
        t_start, c_start = time.perf_counter(), time.process_time()
        for i in range(balls):
            results.append(self.play_ball(serves.subset(slice(i, i + 1)), i, seed=rng))
            if progress is not None:
                progress(i + 1, balls)
        wall, cpu = time.perf_counter() - t_start, time.process_time() - c_start
        return RallyResult(pd.DataFrame([r.row for r in results], columns=RALLY_COLUMNS), results, wall,
                           self.config, self.pitcher.describe(), self.paddle_model, cpu)


def rally(balls: int = 100, seed: int = 0, target=None, patterns=None, config: RallyConfig | None = None,
          progress=None) -> RallyResult:
    """Play a simulated rally of ``balls`` nominal serves.

    Parameters
    ----------
    balls : int
    seed : int
    target : (float, float), optional
        Aimed landing point (m, table frame); default :class:`RallyConfig`'s.
    patterns : PatternSet or list of StrokePattern
        The strokes to play (``strokelab.defaults.default_patterns()`` learns them from data/sample).
    config : RallyConfig, optional
    progress : callable, optional
        ``progress(done, total)`` in balls played.
    """
    config = config or RallyConfig()
    if target is not None:
        config = replace(config, target=tuple(float(v) for v in target))
    game = Rally(patterns, config)
    try:
        return game.play(balls, seed=seed, progress=progress)
    finally:
        game.close()
