"""The drag-aware hitting-point predictor: a robust fit of the full flight model, uncertainty at the
plane, and ball parameters learned flight by flight (:meth:`DragAwarePredictor.partial_fit`).

Table frame, SI units as in :mod:`playback.ball`; the predictor interface of
:mod:`playback.ball._prediction` (``predict(t, p, t_now) -> HitPrediction | None``).
"""
from __future__ import annotations

import numpy as np

from ._ballfit import PRIOR_SD, BallFit, combine_estimates, estimate_flight
from ._calibration import Calibration, local_crossing
from ._flight import DEFAULT_BALL, NET_X, BallParams
from ._fly import integrate_free, plane_crossings
from ._prediction import HIT_X, HitPrediction, pre_bounce, held
from ._tracking import detect_bounce
from ._trajfit import SegmentFit, fit_segment, initial_state, segment_positions

_STEPS = np.array([1e-4] * 3 + [1e-3] * 3 + [1.0] * 3)
"""Finite-difference steps of the state ``[p, v, w]`` for the plane Jacobian."""
_DIAG = np.arange(9)
_LEADS = (0.25, 0.20, 0.15, 0.10, 0.07, 0.05, 0.03)
_AFTER_BOUNCE = (0.03, 0.04, 0.06)
"""Lead times (s) before the crossing and times after the bounce of the calibration replays."""


def _absolute_sd(params: BallParams, sd: dict = PRIOR_SD) -> dict:
    """Standard deviations ``sd`` (default :data:`PRIOR_SD`) in absolute units for ``params``."""
    return {"drag_coefficient": sd["drag_coefficient"] * params.drag_coefficient,
            "magnus_coefficient": sd["magnus_coefficient"] * params.magnus_coefficient,
            "table_restitution": sd["table_restitution"], "table_friction": sd["table_friction"]}


def _at_bounce(tc, pc, vc, wc, b, hit_x: float) -> None:
    """Where :func:`playback.ball._fly.plane_crossings` found the receiver's bounce ``b`` only past the plane
    ``x = hit_x`` (no crossing after it: ``tc`` NaN), the bounce with x on the plane, in place: the limit the
    crossing goes to as the bounce reaches the plane, so the answer moves on continuously as the predicted
    bounce passes it instead of flipping to None. ``tc (N,)``, ``pc, vc, wc (N, 3)``."""
    back = np.isnan(tc) & np.isfinite(b["t"]) & (b["p"][:, 0] < hit_x)
    tc[back] = b["t"][back]
    pc[back] = b["p"][back]
    pc[back, 0] = hit_x
    vc[back] = b["v_out"][back]
    wc[back] = b["w_out"][back]


