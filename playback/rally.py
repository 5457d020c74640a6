"""The simulated rally: serve → perception → prediction → stroke planning → arm replay → contact.

Table frame as in :mod:`playback.ball` (the pybullet world of :mod:`playback.arm` is the same).
For each ball:

1. the :class:`~playback.pitcher.Pitcher` serves; its true flight is integrated by
   :func:`playback.ball.fly`, the :class:`~playback.ball_tracking.StereoTracker` observes it;
2. from the first usable prediction on, at every ``replan_period`` until ``last_replan_lead``
   before the predicted hit, the :class:`~playback.hit_prediction.DragAwarePredictor` predicts
   the hitting point, time, ball velocity and spin on the plane ``x = hit_x``;
3. :func:`playback.racket.solve_racket` gives the paddle normal and speed that send the ball to the
   target, with the paddle moving along the chosen pattern's own hit direction (rotated with the
   face);
4. the pattern (the demonstrated stroke whose hitting point is nearest the prediction) is rotated
   about its hit so its hitting face has that normal, scaled in amplitude so its hit speed is the
   required one, and retargeted (:meth:`patterns.pattern.StrokePattern.retarget`) to the hitting
   pose at the predicted time, starting at the first plan's time from the first plan's start pose;
5. each re-plan is blended into the previous desired trajectory from the re-plan time to the hit
   with a quintic smoothstep (zero velocity and acceleration change at the re-plan instant: no
   discontinuity, seed 001's adaptive quintic path planning), and at the hit the new plan holds;
6. the final desired paddle trajectory is replayed on the humanoid arm (:func:`playback.replay.replay`,
   no time scaling, so the timing is kept);
7. ball and paddle meet in pybullet (:class:`ContactSimulator`): ``physics_hz`` ≥ 1 kHz, continuous
   collision detection for the ball, paddle restitution and friction, the actual replayed paddle
   motion imposed on a heavy blade body, pybullet's damping set to zero and gravity, drag and
   Magnus force applied by us as external forces each step;
8. after the contact window the ball flies on (:func:`playback.ball.fly`) to its landing.

The re-planning only depends on the ball observations (not on the arm's state), so the stitched
plan can be replayed once after the last re-plan: the arm sees exactly the trajectory it would have
been streamed.
"""
from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from mocap import quaternion as quat
from mocap.trajectory import Trajectory

from ._client import PybulletClient
from .ball import DEFAULT_BALL, NET_X, BallParams, Flight, acceleration, fly, hermite
from .ball_tracking import StereoTracker
from .hit_prediction import HIT_X, DragAwarePredictor
from .pitcher import Pitcher
from .racket import PaddleModel, on_court, solve_racket

RALLY_COLUMNS = ["ball", "hit", "returned", "land_x", "land_y", "target_x", "target_y", "pred_err_m", "pred_err_s"]
"""Columns of rally.csv, in order."""

PADDLE_RADIUS = 0.076
"""Blade radius (m), as the URDF's paddle collision cylinder."""
PADDLE_THICKNESS = 0.012
"""Blade thickness (m), as the URDF's paddle collision cylinder."""


