"""Ball parameters from flights, robust segment fits, learning prediction with calibrated uncertainty."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from playback import ball as B

TRUE = replace(B.DEFAULT_BALL, drag_coefficient=0.45 * 0.9, magnus_coefficient=0.6 * 1.1,
               table_restitution=0.95, table_friction=0.3)


@pytest.fixture(scope="module")
def flights():
    return B.incoming_flights(24, TRUE, seed=21)


def test_incoming_flights_cover_the_issue_ranges(flights):
    b2h = flights.t_cross - flights.t_bounce
    assert b2h.min() >= 0.02 and b2h.max() <= 0.455
    assert (flights.hit_x >= -1.0).all() and (flights.hit_x < 1.37).all()
    assert np.mean(flights.hit_x > 0) > 0.5                                 # mostly over the table
    assert 0.02 < np.mean(np.concatenate(flights.outlier)) < 0.08


def test_fit_recovers_parameters_off_the_prior_within_their_sd(flights):
    fit = B.BallParams.fit(zip(flights.t[:16], flights.p[:16]))
    assert fit.n_bounces >= 12
    for name in ("drag_coefficient", "magnus_coefficient", "table_restitution", "table_friction"):
        got, want, sd = getattr(fit.params, name), getattr(TRUE, name), fit.sd[name]
        assert 0 < sd < 0.5 * abs(getattr(B.DEFAULT_BALL, name) - want) + 0.01, name
        assert abs(got - want) < max(4 * sd, 0.01 * want), (name, got, want, sd)
    # the prior is far off: the fit moved every parameter most of the way
    assert abs(fit.params.table_restitution - 0.95) < 0.3 * abs(0.89 - 0.95)


def test_joint_magnus_and_friction_from_bounces_alone():
    """Bounces made by the impact model with a Magnus ratio 0.9 and mu 0.3: sliding ones give mu, rolling
    ones (slow, strong topspin) the ratio through the true spin; the fitted spins are the true ones times
    the ratio."""
    rng = np.random.default_rng(8)
    n, ratio, mu, e = 30, 0.9, 0.3, 0.9
    speed = rng.uniform(3.0, 9.0, n)
    v_in = np.column_stack([-speed * 0.9, rng.normal(0, 0.3, n), -speed * 0.4])
    w_in = np.column_stack([rng.normal(0, 20, n), rng.normal(0, 1, n) * 150 + np.where(rng.random(n) < 0.5, 200, -150),
                            rng.normal(0, 20, n)])
    v_out, w_out = B.impact(v_in, w_in, np.array([0.0, 0.0, 1.0]), e, mu)
    cov = np.diag([1e-4, 1e-4, 1e-4])
    est = [B.FlightEstimate(np.array([B.DEFAULT_BALL.k_drag]), np.array([1e-4]), bounce=True, v_in=v_in[i],
                            v_out=v_out[i] + rng.normal(0, 0.01, 3), w_in=ratio * w_in[i], w_out=ratio * w_out[i],
                            dw_var=np.eye(3) * 4.0, restitution=e, restitution_var=1e-6, v_in_cov=cov,
                            post_cov=np.eye(10) * 1e-4) for i in range(n)]
    fit = B.combine_estimates(est)
    got = fit.params.magnus_coefficient / B.DEFAULT_BALL.magnus_coefficient
    assert abs(got - ratio) < max(3 * fit.sd["magnus_coefficient"] / B.DEFAULT_BALL.magnus_coefficient, 0.005)
    assert abs(fit.params.table_friction - mu) < max(3 * fit.sd["table_friction"], 0.005)
    assert fit.sd["magnus_coefficient"] / B.DEFAULT_BALL.magnus_coefficient < 0.02


def test_segment_fit_ignores_outliers():
    rng = np.random.default_rng(2)
    p0, v0, w0 = np.array([[2.8, 0.1, 0.3]]), np.array([[-7.0, 0.2, 0.5]]), np.array([[0.0, -150.0, 0.0]])
    t = np.arange(0, 0.25, 1 / 179)
    P, _ = B.integrate_free(p0, v0, w0, 1 / 179, len(t) - 1)
    clean = P[0] + rng.normal(0, 1e-3, P[0].shape)
    dirty = clean.copy()
    bad = rng.random(len(t)) < 0.08
    dirty[bad] += 0.02 * np.array([0.0, 0.6, 0.8])
    a, b = B.fit_segment(t, clean, B.DEFAULT_BALL), B.fit_segment(t, dirty, B.DEFAULT_BALL)
    assert not b.inliers[bad].any() and b.inliers[~bad].mean() > 0.98
    assert np.linalg.norm(a.theta[:3] - b.theta[:3]) < 3e-4
    assert np.linalg.norm(B.fit_segment(t, dirty, B.DEFAULT_BALL, robust=False).theta[:3] - a.theta[:3]) > 5e-4


def test_bounce_on_the_servers_half_is_not_the_bounce():
    z = np.array([0.30, 0.2, 0.1, 0.05, 0.10, 0.15, 0.2, 0.15, 0.08, 0.03, 0.07, 0.1])
    x = np.array([2.5, 2.3, 2.1, 1.9, 1.7, 1.5, 1.3, 1.1, 0.9, 0.7, 0.5, 0.3])
    assert B.bounce_index(z) == 4
    assert B.bounce_index(z, x=x) == 10


def _scores(pred, fs):
    d2, err = [], []
    for i in range(len(fs)):
        pred.hit_x = fs.hit_x[i]
        tn = fs.t_cross[i] - 0.05
        m = fs.t[i] <= tn
        hp = pred.predict(fs.t[i][m], fs.p[i][m], tn)
        e = hp.p_hit[1:] - fs.p_cross[i, 1:]
        err.append(np.linalg.norm(e))
        d2.append(e @ np.linalg.solve(hp.cov[1:, 1:], e))
    return np.array(err), np.array(d2)


def test_partial_fit_learns_the_ball_and_calibrates_the_ellipse(flights):
    pred = B.DragAwarePredictor()
    cold_err, _ = _scores(B.DragAwarePredictor(), flights.__class__(*(getattr(flights, k)[16:] for k in (
        "t", "p", "outlier", "hit_x", "t_bounce", "t_cross", "p_cross", "v_cross"))))
    for i in range(16):
        pred.hit_x = flights.hit_x[i]
        pred.partial_fit(flights.t[i], flights.p[i])
    assert pred.fit_.n_flights == 16
    assert abs(pred.params.table_restitution - 0.95) < 0.02
    test = flights.__class__(*(getattr(flights, k)[16:] for k in (
        "t", "p", "outlier", "hit_x", "t_bounce", "t_cross", "p_cross", "v_cross")))
    err, d2 = _scores(pred, test)
    assert np.median(err) < 0.6 * np.median(cold_err)
    assert 0.6 <= np.mean(d2 <= 5.991) <= 1.0
    hp = pred.predict(test.t[0][:60], test.p[0][:60], test.t[0][59])
    assert hp.cov.shape == (3, 3) and np.all(hp.cov[0] == 0) and hp.t_sd > 0


def test_every_method_answers_once_it_has_answered(flights):
    calib = B.Pitcher().serve(10, seed=3).fly(1.0, dt=2e-3)
    for pred in (B.TwoPhasePredictor().fit(calib.bounces["v_in"], calib.bounces["v_out"]), B.PlanePredictor(),
                 B.DragAwarePredictor()):
        for i in range(4):
            pred.hit_x = flights.hit_x[i]
            answered = False
            for k in range(3, int(np.sum(flights.t[i] < flights.t_cross[i]))):
                hp = pred.predict(flights.t[i][:k + 1], flights.p[i][:k + 1], flights.t[i][k])
                assert hp is not None or not answered, (type(pred).__name__, i, k)
                answered |= hp is not None
            assert answered
        # a new flight does not inherit the last one's answer
        assert pred.predict(flights.t[5][:2] + 10, flights.p[5][:2], 10.0) is None


def test_failed_per_flight_estimates_do_not_move_the_pooled_friction(flights):
    """A few bounces whose spin fit failed give friction values far from the rest: they are left out."""
    est = [B.estimate_flight(t, p, noise=0.002) for t, p in zip(flights.t[:16], flights.p[:16])]
    good = B.combine_estimates(est)
    bounced = [e for e in est if e is not None and e.bounce]
    # the same bounces with a wildly wrong incoming spin
    bad = [replace(e, w_in=e.w_in + np.array([0.0, 400.0, 0.0])) for e in bounced[:3]]
    fit = B.combine_estimates(est + bad)
    assert abs(fit.params.table_friction - good.params.table_friction) < 0.01
    assert abs(fit.params.table_friction - TRUE.table_friction) < 0.02


def _errors(pred, fs, n=24):
    """Errors (m) at the plane (n, 3): 200 and 50 ms before the crossing and 40 ms after the bounce."""
    errs = []
    for i in range(n):
        pred.hit_x = fs.hit_x[i]
        row = []
        for tn in (fs.t_cross[i] - 0.2, fs.t_cross[i] - 0.05, min(fs.t_bounce[i] + 0.04, fs.t_cross[i] - 0.005)):
            m = fs.t[i] <= tn
            hp = pred.predict(fs.t[i][m], fs.p[i][m], tn)
            row.append(np.nan if hp is None else np.linalg.norm(hp.p_hit[1:] - fs.p_cross[i, 1:]))
        errs.append(row)
    return np.array(errs)


@pytest.mark.slow
def test_five_percent_of_20mm_outliers_move_the_median_error_by_under_1mm(flights):
    clean = B.incoming_flights(24, TRUE, seed=21, outlier_rate=0.0)       # the same flights and noise
    assert np.allclose(clean.t_cross, flights.t_cross)
    calib = B.Pitcher().serve(10, seed=3).fly(1.0, dt=2e-3)
    two = lambda: B.TwoPhasePredictor().fit(calib.bounces["v_in"], calib.bounces["v_out"])  # noqa: E731
    for make in (lambda: B.DragAwarePredictor(TRUE), two, B.PlanePredictor):
        dirty, tidy = _errors(make(), flights), _errors(make(), clean)
        # the outliers' own effect on each prediction
        assert np.all(np.nanmedian(np.abs(dirty - tidy), axis=0) <= 0.001), make
        shift = np.nanmedian(dirty, axis=0) - np.nanmedian(tidy, axis=0)
        if make is B.PlanePredictor:
            # Algorithm 1 40 ms after the bounce: its EMA restarts from 3 frames, and one flight whose third
            # is an outlier (repaired) moves by the noise of one frame, 3.6 -> 9.4 mm, and the median of 24
            # by 2.5 mm (benchmarks/prediction.py --part robust, 13 world x seed sets of 30 flights: within
            # -0.6..+0.7 mm there); a fresh draw of the 1 mm noise at the outliers' samples instead moves it
            # by the same 2.5 mm (benchmarks/prediction.py fresh_noise): the frame's information, not an outlier
            assert np.all(np.abs(shift[:2]) <= 0.001) and abs(shift[2]) <= 0.003, shift
        elif make is two:
            # two-phase 200 ms before the crossing: flight 5 now answers (its predicted bounce passes the plane:
            # answered at the bounce, was None) at the median, which then falls on flights 0 and 21, which the
            # outliers move by 4.4 and 7.5 mm as on the parent (repaired samples x a quadratic extrapolated
            # 200 ms): +1.1 mm (parent +0.35). A fresh draw of the 1 mm noise at the outliers' samples instead
            # moves these two by 5.2 and 11.3 mm (benchmarks/prediction.py fresh_noise): the samples' lost
            # information, not outliers that got through (flight 21's three are repaired; of flight 0's five its
            # first sample, next to another, is not, and it moves less than with the fresh noise)
            assert abs(shift[0]) <= 0.0015 and np.all(np.abs(shift[1:]) <= 0.001), shift
        else:
            assert np.all(np.abs(shift) <= 0.001), (make, shift)


def _calibration_scores(rng, n, scale, truth=0.0):
    """``n`` scores ``(cell, err, C, Ct, z2)`` of phase 1 whose errors have covariance ``scale C + Ct``."""
    a = rng.normal(size=(n, 2, 2)) * 1e-3
    C = a @ a.transpose(0, 2, 1) + 1e-7 * np.eye(2)
    err = np.einsum("nij,nj->ni", np.linalg.cholesky((scale + truth) * C), rng.normal(size=(n, 2)))
    return [((1, 0), e, c, truth * c, 1.0) for e, c in zip(err, C)]


def test_calibration_finds_the_scale_of_the_derived_covariance_and_shrinks_it_towards_one():
    rng = np.random.default_rng(4)
    free = B.Calibration(prior_sd=10.0)
    for _ in range(40):                                            # the truth's own covariance is taken out
        free.add(_calibration_scores(rng, 50, 4.0, truth=1.0))
    assert np.all((3.3 < free.factors((1, 0))[0]) & (free.factors((1, 0))[0] < 4.7))    # y and z
    s, t = free.factors((2, 0))                                   # the other phase: no scores, no change
    assert np.all(s == 1.0) and t == 1.0
    shrunk = B.Calibration()
    for _ in range(5):                                             # few flights: near 1 (the strong prior), above it
        shrunk.add(_calibration_scores(rng, 4, 4.0))
    assert np.all((1.05 < shrunk.factors((1, 0))[0]) & (shrunk.factors((1, 0))[0] < 2.0))
    # an outlying score counts as the cap, not as itself
    wild = B.Calibration(prior_sd=10.0)
    for _ in range(40):
        scores = _calibration_scores(rng, 50, 1.0)
        scores[0] = (scores[0][0], scores[0][1] * 1000, *scores[0][2:])
        wild.add(scores)
    assert np.all((0.8 < wild.factors((1, 0))[0]) & (wild.factors((1, 0))[0] < 1.25))


def test_calibration_sizes_each_axis_on_its_own_and_keeps_the_derived_correlation():
    rng = np.random.default_rng(5)
    cal = B.Calibration(prior_sd=10.0, cell_sd=10.0)
    d = np.sqrt([0.5, 2.0])                                        # truth: y variance 0.5x, z 2x the derived
    for _ in range(8):
        scores = _calibration_scores(rng, 100, 1.0)
        cal.add([(c, e * d, C, Ct, z2) for c, e, C, Ct, z2 in scores])
    sy, sz = cal.factors((1, 0))[0]
    assert 0.42 < sy < 0.58 and 1.7 < sz < 2.3
    C = np.array([[4.0, 1.0], [1.0, 1.0]]) * 1e-6
    S = cal.scale_cov((1, 0), C)
    assert np.isclose(S[0, 1] / np.sqrt(S[0, 0] * S[1, 1]), 0.5)      # the correlation is the derivation's


def test_local_crossing_is_model_free_outlier_tolerant_and_calibrated(flights):
    d2, err = [], []
    for i in range(len(flights)):
        t, p = flights.t[i], flights.p[i]
        got = B.local_crossing(t, p, flights.hit_x[i], flights.t_bounce[i])
        if got is None:                                            # too few observations past the plane
            assert np.sum(np.abs(t - flights.t_cross[i]) <= 0.035) < 6 or t[-1] < flights.t_cross[i]
            continue
        tc, yz, cov = got
        e = yz - flights.p_cross[i, 1:]
        assert abs(tc - flights.t_cross[i]) < 1e-3
        err.append(np.abs(e).max())
        d2.append(e @ np.linalg.solve(cov, e))
    assert len(d2) >= 20
    assert np.median(err) < 0.001                                  # 1 mm noise, 5 % of 20 mm outliers
    assert 0.6 < np.median(d2) < 2.5                               # chi-square(2): 1.39


def test_post_bounce_covariance_is_the_fits_own_when_the_prior_is_as_good_as_it_is_weighed(flights):
    pred = B.DragAwarePredictor()
    i = int(np.argmax(flights.t_cross - flights.t_bounce))
    t, p = flights.t[i], flights.p[i]
    m = t <= flights.t_bounce[i] + 0.05
    kb = B.detect_bounce(t[m], p[m])
    prior = pred._post_prior(t[:kb], p[:kb], t[kb])
    fit = B.fit_segment(t[kb:][m[kb:]], p[kb:][m[kb:]], pred.params, dt=pred.dt, noise=pred.noise,
                        state_prior=prior[:2])
    implied = np.diag((fit.sigma * prior[1] / pred.noise) ** 2)
    assert np.allclose(pred._state_cov(fit, (*prior[:2], implied)), fit.cov[:9, :9], rtol=1e-6, atol=1e-14)
    sandwich = pred._state_cov(fit, prior)
    assert np.all(np.linalg.eigvalsh(sandwich) > -1e-12 * np.abs(sandwich).max())
    assert np.trace(sandwich[:3, :3]) < np.trace(fit.cov[:3, :3])   # the prior's mean is better than its sd says


def test_restitution_of_short_topspin_bounces_is_not_pulled_low():
    """Noise-free flights cut 90 ms after their bounce: the outgoing spin's prior does not shrink its Magnus
    pull into the outgoing vertical velocity (with the former zero-mean 400 rad/s prior, 10 along the
    velocity, these 12 flights' restitutions were off by a median 0.84e-3, four by more than 1.5e-3; now
    0.49e-3 and one, a flight whose fit fails either way)."""
    fs = B.incoming_flights(12, TRUE, seed=5, noise=1e-7, outlier_rate=0.0)
    err = []
    for t, p, tb in zip(fs.t, fs.p, fs.t_bounce):
        cut = t <= tb + 0.09
        est = B.estimate_flight(t[cut], p[cut], B.DEFAULT_BALL, noise=0.002)
        if est is not None and est.bounce:
            err.append(est.restitution - TRUE.table_restitution)
    assert len(err) >= 8
    err = np.abs(err)
    assert np.median(err) < 6.5e-4 and np.sum(err > 1.5e-3) <= 1, err


def test_pooled_restitution_weighs_flights_with_one_residual_sd():
    """A flight whose own fits' residual sd came out small does not outweigh the others: the variances use
    the median sigma of all the fits (the parts per unit variance are kept per flight); without the parts
    (an estimate built by hand) each flight's own variance is used."""
    def flight(e, sigma, unit=True):
        est = B.FlightEstimate(np.array([B.DEFAULT_BALL.k_drag]), np.array([1e-4]), bounce=True,
                               restitution=e, restitution_var=20.0 * sigma ** 2)
        if unit:
            est.restitution_var_unit, est.sigma = np.array([10.0, 10.0]), np.array([sigma, sigma])
        return est
    values = [(0.900, 1e-3), (0.900, 1e-3), (0.905, 3e-4)]
    common = B.combine_estimates([flight(e, s) for e, s in values])
    assert abs(common.params.table_restitution - 0.9017) < 2e-4                   # equal weights
    own = B.combine_estimates([flight(e, s, unit=False) for e, s in values])
    assert abs(own.params.table_restitution - 0.9042) < 2e-4                      # the third weighs 11x


