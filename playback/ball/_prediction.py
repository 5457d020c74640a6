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
  polynomials to the post-bounce observations only (here anchored to the phase-I bounce, outliers
  repaired (:func:`despiked`) and rejected by their studentized residuals (:func:`_inliers`); a predicted
  bounce on the table past the plane answers at the bounce).
* :class:`PlanePredictor` (Algorithm 1 of *SpikePingpong: High-Frequency Spike Vision-based Robot
  Learning for Precise Striking in Table Tennis Game*, 2025): the EMA-filtered state projected
  ballistically (gravity only, constant horizontal velocity) onto the hitting plane, with the rebound of
  equations (1)-(2) when the ball meets the table first.
* :class:`~playback.ball.DragAwarePredictor` (:mod:`playback.ball._dragaware`): a robust
  nonlinear least-squares fit of the full flight model (gravity, quadratic drag, Magnus force with
  the spin as unknown) integrated through the table bounce model to the plane, with uncertainty,
  learning the ball parameters flight by flight.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ._despike import repair_spikes
from ._flight import DEFAULT_BALL, TABLE_LENGTH, TABLE_WIDTH, BallParams
from ._tracking import BOUNCE_Z_MAX, EMAFilter, bounce_at_end, detect_bounce
from ._trajfit import CHI3_MEDIAN, REJECT, SIGMA_FLOOR