# ----------------------------------------------------------------------------- contact
class ContactSimulator(PybulletClient):
    """Ball-paddle contact in pybullet (own DIRECT client).

    Parameters
    ----------
    physics_hz : float
        Physics rate (Hz), >= 1000.
    ball_restitution, paddle_restitution : float
        pybullet restitution of the ball and of the blade (bullet combines them as a product).
    paddle_friction : float
        Lateral friction of the blade (bullet combines ball and blade friction as a product;
        the ball's is 1).
    params : BallParams
        The ball (mass, radius, thin-shell inertia) and the air model applied as external forces.
    """

    def __init__(self, physics_hz: float = 2000.0, ball_restitution: float = 0.92, paddle_restitution: float = 0.92,
                 paddle_friction: float = 0.30, params: BallParams = DEFAULT_BALL):
        import pybullet as pb

        if physics_hz < 1000:
            raise ValueError("contact physics must run at >= 1 kHz")
        self._pb = pb
        self.physics_hz = physics_hz
        self.params = params
        self.client = c = pb.connect(pb.DIRECT)
        pb.setGravity(0, 0, 0, physicsClientId=c)               # gravity and air are ours
        pb.setTimeStep(1.0 / physics_hz, physicsClientId=c)
        # faithful restitution (no threshold, no warm start, split impulse; bullet3 issue #3094)
        # and no position-error feedback (ERP 0): otherwise the penetration at the step the contact
        # starts feeds back into the rebound and the effective restitution varies by +-3 % with the
        # phase of the contact within the step
        pb.setPhysicsEngineParameter(restitutionVelocityThreshold=0, warmStartingFactor=0, useSplitImpulse=1,
                                     contactSlop=0, erp=0.0, contactERP=0.0, frictionERP=0.0, physicsClientId=c)
        m, r = params.mass, params.radius
        inertia = params.inertia_factor * m * r * r
        shape = pb.createCollisionShape(pb.GEOM_SPHERE, radius=r, physicsClientId=c)
        self.ball = pb.createMultiBody(m, shape, -1, basePosition=(0, 0, 1), physicsClientId=c)
        pb.changeDynamics(self.ball, -1, linearDamping=0.0, angularDamping=0.0, restitution=ball_restitution,
                          lateralFriction=1.0, rollingFriction=0.0, spinningFriction=0.0,
                          localInertiaDiagonal=[inertia] * 3, ccdSweptSphereRadius=0.9 * r,
                          contactProcessingThreshold=0.0, physicsClientId=c)
        blade = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=PADDLE_RADIUS, height=PADDLE_THICKNESS,
                                        physicsClientId=c)
        self.paddle = pb.createMultiBody(10.0, blade, -1, basePosition=(0, 0, -1), physicsClientId=c)
        pb.changeDynamics(self.paddle, -1, linearDamping=0.0, angularDamping=0.0, restitution=paddle_restitution,
                          lateralFriction=paddle_friction, rollingFriction=0.0, spinningFriction=0.0,
                          contactProcessingThreshold=0.0, physicsClientId=c)

    def run(self, paddle_t, paddle_p, paddle_q, paddle_v, paddle_w, p0, v0, w0, t0: float, t1: float):
        """Simulate ball and paddle from ``t0`` to ``t1``.

        Parameters
        ----------
        paddle_t : ndarray, shape (M,)
            Times (s) of the paddle samples (must cover [t0, t1]).
        paddle_p, paddle_q, paddle_v, paddle_w : ndarray, shapes (M, 3), (M, 4), (M, 3), (M, 3)
            Actual paddle (blade centre) pose ``[w,x,y,z]`` paddle → table, velocity and angular
            velocity, table frame.
        p0, v0, w0 : ndarray, shape (3,)
            Ball state at ``t0`` (table frame).

        Returns
        -------
        dict
            ``contact`` (bool), ``t_contact`` (s, NaN if none), ``p``, ``v``, ``w`` (ball state at
            ``t1``), ``p_contact`` (ball centre at the first contact).
        """
        pb, c = self._pb, self.client
        h = 1.0 / self.physics_hz
        steps = int(np.ceil((t1 - t0) / h))
        ts = t0 + h * np.arange(steps + 1)
        k = np.clip(np.searchsorted(paddle_t, ts, side="right") - 1, 0, len(paddle_t) - 2)
        dt = paddle_t[k + 1] - paddle_t[k]
        s = ((ts - paddle_t[k]) / dt)[:, None]
        pp, vv = hermite(paddle_p[k], paddle_v[k], paddle_p[k + 1], paddle_v[k + 1], dt[:, None], s)
        qq = quat.normalize(quat.multiply(quat.exp(s * quat.log(quat.multiply(paddle_q[k + 1],
                                                                               quat.conjugate(paddle_q[k])))),
                                          paddle_q[k]))
        ww = paddle_w[k] + s * (paddle_w[k + 1] - paddle_w[k])
        pb.resetBasePositionAndOrientation(self.ball, list(p0), (0, 0, 0, 1), physicsClientId=c)
        pb.resetBaseVelocity(self.ball, list(v0), list(w0), physicsClientId=c)
        m = self.params.mass
        contact, t_contact, p_contact, i_contact = False, np.nan, np.full(3, np.nan), -10
        v_before = w_before = v_after = w_after = pad_contact = None
        for i in range(steps):
            pb.resetBasePositionAndOrientation(self.paddle, pp[i].tolist(), qq[i, [1, 2, 3, 0]].tolist(),
                                               physicsClientId=c)
            pb.resetBaseVelocity(self.paddle, vv[i].tolist(), ww[i].tolist(), physicsClientId=c)
            pos, _ = pb.getBasePositionAndOrientation(self.ball, physicsClientId=c)
            v, w = pb.getBaseVelocity(self.ball, physicsClientId=c)
            force = m * acceleration(np.array(v), np.array(w), self.params)
            pb.applyExternalForce(self.ball, -1, force.tolist(), pos, pb.WORLD_FRAME, physicsClientId=c)
            pb.stepSimulation(physicsClientId=c)
            if not contact and pb.getContactPoints(self.ball, self.paddle, physicsClientId=c):
                contact, t_contact, i_contact = True, ts[i + 1], i
                p_contact = np.array(pb.getBasePositionAndOrientation(self.ball, physicsClientId=c)[0])
                v_before, w_before = np.array(v), np.array(w)
                pad_contact = (vv[i].copy(), ww[i].copy(), qq[i].copy(), pp[i].copy())
            if contact and i == i_contact + 4:
                v_after = np.array(pb.getBaseVelocity(self.ball, physicsClientId=c)[0])
                w_after = np.array(pb.getBaseVelocity(self.ball, physicsClientId=c)[1])
        pos, _ = pb.getBasePositionAndOrientation(self.ball, physicsClientId=c)
        v, w = pb.getBaseVelocity(self.ball, physicsClientId=c)
        return {"contact": contact, "t_contact": t_contact, "p_contact": p_contact, "v_before": v_before,
                "w_before": w_before, "v_after": v_after, "w_after": w_after, "paddle": pad_contact,
                "p": np.array(pos), "v": np.array(v), "w": np.array(w), "t": ts[-1]}


