"""Knot selection from the PCA."""

import numpy as np
from scipy.interpolate import BPoly

from patterns.knots import (knot_error, pca_knots, segment_errors, subspace_matrix, uniform_knots,
                            uniform_knots_with_hit)
from patterns.pattern import hermite5
from patterns.patternset import grid_times
from patterns.pca import StrokePCA, align_strokes
from tests.helpers.stroke_family import make_strokes


def test_hermite5_is_the_quintic_hermite_spline():
    rng = np.random.default_rng(0)
    tk = np.sort(rng.uniform(0, 2, 7))
    y, dy, ddy = rng.normal(size=(3, 7, 4))
    t = np.linspace(tk[0], tk[-1], 300)
    ref = BPoly.from_derivatives(tk, np.stack([y, dy, ddy], axis=1))
    np.testing.assert_allclose(hermite5(tk, y, dy, ddy, t), ref(t), atol=1e-10)
    np.testing.assert_allclose(hermite5(tk, y, dy, ddy, tk), y, atol=1e-12)


def test_pca_knots_beat_uniform_knots_and_contain_start_hit_end():
    s = make_strokes(20, seed=5, n=80)
    a = align_strokes(s)
    pca = StrokePCA(0.999).fit(a)
    times = grid_times(a.hit_index, 80, a.pre_durations.mean(), a.post_durations.mean())
    y = subspace_matrix(pca)
    # the subspace matrix carries the total training error: compare with the explicit sum
    rec = pca.inverse_transform(pca.scores_)
    w = np.array([1, 1, 1, 0.1, 0.1, 0.1])
    explicit = sum(knot_error(times, (r * w), uniform_knots(80, 8)) for r in rec)
    np.testing.assert_allclose(knot_error(times, y, uniform_knots(80, 8)), explicit, rtol=1e-6)
    for n_knots in (6, 8, 10):
        k = pca_knots(pca, times, a.hit_index, n_knots)
        assert len(k) == n_knots and {0, a.hit_index, 79} <= set(k.tolist())
        u = uniform_knots_with_hit(80, n_knots, a.hit_index)
        assert knot_error(times, y, k) < 0.7 * knot_error(times, y, u)
        assert knot_error(times, y, k) < knot_error(times, y, uniform_knots(80, n_knots))


def test_all_points_as_knots_reproduce_the_curve():
    t = np.linspace(0, 1, 30)
    y = np.column_stack([np.sin(3 * t), t**3])
    assert knot_error(t, y, np.arange(30)) < 1e-20


def test_segment_errors_are_each_intervals_own_hermite_residual_to_the_bit():
    rng = np.random.default_rng(3)
    for trial in range(6):
        n, c = int(rng.integers(6, 30)), int(rng.integers(1, 5))
        t = np.cumsum(rng.uniform(0.01, 0.1, n))
        y, dy, ddy = rng.normal(size=(3, n, c))
        cand = np.unique(np.concatenate([rng.choice(n, n // 2, replace=False), [0, n - 1]]))
        barrier = int(rng.integers(1, n - 1)) if trial % 2 else None
        ref = np.full((len(cand), len(cand)), np.inf)
        for i, a in enumerate(cand):                  # the definition: one spline piece per interval
            for j in range(i + 1, len(cand)):
                b = cand[j]
                if barrier is not None and a < barrier < b:
                    break
                r = y[a + 1:b] - hermite5(t[[a, b]], y[[a, b]], dy[[a, b]], ddy[[a, b]], t[a + 1:b])
                ref[i, j] = float(np.sum(r * r))
        np.testing.assert_array_equal(segment_errors(t, y, cand, dy, ddy, barrier), ref)
