"""Curvature compaction (time-synchronised 6-D Douglas–Peucker)."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from patterns.compaction import compact_curve, compact_strokes
from patterns.pca import align_strokes
from tests.helpers.stroke_family import make_strokes


def test_uniform_straight_motion_compacts_to_its_ends():
    t = np.linspace(0, 1, 50)
    y = np.outer(t, [0.3, -0.2, 0.1, 0.5, 0.0, -0.4])
    np.testing.assert_array_equal(compact_curve(t, y, 1e-4), [0, 49])


def test_a_corner_is_kept():
    t = np.linspace(0, 1, 41)
    y = np.zeros((41, 6))
    y[:, 0] = np.minimum(t, 1 - t)          # a tent: the corner at t = 0.5
    assert 20 in compact_curve(t, y, 1e-4)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), tol=st.floats(1e-4, 2e-2))
def test_every_dropped_point_is_within_tolerance_of_its_chord(seed, tol):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.5, 1.5, 60))
    y = np.cumsum(rng.normal(0, 0.01, (60, 6)), axis=0)
    keep = compact_curve(t, y, tol, angle_scale=0.1)
    z = np.concatenate([y[:, :3], 0.1 * y[:, 3:]], axis=1)
    for a, b in zip(keep[:-1], keep[1:]):
        u = (t[a:b + 1] - t[a]) / (t[b] - t[a])
        chord = z[a] + u[:, None] * (z[b] - z[a])
        assert np.linalg.norm(z[a:b + 1] - chord, axis=1).max() <= tol + 1e-12


def test_stroke_compaction_reduces_and_concentrates_near_the_hit():
    s = make_strokes(8, seed=4, n=100)
    a = align_strokes(s)
    c = compact_strokes(a.times, a.features, tolerance=0.002)
    assert 0.05 < c.reduction_ratio < 0.6
    f = c.frequency()
    assert f[0] == 1.0 and f[-1] == 1.0
    assert set(c.union) <= set(range(100))


def _reference_compaction(t, y, tolerance, angle_scale=0.1):
    """The Douglas-Peucker loop as it was written before (np.linalg.norm of the chord gaps)."""
    z = np.concatenate([y[:, :3], angle_scale * y[:, 3:]], axis=1)
    keep = np.zeros(len(t), dtype=bool)
    keep[[0, len(t) - 1]] = True
    stack = [(0, len(t) - 1)]
    while stack:
        a, b = stack.pop()
        if b - a < 2:
            continue
        u = (t[a + 1:b] - t[a]) / (t[b] - t[a])
        dev = np.linalg.norm(z[a + 1:b] - (z[a] + u[:, None] * (z[b] - z[a])), axis=1)
        j = int(np.argmax(dev))
        if dev[j] > tolerance:
            keep[a + 1 + j] = True
            stack.extend([(a, a + 1 + j), (a + 1 + j, b)])
    return np.flatnonzero(keep)


@pytest.mark.parametrize("seed", range(4))
def test_kept_points_are_those_of_the_norm_based_loop(seed):
    # the loop sums the squared gaps itself (speed, issue 18): the same deviations, bit for bit
    rng = np.random.default_rng(seed)
    for tol in (1e-4, 2e-3, 1e-2):
        n = int(rng.integers(3, 400))
        t = np.cumsum(rng.uniform(0.001, 0.02, n))
        y = np.cumsum(rng.normal(0.0, 0.01, (n, 6)), axis=0)
        assert np.array_equal(compact_curve(t, y, tol), _reference_compaction(t, y, tol))