def calibrate_paddle(sim: ContactSimulator, n: int = 40, seed: int = 0) -> PaddleModel:
    """Fit the :class:`~playback.racket.PaddleModel` to pybullet impacts (seed 003's map 2).

    Random incoming velocities, spins, blade normals and blade velocities around those of the rally
    are simulated on a blade moving at constant velocity; the model's restitution and friction are
    fitted to pybullet's outgoing velocities.
    """
    rng = np.random.default_rng(seed)
    prm = sim.params
    vin, win, nrm, vpad, vout = [], [], [], [], []
    for _ in range(n):
        normal = np.array([1.0, rng.normal(0, 0.2), rng.normal(0.2, 0.2)])
        normal /= np.linalg.norm(normal)
        q = quat.from_matrix(_frame_with_z(normal))
        v_in = np.array([rng.uniform(-3.0, -1.5), rng.normal(0, 0.4), rng.normal(0.3, 0.6)])
        w_in = rng.normal(0, 60, 3)
        v_p = normal * rng.uniform(0.5, 2.0) + rng.normal(0, 0.5, 3)
        t = np.array([0.0, 0.1])
        gap = prm.radius + PADDLE_THICKNESS / 2 + 0.01
        rel = v_in - v_p
        closing = -np.dot(rel, normal)
        if closing < 0.3:
            continue
        p_ball = normal * gap + rel * (-0.01 / closing) * 1.0
        p_pad = np.stack([np.zeros(3), v_p * 0.1])
        res = sim.run(t, p_pad, np.stack([q, q]), np.stack([v_p, v_p]), np.zeros((2, 3)),
                      p_ball, v_in, w_in, 0.0, 0.03)
        if not res["contact"]:
            continue
        # the ball state just before and 2 ms after the contact (air and gravity act over 2 ms only)
        vin.append(res["v_before"]), win.append(res["w_before"]), nrm.append(normal), vpad.append(v_p)
        vout.append(res["v_after"])
    return PaddleModel(params=prm).fit(np.array(vin), np.array(win), np.array(nrm), np.array(vpad), np.array(vout))


def _frame_with_z(z: np.ndarray, x_hint=(0.0, 0.0, 1.0)) -> np.ndarray:
    """A rotation matrix (paddle → table) whose third column is ``z``."""
    z = z / np.linalg.norm(z)
    x = np.cross(np.asarray(x_hint, float), z)
    if np.linalg.norm(x) < 1e-6:
        x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


# ----------------------------------------------------------------------------- pattern helpers
def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Minimal rotation quaternion (4,) taking unit vector ``a`` onto ``b``."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    axis = np.cross(a, b)
    s = np.linalg.norm(axis)
    angle = np.arctan2(s, np.dot(a, b))
    return quat.exp(axis / s * angle) if s > 1e-12 else np.array([1.0, 0.0, 0.0, 0.0])


def hitting_face(pattern) -> np.ndarray:
    """Hitting-face normal (3,) of a pattern at its hit: the paddle z axis or its opposite, whichever
    faces the paddle's direction of motion (table frame)."""
    tr = pattern.evaluate(np.array([pattern.hit_time]))
    z = quat.rotate(tr.q[0], np.array([0.0, 0.0, 1.0]))
    return z if np.dot(z, tr.v[0]) >= 0 else -z


