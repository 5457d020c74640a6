"""The capped time-optimal path parameterisation: inside the limits, as fast as a brute-force search."""
import numpy as np
import pytest

from playback.robot import retimed_times, speed_profile


def _path(n=41, joints=2, seed=0):
    """A smooth joint path q(s) on s in [0, 1] s: value, dq/ds, d²q/ds² (analytic) and spacing."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 1.0, n)
    amp = rng.uniform(0.5, 2.0, joints)
    freq = rng.uniform(1.0, 3.0, joints)
    q = amp * np.sin(freq * s[:, None])
    dq = amp * freq * np.cos(freq * s[:, None])
    ddq = -amp * freq ** 2 * np.sin(freq * s[:, None])
    return s, q, dq, ddq, s[1] - s[0]


def _rates(q, t):
    qd = np.diff(q, axis=0) / np.diff(t)[:, None]
    tm = 0.5 * (t[1:] + t[:-1])
    qdd = np.diff(qd, axis=0) / np.diff(tm)[:, None]
    return qd, qdd


def test_unconstrained_path_keeps_the_demonstrated_timing():
    s, q, dq, ddq, ds = _path()
    x = speed_profile(dq, ddq, ds, np.full(2, 1e3), np.full(2, 1e4), cap=1.0)
    assert np.allclose(x, 1.0)
    assert np.allclose(retimed_times(x, ds), s)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_retimed_path_respects_velocity_and_acceleration_limits(seed):
    s, q, dq, ddq, ds = _path(n=401, seed=seed)
    v_max, a_max = np.array([1.0, 1.5]), np.array([4.0, 6.0])
    x = speed_profile(dq, ddq, ds, v_max, a_max, cap=1.0, x_start=0.0, x_end=0.0)
    t = retimed_times(x, ds)
    qd, qdd = _rates(q, t)
    assert (np.abs(qd) <= v_max * 1.01).all()
    assert (np.abs(qdd) <= a_max * 1.10).all()       # discretisation of the finite differences
    assert t[-1] > s[-1]                              # the limits bind: slower than demonstrated


def _brute_force_time(dq, ddq, ds, v_max, a_max, levels=400):
    """Shortest traversal over a fine lattice of x = ṡ² values (dynamic programming over all
    feasible level sequences): the exact optimum of the discretised problem up to the lattice."""
    n = len(dq)
    grid = np.linspace(0.0, 1.0, levels)
    best = np.where(grid <= 1e-12, np.inf, 0.0)        # start anywhere allowed ...
    ok0 = (np.abs(dq[0])[None, :] * np.sqrt(grid)[:, None] <= v_max).all(axis=1)
    best = np.where(ok0, 0.0, np.inf)
    for k in range(n - 1):
        xa, xb = grid[:, None], grid[None, :]
        u = (xb - xa) / (2 * ds)
        acc_a = dq[k][None, None, :] * u[..., None] + ddq[k][None, None, :] * xa[..., None]
        acc_b = dq[k + 1][None, None, :] * u[..., None] + ddq[k + 1][None, None, :] * xb[..., None]
        vel = (np.abs(dq[k + 1])[None, None, :] * np.sqrt(xb)[..., None] <= v_max).all(axis=-1)
        feas = vel & (np.abs(acc_a) <= a_max).all(axis=-1) & (np.abs(acc_b) <= a_max).all(axis=-1)
        dt = 2 * ds / np.maximum(np.sqrt(xa) + np.sqrt(xb), 1e-9)
        cost = np.where(feas, best[:, None] + dt, np.inf)
        best = cost.min(axis=0)
    return best.min()


def test_profile_is_as_fast_as_a_brute_force_search():
    s, q, dq, ddq, ds = _path(n=16, joints=2, seed=3)
    v_max, a_max = np.array([1.2, 1.8]), np.array([5.0, 8.0])
    x = speed_profile(dq, ddq, ds, v_max, a_max, cap=1.0)
    ours = retimed_times(x, ds)[-1]
    brute = _brute_force_time(dq, ddq, ds, v_max, a_max)
    assert np.isfinite(brute)
    # the brute force is optimal on its lattice and its per-interval constraints; ours is within 3 %
    assert ours <= brute * 1.03
    assert ours >= brute * 0.97
