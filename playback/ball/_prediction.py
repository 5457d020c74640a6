"""Hitting-point and hitting-time prediction from the ball observations available so far.

Table frame as in :mod:`playback.ball`. The hitting point is where the incoming ball, after its
bounce on the player's court, crosses the hitting plane ``x = hit_x`` (default -0.30 m, the
hitting area of the default session) while moving towards the player. Every predictor has
``predict(t, p, t_now) -> HitPrediction or None`` taking all detected observations available at
``t_now`` (times ``t (K,)``, positions ``p (K, 3)``); calling it again as observations arrive gives
the updated prediction. Three methods:

* :class:`TwoPhasePredictor` (Li, Wu, Lou, Kühnlenz & Ravn (2012), *Ping-Pong Robotics with
  High-Speed Vision System*): phase I fits ``x, y`` linear and ``z`` quadratic in time to the
  pre-bounce observations and carries them through the bounce with velocity ratios
  ``K = (Kx, Ky, Kz)`` (``fit`` learns them from example bounces); phase II re-fits the same
  polynomials to the post-bounce observations only.
* :class:`PlanePredictor` (Algorithm 1 of *SpikePingpong: High-Frequency Spike Vision-based Robot
  Learning for Precise Striking in Table Tennis Game*, 2025): the EMA-filtered state projected
  ballistically (gravity only, constant horizontal velocity) onto the hitting plane, with the rebound of
  equations (1)-(2) when the ball meets the table first.
* :class:`DragAwarePredictor`: a nonlinear least-squares fit of the full flight model (gravity,
  quadratic drag, Magnus force with the spin as unknown) to the recent observations, integrated
  through the table bounce model to the plane; after the bounce it re-fits to the post-bounce
  observations with the spin carried through the bounce as a prior.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mocap.base.rotations import cross

from ._flight import DEFAULT_BALL, TABLE_LENGTH, TABLE_WIDTH, BallParams, hermite
from ._fly import fly, integrate_free
from ._tracking import BOUNCE_Z_MAX, EMAFilter, bounce_at_end, detect_bounce

HIT_X = -0.30
"""Default hitting plane x (m), table frame."""
_UP = np.array([0.0, 0.0, 1.0])


@dataclass
class HitPrediction:
    """A predicted hit.

    Attributes
    ----------
    t_hit : float
        Predicted time (s) the ball reaches the hitting plane.
    p_hit, v_hit : ndarray, shape (3,)
        Predicted ball-centre position (m) and velocity (m/s) there, table frame.
    w_hit : ndarray, shape (3,)
        Predicted spin (rad/s), table frame (NaN where the method has no spin).
    phase : int
        1 = predicted before the bounce was observed, 2 = after.
    t_made : float
        Time (s) the prediction was made.
    """

    t_hit: float
    p_hit: np.ndarray
    v_hit: np.ndarray
    w_hit: np.ndarray
    phase: int
    t_made: float


def _poly_hit(coef_x, coef_y, coef_z, t_ref, hit_x, t_min):
    """Where polynomials in ``(t - t_ref)`` (highest power first) reach ``x = hit_x`` moving to -x."""
    cx = np.array(coef_x, dtype=float)
    cx[-1] -= hit_x
    roots = np.roots(cx) if len(cx) > 1 else np.array([])
    roots = roots[np.isreal(roots)].real
    dx = np.polyder(np.asarray(coef_x))
    roots = [r for r in roots if r + t_ref >= t_min and np.polyval(dx, r) < 0]
    if not roots:
        return None
    s = min(roots)
    p = np.array([hit_x, np.polyval(coef_y, s), np.polyval(coef_z, s)])
    v = np.array([np.polyval(np.polyder(c), s) if len(c) > 1 else 0.0 for c in (coef_x, coef_y, coef_z)])
    return t_ref + s, p, v


def _pre_bounce(t, p, kb, z_max: float = BOUNCE_Z_MAX):
    """Observations before the bounce: cut at ``kb`` (detected bounce) or, with no bounce detected
    yet, drop a trailing low observation and the rising one after it (:func:`bounce_at_end`: the
    bounce may be just behind them)."""
    if kb is not None:
        return t[:kb - 1], p[:kb - 1]
    if bounce_at_end(p[:, 2], z_max):
        return t[:-2], p[:-2]
    return t, p


def _over_table(x, y):
    return 0 <= x <= TABLE_LENGTH and abs(y) <= TABLE_WIDTH / 2


class TwoPhasePredictor:
    """The two-phase polynomial prediction of Li et al. (2012) with a bounce model.

    Parameters
    ----------
    hit_x : float
        Hitting plane (m).
    k_bounce : (float, float, float)
        Velocity ratios after/before the bounce in x, y, z (``Kz < 0``); replaced by ``fit``.
    min_points : int
        Observations needed before a phase's fit is made.
    window : float or None
        Use only the last ``window`` seconds of each phase's observations (None: all).
    params : BallParams
        Gravity and ball radius.
    """

    def __init__(self, hit_x: float = HIT_X, k_bounce=(0.75, 0.75, -0.89), min_points: int = 6,
                 window: float | None = None, params: BallParams = DEFAULT_BALL):
        self.hit_x = hit_x
        self.k_bounce = k_bounce
        self.min_points = min_points
        self.window = window
        self.params = params

    def fit(self, v_in: np.ndarray, v_out: np.ndarray) -> "TwoPhasePredictor":
        """Learn the bounce ratios ``k_`` (3,) by least squares from example bounces.

        Parameters
        ----------
        v_in, v_out : ndarray, shape (B, 3)
            Velocities just before and after table bounces (m/s), table frame (e.g. from
            ``Flight.bounces``).
        """
        v_in, v_out = np.asarray(v_in, float), np.asarray(v_out, float)
        self.k_ = np.sum(v_in * v_out, axis=0) / np.maximum(np.sum(v_in * v_in, axis=0), 1e-12)
        return self

    @property
    def _k(self):
        return np.asarray(getattr(self, "k_", self.k_bounce), dtype=float)

    def _polyfit(self, t, p, t_ref):
        if self.window is not None:
            keep = t >= t[-1] - self.window
            t, p = t[keep], p[keep]
        s = t - t_ref
        return np.polyfit(s, p[:, 0], 1), np.polyfit(s, p[:, 1], 1), np.polyfit(s, p[:, 2], 2)

    def predict(self, t: np.ndarray, p: np.ndarray, t_now: float) -> HitPrediction | None:
        """Predict the hit from observations ``t (K,)``, ``p (K, 3)`` available at ``t_now``."""
        g = -self.params.gravity[2]
        r = self.params.radius
        kb = detect_bounce(t, p)
        if kb is not None and len(t) - kb >= self.min_points:          # phase II
            t2, p2 = t[kb:], p[kb:]
            t_ref = t2[-1]
            cx, cy, cz = self._polyfit(t2, p2, t_ref)
            hit = _poly_hit(cx, cy, cz, t_ref, self.hit_x, t_ref - 1.0)
            phase = 2
        else:                                                           # phase I
            t1, p1 = _pre_bounce(t, p, kb)
            if len(t1) < self.min_points:
                return None
            t_ref = t1[-1]
            cx, cy, cz = self._polyfit(t1, p1, t_ref)
            cz_r = cz.copy()
            cz_r[-1] -= r
            roots = np.roots(cz_r)
            roots = roots[np.isreal(roots)].real
            roots = roots[roots > -0.05]
            if not len(roots):
                return None
            sb = roots.max()                                            # the descending crossing
            pb = np.array([np.polyval(cx, sb), np.polyval(cy, sb), r])
            vb = np.array([cx[0], cy[0], 2 * cz[0] * sb + cz[1]])
            k = self._k
            vo = k * vb
            # post-bounce polynomials in (t - t_ref): x = pb + vo (s - sb), z = r + vo_z (s - sb) - g/2 (s - sb)^2
            cx2 = np.array([vo[0], pb[0] - vo[0] * sb])
            cy2 = np.array([vo[1], pb[1] - vo[1] * sb])
            cz2 = np.array([-g / 2, vo[2] + g * sb, r - vo[2] * sb - g / 2 * sb * sb])
            hit = _poly_hit(cx2, cy2, cz2, t_ref, self.hit_x, t_ref + sb)
            phase = 1
        if hit is None:
            return None
        t_hit, p_hit, v_hit = hit
        return HitPrediction(float(t_hit), p_hit, v_hit, np.full(3, np.nan), phase, float(t_now))


class PlanePredictor:
    """Algorithm 1 of SpikePingpong (2025) on the hitting plane, from the EMA-filtered state.

    The state is propagated with gravity only and constant horizontal velocity; if the ball
    reaches the table (centre height r) over the table before the plane, the rebound of
    equations (1)-(2) (``v_z,out = -e v_z,in``) is applied, and again for a second rebound.

    Parameters
    ----------
    hit_x : float
    restitution : float
        ``e`` of equation (2).
    ema : EMAFilter, optional
    params : BallParams
    """

    def __init__(self, hit_x: float = HIT_X, restitution: float = DEFAULT_BALL.table_restitution,
                 ema: EMAFilter | None = None, params: BallParams = DEFAULT_BALL):
        self.hit_x = hit_x
        self.restitution = restitution
        self.ema = ema
        self.params = params

    def hittable(self, p0: np.ndarray, v0: np.ndarray, t_current: float, require_bounce: bool = True):
        """Algorithm 1 with rebounds: ``(p_hit (3,), v_hit (3,), t_arrival)`` or None (not hittable)."""
        g = -self.params.gravity[2]
        r = self.params.radius
        if abs(v0[0]) < 1e-6:
            return None                                     # moving parallel to the plane
        t_hit = (self.hit_x - p0[0]) / v0[0]
        if t_hit < 0:
            return None                                     # already passed the plane
        p, v, t = np.array(p0, float), np.array(v0, float), 0.0
        bounced = False
        for _ in range(2):                                  # up to two rebounds before the plane
            disc = v[2] ** 2 + 2 * g * (p[2] - r)
            if disc < 0:
                break
            s_rb = (v[2] + np.sqrt(disc)) / g               # z + vz s - g/2 s^2 = r
            x_rb, y_rb = p[0] + v[0] * s_rb, p[1] + v[1] * s_rb
            if not (t + s_rb < t_hit and _over_table(x_rb, y_rb)):
                break
            vz_in = -np.sqrt(disc)                          # equation (1)
            p = np.array([x_rb, y_rb, r])
            v[2] = -self.restitution * vz_in                # equation (2)
            t += s_rb
            bounced = True
        if require_bounce and not bounced:
            return None
        s = t_hit - t
        z = p[2] + v[2] * s - 0.5 * g * s * s
        if z < r:
            return None                                     # below the table at the plane
        p_hit = np.array([self.hit_x, p[1] + v[1] * s, z])
        v_hit = np.array([v[0], v[1], v[2] - g * s])
        return p_hit, v_hit, t_current + t_hit

    def predict(self, t: np.ndarray, p: np.ndarray, t_now: float) -> HitPrediction | None:
        """Predict the hit from observations ``t (K,)``, ``p (K, 3)`` available at ``t_now``."""
        ema = self.ema if self.ema is not None else EMAFilter(gravity=self.params.gravity)
        ph, vh = ema.run(t, p)
        if not len(t) or not np.isfinite(ph[-1]).all():
            return None
        phase = 2 if detect_bounce(t, p) is not None else 1
        res = self.hittable(ph[-1], vh[-1], t[-1], require_bounce=phase == 1)
        if res is None:
            return None
        return HitPrediction(float(res[2]), res[0], res[1], np.full(3, np.nan), phase, float(t_now))


class DragAwarePredictor:
    """Least-squares fit of the full flight model (drag, Magnus, bounce) to the observations.

    Unknowns: ball position, velocity and spin at the first observation of the fitting window
    (9 parameters); Gauss-Newton with a finite-difference Jacobian (the 10 perturbed flights are
    integrated together), a weak zero-mean prior on the spin (``spin_sd``; ``axial_spin_sd`` along the
    velocity) before the bounce and,
    after the bounce, a prior equal to the pre-bounce spin carried through the bounce model
    (``post_spin_sd``). The fitted state is integrated forward through the table bounce to the plane.

    Parameters
    ----------
    hit_x : float
    params : BallParams
        The flight model used for fitting and prediction.
    window : float
        Length (s) of the fitting window (the last ``window`` seconds of the current phase).
    dt : float
        RK4 step (s) of the fit and the prediction.
    noise : float
        Observation standard deviation (m) used to weigh the priors.
    spin_sd, post_spin_sd : float
        Prior standard deviations of the spin (rad/s) before / after the bounce.
    axial_spin_sd : float
        Prior standard deviation (rad/s) of the pre-bounce spin component along the velocity
        (unobservable in flight, but it deflects the ball sideways at the bounce).
    iterations : int
        Gauss-Newton iterations.
    min_points : int
    """

    def __init__(self, hit_x: float = HIT_X, params: BallParams = DEFAULT_BALL, window: float = 0.30,
                 dt: float = 0.04, noise: float = 0.002, spin_sd: float = 150.0, post_spin_sd: float = 30.0,
                 axial_spin_sd: float = 10.0, iterations: int = 4, min_points: int = 6):
        self.hit_x = hit_x
        self.axial_spin_sd = axial_spin_sd
        self.params = params
        self.window = window
        self.dt = dt
        self.noise = noise
        self.spin_sd = spin_sd
        self.post_spin_sd = post_spin_sd
        self.iterations = iterations
        self.min_points = min_points
        self._cache = {}

    def _model(self, theta, t_obs, t0):
        """Positions (M, K, 3) at ``t_obs`` for M parameter vectors ``theta (M, 9)`` at ``t0``."""
        span = t_obs[-1] - t0
        steps = max(1, int(np.ceil(span / self.dt)))
        h = span / steps if span > 0 else self.dt
        P, V = integrate_free(theta[:, :3], theta[:, 3:6], theta[:, 6:9], h, steps, self.params)
        s = (t_obs - t0) / h
        k = np.clip(np.floor(s).astype(int), 0, steps - 1)
        frac = (s - k)[None, :, None]
        pos, _ = hermite(P[:, k], V[:, k], P[:, k + 1], V[:, k + 1], h, frac)
        return pos

    def _warm_start(self, t0: float):
        """The previous fit's state ``theta (9,)`` carried in free flight to ``t0``, or None.

        Successive predictions fit overlapping windows, so Gauss-Newton started there needs fewer
        iterations (it stops once a step is below 1 um, 1 um/s). A state of the other phase (across
        the bounce) is rejected by the caller's distance test against the polynomial start.
        """
        warm = getattr(self, "_warm", None)
        if warm is None or abs(t0 - warm[0]) > self.window:
            return None
        theta = warm[1].copy()
        span = t0 - warm[0]
        if span != 0:
            steps = max(1, int(np.ceil(abs(span) / self.dt)))
            P, V = integrate_free(theta[None, :3], theta[None, 3:6], theta[None, 6:9], span / steps, steps,
                                  self.params)
            theta[:3], theta[3:6] = P[0, -1], V[0, -1]
        return theta

    def fit_state(self, t: np.ndarray, p: np.ndarray, spin_prior=None, spin_sd: float | None = None):
        """Fit ``theta = [p, v, w]`` (9,) at ``t[0]`` to observations ``t (K,)``, ``p (K, 3)``.

        Returns
        -------
        theta : ndarray, shape (9,)
        rms : float
            RMS residual (m).
        """
        theta = self._fit(t, p, spin_prior, spin_sd)
        pos = self._model(theta[None], t, t[0])[0]
        return theta, float(np.sqrt(np.mean((pos - p) ** 2)))

    def _fit(self, t: np.ndarray, p: np.ndarray, spin_prior=None, spin_sd: float | None = None) -> np.ndarray:
        """:meth:`fit_state`'s ``theta`` (9,) without the residual (the predictions do not use it)."""
        t0 = t[0]
        s = t - t0
        order = 2 if len(t) >= 4 else 1
        coef = np.polyfit(s, p, order)
        p0, v0 = coef[-1], coef[-2]
        prior = np.zeros(3) if spin_prior is None else np.asarray(spin_prior, float)
        sd = self.spin_sd if spin_sd is None else spin_sd
        theta = np.concatenate([p0, v0, prior])
        warm = self._warm_start(t0)
        if warm is not None and np.linalg.norm(warm[:3] - p0) < 0.01 and np.linalg.norm(warm[3:6] - v0) < 0.3:
            theta = warm                    # the previous fit carried to this window's start
        scale = np.array([1e-4] * 3 + [1e-3] * 3 + [1.0] * 3)
        # prior on the spin in a basis aligned with the velocity: the component along v has no
        # Magnus effect in flight and is held by the tighter axial prior
        e1 = v0 / max(np.linalg.norm(v0), 1e-9)
        e2 = cross(e1, _UP)
        e2 = e2 / np.linalg.norm(e2) if np.linalg.norm(e2) > 1e-9 else np.array([0.0, 1.0, 0.0])
        basis = np.stack([e1, e2, cross(e1, e2)])
        axial = self.axial_spin_sd if spin_prior is None else sd
        prior_weight = self.noise * np.diag([1 / axial, 1 / sd, 1 / sd]) @ basis
        for _ in range(self.iterations):
            thetas = np.vstack([theta, theta + np.diag(scale)])
            pos = self._model(thetas, t, t0)
            r0 = (pos[0] - p).ravel()
            J = ((pos[1:] - pos[0]).reshape(9, -1) / scale[:, None]).T           # (3K, 9)
            prior_residual = prior_weight @ (theta[6:] - prior)
            prior_jacobian = np.zeros((3, 9))
            prior_jacobian[:, 6:] = prior_weight
            A = np.vstack([J, prior_jacobian])
            b = np.concatenate([r0, prior_residual])
            step, *_ = np.linalg.lstsq(A, b, rcond=None)
            theta = theta - step
            if np.abs(step[:6]).max() < 1e-6:
                break
        self._warm = (t0, theta.copy())
        return theta

    def _forward(self, theta, t0, phase):
        """Integrate ``theta`` from ``t0`` (through the bounce in phase 1) to the plane: (t, p, v, w) or None."""
        p0, v0, w0 = theta[None, :3], theta[None, 3:6], theta[None, 6:9]
        fl = fly(p0, v0, w0, 2.0, dt=self.dt, params=self.params, t0=t0, net=False, stop_x=self.hit_x - 0.05)
        if phase == 1:
            tb, _ = fl.first_bounce(x_max=1.37)
            if np.isnan(tb[0]):
                return None
            after = tb
        else:
            after = np.array([t0])
        tc, pc, vc = fl.crossing(self.hit_x, after=after)
        if np.isnan(tc[0]):
            return None
        return tc[0], pc[0], vc[0], fl.w[0, -1]

    def predict(self, t: np.ndarray, p: np.ndarray, t_now: float) -> HitPrediction | None:
        """Predict the hit from observations ``t (K,)``, ``p (K, 3)`` available at ``t_now``."""
        kb = detect_bounce(t, p)
        pre_t, pre_p = _pre_bounce(t, p, kb)
        if kb is not None and len(t) - kb >= self.min_points:
            spin_prior = None
            key = (len(pre_t), float(pre_t[-1]) if len(pre_t) else None)
            if len(pre_t) >= self.min_points:
                if key not in self._cache:
                    keep = pre_t >= pre_t[-1] - self.window
                    theta = self._fit(pre_t[keep], pre_p[keep])
                    fl = fly(theta[None, :3], theta[None, 3:6], theta[None, 6:9], 1.0, dt=self.dt,
                             params=self.params, t0=pre_t[keep][0], net=False, until_bounce=True)
                    self._cache = {key: fl.w[0, -1]}
                spin_prior = self._cache[key]
            t2, p2 = t[kb:], p[kb:]
            keep = t2 >= t2[-1] - self.window
            theta = self._fit(t2[keep], p2[keep], spin_prior=spin_prior,
                              spin_sd=self.post_spin_sd if spin_prior is not None else None)
            res = self._forward(theta, t2[keep][0], 2)
            phase = 2
        else:
            if len(pre_t) < self.min_points:
                return None
            keep = pre_t >= pre_t[-1] - self.window
            theta = self._fit(pre_t[keep], pre_p[keep])
            res = self._forward(theta, pre_t[keep][0], 1)
            phase = 1
        if res is None:
            return None
        t_hit, p_hit, v_hit, w_hit = res
        return HitPrediction(float(t_hit), p_hit, v_hit, w_hit, phase, float(t_now))


def prediction_history(predictor, t_obs: np.ndarray, p_obs: np.ndarray, available: np.ndarray,
                       times: np.ndarray) -> list:
    """Predictions made at each of ``times`` (s) from the observations available then.

    Parameters
    ----------
    predictor : object with ``predict(t, p, t_now)``
    t_obs : ndarray, shape (K,)
        Exposure times of detected observations.
    p_obs : ndarray, shape (K, 3)
    available : ndarray, shape (K,)
        Availability times (s).
    times : ndarray, shape (M,)
        Decision times.

    Returns
    -------
    list of HitPrediction or None, length M
    """
    out = []
    for tn in times:
        m = available <= tn
        out.append(predictor.predict(t_obs[m], p_obs[m], float(tn)) if m.sum() >= 3 else None)
    return out