def transform_pattern(pattern, rotation: np.ndarray, amplitude: float):
    """The pattern rotated rigidly about its hitting point and scaled in amplitude about it.

    Positions ``p' = p_h + a R (p - p_h)``, velocities and accelerations ``a R v``, ``a R acc``;
    orientations ``q' = exp(a R log(q q_h*)) R q_h`` with angular rates ``a R w`` (exact for the
    hit, first-order away from it). Times are unchanged.

    Parameters
    ----------
    pattern : patterns.pattern.StrokePattern
    rotation : ndarray, shape (4,)
        ``R`` as a quaternion, table frame.
    amplitude : float
        ``a`` > 0.
    """
    from patterns.pattern import StrokePattern

    h = pattern.hit_knot
    ph, qh = pattern.knot_positions[h], pattern.knot_quaternions[h]
    rot = lambda x: quat.rotate(rotation, x)
    p = ph + amplitude * rot(pattern.knot_positions - ph)
    rel = quat.log(quat.multiply(pattern.knot_quaternions, quat.conjugate(qh)))
    q = quat.multiply(quat.exp(amplitude * rot(rel)), quat.multiply(rotation, qh))
    return StrokePattern(pattern.knot_times, p, q, amplitude * rot(pattern.knot_velocities),
                         amplitude * rot(pattern.knot_accelerations),
                         amplitude * rot(pattern.knot_angular_velocities),
                         amplitude * rot(pattern.knot_angular_accelerations), h, t0=0.0,
                         source=(pattern.source + " transformed").strip())


def _smoothstep(t: np.ndarray, ta: float, tb: float) -> np.ndarray:
    """Quintic smoothstep from 0 at ``ta`` to 1 at ``tb`` (zero slope and curvature at both ends)."""
    u = np.clip((t - ta) / max(tb - ta, 1e-9), 0.0, 1.0)
    return u ** 3 * (10 - 15 * u + 6 * u * u)


def _trajectory_from_pose(t, p, q) -> Trajectory:
    """Trajectory with velocities by differentiation of sampled poses (table frame)."""
    q = quat.make_continuous(q)
    v = np.gradient(p, t, axis=0)
    dq = quat.log(quat.multiply(q[1:], quat.conjugate(q[:-1]))) / np.diff(t)[:, None]
    w = np.vstack([dq, dq[-1:]])
    return Trajectory(t, p, q, v, w)


#: the true serve is integrated until the ball is this far (m) past the hitting plane (towards -x)
SERVE_STOP_PAST_HIT = 0.30


def _serve_flight(serve, duration: float, dt: float, params: BallParams, stop_x: float | None,
                  clock_dt: float = 1e-3):
    """The true flight of a one-ball serve: RK4 steps of ``dt`` until the ball is at ``x < stop_x``
    moving towards -x.

    Parameters
    ----------
    serve : playback.pitcher.Serves
        One ball.
    duration : float
        The grid ends at ``clock_dt * ceil(duration / clock_dt)`` (s) after the serve.
    dt : float
        RK4 step (s). The flight is smooth between the bounce (located inside its step) and the
        hit, so 10 ms gives positions within 0.01 um and velocities within 1 um/s of the 1 ms
        integration (``tests/playback/test_rally.py``).
    stop_x : float or None
        Plane (m, table frame) ending the integration.
    clock_dt : float
        Spacing (s) of the grid the flight is held on after the stop.

    Returns
    -------
    flight : Flight
        The integrated part, then the rest of the grid ``clock_dt * arange(ceil(duration / clock_dt) + 1)``
        holding the ball at its last position with zero velocity (as for a stopped ball). The grid
        keeps its full length because the tracker's frame clock (and so its random draws) depends
        on it; frames after the hit are discarded by the tracker anyway.
    t_end : float
        End (s) of the integrated part.
    """
    steps = int(np.ceil(duration / clock_dt - 1e-9))
    t_full = clock_dt * np.arange(steps + 1)
    fl = serve.fly(t_full[-1], dt=dt, params=params, stop_x=stop_x)
    t_end = float(fl.t[-1])
    if t_end > t_full[-1] - 1e-9:                   # integrated to the end: the clock grid's end
        fl.t[-1] = t_full[-1]
        return fl, t_end
    tail = t_full[t_full > t_end + 1e-9]

    def hold(a, fill=None):
        rest = np.repeat(a[:, -1:], len(tail), axis=1) if fill is None else np.full((len(a), len(tail), 3), fill)
        return np.concatenate([a, rest], axis=1)

    return (Flight(np.concatenate([fl.t, tail]), hold(fl.p), hold(fl.v, 0.0), hold(fl.w), fl.status, fl.bounces,
                   fl.stops), t_end)


def _stitch(plans, t: np.ndarray):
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
        b = _smoothstep(t[i:], t_replan, t_hit)[:, None]
        P[i:] = P[i:] + b * (tr.p - P[i:])
        dq = quat.log(quat.multiply(tr.q, quat.conjugate(Q[i:])))
        Q[i:] = quat.normalize(quat.multiply(quat.exp(b * dq), Q[i:]))
    return P, Q