class DragAwarePredictor:
    """Least-squares fit of the full flight model (drag, Magnus, bounce) to the observations.

    Unknowns: ball position, velocity and spin at the first observation of the fitting window
    (9 parameters); robust Gauss-Newton (:func:`playback.ball._trajfit.fit_segment`: outliers
    rejected), a weak zero-mean prior on the spin (``spin_sd``; ``axial_spin_sd`` along the
    velocity) before the bounce and, after it, a prior on the whole state: the pre-bounce fit carried
    through the bounce model, with its uncertainty and that of the restitution and friction
    (``post_spin_sd`` on the spin), so a few post-bounce observations refine it rather than start over. The fitted state is integrated through the table bounce to
    the plane ``x = hit_x`` (public: a caller may move it between flights). The prediction's
    ``cov`` (3x3, table frame; zero along x) and ``t_sd`` propagate the fit's covariance (after the
    bounce the sandwich of a fit whose prior is weighed by its ``sd`` but off by the propagated
    covariance of the pre-bounce fit, :meth:`_state_cov`) and the ball parameters' uncertainty (drag;
    restitution and friction before the bounce) linearly to the plane, times the factor of its cell
    (phase and lead, or time since the bounce: ``calibration``, :class:`playback.ball._calibration.Calibration`)
    that :meth:`partial_fit` learns from replays.

    The post-bounce observations start after the bounce the pre-bounce fit flies to (:meth:`_split`), not
    at the raw bounce rule's index; a bounce past the plane answers at the bounce (:func:`_at_bounce`).

    :meth:`partial_fit` takes a whole observed flight: it replays the predictions this predictor
    would have made on it (before learning from it) to calibrate the uncertainty, then re-estimates
    the ball parameters from all flights seen so far (:mod:`playback.ball._ballfit`).

    Parameters
    ----------
    hit_x : float
    params : BallParams
        The flight model's prior (updated by :meth:`partial_fit`; the current one is ``params``).
    window : float
        Length (s) of the fitting window (the last ``window`` seconds of the current phase).
    dt : float
        RK4 step (s) of the fit and the prediction.
    noise : float
        Observation standard deviation (m) used to weigh the priors.
    spin_sd, post_spin_sd, axial_spin_sd : float
        Prior standard deviations of the spin (rad/s), see above.
    iterations : int
        Gauss-Newton iterations.
    min_points : int
    robust : bool
        Reject outliers in the fits.
    """

    def __init__(self, hit_x: float = HIT_X, params: BallParams = DEFAULT_BALL, window: float = 0.30,
                 dt: float = 0.04, noise: float = 0.002, spin_sd: float = 150.0, post_spin_sd: float = 30.0,
                 axial_spin_sd: float = 10.0, iterations: int = 4, min_points: int = 6, robust: bool = True):
        self.hit_x = hit_x
        self.prior = params
        self.params = params
        self.param_sd = _absolute_sd(params)
        self.window, self.dt, self.noise = window, dt, noise
        self.spin_sd, self.post_spin_sd, self.axial_spin_sd = spin_sd, post_spin_sd, axial_spin_sd
        self.iterations, self.min_points, self.robust = iterations, min_points, robust
        self.fit_: BallFit | None = None
        self.calibration = Calibration()
        self._estimates = []
        self._cache, self._warm = {}, None

    # -- fitting -----------------------------------------------------------------------------
    def _model(self, theta, t_obs, t0):
        """Positions (M, K, 3) at ``t_obs`` for M parameter vectors ``theta (M, 9)`` at ``t0``."""
        return segment_positions(theta, t_obs, t0, self.params, self.dt)

    def _warm_start(self, t0: float):
        """The previous fit's state ``theta (9,)`` carried in free flight to ``t0``, or None.

        Successive predictions fit overlapping windows, so Gauss-Newton started there needs fewer
        iterations. A state of the other phase (across the bounce) is rejected by the caller's
        distance test against the polynomial start.
        """
        if self._warm is None or abs(t0 - self._warm[0]) > self.window:
            return None
        theta = self._warm[1].copy()
        span = t0 - self._warm[0]
        if span != 0:
            steps = max(1, int(np.ceil(abs(span) / self.dt)))
            P, V = integrate_free(theta[None, :3], theta[None, 3:6], theta[None, 6:9], span / steps, steps,
                                  self.params)
            theta[:3], theta[3:6] = P[0, -1], V[0, -1]
        return theta

    def _fit(self, t, p, spin_prior=None, spin_sd=None, state_prior=None) -> SegmentFit:
        """Robust fit of the state at ``t[0]`` to ``t (K,)``, ``p (K, 3)``, warm-started when it fits."""
        start = self._warm_start(t[0])
        if start is not None:
            s0 = initial_state(t, p)
            if np.linalg.norm(start[:3] - s0[:3]) > 0.01 or np.linalg.norm(start[3:6] - s0[3:]) > 0.3:
                start = None                                    # the polynomial start and the spin prior
        fit = fit_segment(t, p, self.params, dt=self.dt, start=start, spin_prior=spin_prior,
                          spin_sd=self.spin_sd if spin_sd is None else spin_sd, axial_sd=self.axial_spin_sd,
                          noise=self.noise, iterations=self.iterations, robust=self.robust, state_prior=state_prior)
        self._warm = (fit.t0, fit.theta.copy())
        return fit

    def fit_state(self, t: np.ndarray, p: np.ndarray, spin_prior=None, spin_sd: float | None = None):
        """Fit ``theta = [p, v, w]`` (9,) at ``t[0]`` to observations ``t (K,)``, ``p (K, 3)``.

        Returns
        -------
        theta : ndarray, shape (9,)
        rms : float
            RMS residual (m) of all observations.
        """
        theta = self._fit(t, p, spin_prior, spin_sd).theta
        pos = self._model(theta[None], t, t[0])[0]
        return theta, float(np.sqrt(np.mean((pos - p) ** 2)))

    # -- forward to the plane ----------------------------------------------------------------
    def _state_cov(self, fit: SegmentFit, prior=None) -> np.ndarray:
        """Covariance (9, 9) of the fitted state ``fit.theta[:9]``: the fit's own, or with a state prior
        ``(mean, sd, err_cov)`` the sandwich ``H^-1 (sigma^2 J^T J + P err_cov P) H^-1`` of the fit's normal
        matrix ``H = J^T J + P`` (``P = diag(noise / sd)^2``, the prior's weight in the fit): the fit
        weighs the prior with ``sd``, its mean is off by ``err_cov`` (:meth:`_post_prior`)."""
        if prior is None or len(prior) < 3:
            return fit.cov[:9, :9]
        _, sd, err_cov = prior
        s2 = max(fit.sigma, 1e-12) ** 2
        ptp = (self.noise / np.asarray(sd, float)) ** 2
        G = fit.cov[:9, :9] / s2 * ptp                          # H^-1 P
        # sigma^2 H^-1 (H - P) H^-1 = cov - sigma^2 H^-1 P H^-1
        C = fit.cov[:9, :9] - s2 * G @ (fit.cov[:9, :9] / s2) + G @ err_cov @ G.T
        return 0.5 * (C + C.T)

    def _forward(self, fit: SegmentFit, phase: int, t_now: float, prior=None, since: float = 0.0):
        """Base crossing and its covariance: ``(t, p (3,), v (3,), w (3,), cov (3, 3), t_var)`` or None
        (``prior``: the state prior of a post-bounce fit, :meth:`_state_cov`)."""
        # the fit's own sds (formal, at least the jackknife's, :mod:`playback.ball._ballfit`): no floor; what
        # they miss, the calibration scales
        sd = self.param_sd
        kd = self.params.k_drag
        kd_sd = sd["drag_coefficient"] * kd / max(self.params.drag_coefficient, 1e-9)
        dkd = max(kd_sd, 1e-4)
        # rows: the state, its 9 perturbations, drag + 1 sd, restitution + 1 sd, friction + 1 sd
        thetas = np.empty((13, 9))
        thetas[:] = fit.theta[:9]
        thetas[_DIAG + 1, _DIAG] += _STEPS
        k_drag, restitution, friction = (np.full(13, x) for x in (kd, self.params.table_restitution,
                                                                  self.params.table_friction))
        k_drag[10] += dkd
        restitution[11] += sd["table_restitution"]
        friction[12] += sd["table_friction"]
        tc, pc, vc, wc, b = plane_crossings(
            thetas[:, :3], thetas[:, 3:6], thetas[:, 6:9], fit.t0, self.hit_x, self.dt, self.params,
            k_drag=k_drag, bounce_x_max=NET_X if phase == 1 else None, restitution=restitution, friction=friction)
        if phase == 1:
            _at_bounce(tc, pc, vc, wc, b, self.hit_x)
        if not np.isfinite(tc[:11]).all():
            if np.isnan(tc[0]):
                return None
            return tc[0], pc[0], vc[0], wc[0], np.full((3, 3), np.nan), np.nan
        Y = np.column_stack([pc[:, 1:], tc])                  # (13, 3): y, z, t at the plane
        J = (Y[1:10] - Y[0]) / _STEPS[:, None]                # (9, 3)
        C = J.T @ self._state_cov(fit, prior) @ J
        D = Y[10] - Y[0]
        C += np.outer(D, D) * (kd_sd / dkd) ** 2
        if phase == 1 and np.isfinite(tc[11:]).all():        # one sd of e, of mu (before the bounce)
            D = Y[11:] - Y[0]
            C += D.T @ D
        self._cell = Calibration.cell(phase, tc[0] - t_now, since)
        self._derived = (C[:2, :2], C[2, 2])                    # unscaled: what partial_fit scores
        cov = np.zeros((3, 3))
        cov[1:, 1:] = self.calibration.scale_cov(self._cell, C[:2, :2])
        return tc[0], pc[0], vc[0], wc[0], cov, C[2, 2] * self.calibration.factors(self._cell)[1]

    # -- prediction --------------------------------------------------------------------------
    def _pre_fit(self, pre_t, pre_p, bounce: bool = True):
        """The pre-bounce fit of ``pre_t (K,)``, ``pre_p (K, 3)`` (its last ``window`` seconds) and, with
        ``bounce``, the receiver's bounce it flies to within 0.1 s of its data (:func:`plane_crossings`'
        bounce dict; NaN where none; else None): ``(fit, bounce)``, cached per pre-bounce data."""
        key = ("pre", len(pre_t), float(pre_t[-1]), float(pre_t[0]))
        if key not in self._cache:
            keep = pre_t >= pre_t[-1] - self.window
            if len(self._cache) > 8:        # this flight's two splits (the rule's, the fit's) and their priors
                self._cache = {}
            self._cache[key] = (self._fit(pre_t[keep], pre_p[keep]), None)
        fit, b = self._cache[key]
        if bounce and b is None:
            theta = fit.theta
            _, _, _, _, b = plane_crossings(theta[None, :3], theta[None, 3:6], theta[None, 6:9], fit.t0, -np.inf,
                                            self.dt, self.params, bounce_x_max=NET_X,
                                            duration=pre_t[-1] - fit.t0 + 0.1, max_bounces=2)
            self._cache[key] = (fit, b)
        return fit, b

    def _split(self, t, p, kb):
        """The first observation after the bounce: the one after the bounce the pre-bounce fit flies to
        (:meth:`_pre_fit` of the observations before the bounce rule's index ``kb``), else ``kb``. The rule
        reads raw heights: an outlier among the few samples by the table moved it by up to 4 samples
        (a post-bounce sample in the pre-bounce fit, the phase flipped), where the robust fit through the
        flight before it does not move."""
        pre_t, pre_p = pre_bounce(t, p, kb)
        if len(pre_t) < self.min_points:
            return kb
        tb = self._pre_fit(pre_t, pre_p)[1]["t"][0]
        k = int(np.searchsorted(t, tb, side="right")) if np.isfinite(tb) else kb
        return k if 1 < k < len(t) else kb

    def _post_prior(self, pre_t, pre_p, t0):
        """Prior ``(mean (9,), sd (9,), err_cov (9, 9))`` on the state at ``t0`` after the bounce: the pre-bounce
        fit flown through the bounce model, or None without enough pre-bounce observations (cached)."""
        if len(pre_t) < self.min_points:
            return None
        fit, b = self._pre_fit(pre_t, pre_p)
        key = ("post", len(pre_t), float(pre_t[-1]), float(t0))
        if key not in self._cache:
            tb = b["t"]
            if np.isnan(tb[0]) or tb[0] > t0:
                self._cache[key] = None
                return None
            span = t0 - tb[0]
            steps = max(1, int(np.ceil(span / self.dt)))
            P, V = integrate_free(b["p"], b["v_out"], b["w_out"], span / steps, steps, self.params)
            v_in = b["v_in"][0]
            vz = abs(v_in[2])
            sd_v = np.sqrt(np.diag(fit.cov)[3:6]) + 0.03
            sd_v[:2] += self.param_sd["table_friction"] * 2 * vz
            sd_v[2] += self.param_sd["table_restitution"] * vz
            sd_p = np.sqrt(np.diag(fit.cov)[:3]) + 0.002 + sd_v * (t0 - tb[0])
            mean = np.concatenate([P[0, -1], V[0, -1], b["w_out"][0]])
            self._cache[key] = (mean, np.concatenate([sd_p, sd_v, np.full(3, self.post_spin_sd)]),
                                self._prior_error(fit, t0))
        return self._cache[key]

    def _prior_error(self, fit: SegmentFit, t0: float) -> np.ndarray:
        """Covariance (9, 9) of the post-bounce prior's mean at ``t0``: the pre-bounce fit's covariance
        (``fit``) and one sd of the restitution and of the friction (``param_sd``), flown through the
        bounce (finite differences of the same flight; a row whose bounce moves by ``d`` is shifted back
        by ``d``)."""
        rows = np.empty((12, 9))
        rows[:] = fit.theta[:9]
        rows[_DIAG + 1, _DIAG] += _STEPS
        restitution = np.full(12, self.params.table_restitution)
        friction = np.full(12, self.params.table_friction)
        restitution[10] += max(self.param_sd["table_restitution"], 1e-4)
        friction[11] += max(self.param_sd["table_friction"], 1e-4)
        _, _, _, _, b = plane_crossings(rows[:, :3], rows[:, 3:6], rows[:, 6:9], fit.t0, -np.inf, self.dt, self.params,
                                        bounce_x_max=NET_X, duration=t0 - fit.t0 + self.dt, max_bounces=2,
                                        restitution=restitution, friction=friction)
        if not np.isfinite(b["t"]).all():
            return np.diag(np.full(9, np.inf))
        span = t0 - b["t"][0]
        steps = max(1, int(np.ceil(span / self.dt)))
        P, V = integrate_free(b["p"], b["v_out"], b["w_out"], span / steps, steps, self.params)
        shift = (b["t"] - b["t"][0])[:, None]
        acc = (V[:, -1] - b["v_out"]) / span if span > 0 else np.asarray(self.params.gravity, float)
        S = np.column_stack([P[:, -1] - V[:, -1] * shift, V[:, -1] - acc * shift, b["w_out"]])
        J = (S[1:10] - S[0]) / _STEPS[:, None]                # (9 pre, 9 post)
        D = S[10:] - S[0]
        return J.T @ fit.cov[:9, :9] @ J + D.T @ D

    def predict(self, t: np.ndarray, p: np.ndarray, t_now: float) -> HitPrediction | None:
        """Predict the hit from observations ``t (K,)``, ``p (K, 3)`` available at ``t_now`` (the last answer
        on this flight while a fit cannot answer, :func:`playback.ball._prediction.held`)."""
        return held(self, t, p, t_now, self._predict(t, p, t_now))

    def _predict(self, t, p, t_now):
        kb = detect_bounce(t, p)
        if kb is not None:
            kb = self._split(t, p, kb)
        pre_t, pre_p = pre_bounce(t, p, kb)
        if kb is not None and len(t) - kb >= self.min_points:
            t2, p2 = t[kb:], p[kb:]
            keep = t2 >= t2[-1] - self.window
            prior = self._post_prior(pre_t, pre_p, t2[keep][0])
            fit = self._fit(t2[keep], p2[keep], state_prior=None if prior is None else prior[:2])
            phase = 2
        else:
            if len(pre_t) < self.min_points:
                return None
            fit, prior = self._pre_fit(pre_t, pre_p, bounce=False)[0], None
            phase = 1
        res = self._forward(fit, phase, t_now, prior if phase == 2 else None,
                            t_now - t[kb] if phase == 2 else 0.0)
        if res is None:
            return None
        t_hit, p_hit, v_hit, w_hit, cov, t_var = res
        return HitPrediction(float(t_hit), p_hit, v_hit, w_hit, phase, float(t_now), cov, float(np.sqrt(t_var)))

    # -- learning ----------------------------------------------------------------------------
    def partial_fit(self, t: np.ndarray, p: np.ndarray) -> "DragAwarePredictor":
        """Learn from one whole observed flight: times ``t (K,)`` (s), ball centres ``p (K, 3)`` (m, table frame).

        First the predictions this predictor makes on the flight (250 to 30 ms before it crosses
        ``hit_x``, 30 to 60 ms after the bounce: :data:`_LEADS`, :data:`_AFTER_BOUNCE`) are scored
        against the crossing the flight shows, which calibrates ``cov`` and ``t_sd`` per cell
        (``calibration``); then the ball parameters are re-estimated from every flight so far (``fit_``,
        ``params``, ``param_sd``). A flight without a bounce on the receiver's half only updates
        the drag; one that does not reach the plane is not scored.
        """
        t, p = np.asarray(t, dtype=float), np.asarray(p, dtype=float)
        est = estimate_flight(t, p, self.prior, noise=self.noise)
        if est is None:
            return self
        if est.bounce:
            self._score(t, p, est)
        self._estimates.append(est)
        self.fit_ = combine_estimates(self._estimates, self.prior)
        self.params = self.fit_.params
        self.param_sd = {k: self.fit_.sd[k] for k in self.param_sd}
        self._cache, self._warm = {}, None
        return self

    def observed_crossing(self, t: np.ndarray, p: np.ndarray):
        """Where a whole observed flight ``t (K,)``, ``p (K, 3)`` crosses ``hit_x`` after its bounce:
        ``(t, y, z)`` of its post-bounce fit (s, m), or None (no bounce, or the data end > 30 ms before)."""
        est = estimate_flight(np.asarray(t, float), np.asarray(p, float), self.prior, noise=self.noise)
        return None if est is None or not est.bounce else self._observed_crossing(np.asarray(t, float), est)

    def _observed_crossing(self, t, est):
        """Crossing ``(t, y, z)`` of ``hit_x`` by the flight's post-bounce fit, or None past its data."""
        theta, t0 = est.post_state, est.post_t0
        tc, pc, _, _, _ = plane_crossings(theta[None, :3], theta[None, 3:6], theta[None, 6:9], t0, self.hit_x, 0.005,
                                          self.prior, k_drag=theta[None, 9], table=False, duration=t[-1] + 0.03 - t0)
        return None if np.isnan(tc[0]) else (float(tc[0]), float(pc[0, 1]), float(pc[0, 2]))

    def _score(self, t, p, est):
        """Score the replayed predictions on one flight and update the calibration factors."""
        seen = self._observed_crossing(t, est)
        local = local_crossing(t, p, self.hit_x, est.t_bounce)
        if seen is None or local is None:
            return
        tc = seen[0]
        # the truth in (y, z): where the flight's own observations cross the plane (model-free, its data
        # near the crossing, not the prediction's: its covariance adds); in time: the post-bounce fit's
        _, truth, truth_cov = local
        # in time order: each replay's fit warm-starts the next
        times = sorted([tc - lead for lead in _LEADS] + [est.t_bounce + d for d in _AFTER_BOUNCE if est.t_bounce + d < tc])
        scores = []
        for tn in times:
            m = t <= tn
            hp = self.predict(t[m], p[m], tn) if m.sum() >= self.min_points else None
            if hp is None or not np.isfinite(hp.cov).all() or not np.isfinite(hp.t_sd):
                continue
            if hp.t_made != tn or hp is not getattr(self, "_held", (None, None))[1]:
                continue                                # a held answer: not this replay's own
            C, t_var = self._derived
            scores.append((self._cell, hp.p_hit[1:] - truth, C, truth_cov,
                           (hp.t_hit - tc) ** 2 / max(t_var, 1e-12)))
        self.calibration.add(scores)
        self._cache, self._warm = {}, None