HIT_X = -0.30
"""Default hitting plane x (m), table frame."""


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
    cov : ndarray, shape (3, 3)
        Covariance (m^2) of ``p_hit``, table frame (zero along x: the plane fixes it); NaN where the
        method gives none.
    t_sd : float
        Standard deviation (s) of ``t_hit`` (NaN where the method gives none).
    """

    t_hit: float
    p_hit: np.ndarray
    v_hit: np.ndarray
    w_hit: np.ndarray
    phase: int
    t_made: float
    cov: np.ndarray = field(default_factory=lambda: np.full((3, 3), np.nan))
    t_sd: float = np.nan


def _poly_hit(coef_x, coef_y, coef_z, t_ref, hit_x, t_min, clamp: bool = False):
    """Where polynomials in ``(t - t_ref)`` (highest power first) reach ``x = hit_x`` moving to -x, from
    ``t_min`` (s) on. When they reach it only before ``t_min`` (the bounce: the predicted bounce has passed
    the plane) and ``clamp``, the answer is their state at ``t_min`` with x on the plane, the limit the
    crossing goes to as the bounce reaches the plane (not None: the answer moves on continuously).
    ``(t, p (3,), v (3,))`` or None."""
    cx = np.array(coef_x, dtype=float)
    cx[-1] -= hit_x
    roots = np.roots(cx) if len(cx) > 1 else np.array([])
    roots = roots[np.isreal(roots)].real
    dx = np.polyder(np.asarray(coef_x))
    roots = [r for r in roots if np.polyval(dx, r) < 0]
    if not roots:
        return None
    after = [r for r in roots if r + t_ref >= t_min]
    if not after and not clamp:
        return None
    s = min(after) if after else t_min - t_ref
    p = np.array([hit_x, np.polyval(coef_y, s), np.polyval(coef_z, s)])
    v = np.array([np.polyval(np.polyder(c), s) if len(c) > 1 else 0.0 for c in (coef_x, coef_y, coef_z)])
    return t_ref + s, p, v


def pre_bounce(t, p, kb, z_max: float = BOUNCE_Z_MAX):
    """Observations before the bounce: cut at ``kb`` (detected bounce) or, with no bounce detected
    yet, drop a trailing low observation and the rising one after it (:func:`bounce_at_end`: the
    bounce may be just behind them)."""
    if kb is not None:
        return t[:kb - 1], p[:kb - 1]
    if len(p) >= 2 and bounce_at_end(p[:, 2], z_max, x_low=p[-2, 0]):
        return t[:-2], p[:-2]
    return t, p


def held(predictor, t: np.ndarray, p: np.ndarray, t_now: float, hp: HitPrediction | None) -> HitPrediction | None:
    """``hp``, or while a method cannot answer (a fit that fails on the newest observations), its last
    answer on the same flight (same first observation) re-issued at ``t_now``: once a method has
    answered on a flight it answers on every sample. Kept in ``predictor._held``."""
    key = (float(t[0]), *map(float, p[0])) if len(t) else None
    if hp is not None:
        predictor._held = (key, hp)
        return hp
    last = getattr(predictor, "_held", None)
    if last is None or last[0] != key:
        return None
    return replace(last[1], t_made=float(t_now))


def _leverage(V, keep, P=None):
    """Leverage (K,) of each row of the design ``V (K, m)`` in the least-squares fit of its ``keep`` rows
    (and the prior rows ``P (k, m)``, in the same units): ``v^T G v``, ``G`` the inverse normal matrix,
    as the fit's own ``h`` of the kept rows and the prediction's variance factor of the others."""
    A = V[keep].T @ V[keep] + (0.0 if P is None else P.T @ P)
    return np.einsum("km,mn,kn->k", V, np.linalg.pinv(A), V)


def _inliers(s, p, fit, designs, P=None, min_points: int = 5, reject: float = REJECT, floor: float = SIGMA_FLOOR):
    """Mask (K,) of the observations ``p (K, 3)`` at ``s (K,)`` whose residual from a first fit
    ``fit(s, p, None) -> [coef_x, coef_y, coef_z]`` (polynomials in s), studentized by its leverage, is
    within ``reject`` robust standard deviations (median norm / 1.538, at least ``floor`` m): the outlier
    rejection of the polynomial predictors. ``designs``: the powers of ``s`` of each axis' polynomial (e.g.
    ``(2, 2, 3)`` for lines in x, y and a quadratic in z), ``P`` the prior rows (k, powers) of every axis
    in the units of the observations' rows. Each axis' residual of a kept observation is divided by
    ``sqrt(1 - h)``, of a left-out one by ``sqrt(1 + h)`` (``h`` its leverage, :func:`_leverage`): the
    newest sample of a short segment pulls the fit towards itself and hides most of its own residual,
    studentized it is judged on the noise's scale like the others. From ``min_points`` observations on."""
    keep = np.ones(len(s), dtype=bool)
    if len(s) < min_points:
        return keep
    V = {m: np.vander(s, m) for m in set(designs)}
    for _ in range(2):                      # twice: the first fit's residuals are inflated by the outliers
        coef = fit(s[keep], p[keep], None)
        res = np.column_stack([np.polyval(c, s) for c in coef]) - p
        lev = {m: np.clip(_leverage(V[m], keep, P), 0.0, 0.99) for m in V}
        div = np.column_stack([np.where(keep, 1 - lev[m], 1 + lev[m]) for m in designs])
        r = np.sqrt(np.sum(res * res / div, axis=1))
        keep = r <= reject * max(np.median(r[keep]) / CHI3_MEDIAN, floor)
    return keep


