"""StoppingDetector: Eqs. 6–10, agreement with scikit-learn's QDA, EM, streaming, degenerate fits."""
from __future__ import annotations

import warnings

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.discriminant_analysis import QuadraticDiscriminantAnalysis
from sklearn.exceptions import NotFittedError
from sklearn.utils.estimator_checks import parametrize_with_checks

from mocap.base import InputError
from segment.detector import DegenerateFitWarning, StoppingDetector
from segment.features import lagged_features
from segment.segmentation import segment_features


def _two_classes(seed=0, n0=3000, n1=2000):
    rng = np.random.default_rng(seed)
    X0 = rng.normal([0.01, 0.01, 0.0, 0.1], [0.005, 0.006, 0.002, 0.05], (n0, 4))
    C = np.array([[1.0, 0.8, 0, 0.5], [0.8, 1.0, 0, 0.4], [0, 0, 0.04, 0], [0.5, 0.4, 0, 4.0]])
    X1 = rng.multivariate_normal([2, 2, 0.0, 3], C, n1)
    return np.r_[X0, X1], np.r_[np.zeros(n0, int), np.ones(n1, int)]


def test_supervised_fit_is_eqs_7_8():
    X, y = _two_classes()
    det = StoppingDetector().fit(X, y)
    for i in (0, 1):
        Xi = X[y == i]
        np.testing.assert_allclose(det.means_[i], Xi.mean(axis=0), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(det.covariances_[i], np.cov(Xi, rowvar=False, bias=True), rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(det.priors_, [0.6, 0.4])


def test_agrees_with_sklearn_qda_given_the_same_labels():
    X, y = _two_classes(1)
    det = StoppingDetector().fit(X, y)
    # tol: sklearn's default rank tolerance (1e-4 on variances) rejects the narrow static class
    qda = QuadraticDiscriminantAnalysis(store_covariance=True, tol=1e-12).fit(X, y)
    np.testing.assert_allclose(det.means_, qda.means_, rtol=1e-12)
    n = np.bincount(y)[:, None, None]
    cov = np.asarray(qda.covariance_)
    # scikit-learn ≥ 1.6 divides by n (ML, Eq. 8); older versions by n - 1
    assert (np.allclose(det.covariances_, cov, rtol=1e-9)
            or np.allclose(det.covariances_ * n / (n - 1), cov, rtol=1e-9))
    Xt, _ = _two_classes(2)
    agree = (det.predict(Xt) == qda.predict(Xt)).mean()
    assert agree >= 0.999
    np.testing.assert_allclose(det.predict_proba(Xt), qda.predict_proba(Xt), atol=2e-3)


def test_decision_function_is_eq9_log_odds():
    X, y = _two_classes(3)
    det = StoppingDetector().fit(X, y)
    P = det.predict_proba(X[:500])
    d = det.decision_function(X[:500])
    ok = (P.min(axis=1) > 1e-12)
    np.testing.assert_allclose(d[ok], np.log(P[ok, 1] / P[ok, 0]), rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(det.predict(X[:500]), np.argmax(P, axis=1))      # Eq. 10
    assert det.score(X, y) > 0.999


def test_unsupervised_em_recovers_the_classes():
    X, y = _two_classes(4)
    det = StoppingDetector().fit(X)
    assert det.converged_
    assert det.means_[0, 0] < det.means_[1, 0]                 # class 0 is static
    assert (det.predict(X) == y).mean() > 0.999
    np.testing.assert_allclose(det.priors_, [0.6, 0.4], atol=0.01)
    np.testing.assert_allclose(det.means_[1], [2, 2, 0, 3], atol=0.15)


def test_subsampled_em_matches_full_em():
    X, _ = _two_classes(5, 6000, 4000)
    full = StoppingDetector(max_em_samples=None).fit(X)
    sub = StoppingDetector(max_em_samples=2000).fit(X)
    np.testing.assert_allclose(sub.means_, full.means_, rtol=0.02, atol=1e-4)
    assert (sub.predict(X) == full.predict(X)).mean() > 0.999


def test_collinear_paper_features_fit_without_regularisation():
    """[s_t, s_{t-1}, s_t - s_{t-1}] is rank 2: the detector works in its column space."""
    rng = np.random.default_rng(6)
    s = np.abs(np.concatenate([rng.normal(0.01, 0.004, 2000), 1.5 + rng.normal(0, 0.5, 1500)]))
    X = lagged_features(s)
    with warnings.catch_warnings():
        warnings.simplefilter("error", DegenerateFitWarning)
        det = StoppingDetector().fit(X)
    assert det.basis_.shape == (3, 2)
    assert not det.regularized_.any()
    y = np.r_[np.zeros(2000, int), np.ones(1500, int)]
    assert (det.predict(X) == y).mean() > 0.99


def test_singular_class_covariance_is_regularised_with_a_warning():
    X, y = _two_classes(7)
    X[y == 0] = [0.0, 0.0, 0.0, 0.0]                          # a perfectly still static class
    with pytest.warns(DegenerateFitWarning, match="regularised"):
        det = StoppingDetector().fit(X, y)
    assert det.regularized_[0] and not det.regularized_[1]
    assert np.isfinite(det.decision_function(X)).all()
    assert (det.predict(X) == y).mean() > 0.999


def test_one_class_data_warns():
    rng = np.random.default_rng(8)
    X = lagged_features(np.abs(rng.normal(0.01, 0.004, 5000)))     # only sway: all static
    with pytest.warns(DegenerateFitWarning, match="one class"):
        StoppingDetector().fit(X)


def test_wrist_session_with_strokes_fits_without_the_one_class_warning(shared_data):
    """A real wrist-IMU session (79 strokes at the ball machine's rhythm): its class means are
    only 4.3 σ0 apart, but the classes expect 2 % misclassification, so no one-class warning."""
    from mocap.io import Recording, roles_except
    from segment.segmentation import segment_recording

    rec = Recording.load(shared_data / "applewatch-sessions" / "fast_block_2021-04-08_19_29_48",
                         skip=roles_except("imu"))
    with warnings.catch_warnings():
        warnings.simplefilter("error", DegenerateFitWarning)
        seg = segment_recording(rec, "imu")
    assert seg.detector.separation_ < 5 and seg.detector.bayes_error_ < 0.05
    assert len(seg.segments) > 70


def test_bad_input_errors():
    with pytest.raises(InputError, match="too short"):
        StoppingDetector().fit(np.ones((5, 3)))
    X, y = _two_classes(9)
    Xn = X.copy()
    Xn[10, 2] = np.nan
    with pytest.raises(InputError, match="NaN"):
        StoppingDetector().fit(Xn)
    with pytest.raises(InputError, match="both classes"):
        StoppingDetector().fit(X, np.zeros(len(X), int))
    det = StoppingDetector().fit(X, y)
    with pytest.raises(InputError, match="features"):
        det.predict(X[:, :3])


def test_partial_fit_with_labels_equals_batch_fit():
    X, y = _two_classes(10)
    perm = np.random.default_rng(0).permutation(len(X))
    X, y = X[perm], y[perm]
    batch = StoppingDetector().fit(X, y)
    stream = StoppingDetector()
    for part in np.array_split(np.arange(len(X)), 5):
        stream.partial_fit(X[part], y[part])
    np.testing.assert_allclose(stream.means_, batch.means_, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(stream.covariances_, batch.covariances_, rtol=1e-8, atol=1e-14)
    np.testing.assert_allclose(stream.priors_, batch.priors_)


def test_partial_fit_unsupervised_adapts_to_a_noisier_sensor():
    X, _ = _two_classes(11)
    det = StoppingDetector(memory=2000).fit(X)
    before = det.covariances_[0, 0, 0]
    rng = np.random.default_rng(12)
    noisier = rng.normal([0.02, 0.02, 0.0, 0.15], [0.01, 0.01, 0.004, 0.08], (500, 4))
    for _ in range(10):
        det.partial_fit(noisier)
    assert det.covariances_[0, 0, 0] > 2.5 * before
    assert abs(det.means_[0, 0] - 0.02) < 0.004


def test_is_a_scikit_learn_estimator():
    det = StoppingDetector(reg_covar=1e-8, memory=100)
    c = clone(det)
    assert c.get_params()["memory"] == 100 and c.get_params()["reg_covar"] == 1e-8
    X, y = _two_classes(13)
    assert list(c.fit(X, y).classes_) == [0, 1]
    assert c.get_params() == det.get_params()                  # fit changed no hyper-parameter
    with pytest.raises(NotFittedError):
        StoppingDetector().predict(X)


@pytest.mark.filterwarnings("ignore::segment.detector.DegenerateFitWarning")   # the checks' random data
@parametrize_with_checks([StoppingDetector()])
def test_scikit_learn_check_estimator(estimator, check):
    check(estimator)


def test_any_two_labels_and_segmentation_with_a_supervised_detector():
    """Labels need not be 0/1: 'dynamic' sorts before 'static', and segmentation still finds the
    more active class as the dynamic one."""
    X, y = _two_classes(15)
    names = np.where(y == 1, "dynamic", "static")
    det = StoppingDetector().fit(X, names)
    assert list(det.classes_) == ["dynamic", "static"]
    np.testing.assert_array_equal(det.predict(X) == "dynamic", StoppingDetector().fit(X, y).predict(X) == 1)
    t = np.arange(len(X)) * 0.01
    order = np.r_[np.flatnonzero(y == 0)[:1000], np.flatnonzero(y == 1)[:300], np.flatnonzero(y == 0)[1000:2000]]
    found = segment_features(t[:len(order)], X[order], detector=det)
    assert len(found.segments) == 1
    assert found.segments.t_start[0] == pytest.approx(t[1000]) and found.segments.t_end[0] == pytest.approx(t[1299])


def test_decision_is_exact_for_a_very_tight_class_far_from_zero():
    """x ≈ μ of a class with σ = 1e-7: the fast expanded quadratic form would cancel badly."""
    rng = np.random.default_rng(14)
    X0 = 5.0 + 1e-7 * rng.standard_normal((500, 2))
    X1 = rng.normal(3.0, 1.0, (500, 2))
    X, y = np.r_[X0, X1], np.r_[np.zeros(500, int), np.ones(500, int)]
    det = StoppingDetector().fit(X, y)
    qda = QuadraticDiscriminantAnalysis(tol=1e-20).fit(X, y)
    np.testing.assert_allclose(det.decision_function(X0[:50]), qda.decision_function(X0[:50]), rtol=1e-6)
    assert (det.predict(X0) == 0).all()
