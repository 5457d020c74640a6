"""The compiled one-ball flight side by side with fly()'s numpy loop: the same numbers."""
import numpy as np
from hypothesis import given, settings, strategies as st

from playback.ball import fly

from tests.helpers.examples import examples, full_in_slow


def _same(a, b):
    np.testing.assert_array_equal(a.t, b.t)
    for name in ("p", "v", "w", "status"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    for table in ("bounces", "stops"):
        x, y = getattr(a, table), getattr(b, table)
        assert x.keys() == y.keys()
        for key in x:
            assert x[key].dtype.kind == y[key].dtype.kind and x[key].shape == y[key].shape, (table, key)
            np.testing.assert_array_equal(x[key], y[key])


@full_in_slow
@settings(max_examples=examples(60, fast=20), deadline=None)
@given(st.integers(0, 100_000), st.sampled_from(["serve", "return", "net", "free"]))
def test_compiled_one_ball_flight_equals_the_numpy_loop(seed, kind):
    rng = np.random.default_rng(seed)
    w = rng.normal(0, 80, 3)
    if kind == "serve":          # from the opponent's side, bounce on ours, stop past the hitting plane
        p, v = [2.2 + rng.normal(0, 0.05), rng.normal(0, 0.1), 0.35], [-4.5 + rng.normal(0, 0.5), rng.normal(0, 0.3), 0.3]
        kw = dict(stop_x=-0.3)
    elif kind == "return":       # from our hitting plane to its landing
        p, v = [-0.2, rng.normal(0, 0.2), 0.25 + rng.uniform(0, 0.1)], [rng.uniform(3, 7), rng.normal(0, 0.5), rng.uniform(0, 2.5)]
        kw = dict(until_bounce=True, t0=0.7)
    elif kind == "net":          # low and fast: many hit the net, some the net just above the table
        p, v = [0.8, rng.normal(0, 0.3), rng.uniform(0.03, 0.2)], [rng.uniform(2, 6), 0.0, rng.uniform(-1.5, 0.5)]
        kw = {}
    else:                        # no table, off the side, to the floor
        p, v = [1.0, 0.5, 0.3], [rng.normal(0, 2), rng.uniform(2, 4), rng.uniform(0, 3)]
        kw = dict(table=bool(seed % 2))
    dt = float(rng.choice([1e-3, 1e-2]))
    _same(fly(p, v, w, 1.5, dt=dt, **kw), fly(p, v, w, 1.5, dt=dt, compiled=False, **kw))


def test_first_bounces_equal_the_joint_flight():
    """first_bounces() (ball by ball, compiled) against fly(until_bounce=True) of the whole batch: the
    same bounce points and final statuses, also for the balls that bounce and then meet the net or
    the floor while the others fly on (wild launches like the pitcher's aiming candidates)."""
    from playback.ball import first_bounces
    rng = np.random.default_rng(3)
    n = 30
    p = np.array([2.2, 0.0, 0.35]) + rng.normal(0, 0.05, (n, 3))
    speed, elev, azim = rng.uniform(2, 9, n), rng.uniform(-0.5, 1.3, n), np.pi + rng.normal(0, 0.4, n)
    v = speed[:, None] * np.stack([np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim), np.sin(elev)], axis=1)
    w = rng.normal(0, 80, (n, 3))
    fl = fly(p, v, w, 1.0, dt=2e-3, until_bounce=True)
    tb, pb = fl.first_bounce()
    got, flying = first_bounces(p, v, w, 1.0, 2e-3)
    np.testing.assert_array_equal(got, pb)
    np.testing.assert_array_equal(flying, fl.status == 0)
    assert (np.isfinite(tb) & (fl.status != 0)).sum() >= 5          # the case the second pass is for