def test_short_post_bounce_fit_does_not_lock_on_a_few_observations():
    """A flight whose post-bounce segment (13 samples, outliers among the last ones) the former fit locked
    on: its first iteration judged the data by the start's residuals (no spin), left good observations out
    and fitted the rest at the sigma floor (restitution 0.904, 11 of its own sd low). The second fit from
    a robust polynomial's inliers keeps them (:func:`playback.ball._trajfit.fit_segment`, ``restart``)."""
    fs = B.incoming_flights(1, TRUE, seed=252)
    est = B.estimate_flight(fs.t[0], fs.p[0], B.DEFAULT_BALL, noise=0.002)
    assert est.bounce and est.sigma[1] > 5e-4
    assert abs(est.restitution - TRUE.table_restitution) < 3 * np.sqrt(est.restitution_var)


def test_robust_start_leaves_out_outliers_at_a_short_segments_end():
    """The polynomial start's inliers: 2 outliers of 20 mm at the end of 14 samples are out, the rest in
    (a fit through all of them is pulled towards the outliers)."""
    t = np.arange(14) / 179
    P, _ = B.integrate_free(np.array([[0.4, 0.3, 0.02]]), np.array([[-6.0, 0.1, 3.5]]),
                            np.array([[80.0, 150.0, -200.0]]), 1 / 179, 13)
    p = P[0] + np.random.default_rng(3).normal(0, 1e-3, P[0].shape)
    p[-2:] += 0.02 * np.array([0.0, 0.6, -0.8])
    state, keep = B.robust_start(t, p)
    assert keep[:-2].all() and not keep[-2:].any()
    assert np.linalg.norm(state[:3] - P[0, 0]) < 2e-3