def despiked(t: np.ndarray, p: np.ndarray):
    """The observations ``t (K,)``, ``p (K, 3)`` with isolated outliers repaired (:func:`repair_spikes`) and a
    flagged newest one (above ``BOUNCE_Z_MAX``) left out: its repair is an extrapolation with the most
    leverage of all, whose error moves a fit or the EMA filter's velocity (its own error over one frame,
    times alpha) more than the sample left out does. Returns ``(t, p)`` (K or K - 1 rows)."""
    p, flagged = repair_spikes(t, p)
    if len(t) and flagged[-1] and p[-1, 2] > BOUNCE_Z_MAX:
        return t[:-1], p[:-1]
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
        keep = _inliers(s, p, lambda s_, p_, _: [np.polyfit(s_, p_[:, 0], 1), np.polyfit(s_, p_[:, 1], 1),
                                                 np.polyfit(s_, p_[:, 2], 2)], (2, 2, 3))
        return np.polyfit(s[keep], p[keep, 0], 1), np.polyfit(s[keep], p[keep, 1], 1), \
            np.polyfit(s[keep], p[keep, 2], 2)

    def _bounce(self, t1, p1):
        """Phase I: ``(t_b, p_b (3,), v_out (3,))`` of the bounce the pre-bounce fit predicts, or None."""
        r = self.params.radius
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
        return t_ref + sb, pb, self._k * vb

    def _phase2(self, t2, p2, bounce):
        """Phase II polynomials in ``t - t_b``: x, y linear and z with gravity's fixed curvature,
        anchored to the phase-I bounce (point and velocity as priors) when there is one."""
        g = -self.params.gravity[2]
        if bounce is None:
            t_b, pb, vo, prior_w = t2[0], p2[0], np.zeros(3), 0.0
        else:
            (t_b, pb, vo), prior_w = bounce, 1.0
        s = t2 - t_b
        y = p2.copy()
        y[:, 2] += 0.5 * g * s * s                                  # gravity's known part
        noise, sd_p, sd_v = 0.002, 0.005, 0.5
        P = prior_w * np.diag([1 / sd_p, 1 / sd_v])

        def solve(s_, y_, w):
            rows = np.column_stack([np.ones_like(s_), s_]) / noise * (w[:, None] if w is not None else 1.0)
            A_ = np.vstack([rows, P])
            b_ = np.vstack([y_ / noise * (w[:, None] if w is not None else 1.0),
                            P @ np.vstack([pb, vo])])
            return list(np.linalg.lstsq(A_, b_, rcond=None)[0].T[:, ::-1])     # per axis [v, p0]

        # the prior rows in the observations' units, columns in np.vander's order (s, 1)
        keep = _inliers(s, y, solve, (2, 2, 2), (P * noise)[:, ::-1], 5)
        c = solve(s[keep], y[keep], None)
        cz = np.array([-g / 2, c[2][0], c[2][1]])
        return c[0], c[1], cz, t_b

    def predict(self, t: np.ndarray, p: np.ndarray, t_now: float) -> HitPrediction | None:
        """Predict the hit from observations ``t (K,)``, ``p (K, 3)`` available at ``t_now`` (:func:`held`)."""
        return held(self, t, p, t_now, self._predict(t, p, t_now))

    def _predict(self, t, p, t_now):
        g = -self.params.gravity[2]
        r = self.params.radius
        t, p = despiked(t, p)
        kb = detect_bounce(t, p)
        t1, p1 = pre_bounce(t, p, kb)
        bounce = self._bounce(t1, p1) if len(t1) >= self.min_points else None
        if kb is not None and len(t) - kb >= 3 and (bounce is not None or len(t) - kb >= self.min_points):
            cx, cy, cz, t_ref = self._phase2(t[kb:], p[kb:], bounce)         # phase II
            # at the bounce when its line meets the plane before it, the bounce (phase I's, else the first
            # observation after it) on the table
            hit = _poly_hit(cx, cy, cz, t_ref, self.hit_x, t_ref, bounce is None or _over_table(*bounce[1][:2]))
            phase = 2
        else:                                                           # phase I
            if bounce is None:
                return None
            t_b, pb, vo = bounce
            # post-bounce polynomials in (t - t_b): x = pb + vo s, z = r + vo_z s - g/2 s^2
            hit = _poly_hit([vo[0], pb[0]], [vo[1], pb[1]], [-g / 2, vo[2], r], t_b, self.hit_x, t_b,
                            _over_table(pb[0], pb[1]))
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
    gate : float or None
        Outlier gate (m) of the default EMA filter (see :class:`EMAFilter`; off by default).
    robust_gate : float or None
        Robust gate (robust standard deviations of the recent innovations) of the default EMA filter; off by
        default: on clean flights it ignores good observations too (the median error 200 ms before the
        crossing went from 51.8 to 57.3 mm on 30 flights), and behind the repair it never fired on outliers.
    velocity_frames : int
        Frames of the default EMA filter's velocity observation (:class:`EMAFilter`): 6, a quadratic's slope at
        the newest frame, not the paper's difference of the last two (2), whose noise moved the prediction by
        the weight of one frame's noise (an outlier left out or repaired moved it as much).

    Isolated outliers are repaired before the filter (:func:`despiked`); a flagged newest observation is
    left out (above ``BOUNCE_Z_MAX``). When the first rebound comes only after the plane the answer is the
    rebound (:meth:`hittable`), not None.

    While the EMA filter restarts after the bounce (3 observations) the prediction is made from its
    last state before the bounce, so the method answers on every sample once it has answered.
    """

    def __init__(self, hit_x: float = HIT_X, restitution: float = DEFAULT_BALL.table_restitution,
                 ema: EMAFilter | None = None, params: BallParams = DEFAULT_BALL, gate: float | None = None,
                 robust_gate: float | None = None, velocity_frames: int = 6):
        self.velocity_frames = velocity_frames
        self.gate = gate
        self.robust_gate = robust_gate
        self.hit_x = hit_x
        self.restitution = restitution
        self.ema = ema
        self.params = params

    def hittable(self, p0: np.ndarray, v0: np.ndarray, t_current: float, require_bounce: bool = True):
        """Algorithm 1 with rebounds: ``(p_hit (3,), v_hit (3,), t_arrival)`` or None (not hittable).

        The crossing counted is the one after the bounce: when the first rebound over the table comes only
        after the plane (``require_bounce``), the answer is the rebound with x on the plane, the limit the
        crossing goes to as the rebound reaches the plane (not None: the answer moves on continuously as the
        predicted bounce passes the plane)."""
        g = -self.params.gravity[2]
        r = self.params.radius
        if abs(v0[0]) < 1e-6:
            return None                                     # moving parallel to the plane
        t_hit = (self.hit_x - p0[0]) / v0[0]
        if t_hit < 0 and (not require_bounce or v0[0] > 0):
            return None                                     # already passed the plane, or moving away from it
        p, v, t = np.array(p0, float), np.array(v0, float), 0.0
        bounced = False
        for _ in range(2):                                  # up to two rebounds before the plane
            disc = v[2] ** 2 + 2 * g * (p[2] - r)
            if disc < 0:
                break
            s_rb = (v[2] + np.sqrt(disc)) / g               # z + vz s - g/2 s^2 = r
            x_rb, y_rb = p[0] + v[0] * s_rb, p[1] + v[1] * s_rb
            late = t + s_rb >= t_hit                        # the rebound only after the plane
            if not ((not late or require_bounce and not bounced) and _over_table(x_rb, y_rb)):
                break
            vz_in = -np.sqrt(disc)                          # equation (1)
            p = np.array([x_rb, y_rb, r])
            v[2] = -self.restitution * vz_in                # equation (2)
            t += s_rb
            bounced = True
            if late:
                return np.array([self.hit_x, y_rb, r]), v, t_current + t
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
        """Predict the hit from observations ``t (K,)``, ``p (K, 3)`` available at ``t_now`` (:func:`held`)."""
        return held(self, t, p, t_now, self._predict(t, p, t_now))

    def _predict(self, t, p, t_now):
        t, p = despiked(t, p)
        ema = self.ema if self.ema is not None else EMAFilter(gravity=self.params.gravity, gate=self.gate,
                                                              robust_gate=self.robust_gate,
                                                              velocity_frames=self.velocity_frames)
        ph, vh = ema.run(t, p)
        ready = np.flatnonzero(np.isfinite(ph).all(axis=1))
        if not len(ready):
            return None
        k = ready[-1]                       # while the filter restarts after the bounce: its last state
        kb = detect_bounce(t, p)
        phase = 2 if kb is not None and k >= kb else 1
        res = self.hittable(ph[k], vh[k], t[k], require_bounce=phase == 1)
        if res is None:
            return None
        return HitPrediction(float(res[2]), res[0], res[1], np.full(3, np.nan), phase, float(t_now))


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