# ----------------------------------------------------------------------------- the rally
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
        IK weighting of the replay.
    min_observations : int
        Observations needed before the first prediction is used (the stroke starts then).
    pattern_candidates : int
        The stroke pattern is chosen among this many nearest (by hitting point) as the one whose
        first plan leaves the workspace least (1 = the nearest).
    serve_dt : float
        RK4 step (s) of the true serve's flight (see :func:`_serve_flight`: positions within
        0.01 um, velocities within 1 um/s of the 1 ms integration).
    return_dt : float
        RK4 step (s) of the true flight of the returned ball after the contact window (its landing
        within 0.01 um of the 1 ms integration, ``tests/playback/test_rally.py``).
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
    weighting: str = "limits"
    min_observations: int = 12
    pattern_candidates: int = 3
    serve_dt: float = 1e-2
    return_dt: float = 1e-2


@dataclass
class BallResult:
    """Outcome of one ball (see :data:`RALLY_COLUMNS`) and its details."""

    row: dict
    plans: list = field(default_factory=list)
    replay: object = None
    detail: dict = field(default_factory=dict)


class Rally:
    """The simulated rally (see the module docstring).

    Parameters
    ----------
    patterns : patterns.patternset.PatternSet or list of StrokePattern
    config : RallyConfig
    pitcher : Pitcher
    tracker : StereoTracker
    predictor : object with ``predict(t, p, t_now)``
    arm : playback.arm.Arm, optional
    params : BallParams
    paddle_model : PaddleModel, optional
        Default: calibrated on the contact simulator (:func:`calibrate_paddle`).
    """

    def __init__(self, patterns, config: RallyConfig | None = None, pitcher: Pitcher | None = None,
                 tracker: StereoTracker | None = None, predictor=None, arm=None,
                 params: BallParams = DEFAULT_BALL, paddle_model: PaddleModel | None = None):
        from .arm import Arm

        self.patterns = list(getattr(patterns, "patterns", patterns))
        if not self.patterns:
            raise ValueError("the rally needs at least one stroke pattern")
        self.config = config or RallyConfig()
        self.pitcher = pitcher or Pitcher(params=params)
        self.tracker = tracker or StereoTracker()
        self.predictor = predictor or DragAwarePredictor(hit_x=self.config.hit_x, params=params)
        self.params = params
        self.arm = arm if arm is not None else Arm()
        self.contact = ContactSimulator(self.config.physics_hz, params=params)
        self.paddle_model = paddle_model or calibrate_paddle(self.contact)
        at_hit = [p.evaluate(np.array([p.hit_time])) for p in self.patterns]
        self._hits = np.array([tr.p[0] for tr in at_hit])
        self._faces = [hitting_face(p) for p in self.patterns]
        self._hit_velocities = [tr.v[0] for tr in at_hit]
        self._dynamics_arm = None                      # the arm clone running the replays' dynamics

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
        """Retargeted pattern for prediction ``pred`` with the stroke starting at ``t0``
        (``sol``: the racket solution if already solved for ``pred``; it does not depend on the
        pattern)."""
        cfg = self.config
        pattern, face = self.patterns[k], self._faces[k]
        hv = self._hit_velocities[k]
        speed0 = np.linalg.norm(hv)
        if sol is None:
            sol = self._racket(pred, initial)
        # the stroke's path is turned about the hit so the paddle moves along the required normal,
        # then the blade is turned (about the hit) so its hitting face has that normal
        path_rot = _rotation_between(hv, sol.normal)
        hit_rel = pred.t_hit - t0
        speed = np.linalg.norm(sol.v_paddle)
        amplitude = speed * hit_rel / (speed0 * pattern.hit_time)
        moved = transform_pattern(pattern, path_rot, amplitude)
        face_rot = _rotation_between(quat.rotate(path_rot, face), sol.normal)
        q_hit = quat.multiply(face_rot, moved.knot_quaternions[moved.hit_knot])
        p_pad = pred.p_hit - (self.params.radius + PADDLE_THICKNESS / 2) * sol.normal
        # the follow-through keeps the pattern's timing scale (a different scale after the hit
        # would change the speed right after the hit)
        post = (pattern.duration - pattern.hit_time) * hit_rel / pattern.hit_time
        if cfg.post_hit is not None:
            post = min(post, cfg.post_hit)
        new = moved.retarget(start_pose=start_pose, hit_pose=(p_pad, q_hit), hit_time=hit_rel,
                             duration=hit_rel + post)
        return new, sol

    def _choose_pattern(self, pred, t0: float):
        """Among the ``pattern_candidates`` patterns whose hitting points are nearest the prediction,
        the one whose first plan leaves the arm's workspace least (samples that
        :func:`playback.replay.clip_to_workspace` would move, at 100 Hz); ties go to the nearest.

        Returns the pattern index, the cold-started racket solution for ``pred`` if one was solved
        (None otherwise) and the chosen pattern's plan for it (the first plan: ``_plan(k, pred, t0,
        None, sol=sol)``; None if not made): the first plan, also cold-started for the same
        prediction, reuses them instead of making them again."""
        from .replay import clip_to_workspace

        order = np.argsort(np.linalg.norm(self._hits - pred.p_hit, axis=1), kind="stable")
        order = order[:max(1, self.config.pattern_candidates)]
        if len(order) == 1:
            return int(order[0]), None, None
        try:
            sol = self._racket(pred)
        except (ValueError, np.linalg.LinAlgError):
            return int(order[0]), None, None
        if not np.isfinite(sol.error):
            return int(order[0]), sol, None
        best, best_score, best_plan = int(order[0]), np.inf, None
        for k in order:
            try:
                new, _ = self._plan(int(k), pred, t0, None, sol=sol)
            except (ValueError, np.linalg.LinAlgError):
                continue
            t = np.arange(0.0, new.duration, 0.01)
            _, mask = clip_to_workspace(new.evaluate(t), self.arm)
            score = int(mask.sum())
            if score < best_score:
                best, best_score, best_plan = int(k), score, new
        return best, sol, best_plan

    def _replay(self, grid, P, Q):
        """Replay the desired paddle poses (table frame) on the arm at the control rate, without
        time scaling (the hitting time must be kept)."""
        from .replay import replay

        cfg = self.config
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")          # clipping warnings: the metrics report them
            if self._dynamics_arm is None:
                self._dynamics_arm = self.arm.clone()
            return replay(_trajectory_from_pose(grid, P, Q), self.arm, weighting=cfg.weighting,
                          rate_hz=cfg.rate_hz, max_time_scale=1.0, dynamics_arm=self._dynamics_arm)

    def play_ball(self, serve, index: int = 0, seed=None) -> BallResult:
        """Play one served ball (a one-ball :class:`~playback.pitcher.Serves`)."""
        cfg, prm = self.config, self.params
        rng = np.random.default_rng(seed)
        fl, t_flown = _serve_flight(serve, 1.4, cfg.serve_dt, prm, cfg.hit_x - SERVE_STOP_PAST_HIT)
        tb, _ = fl.first_bounce(x_max=NET_X)
        th, ph, vh = fl.crossing(cfg.hit_x, after=tb)
        row = {"ball": index, "hit": 0, "returned": 0, "land_x": np.nan, "land_y": np.nan,
               "target_x": cfg.target[0], "target_y": cfg.target[1], "pred_err_m": np.nan, "pred_err_s": np.nan}
        if not np.isfinite(th[0]):
            return BallResult(row, detail={"reason": "serve does not reach the hitting plane"})
        t_hit_true, p_hit_true = th[0], ph[0]
        ob = self.tracker.observe(fl, th, seed=rng)
        m = ob.valid()[0]
        t_obs, p_obs, avail = ob.t[m], ob.p[0, m], ob.available[0, m]
        frame = 1.0 / self.tracker.rate_hz
        # decision times: from the first frame available on, every replan_period
        plans = []
        clock = {"predict": 0.0, "plan": 0.0, "replay": 0.0, "contact": 0.0}     # CPU time (s) by phase
        tic = time.process_time
        t_now = avail[0] if len(avail) else np.inf
        t0 = start_pose = grid = None
        k = None
        stitch = []                                     # (plan, t0, re-plan time, predicted hit)
        last_pred = last_sol = None
        while t_now < t_hit_true:
            sel = avail <= t_now
            c0 = tic()
            pred = (self.predictor.predict(t_obs[sel], p_obs[sel], float(t_now))
                    if sel.sum() >= cfg.min_observations else None)
            if pred is not None and pred.p_hit[2] < prm.radius:
                pred = None                             # an implausible hit below the table
            clock["predict"] += tic() - c0
            late = pred is not None and pred.t_hit - t_now < cfg.last_replan_lead
            if late and last_pred is not None and (pred.phase == 2 or last_pred.phase == 2):
                break                                   # too late for another re-plan
            if pred is not None and not late:
                if t0 is None:
                    t0 = float(t_now)
                    c0 = tic()
                    k, first_sol, first_plan = self._choose_pattern(pred, t0)
                    clock["plan"] += tic() - c0
                else:
                    first_sol = first_plan = None
                c0 = tic()
                new = sol = None
                for initial in ((last_sol, None) if last_sol is not None else (None,)):
                    try:                                # warm start; cold start if that fails
                        if initial is None and first_plan is not None:
                            new, sol = first_plan, first_sol        # the pattern choice's plan
                        else:
                            new, sol = self._plan(k, pred, t0, start_pose, initial=initial,
                                                  sol=first_sol if initial is None else None)
                    except (ValueError, np.linalg.LinAlgError):
                        new = None
                    if new is not None and np.isfinite(sol.error):
                        break
                clock["plan"] += tic() - c0
                if new is not None and np.isfinite(sol.error):
                    if start_pose is None:
                        start_pose = new.pose("start")
                        end = t0 + new.duration + 0.5
                        grid = t0 + np.arange(int(np.ceil((end - t0) * cfg.rate_hz)) + 1) / cfg.rate_hz
                    # the plans are stitched (blended) once, over the replayed part of the grid
                    stitch.append((new, t0, float(t_now), pred.t_hit))
                    plans.append({"t": float(t_now), "t_hit": pred.t_hit, "p_hit": pred.p_hit.copy(),
                                  "normal": sol.normal, "speed": float(np.linalg.norm(sol.v_paddle)),
                                  "predicted_landing": sol.landing})
                    last_pred, last_sol = pred, sol
                # the last re-plan falls exactly last_replan_lead before the predicted hit, and
                # re-planning goes on until a prediction made after the bounce has been used
                if pred.phase == 2 and t_now >= pred.t_hit - cfg.last_replan_lead - 1e-9:
                    break
                t_next = t_now + cfg.replan_period
                if pred.phase == 2:
                    t_next = min(t_next, pred.t_hit - cfg.last_replan_lead)
                t_now = max(t_next, t_now + frame)
            else:
                t_now += frame
        if last_pred is None:
            return BallResult(row, plans, detail={"reason": "no prediction / plan in time"})
        row["pred_err_m"] = float(np.linalg.norm(last_pred.p_hit - p_hit_true))
        row["pred_err_s"] = float(last_pred.t_hit - t_hit_true)
        # the arm is replayed up to just after the contact window (two control periods past it, so
        # the commands and the arm's motion through the window are those of a longer replay: the
        # control loop is causal); the rest of the follow-through cannot change the ball
        ta, tb_ = last_pred.t_hit - cfg.contact_window, last_pred.t_hit + cfg.contact_window
        keep = grid <= tb_ + 2.0 / cfg.rate_hz + 1e-9
        c0 = tic()
        P, Q = _stitch(stitch, grid[keep])
        clock["plan"] += tic() - c0
        c0 = tic()
        rep = self._replay(grid[keep], P, Q)
        clock["replay"] += tic() - c0
        c0 = tic()
        # actual paddle twist from the joint velocities (J q̇) at the samples the contact simulation
        # interpolates (those around the contact window)
        i0 = max(int(np.searchsorted(rep.t, ta, side="right")) - 2, 0)
        i1 = min(int(np.searchsorted(rep.t, tb_, side="right")) + 2, len(rep.t))
        win = slice(i0, i1)
        qd = rep.qd if rep.qd is not None else np.gradient(rep.q, rep.t, axis=0)
        J = np.stack([self.arm.jacobian(q) for q in rep.q[win]])
        twist = np.einsum("nij,nj->ni", J, qd[win])
        if ta >= t_flown:                               # (never with sane predictions) the whole flight
            fl = serve.fly(1.4, dt=cfg.serve_dt, params=prm)
        p0, v0 = fl.state_at(np.array([ta]))
        w0 = fl.w[0, np.searchsorted(fl.t, ta)]
        res = self.contact.run(rep.t[win], rep.p[win], rep.quat[win], twist[:, :3], twist[:, 3:], p0[0, 0], v0[0, 0],
                               w0, ta, tb_)
        clock["contact"] += tic() - c0
        row["hit"] = int(res["contact"])
        t_end = tb_
        if res["contact"]:
            after = fly(res["p"], res["v"], res["w"], 2.0, dt=cfg.return_dt, params=prm, t0=res["t"],
                        until_bounce=True)
            tl, pl = after.first_bounce()
            t_end = after.t[-1]
            if np.isfinite(tl[0]):
                t_end = float(tl[0])
                row["land_x"], row["land_y"] = float(pl[0, 0]), float(pl[0, 1])
                row["returned"] = int(on_court(pl[:, :2])[0] and after.status[0] == 0)
        detail = {"t_hit_true": t_hit_true, "p_hit_true": p_hit_true, "contact": res, "t_end": t_end,
                  "racket": last_sol, "prediction": last_pred, "timing": clock,
                  "pattern": k, "replay_pos_rmse": rep.metrics.get("pos_rmse_m"),
                  "paddle_at_hit_err": float(np.interp(last_pred.t_hit, rep.t, rep.pos_err)),
                  "paddle_at_hit_rot_err": float(np.interp(last_pred.t_hit, rep.t, rep.rot_err))}
        return BallResult(row, plans, rep, detail)

    def play(self, balls: int = 100, seed: int = 0, progress=None) -> "RallyResult":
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


