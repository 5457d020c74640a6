"""Generalisation to unseen hitting points: LWR, Gaussian conditioning, ridge; far-out warnings."""
import warnings

import numpy as np
import pytest
from sklearn.exceptions import NotFittedError
from sklearn.utils.estimator_checks import parametrize_with_checks

from mocap.sim import simulate_session
from mocap.base import Trajectory
from patterns.generalize import ExtrapolationWarning, LWRMap, condition_on_hit, extrapolation
from patterns.patternset import learn
from patterns.pca import align_strokes
from segment.resample import resample_strokes
from tests.helpers.stroke_family import make_strokes


def test_lwr_is_exact_on_linear_maps_and_beats_a_global_line_on_curved_ones():
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, (60, 3))
    Y = X @ [[1.0, -2.0], [0.5, 0.0], [0.0, 3.0]] + [0.1, -0.2]
    m = LWRMap(ridge=0.0).fit(X, Y)
    q = rng.uniform(-0.8, 0.8, (10, 3))
    np.testing.assert_allclose(m.predict(q), q @ [[1.0, -2.0], [0.5, 0.0], [0.0, 3.0]] + [0.1, -0.2], atol=1e-8)
    f = lambda x: np.sin(3 * x[:, 0]) + x[:, 1] ** 2
    X = rng.uniform(-1, 1, (300, 3))
    lwr = LWRMap().fit(X, f(X))
    A = np.column_stack([np.ones(300), X])
    beta = np.linalg.lstsq(A, f(X), rcond=None)[0]
    err_lwr = np.sqrt(np.mean((lwr.predict(q) - f(q)) ** 2))
    err_lin = np.sqrt(np.mean((np.column_stack([np.ones(10), q]) @ beta - f(q)) ** 2))
    assert err_lwr < 0.5 * err_lin
    assert lwr.bandwidth_ in lwr.bandwidths


@parametrize_with_checks([LWRMap(bandwidths=(0.5, 2.0))])    # two bandwidths: the search, 4x faster
def test_lwr_map_passes_scikit_learn_check_estimator(estimator, check):
    check(estimator)


def test_lwr_map_validates_its_input():
    X = np.random.default_rng(3).normal(size=(20, 3))
    with pytest.raises(NotFittedError):
        LWRMap().predict(X)
    m = LWRMap().fit(X, X[:, 0])
    assert m.n_features_in_ == 3 and m.predict(X[:4]).shape == (4,)
    assert m.get_params() == LWRMap().get_params()              # fit changed no hyper-parameter
    bad = X.copy()
    bad[5, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        LWRMap().fit(bad, X[:, 0])
    with pytest.raises(ValueError, match="features"):
        m.predict(X[:, :2])


def test_gaussian_conditioning_meets_the_observation_and_shrinks_the_covariance():
    rng = np.random.default_rng(1)
    cov = np.diag([4.0, 1.0, 0.25, 0.1])
    H = rng.normal(size=(2, 4))
    target = np.array([0.3, -0.7])
    mean, post = condition_on_hit(np.zeros(4), cov, np.array([0.1, 0.1]), H, target, noise=1e-6)
    np.testing.assert_allclose(0.1 + H @ mean, target, atol=1e-6)
    assert np.all(np.linalg.eigvalsh(cov - post) > -1e-12)
    np.testing.assert_allclose(H @ post @ H.T, 0.0, atol=1e-6)


@pytest.fixture(scope="module")
def family():
    return make_strokes(31, seed=7, n=70)


def test_synthesised_strokes_beat_the_shifted_mean_stroke(family):
    held = [3, 11, 19, 27]
    ps = learn(family.subset([i for i in range(len(family)) if i not in held]), n_knots=10)
    errs = {m: [] for m in ("lwr+condition", "lwr", "ridge", "mean")}
    for j in held:
        a = align_strokes(family.subset([j]), n_points=ps.n_points, q_ref=ps.q_ref, hit_index=ps.hit_index)
        truth = a.features[0, :, :3]
        hit = truth[ps.hit_index]
        for m in errs:
            pat = ps.mean_pattern(shift_to=hit) if m == "mean" else ps.synthesize(hit, method=m)
            h = ps.hit_index
            t = np.r_[np.linspace(0, pat.hit_time, h + 1), np.linspace(pat.hit_time, pat.duration, ps.n_points - h)[1:]]
            e = pat.evaluate(t).p - truth
            assert np.linalg.norm(e[h]) < 1e-4        # exactly through the requested hit
            errs[m].append(np.sqrt(np.mean(np.sum(e**2, axis=1))))
    rmse = {m: float(np.mean(v)) for m, v in errs.items()}
    assert rmse["lwr+condition"] < 0.5 * rmse["mean"]
    assert rmse["lwr"] < 0.5 * rmse["mean"]
    assert rmse["lwr"] < rmse["ridge"]


def test_far_out_hitting_point_warns_and_says_how_far(family):
    ps = learn(family.subset(range(12)), n_knots=8)
    centre = ps.hit_positions.mean(axis=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ps.synthesize(centre)                  # inside: no warning
    far = centre + [0.0, 0.0, 0.5]
    info = extrapolation(ps.hit_positions, far)
    with pytest.warns(ExtrapolationWarning, match=f"{info['outside']:.3f} m outside"):
        ps.synthesize(far)
    assert info["outside"] > 0.3 and info["nearest"] > info["outside"]


def test_simulated_strokes_generalise_from_the_hitting_point_alone():
    """Issue 6's generalisation target on the simulator: a held-out stroke synthesised from its
    hitting position alone is within 15 mm RMS over the stroke and at least 2x better than the mean
    stroke shifted there (the simulated stroke adapts to its ball; its ready pose does not)."""
    rec = simulate_session(n_strokes=30, seed=3)
    s = resample_strokes(Trajectory.from_frame(rec.truth), rec.strokes, n=100)
    held = [2, 9, 16, 23]
    ps = learn(s.subset([i for i in range(len(s)) if i not in held]), n_knots=10)
    errs = {"lwr+condition": [], "mean": []}
    for j in held:
        a = align_strokes(s.subset([j]), n_points=ps.n_points, q_ref=ps.q_ref, hit_index=ps.hit_index)
        truth, h = a.features[0, :, :3], ps.hit_index
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ExtrapolationWarning)
            pats = {"lwr+condition": ps.synthesize(truth[h]), "mean": ps.mean_pattern(shift_to=truth[h])}
        for m, pat in pats.items():
            t = np.r_[np.linspace(0, pat.hit_time, h + 1), np.linspace(pat.hit_time, pat.duration, ps.n_points - h)[1:]]
            errs[m].append(np.sqrt(np.mean(np.sum((pat.evaluate(t).p - truth) ** 2, axis=1))))
    rmse = {m: float(np.mean(v)) for m, v in errs.items()}
    assert rmse["lwr+condition"] < 0.015
    assert rmse["lwr+condition"] < 0.5 * rmse["mean"]