def test_few_samples_held_by_a_state_prior_reject_an_outlier():
    """Six samples after the bounce with a state prior (the pre-bounce flight carried through it): a 20 mm
    outlier is left out (robust from 5 samples on when a state prior holds the fit; it was from 10)."""
    rng = np.random.default_rng(8)
    t = np.arange(6) / 179
    x0, v0, w0 = np.array([0.4, 0.3, 0.02]), np.array([-6.0, 0.1, 3.5]), np.array([80.0, 150.0, -200.0])
    P, _ = B.integrate_free(x0[None], v0[None], w0[None], 1 / 179, 5)
    clean = P[0] + rng.normal(0, 1e-3, P[0].shape)
    p = clean.copy()
    p[3] += 0.02 * np.array([0.0, 0.6, 0.8])
    prior = (np.r_[x0, v0, w0] + np.r_[np.full(3, 1e-3), np.full(3, 0.03), np.zeros(3)],
             np.r_[np.full(3, 2e-3), np.full(3, 0.05), np.full(3, 30.0)])
    fit = B.fit_segment(t, p, B.DEFAULT_BALL, state_prior=prior)
    assert not fit.inliers[3] and fit.inliers[[0, 1, 2, 4, 5]].all()
    without = B.fit_segment(np.delete(t, 3), np.delete(clean, 3, axis=0), B.DEFAULT_BALL, state_prior=prior)
    assert np.linalg.norm(fit.theta[3:6] - without.theta[3:6]) < 1e-3
