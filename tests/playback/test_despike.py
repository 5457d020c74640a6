"""Outliers of the polynomial and EMA predictors' input: repaired (also beside the bounce), or gated by the EMA."""
from __future__ import annotations

import numpy as np

from playback import ball as B
from playback.ball import repair_spikes


def _observed(seed=0):
    """A drag-free flight through its bounce (restitution 0.9, no friction) at 179 Hz with 1 mm noise: times,
    truth, observations and the bounce index (closed form: no integration to compile)."""
    g, r = 9.81, B.DEFAULT_BALL.radius
    p0, v0 = np.array([1.25, 0.1, 0.30]), np.array([-4.0, -0.2, -0.5])
    tb = (v0[2] + np.sqrt(v0[2] ** 2 + 2 * g * (p0[2] - r))) / g
    t = np.arange(0.001, 0.4, 1 / 179)
    s = np.where(t < tb, t, t - tb)
    vz = np.where(t < tb, v0[2], 0.9 * (g * tb - v0[2]))
    z = np.where(t < tb, p0[2], r) + vz * s - 0.5 * g * s * s
    truth = np.column_stack([p0[0] + v0[0] * t, p0[1] + v0[1] * t, z])
    p = truth + np.random.default_rng(seed).normal(0, 1e-3, truth.shape)
    return t, truth, p, B.detect_bounce(t, truth)


def test_outliers_beside_each_other_and_beside_the_bounce_are_found_and_repaired():
    t, truth, p, kb = _observed()
    assert kb is not None and 20 < kb < len(t) - 20
    clean, flagged = repair_spikes(t, p)
    assert not flagged.any() and clean is p
    planted = np.array([10, 11, kb - 1, kb + 8, len(t) - 1])       # a pair, the lowest before the bounce, the newest
    rng = np.random.default_rng(1)
    d = rng.normal(size=(len(planted), 3))
    bad = p.copy()
    bad[planted] += 0.02 * d / np.linalg.norm(d, axis=1, keepdims=True)
    fixed, flagged = repair_spikes(t, bad)
    np.testing.assert_array_equal(np.flatnonzero(flagged), planted)
    assert np.abs(fixed[planted] - truth[planted]).max() < 0.004
    assert np.array_equal(fixed[~flagged], bad[~flagged])


def test_the_ema_robust_gate_ignores_a_far_innovation_once_without_restarting():
    t, truth, p, kb = _observed(seed=2)
    t, p = t[:kb - 5], p[:kb - 5].copy()                                    # before the bounce, above the table
    p[-3] += np.array([0.0, 0.02, 0.0])                                     # 20 mm off, two frames before the end
    gated = B.EMAFilter(robust_gate=4.0)
    ph, vh = gated.run(t, p)
    plain_p, _ = B.EMAFilter().run(t, p)
    assert np.isfinite(ph[2:]).all()                                        # no restart: a state from the 3rd frame on
    dt = t[-3] - t[-4]
    predicted = ph[-4] + vh[-4] * dt + 0.5 * np.asarray(B.DEFAULT_BALL.gravity) * dt * dt
    np.testing.assert_allclose(ph[-3], predicted, atol=1e-12)               # not folded in
    assert abs(plain_p[-1, 1] - truth[len(t) - 1, 1]) > 2 * abs(ph[-1, 1] - truth[len(t) - 1, 1])
    wild = B.EMAFilter(robust_gate=4.0)
    q = p.copy()
    q[-3:] += np.array([0.0, 0.05, 0.0])                                    # the ball is elsewhere: taken back
    qh, _ = wild.run(t, q)
    assert qh[-2, 1] - ph[-2, 1] > 0.005


def test_a_pair_of_outliers_at_a_segments_start_is_repaired_from_its_nearest_neighbours():
    """The first two samples out: their repair extrapolates the 12 nearest samples' quadratic (a quadratic
    through the 5 on their one side, the window's share, extrapolated two samples out missed by 5-8 mm)."""
    errs = []
    for seed in range(6):
        t, truth, p, _ = _observed(seed)
        bad = p.copy()
        bad[:2] += 0.02 * np.array([[0.0, 0.6, 0.8], [0.8, 0.0, -0.6]])
        fixed, flagged = repair_spikes(t, bad)
        assert flagged[:2].all()
        errs.append(np.linalg.norm(fixed[:2] - truth[:2], axis=1))
    assert np.max(errs) < 0.0045 and np.median(errs) < 0.002


def test_an_outlier_among_the_first_three_post_bounce_samples_is_judged_by_the_bounce():
    """Three samples after the bounce, one of them 20 mm out: too few for the local fits (3 neighbours), so the
    bounce's local model judges them (the path continues from where the pre-bounce samples meet the table);
    the outlier is found, wherever it is among the three, and repaired within a few mm; clean, none is flagged.
    The outliers are horizontal: one up or down can hide the bounce from the bounce rule (a rise it needs
    confirmed twice, or the lowest sample) before any repair."""
    errs = []
    for seed in range(4):
        t, truth, p, kb = _observed(seed)
        t, truth, p = t[:kb + 3], truth[:kb + 3], p[:kb + 3]
        fixed, flagged = repair_spikes(t, p)
        assert not flagged.any(), seed
        for j in range(3):
            bad = p.copy()
            d = np.r_[np.random.default_rng(10 * seed + j).normal(size=2), 0.0]
            bad[kb + j] += 0.02 * d / np.linalg.norm(d)
            fixed, flagged = repair_spikes(t, bad)
            assert np.array_equal(np.flatnonzero(flagged), [kb + j]), (seed, j)
            errs.append(np.linalg.norm(fixed[kb + j] - truth[kb + j]))
    assert np.max(errs) < 0.005 and np.median(errs) < 0.003, errs