@dataclass
class RallyResult:
    """All balls of a rally.

    Attributes
    ----------
    table : DataFrame
        One row per ball, :data:`RALLY_COLUMNS`.
    balls : list of BallResult
    wall_time : float
        Compute time (s, wall clock).
    config : RallyConfig
    serve_distribution : str
    paddle_model : PaddleModel
    cpu_time : float
        Compute time (s, CPU time of this process: fairer than the wall clock on a shared machine).
    """

    table: pd.DataFrame
    balls: list
    wall_time: float
    config: RallyConfig
    serve_distribution: str
    paddle_model: PaddleModel
    cpu_time: float | None = None

    @property
    def simulated_time(self) -> float:
        """Ball time simulated (s), summed over the balls: from the serve to the return's landing (or
        to the end of the contact window when there is no return)."""
        return float(sum(b.detail.get("t_end", b.detail.get("t_hit_true", 0.0)) for b in self.balls))

    def summary(self) -> dict:
        """Rates and errors against the issue's targets."""
        t = self.table
        n = len(t)
        land = t[["land_x", "land_y"]].to_numpy(float)
        dist = np.linalg.norm(land - t[["target_x", "target_y"]].to_numpy(float), axis=1)
        within = np.where(t["returned"].to_numpy() == 1, dist <= 0.30, False)
        return {
            "balls": n,
            "hit_rate": float(t["hit"].mean()),
            "returned_rate": float(t["returned"].mean()),
            "within_30cm_rate": float(np.mean(within)),
            "landing_error_median_m": float(np.nanmedian(np.where(t["returned"] == 1, dist, np.nan)))
            if (t["returned"] == 1).any() else None,
            "pred_err_m_median": float(np.nanmedian(t["pred_err_m"])),
            "pred_err_m_max": float(np.nanmax(t["pred_err_m"])),
            "pred_err_s_abs_median": float(np.nanmedian(np.abs(t["pred_err_s"]))),
            "pred_err_s_abs_max": float(np.nanmax(np.abs(t["pred_err_s"]))),
            "wall_time_s": self.wall_time,
            "real_time_factor": self.simulated_time / self.wall_time if self.wall_time > 0 else None,
            "cpu_time_s": self.cpu_time,
            "real_time_factor_cpu": self.simulated_time / self.cpu_time if self.cpu_time else None,
            "serve_distribution": self.serve_distribution,
            "target": list(self.config.target),
            "paddle_model": {"restitution": self.paddle_model.restitution, "friction": self.paddle_model.friction},
        }

    def save(self, out_dir) -> list:
        """Write ``rally.csv``, ``rally.json`` (summary) and ``rally.png`` (figure) into ``out_dir`` (atomically)."""
        import io
        import json
        from pathlib import Path

        from mocap.atomic import write_bytes, write_csv, write_text

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        files = [write_csv(out / "rally.csv", self.table, float_format="%.6g")]
        summary = {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in self.summary().items()}
        files.append(write_text(out / "rally.json", json.dumps(summary, indent=2) + "\n"))
        from .plots import plot_rally

        fig = plot_rally(self)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110)
        files.append(write_bytes(out / "rally.png", buf.getvalue()))
        return files


