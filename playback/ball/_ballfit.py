"""Ball parameters from recorded flights: drag, Magnus, table restitution and friction, with uncertainty.

Table frame, SI units as in :mod:`playback.ball`. A recorded flight is times ``t (K,)`` (s) and ball
centres ``p (K, 3)`` (m) from the opponent's hit over the net, through one bounce on the receiver's
half, to the receiver's hit. Per flight (:func:`estimate_flight`):

* each free-flight segment (before / after the bounce) is fitted robustly with its own drag constant
  ``k_d`` (:func:`playback.ball._trajfit.fit_segment`, a weak prior) — drag from every segment;
* the pre-bounce fit is extrapolated to the table (centre height r): the bounce's time, point and
  incoming velocity; the post-bounce segment is fitted from that point (a pseudo-observation weighing
  three) — the outgoing velocity; normal restitution ``e = -v_out,z / v_in,z`` and the horizontal
  velocity ratio;
* Magnus and friction, jointly over the bounces (:func:`_bounce_chi2`): in flight only the product
  ``k_m w`` is observable (the fit's spin is ``w k_m,true / k_m,prior``), but the bounce changes the
  true spin by ``dw = -n x dv_t / (kappa r)`` (the impulse that changes the tangential velocity,
  :func:`playback.ball.impact`), so the change of the fitted spins across the bounce measures the ratio
  ``k_m,true / k_m,prior``; and a bounce that reaches the rolling limit leaves with a tangential
  velocity set by the true spin (the fitted one over the ratio), a sliding one with a change set by
  ``mu``. A grid over (ratio, mu) of the chi^2 of the observed outgoing tangential velocity and spin
  change, with the priors, gives both and their sd.

:func:`combine_estimates` pools the flights with the prior (precision weighting; the restitution's
per-flight variance from the two fits' covariances) and returns a :class:`BallFit` with standard
deviations. Priors (``PRIOR_SD``): C_D of a smooth sphere at the Reynolds numbers of a 40 mm ball at
3-20 m/s (Re 8e3-5e4), subcritical, ≈ 0.4-0.5 (Achenbach 1972, *J. Fluid Mech.* 54, 565-575), sd
15 %; C_M sd 30 % (published table-tennis lift coefficients scatter widely); table restitution:
the ITTF ball rule (a drop from 305 mm rebounds 240-260 mm: e ≈ 0.89-0.92), while the 135 real rally
bounces of issue 15 gave ≈ 0.95 vertically — sd 0.05 covers both; friction sd 0.10.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ._flight import DEFAULT_BALL, BallParams
from ._fly import integrate_free
from ._trajfit import fit_segment
from ._tracking import bounce_index

PRIOR_SD = {"drag_coefficient": 0.15, "magnus_coefficient": 0.30, "table_restitution": 0.05,
            "table_friction": 0.10}
"""Prior standard deviations: relative for the drag and Magnus coefficients, absolute otherwise."""
_MU_GRID = np.linspace(0.02, 0.8, 79)
_MIN_SEGMENT = 8
_ANCHOR = 3
_MIN_POST = 4
_SPIN_SD = 400.0
"""Prior sd (rad/s) of a pre-bounce segment's spin across its velocity (zero mean; along it ``fit_segment``'s
default axial sd)."""
_POST_SPIN_SD = 1000.0
"""Prior sd (rad/s) of the post-bounce segment's spin, every component: in effect none. The bounce turns the
velocity up, so a spin that was across the incoming velocity lies partly along the outgoing one, and topspin
leaves the table larger: a zero-mean prior of 400 rad/s (10 along the velocity) shrank the Magnus
acceleration of short post-bounce segments, and their fit took it out of the outgoing vertical velocity:
over 60 development worlds of the model-gap benchmark the pooled restitution came out 0.43 of its sd low
on average (Magnus 0.40 sd low); with this prior -0.04 and -0.12."""
_OUTLIER = 4.0
"""Per-flight values farther from their median than this many robust standard deviations (or of
their median formal sd, if larger) are left out of the pooled estimate."""


@dataclass
class FlightEstimate:
    """What one flight says about the ball (see the module docstring).

    Attributes
    ----------
    k_drag, k_drag_var : ndarray, shape (S,)
        Drag constant (1/m) of each fitted segment and its variance.
    bounce : bool
        Whether both segments of a bounce were fitted (the fields below are NaN otherwise).
    t_bounce : float
    v_in, v_out : ndarray, shape (3,)
        Velocities (m/s) just before / after the bounce, table frame.
    w_in, w_out : ndarray, shape (3,)
        Fitted (effective) spins (rad/s) before / after, in the prior's Magnus units.
    dw_var : ndarray, shape (3, 3)
        Covariance of ``w_out - w_in``.
    restitution, tangential_ratio : float
    v_in_cov : ndarray, shape (3, 3)
        Covariance of ``v_in`` (the incoming fit's, carried to the bounce).
    restitution_var : float
        Variance of ``restitution`` from the two fits' covariances (:func:`_bounce_velocity_cov`).
    restitution_var_unit : ndarray, shape (2,)
        Its two parts, the outgoing and the incoming fit's, per unit residual variance of their fit.
    sigma : ndarray, shape (2,)
        Residual sd (m, per axis) of the incoming and the outgoing fit.
    post_state : ndarray, shape (10,)
        The post-bounce fit ``[p, v, w, k_d]`` at ``post_t0`` (s) (NaN without a bounce).
    post_cov : ndarray, shape (10, 10)
        Its covariance.
    """

    k_drag: np.ndarray
    k_drag_var: np.ndarray
    bounce: bool = False
    t_bounce: float = np.nan
    v_in: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    v_out: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    w_in: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    w_out: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    dw_var: np.ndarray = field(default_factory=lambda: np.full((3, 3), np.nan))
    restitution: float = np.nan
    tangential_ratio: float = np.nan
    restitution_var: float = np.nan
    v_in_cov: np.ndarray = field(default_factory=lambda: np.full((3, 3), np.nan))
    restitution_var_unit: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))
    sigma: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))
    bounce_chi2: tuple | None = field(default=None, repr=False, compare=False)
    """Cache of :func:`_bounce_chi2`: ``((radius, inertia_factor), chi2 (C, M))``."""
    post_state: np.ndarray = field(default_factory=lambda: np.full(10, np.nan))
    post_t0: float = np.nan
    post_cov: np.ndarray = field(default_factory=lambda: np.full((10, 10), np.nan))


@dataclass(frozen=True)
class BallFit:
    """Fitted ball parameters.

    Attributes
    ----------
    params : BallParams
        The prior with the fitted drag and Magnus coefficients, restitution and friction.
    sd : dict of str to float
        Standard deviations of ``drag_coefficient``, ``magnus_coefficient``, ``table_restitution``,
        ``table_friction`` and ``tangential_ratio``.
    tangential_ratio : float
        Mean horizontal velocity ratio after / before the bounce (NaN without bounces).
    n_flights, n_bounces : int
    """

    params: BallParams
    sd: dict
    tangential_ratio: float
    n_flights: int
    n_bounces: int


def _table_crossing(theta, t0, t_end, params, r, h=0.005):
    """Time, position (3,), velocity (3,) where the free flight of ``theta`` (10,) from ``t0`` towards ``t_end`` (earlier
    or later) first comes down to the table (centre height ``r``, in the direction of integration), or None."""
    span = t_end - t0
    steps = max(2, int(np.ceil(abs(span) / h)))
    dt = span / steps
    P, V = integrate_free(theta[None, :3], theta[None, 3:6], theta[None, 6:9], dt, steps, params,
                          k_drag=theta[None, 9])
    z = P[0, :, 2] - r
    k = np.flatnonzero((z[:-1] >= 0) & (z[1:] < 0))
    if not len(k):
        return None
    k = k[0]
    s = z[k] / (z[k] - z[k + 1])
    return t0 + dt * (k + s), P[0, k] + s * (P[0, k + 1] - P[0, k]), V[0, k] + s * (V[0, k + 1] - V[0, k])


def _bounce_velocity_cov(fit, t_bounce: float, params: BallParams, h: float = 0.005) -> np.ndarray:
    """Covariance (3, 3) of the velocity at ``t_bounce`` of a segment fit ``fit`` (state ``[p, v, w, k_d]``
    (10,) at ``fit.t0``): its covariance carried by finite differences of the free flight."""
    steps_ = np.array([1e-4] * 3 + [1e-3] * 3 + [1.0] * 3 + [1e-3])
    rows = np.vstack([fit.theta, fit.theta + np.diag(steps_)])
    span = t_bounce - fit.t0
    steps = max(2, int(np.ceil(abs(span) / h)))
    _, V = integrate_free(rows[:, :3], rows[:, 3:6], rows[:, 6:9], span / steps, steps, params, k_drag=rows[:, 9])
    J = (V[1:, -1] - V[0, -1]) / steps_[:, None]                 # (10, 3)
    return J.T @ fit.cov @ J


def estimate_flight(t: np.ndarray, p: np.ndarray, params: BallParams = DEFAULT_BALL, noise: float = 0.001,
                    dt: float = 0.04) -> FlightEstimate | None:
    """Per-flight drag, bounce and spin estimates from ``t (K,)`` (s), ``p (K, 3)`` (m, table frame).

    Returns None when no segment has enough observations (8).
    """
    t, p = np.asarray(t, dtype=float), np.asarray(p, dtype=float)
    kb = bounce_index(p[:, 2], x=p[:, 0])

    def segment(tt, pp, least=_MIN_SEGMENT, spin=(_SPIN_SD, None)):
        axial = {} if spin[1] is None else {"axial_sd": spin[1]}
        return fit_segment(tt, pp, params, dt=dt, spin_sd=spin[0], noise=noise, iterations=6,
                           drag_sd=0.5 * params.k_drag, restart=True, **axial) if len(tt) >= least else None

    def drag_only(*fits):
        fits = [f for f in fits if f is not None]
        return FlightEstimate(np.array([f.theta[9] for f in fits]), np.array([f.cov[9, 9] for f in fits])) \
            if fits else None

    if kb is None:
        return drag_only(segment(t, p))
    # the lowest observation (kb - 1) may lie on either side of the bounce: in neither segment
    pre = segment(t[:kb - 1], p[:kb - 1])
    hit_in = None if pre is None else _table_crossing(pre.theta, pre.t0, t[kb] + 0.01, params, params.radius)
    if hit_in is None or len(t) - kb < _MIN_POST:
        return drag_only(pre, segment(t[kb:], p[kb:]))
    tb, pb, v_in = hit_in
    # the post-bounce fit starts at the bounce the pre-bounce fit found: its point, as a pseudo-observation
    # of the weight of _ANCHOR observations, ties the outgoing velocity to it
    post = segment(np.r_[np.full(_ANCHOR, tb), t[kb:]], np.vstack([np.repeat(pb[None], _ANCHOR, 0), p[kb:]]),
                   spin=(_POST_SPIN_SD, _POST_SPIN_SD))
    est = drag_only(pre, post)
    v_out = post.theta[3:6]
    if v_in[2] >= 0 or v_out[2] <= 0:
        return est
    vt_in, vt_out = v_in[:2], v_out[:2]
    est.bounce, est.t_bounce = True, float(tb)
    est.v_in, est.v_out = v_in, v_out
    est.w_in, est.w_out = pre.theta[6:9], post.theta[6:9]
    est.dw_var = pre.cov[6:9, 6:9] + post.cov[6:9, 6:9]
    est.restitution = float(-v_out[2] / v_in[2])
    # the variance of e: the outgoing fit's own at the bounce (its t0) and the incoming fit's carried there
    est.v_in_cov = _bounce_velocity_cov(pre, tb, params)
    est.sigma = np.array([pre.sigma, post.sigma])
    est.restitution_var_unit = np.array([post.cov[5, 5], est.restitution ** 2 * est.v_in_cov[2, 2]]) \
        / (v_in[2] * est.sigma[::-1]) ** 2
    est.restitution_var = float(est.restitution_var_unit @ est.sigma[::-1] ** 2)
    est.tangential_ratio = float(vt_out @ vt_in / max(vt_in @ vt_in, 1e-9))
    est.post_state, est.post_t0, est.post_cov = post.theta.copy(), post.t0, post.cov
    return est


def _median(x) -> float:
    """Median of a short 1-D array (``numpy.median`` without its overhead)."""
    x = np.sort(np.asarray(x, dtype=float))
    n = len(x)
    return float(0.5 * (x[(n - 1) // 2] + x[n // 2])) if n else np.nan


def _pool(values, var, prior: float, prior_sd: float):
    """Precision-weighted mean of ``values (n,)`` (variances ``var (n,)``) and the prior; from 3 values on,
    those off by more than :data:`_OUTLIER` robust sd are left out, and the variances are inflated by
    the reduced chi-square of the kept values' scatter when it exceeds 1. Returns (mean, sd)."""
    values, var = np.asarray(values, float), np.asarray(var, float)
    ok = np.isfinite(values) & np.isfinite(var) & (var > 0)
    values, var = values[ok], var[ok]
    if len(values) >= 3:                    # a value off by > 4 robust sd is a failed estimate, not data
        dev = np.abs(values - _median(values))
        keep = dev <= _OUTLIER * max(1.4826 * _median(dev), np.sqrt(_median(var)))
        values, var = values[keep], var[keep]
    if len(values) >= 2:
        mean = np.sum(values / var) / np.sum(1 / var)
        chi2 = np.sum((values - mean) ** 2 / var) / (len(values) - 1)
        var = var * max(chi2, 1.0)
    precision = 1 / prior_sd ** 2 + np.sum(1 / var)
    weighted = prior / prior_sd ** 2 + np.sum(values / var)
    mean = weighted / precision
    loo = (weighted - values / var) / (precision - 1 / var) if len(values) >= 3 else np.full(1, mean)
    return float(mean), max(float(np.sqrt(1 / precision)), _jackknife_sd(loo))


def _jackknife_sd(loo: np.ndarray) -> float:
    """Jackknife standard deviation of an estimate from its leave-one-out values ``loo (n,)`` (0 for n < 3):
    the spread the data show, whatever the per-value variances said."""
    n = len(loo)
    return float(np.sqrt((n - 1) / n * np.sum((loo - np.mean(loo)) ** 2))) if n >= 3 else 0.0


_C_GRID = np.exp(np.linspace(np.log(0.5), np.log(2.0), 71))
"""Grid of the Magnus ratio ``k_m,true / k_m,prior`` (2 % steps; refined by a parabola)."""


def _bounce_chi2(bounces: list, params: BallParams) -> np.ndarray:
    """chi^2 (n, C, M) of each bounce for the Magnus ratio ``_C_GRID`` (C) and friction ``_MU_GRID`` (M).

    The table impact (:func:`playback.ball.impact`, normal +z) of the incoming velocity and the fitted
    spin over the ratio (the true spin) gives the tangential velocity change ``-min(mu J_n, J_roll) s / m``
    along the contact slip ``s``; it is compared with the observed outgoing tangential velocity
    (covariance: the two fits') and, projected on the direction ``u`` of the spin change the observed
    velocity change implies, the ratio times the spin change it makes with the fitted spins' change
    (covariance ``dw_var``). Sliding bounces measure mu, rolling ones the ratio (their outgoing velocity
    depends on the true spin), the spin change both.
    """
    r, kappa = params.radius, params.inertia_factor
    v_in = np.array([e.v_in for e in bounces])
    w_fit = np.array([e.w_in for e in bounces])
    dv_obs = np.array([e.v_out[:2] - e.v_in[:2] for e in bounces])                 # (n, 2)
    cov_v = np.array([e.post_cov[3:5, 3:5] + e.v_in_cov[:2, :2] for e in bounces])
    dw_dir = np.column_stack([dv_obs[:, 1], -dv_obs[:, 0]])
    u = dw_dir / np.maximum(np.linalg.norm(dw_dir, axis=1), 1e-9)[:, None]        # (n, 2)
    dw_fit = np.einsum("ni,ni->n", u, np.array([e.w_out[:2] - e.w_in[:2] for e in bounces]))
    var_w = np.einsum("ni,nij,nj->n", u, np.array([e.dw_var[:2, :2] for e in bounces]), u)
    w_true = w_fit[:, None, :] / _C_GRID[None, :, None]                            # (n, C, 3)
    slip = np.stack([v_in[:, None, 0] - r * w_true[..., 1], v_in[:, None, 1] + r * w_true[..., 0]], axis=-1)
    speed = np.maximum(np.linalg.norm(slip, axis=-1), 1e-12)                        # (n, C)
    s_hat = slip / speed[..., None]
    e_n = np.array([e.restitution for e in bounces])
    mag = np.minimum(_MU_GRID[None, None, :] * ((1 + e_n) * np.abs(v_in[:, 2]))[:, None, None],
                     (speed / (1 + 1 / kappa))[..., None])                         # (n, C, M)
    # residuals are linear in the magnitude: r_v = dv_obs + mag s_hat,
    # r_w = dw_fit - c mag (u . (-s_y, s_x)) / (kappa r)
    inv = np.linalg.inv(cov_v)                                                      # (n, 2, 2)
    a_v = np.einsum("nci,nij,ncj->nc", s_hat, inv, s_hat)
    b_v = np.einsum("nci,nij,nj->nc", s_hat, inv, dv_obs)
    c_v = np.einsum("ni,nij,nj->n", dv_obs, inv, dv_obs)
    g = _C_GRID[None] * (u[:, None, 0] * -s_hat[..., 1] + u[:, None, 1] * s_hat[..., 0]) / (kappa * r)   # (n, C)
    return ((a_v + g * g / var_w[:, None])[..., None] * mag * mag
            + 2 * (b_v - g * dw_fit[:, None] / var_w[:, None])[..., None] * mag
            + (c_v + dw_fit * dw_fit / var_w)[:, None, None])


def _cached_chi2(bounces: list, params: BallParams) -> np.ndarray:
    """:func:`_bounce_chi2` (n, C, M), computed once per estimate (it depends on the ball only through its
    radius and inertia factor: the cache key)."""
    key = (float(params.radius), float(params.inertia_factor))
    todo = [e for e in bounces if e.bounce_chi2 is None or e.bounce_chi2[0] != key]
    if todo:
        for e, chi in zip(todo, _bounce_chi2(todo, params)):
            e.bounce_chi2 = (key, chi)
    return np.stack([e.bounce_chi2[1] for e in bounces])


def _parabola_min(x: np.ndarray, y: np.ndarray):
    """Minima ``(x (n,), curvature d2y/dx2 (n,))`` of the parabolas through the lowest grid point of each row
    of ``y (n, G)`` and its neighbours (the grid point and NaN curvature at an end)."""
    k = np.clip(np.argmin(y, axis=1), 1, len(x) - 2)
    rows = np.arange(len(y))
    x0, x1, x2 = x[k - 1], x[k], x[k + 1]
    y0, y1, y2 = y[rows, k - 1], y[rows, k], y[rows, k + 1]
    d01, d12 = (y1 - y0) / (x1 - x0), (y2 - y1) / (x2 - x1)
    curv = 2 * (d12 - d01) / (x2 - x0)
    ok = (curv > 0) & (y1 <= y0) & (y1 <= y2)
    with np.errstate(divide="ignore", invalid="ignore"):
        best = np.where(ok, 0.5 * (x0 + x1) - d01 / curv, x[np.argmin(y, axis=1)])
    return best, np.where(ok, curv, np.nan)


def _magnus_friction(bounces: list, params: BallParams, sd0: dict):
    """Magnus ratio and friction ``(c, c_sd, mu, mu_sd)`` from the bounces jointly (:func:`_bounce_chi2`),
    with the priors ``c ~ N(1, sd0 magnus^2)``, ``mu ~ N(params mu, sd0 friction^2)``; a bounce whose chi^2
    at the first optimum exceeds 25 times the median's level (a failed fit) is left out, the variances are
    inflated by the reduced chi^2 when it exceeds 1."""
    mu0 = params.table_friction
    prior = ((_C_GRID - 1) / sd0["magnus_coefficient"]) ** 2
    chi = _cached_chi2(bounces, params)
    keep = np.ones(len(bounces), dtype=bool)
    for _ in range(2):
        total = chi[keep].sum(axis=0) + prior[:, None] + ((_MU_GRID - mu0) / sd0["table_friction"]) ** 2
        ic, im = np.unravel_index(np.argmin(total), total.shape)
        each = chi[:, ic, im]
        keep = each <= 25 * max(1.0, _median(each[keep]) / 2.37)      # 2.37: median of chi^2(3)
    dof = 3 * keep.sum() - 2
    inflate = max(1.0, float(chi[keep, ic, im].sum() / dof)) if dof > 0 else 1.0
    total = chi[keep].sum(axis=0) / inflate + prior[:, None] + ((_MU_GRID - mu0) / sd0["table_friction"]) ** 2
    # row 0: all kept bounces; rows 1...: each left out in turn (the jackknife, on a window about the optimum)
    ic, im = np.unravel_index(np.argmin(total), total.shape)
    wc, wm = slice(max(ic - 8, 0), ic + 9), slice(max(im - 10, 0), im + 11)
    win = total[wc, wm]
    totals = np.concatenate([win[None], win[None] - chi[keep][:, wc, wm] / inflate]) if keep.sum() >= 3 else win[None]
    c, curv_c = _parabola_min(np.log(_C_GRID[wc]), totals.min(axis=2))
    mu, curv_mu = _parabola_min(_MU_GRID[wm], totals.min(axis=1))
    c_sd = np.sqrt(2 / curv_c[0]) if np.isfinite(curv_c[0]) else sd0["magnus_coefficient"]
    mu_sd = np.sqrt(2 / curv_mu[0]) if np.isfinite(curv_mu[0]) else sd0["table_friction"]
    c_sd, mu_sd = max(c_sd, _jackknife_sd(c[1:])), max(mu_sd, _jackknife_sd(mu[1:]))
    return float(np.exp(c[0])), float(c_sd * np.exp(c[0])), float(mu[0]), float(mu_sd)


def _restitution_var(bounces: list) -> np.ndarray:
    """Variances (n,) of the bounces' restitutions with one residual sd for every fit: the median of their
    fits' ``sigma`` (the cameras' noise is the same in every flight). A fit's own sigma, from a dozen
    post-bounce observations, scatters by tens of per cent, and a flight whose noise draw made it small
    weighed up to twice its due in the pooled mean (one such flight, 3.4 of its sd high, was most of a
    development world's 3-sd error). Over 60 development worlds of the model-gap benchmark the pooled
    restitution's errors were 0.84 of its sd (rms) with 3 beyond 2 sd; with one sigma 0.75 and 1.
    The fits' own variances where the parts are unknown."""
    unit = np.array([e.restitution_var_unit for e in bounces]).reshape(-1, 2)
    own = np.array([e.restitution_var for e in bounces], dtype=float)
    if not len(bounces) or not np.isfinite(unit).all():
        return own
    sigma = _median(np.concatenate([e.sigma for e in bounces]))
    return unit.sum(axis=1) * sigma ** 2


def combine_estimates(estimates, prior: BallParams = DEFAULT_BALL, prior_sd: dict | None = None) -> BallFit:
    """Pool per-flight estimates (:func:`estimate_flight`, made with ``prior``) into a :class:`BallFit`.

    Parameters
    ----------
    estimates : sequence of FlightEstimate (None entries are skipped)
    prior : BallParams
        The parameters the estimates were made with, also the prior of the pooled values.
    prior_sd : dict, optional
        Overrides of :data:`PRIOR_SD`.
    """
    sd0 = dict(PRIOR_SD, **(prior_sd or {}))
    est = [e for e in estimates if e is not None]
    kd_scale = prior.k_drag / prior.drag_coefficient            # k_d per unit C_D
    kd = np.concatenate([e.k_drag for e in est]) if est else np.zeros(0)
    kd_var = np.concatenate([e.k_drag_var for e in est]) if est else np.zeros(0)
    cd, cd_sd = _pool(kd / kd_scale, kd_var / kd_scale ** 2, prior.drag_coefficient,
                      sd0["drag_coefficient"] * prior.drag_coefficient)
    bounces = [e for e in est if e.bounce]
    e_vals = np.array([e.restitution for e in bounces])
    e_var = _restitution_var(bounces)
    e_hat, e_sd = _pool(e_vals, e_var, prior.table_restitution, sd0["table_restitution"])
    if bounces:
        c_hat, c_sd, mu_hat, mu_sd = _magnus_friction(bounces, prior, sd0)
    else:
        c_hat, c_sd, mu_hat, mu_sd = 1.0, sd0["magnus_coefficient"], prior.table_friction, sd0["table_friction"]
    c_hat = float(np.clip(c_hat, 0.3, 3.0))
    ratios = np.array([e.tangential_ratio for e in bounces])
    params = replace(prior, drag_coefficient=max(cd, 0.0), magnus_coefficient=c_hat * prior.magnus_coefficient,
                     table_restitution=float(np.clip(e_hat, 0.0, 1.0)), table_friction=max(mu_hat, 0.0))
    sd = {"drag_coefficient": cd_sd, "magnus_coefficient": c_sd * prior.magnus_coefficient,
          "table_restitution": e_sd, "table_friction": mu_sd,
          "tangential_ratio": float(np.std(ratios) / np.sqrt(len(ratios))) if len(ratios) > 1 else np.nan}
    return BallFit(params, sd, float(np.mean(ratios)) if len(ratios) else np.nan, len(est), len(bounces))


def fit_ball_params(flights, prior: BallParams = DEFAULT_BALL, noise: float = 0.001,
                    prior_sd: dict | None = None) -> BallFit:
    """Fit drag, Magnus, restitution and friction to recorded flights.

    Parameters
    ----------
    flights : iterable of (t (K,), p (K, 3))
        Times (s) and ball centres (m, table frame) of each flight (one bounce on the receiver's half).
    prior : BallParams
        Starting point and prior (see :data:`PRIOR_SD`).
    noise : float
        Observation standard deviation (m) the priors of the segment fits are weighed against.

    Returns
    -------
    BallFit
    """
    return combine_estimates([estimate_flight(t, p, prior, noise) for t, p in flights], prior, prior_sd)
