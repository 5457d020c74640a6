"""The compiled plane crossings side by side with the numpy code they replaced: the same numbers."""
import numpy as np
from hypothesis import given, settings, strategies as st

from playback.ball import DEFAULT_BALL, crossing_fraction, hermite, impact, virtual_landing


def _numpy_fraction(f0, df0, f1, df1, h, iterations=6):
    """The former crossing_fraction (numpy, a common early end)."""
    hv0, hv1 = h * df0, h * df1
    b, c, d = hv0, 3.0 * (f1 - f0) - 2.0 * hv0 - hv1, 2.0 * (f0 - f1) + hv0 + hv1
    tiny = 1e-12 * np.abs(h)
    s = np.clip(f0 / np.where(f0 - f1 != 0, f0 - f1, 1.0), 0.0, 1.0)
    for _ in range(iterations):
        f = f0 + s * (b + s * (c + s * d))
        dfds = b + s * (2.0 * c + s * (3.0 * d))
        s_new = np.clip(s - f / np.where(np.abs(dfds) > tiny, dfds, 1e-12), 0.0, 1.0)
        if np.array_equal(s_new, s):
            break
        s = s_new
    return s


def _numpy_free_crossing(t, P, V, planes):
    """The former _free_crossing (numpy)."""
    n = len(P)
    f = np.concatenate([direction * (P[..., axis] - value) for value, direction, axis in planes])
    df = np.concatenate([direction * V[..., axis] for _, direction, axis in planes])
    cross = (f[:, :-1] < 0) & (f[:, 1:] >= 0)
    rows = np.flatnonzero(cross.any(axis=1))
    out = np.full((len(planes) * n, 3), np.nan)
    if len(rows):
        k_row = np.argmax(cross, axis=1)[rows]
        h = t[k_row + 1] - t[k_row]
        tq = t[k_row] + _numpy_fraction(f[rows, k_row], df[rows, k_row], f[rows, k_row + 1], df[rows, k_row + 1], h) * h
        k = np.clip(np.searchsorted(t, tq, side="right") - 1, 0, len(t) - 2)
        t0, t1 = t[k], t[k + 1]
        ball = rows % n
        out[rows], _ = hermite(P[ball, k], V[ball, k], P[ball, k + 1], V[ball, k + 1], (t1 - t0)[:, None],
                               ((tq - t0) / (t1 - t0))[:, None])
    return tuple(out[i * n:(i + 1) * n] for i in range(len(planes)))


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 100_000))
def test_crossing_fraction_equals_the_numpy_iteration(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 20))
    f0, f1 = -rng.exponential(1.0, n), rng.exponential(1.0, n)
    df0, df1 = rng.normal(0, 50, n), rng.normal(0, 50, n)
    h = rng.uniform(1e-4, 0.05, n) if seed % 2 else 0.01
    f1[0] = f0[0] if n > 2 else f1[0]                      # a flat step
    np.testing.assert_array_equal(crossing_fraction(f0, df0, f1, df1, h), _numpy_fraction(f0, df0, f1, df1, h))
    nan = f0.copy()
    nan[0] = np.nan
    np.testing.assert_array_equal(crossing_fraction(nan, df0, f1, df1, h), _numpy_fraction(nan, df0, f1, df1, h))


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 100_000))
def test_free_crossing_equals_the_numpy_version(seed):
    """virtual_landing's crossings (compiled) against the former numpy ones on the same flights."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 8))
    p = np.column_stack([rng.uniform(-0.3, 0.3, n), rng.uniform(-0.5, 0.5, n), rng.uniform(0.1, 0.4, n)])
    v = np.column_stack([rng.uniform(2, 8, n), rng.normal(0, 1, n), rng.uniform(-1, 3, n)])
    w = rng.normal(0, 60, (n, 3))
    land, z_net, P, V = virtual_landing(p, v, w, return_grid=True)
    t = 0.05 * np.arange(P.shape[1])
    pl, pn = _numpy_free_crossing(t, P, V, ((DEFAULT_BALL.radius, -1, 2), (1.37, +1, 0)))
    np.testing.assert_array_equal(land, pl[:, :2])
    np.testing.assert_array_equal(z_net, pn[:, 2])
    assert np.isfinite(land).any()


def _numpy_impact(v, w, n, restitution, friction, u, params=DEFAULT_BALL):
    """The former impact (numpy)."""
    e, mu = np.broadcast_to(restitution, v.shape[:1])[:, None], np.broadcast_to(friction, v.shape[:1])[:, None]
    m, r, kappa = params.mass, params.radius, params.inertia_factor
    rel = v - u
    vn = np.sum(rel * n, axis=1, keepdims=True)
    jn = np.where(vn < 0, -(1 + e) * m * vn, 0.0)
    slip = rel - r * np.cross(w, n)
    slip_t = slip - np.sum(slip * n, axis=1, keepdims=True) * n
    speed = np.linalg.norm(slip_t, axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        jt = -np.minimum(mu * jn, m * speed / (1 + 1 / kappa)) * np.where(speed > 1e-12, slip_t / speed, 0.0)
    return v + (jn * n + jt) / m, w - np.cross(n, jt) / (kappa * m * r)


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 100_000))
def test_impact_equals_the_numpy_version(seed):
    rng = np.random.default_rng(seed)
    k = int(rng.integers(1, 12))
    v, w, u = rng.normal(0, 5, (k, 3)), rng.normal(0, 100, (k, 3)), rng.normal(0, 3, (k, 3))
    n = rng.normal(size=(k, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    w[0] = [0.0, 0.0, 0.0]                              # no slip at all on the first row's table bounce
    v[0] = [0.0, 0.0, -3.0]
    e, mu = rng.uniform(0.5, 0.95, k), float(rng.uniform(0.0, 0.6))
    for args in ((v, w, n, e, mu, u), (v, w, np.array([0.0, 0.0, 1.0]), 0.9, 0.25, np.zeros(3))):
        got = impact(*args[:5], surface_velocity=args[5])
        for a, b in zip(got, _numpy_impact(args[0], args[1], np.broadcast_to(args[2], v.shape), *args[3:])):
            np.testing.assert_array_equal(a, b)