def default_patterns():
    """Stroke patterns learned from the committed sample recording (``data/sample``: 8 simulated
    backhand strokes, truth stream) — used when no patterns.json is given."""
    from mocap.recording import load_recording
    from mocap.rig import DATA_DIR
    from patterns.patternset import learn
    from segment.segmentation import segment_recording

    _, strokes, _ = segment_recording(load_recording(DATA_DIR / "sample"), "truth")
    return learn(strokes)


def rally(balls: int = 100, seed: int = 0, target=None, patterns=None, config: RallyConfig | None = None,
          progress=None) -> RallyResult:
    """Play a simulated rally of ``balls`` nominal serves.

    Parameters
    ----------
    balls : int
    seed : int
    target : (float, float), optional
        Aimed landing point (m, table frame); default :class:`RallyConfig`'s.
    patterns : PatternSet or list of StrokePattern, optional
        Default :func:`default_patterns`.
    config : RallyConfig, optional
    progress : callable, optional
        ``progress(done, total)`` in balls played.
    """
    from dataclasses import replace

    config = config or RallyConfig()
    if target is not None:
        config = replace(config, target=tuple(float(v) for v in target))
    game = Rally(patterns if patterns is not None else default_patterns(), config)
    try:
        return game.play(balls, seed=seed, progress=progress)
    finally:
        game.close()
