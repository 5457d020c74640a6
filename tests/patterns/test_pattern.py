"""StrokePattern: C2 quintic spline through knot poses, orientation without flips, retargeting."""
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.interpolate import make_interp_spline

from mocap.base import rotations as quat
from patterns.pattern import StrokePattern
from tests.helpers.stroke_family import make_strokes


def _pattern(seed=0, n_knots=9):
    s = make_strokes(1, seed=seed, n=200)
    t, p, q = s.times[0], s.records[0, :, :3], s.quaternions[0]
    h = int(np.argmin(np.abs(t - s.hit_times[0])))
    knots = np.unique(np.r_[np.round(np.linspace(0, 199, n_knots)).astype(int), h])
    return StrokePattern.from_samples(t, p, q, knots, h), (t, p, q, knots, h)


def _jumps(pat, order):
    """Largest jump of the order-th derivative across interior knots, relative to its range."""
    tk = pat.knot_times[1:-1]
    eps = 1e-9
    left, right = pat.derivative(tk - eps, order), pat.derivative(tk + eps, order)
    scale = np.abs(pat.derivative(np.linspace(0, pat.duration, 500), order)).max()
    return np.abs(right - left).max() / scale


def test_pattern_passes_through_its_knots():
    pat, (t, p, q, knots, h) = _pattern()
    tr = pat.evaluate(t[knots] - t[0])
    np.testing.assert_allclose(tr.p, p[knots], atol=1e-12)
    assert np.rad2deg(quat.angle_between(tr.q, q[knots])).max() < 1e-5  # arccos resolution
    assert pat.hit_time == pytest.approx(t[h] - t[0])


def test_poses_are_the_poses_of_evaluate():
    """poses() (no velocities: the rally's blends and checks) gives evaluate()'s p and q bit for bit,
    also outside [0, duration] (clipped), and the kept knot rotation vectors are to_rotvec's."""
    from patterns.pattern import to_rotvec
    pat, _ = _pattern()
    t = np.linspace(-0.1, pat.duration + 0.1, 97)
    tr = pat.evaluate(t)
    p, q = pat.poses(t)
    np.testing.assert_array_equal(p, tr.p)
    np.testing.assert_array_equal(q, tr.q)
    np.testing.assert_array_equal(pat.knot_rotvecs(), to_rotvec(pat.knot_quaternions, pat.reference_quaternion))


def test_pattern_is_c2_and_velocities_are_derivatives():
    pat, _ = _pattern()
    assert _jumps(pat, 1) < 1e-6 and _jumps(pat, 2) < 1e-6
    # the measure sees a real kink: a quadratic spline through the same knots is only C1
    quad = make_interp_spline(pat.knot_times, pat.knot_positions, k=2)
    c1 = SimpleNamespace(knot_times=np.unique(quad.t), duration=pat.duration, derivative=lambda t, o: quad(t, o))
    assert _jumps(c1, 2) > 1e-2 and _jumps(c1, 1) < 1e-6
    tr = pat.sample(1000.0)
    v_num = np.gradient(tr.p, tr.t, axis=0)
    assert np.abs(v_num[1:-1] - tr.v[1:-1]).max() < 1e-3 * np.abs(tr.v).max()
    dq = quat.multiply(tr.q[1:], quat.conjugate(tr.q[:-1]))
    w_num = quat.log(dq) / np.diff(tr.t)[:, None]
    w_mid = 0.5 * (tr.w[1:] + tr.w[:-1])
    assert np.abs(w_num - w_mid).max() < 1e-3 * np.abs(tr.w).max()


def test_orientation_has_no_flips_for_a_large_turn():
    # a 160° turn about one axis: quaternions must stay sign-continuous and the angle monotone
    t = np.linspace(0, 1, 101)
    ang = np.deg2rad(160) * (3 * t**2 - 2 * t**3) - np.deg2rad(80)
    q = quat.exp(np.outer(ang, [0.0, 0.6, 0.8]))
    p = np.outer(t, [0.1, 0.2, 0.3])
    pat = StrokePattern.from_samples(t, p, q, [0, 20, 50, 80, 100], 50)
    tr = pat.sample(500.0)
    assert np.all(np.sum(tr.q[1:] * tr.q[:-1], axis=1) > 0.999)
    rel = quat.angle_between(tr.q, tr.q[0])
    assert np.all(np.diff(rel) >= -1e-9)
    assert np.rad2deg(rel[-1]) == pytest.approx(160.0, abs=0.1)


@settings(max_examples=25, deadline=None)
@given(dx=st.floats(-0.3, 0.3), dy=st.floats(-0.3, 0.3), dz=st.floats(-0.3, 0.3),
       rot=st.floats(-40, 40), hit_scale=st.floats(0.6, 1.6), post_scale=st.floats(0.6, 1.6))
def test_retarget_hits_the_requested_pose_and_time_and_stays_c2(dx, dy, dz, rot, hit_scale, post_scale):
    pat, _ = _pattern(seed=3)
    p_hit, q_hit = pat.pose("hit")
    target_p = p_hit + [dx, dy, dz]
    target_q = quat.multiply(quat.exp(np.deg2rad(rot) * np.array([0.0, 0.0, 1.0])), q_hit)
    hit_time = pat.hit_time * hit_scale
    duration = hit_time + (pat.duration - pat.hit_time) * post_scale
    start = (pat.pose("start")[0] + [0.02, -0.01, 0.03], quat.multiply(quat.exp([0.05, 0, 0]), pat.pose("start")[1]))
    new = pat.retarget(start_pose=start, hit_pose=(target_p, target_q), hit_time=hit_time, duration=duration)
    at = new.evaluate([hit_time])
    assert np.linalg.norm(at.p[0] - target_p) < 1e-4                      # 0.1 mm
    assert np.rad2deg(quat.angle_between(at.q[0], target_q)) < 0.1        # 0.1°
    assert new.duration == pytest.approx(duration)
    s0 = new.evaluate([0.0])
    assert np.linalg.norm(s0.p[0] - start[0]) < 1e-9
    assert np.rad2deg(quat.angle_between(s0.q[0], start[1])) < 1e-5
    assert _jumps(new, 1) < 1e-6 and _jumps(new, 2) < 1e-6


def test_retarget_without_changes_is_the_identity_and_keeps_shape_after_the_hit():
    pat, _ = _pattern(seed=4)
    same = pat.retarget()
    t = np.linspace(0, pat.duration, 300)
    np.testing.assert_allclose(same.evaluate(t).p, pat.evaluate(t).p, atol=1e-12)
    moved = pat.retarget(hit_pose=(pat.pose("hit")[0] + [0.1, 0, 0], None))
    post = np.linspace(pat.hit_time, pat.duration, 50)
    np.testing.assert_allclose(moved.evaluate(post).p - pat.evaluate(post).p, np.tile([0.1, 0, 0], (50, 1)), atol=1e-9)


def test_bad_retarget_arguments_raise():
    pat, _ = _pattern()
    with pytest.raises(ValueError):
        pat.retarget(hit_time=pat.duration + 0.1)
    with pytest.raises(ValueError):
        pat.retarget(hit_pose=([np.nan, 0, 0], None))


def test_sample_spacing_is_exact():
    pat, _ = _pattern()
    tr = pat.sample(200.0)
    np.testing.assert_array_equal(tr.t, np.arange(len(tr)) / 200.0)
    assert tr.t[-1] <= pat.duration < tr.t[-1] + 0.005


def test_spline_is_scipys_quintic_hermite_through_the_knot_features():
    """The pattern's own quintic (:class:`mocap.base.QuinticSpline`) is the curve
    ``BPoly.from_derivatives`` builds through the knot features, values and derivatives."""
    from scipy.interpolate import BPoly

    pat, _ = _pattern(seed=3)
    y, dy, ddy = pat.knot_features()
    ref = BPoly.from_derivatives(pat.knot_times, np.stack([y, dy, ddy], axis=1))
    t = np.linspace(-0.05, pat.duration + 0.05, 333)
    tc = np.clip(t, 0.0, pat.duration)
    tr = pat.evaluate(t)
    np.testing.assert_allclose(tr.p, ref(tc)[:, :3], rtol=0, atol=1e-12)
    np.testing.assert_allclose(tr.v, ref(tc, 1)[:, :3], rtol=0, atol=1e-9)
    for order in (1, 2):
        np.testing.assert_allclose(pat.derivative(t, order), ref(tc, order), rtol=0, atol=1e-7 * 10 ** order)
    assert pat.derivative(0.1, 2).shape == (6,)


def test_compiled_knot_rates_are_the_numpy_formulas():
    """angular_from_rotvec / rotvec_from_angular (compiled per knot) are ω = J_l ṙ, α = J_l r̈ + J̇_l ṙ
    with numpy's left Jacobian, its central difference and LAPACK solves: ω and ṙ within 1e-13, α
    and r̈ within 1e-8 relative (the central difference over 1e-6 amplifies the Jacobian's rounding);
    zero and tiny rotation vectors (the series branch) included, any leading shape."""
    from patterns.pattern import angular_from_rotvec, left_jacobian, left_jacobian_rate, rotvec_from_angular
    rng = np.random.default_rng(7)
    r, rd, rdd = rng.normal(size=(3, 12, 3)) * np.array([1.0, 4.0, 30.0])[:, None, None]
    r[2], r[3] = 0.0, 2e-6
    j, rate = left_jacobian(r), left_jacobian_rate(r, rd)
    w_ref = (j @ rd[..., None])[..., 0]
    a_ref = (j @ rdd[..., None] + rate @ rd[..., None])[..., 0]
    w, alpha = angular_from_rotvec(r, rd, rdd)
    np.testing.assert_allclose(w, w_ref, rtol=0, atol=1e-13)
    np.testing.assert_allclose(alpha, a_ref, rtol=0, atol=1e-8 * np.abs(a_ref).max())
    back, back2 = rotvec_from_angular(r, w_ref, a_ref)
    np.testing.assert_allclose(back, np.linalg.solve(j, w_ref[..., None])[..., 0], rtol=0, atol=1e-13)
    np.testing.assert_allclose(back, rd, rtol=0, atol=1e-12)
    np.testing.assert_allclose(back2, rdd, rtol=0, atol=1e-8 * np.abs(rdd).max())
    w3, _ = angular_from_rotvec(r[:6].reshape(2, 3, 3), rd[:6].reshape(2, 3, 3), rdd[:6].reshape(2, 3, 3))
    np.testing.assert_array_equal(w3.reshape(6, 3), w[:6])


def test_retarget_keeps_the_features_it_made():
    """A retargeted pattern keeps the spline features retarget made them from; recomputed from its
    knots (log of the orientations, rates back through the left Jacobian) they agree to rounding,
    and so do the poses (1e-12 m, 1e-12 of a unit quaternion)."""
    pat, _ = _pattern(seed=2)
    p_h, q_h = pat.pose("hit")
    new = pat.retarget(start_pose=(pat.pose("start")[0] + [0.02, -0.01, 0.03], quat.multiply(quat.exp([0.1, 0, 0.05]),
                       pat.pose("start")[1])), hit_pose=(p_h + [0.05, 0.0, -0.02], quat.multiply(quat.exp([0, 0.2, 0]), q_h)),
                       hit_time=pat.hit_time * 0.8, duration=pat.duration * 0.9)
    fresh = StrokePattern(new.knot_times, new.knot_positions, new.knot_quaternions, new.knot_velocities,
                          new.knot_accelerations, new.knot_angular_velocities, new.knot_angular_accelerations,
                          new.hit_knot)
    for kept, made, tol in zip(new.knot_features(), fresh.knot_features(), (1e-13, 1e-9, 1e-7)):
        assert not kept.flags.writeable
        np.testing.assert_allclose(kept, made, rtol=0, atol=tol * max(1.0, np.abs(made).max()))
    t = np.linspace(0, new.duration, 120)
    for a, b in zip(new.poses(t), fresh.poses(t)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def test_one_quaternion_rotation_paths_are_the_batched_ones_bit_for_bit():
    """rotate, to_matrix and normalize of one quaternion (4,) (the floats paths retarget and the
    rally take) give the batched (N, 4) forms' numbers exactly, across random and axis quaternions."""
    rng = np.random.default_rng(7)
    qs = np.concatenate([quat.normalize(rng.normal(size=(200, 4))), np.eye(4), [[0.5, 0.5, -0.5, 0.5]]])
    v = rng.normal(size=(3, 11, 3))
    mats = quat.to_matrix(qs)
    prods = quat.multiply(qs, qs[::-1])
    for q, m, q2, pq in zip(qs, mats, qs[::-1], prods):
        np.testing.assert_array_equal(quat.multiply(q, q2), pq)
        np.testing.assert_array_equal(quat.to_matrix(q), m)
        np.testing.assert_array_equal(quat.rotate(q, v), quat.rotate(np.broadcast_to(q, v.shape[:-1] + (4,)), v))
        np.testing.assert_array_equal(quat.rotate(q, v[0, 0]), quat.rotate(q[None], v[:1, 0])[0])
    raw = rng.normal(size=(50, 4)) * 3.0
    unit = raw / np.linalg.norm(raw, axis=-1, keepdims=True)
    np.testing.assert_array_equal(quat.normalize(raw), np.where(unit[:, :1] < 0, -unit, unit))
    edge = np.array([[-0.0, 0.0, -1.0, 0.0], [1e150, 1e150, 0.0, 0.0], [1e-150, -1e-150, 0.0, 0.0]])
    for one in np.concatenate([raw, raw * 1e-3, edge]):
        np.testing.assert_array_equal(quat.normalize(one), quat.normalize(one[None])[0])
        np.testing.assert_array_equal(np.signbit(quat.normalize(one)), np.signbit(quat.normalize(one[None])[0]))


def test_retargeted_knot_arrays_are_their_own_and_writable():
    """The retargeted knots are C-contiguous arrays of their own (not views of the read-only kept
    features), with the hit pose met exactly."""
    pat, _ = _pattern(seed=3)
    p_h, q_h = pat.pose("hit")
    new = pat.retarget(start_pose=(pat.pose("start")[0] + 0.01, None), hit_pose=(p_h - 0.02, q_h),
                       hit_time=pat.hit_time * 1.1, duration=pat.duration * 1.05)
    y, dy, ddy = new.knot_features()
    for arr, feat in ((new.knot_positions, y), (new.knot_velocities, dy), (new.knot_accelerations, ddy)):
        assert arr.flags.c_contiguous and arr.flags.writeable and not np.shares_memory(arr, feat)
        np.testing.assert_array_equal(arr, feat[:, :3])
    np.testing.assert_array_equal(new.pose("hit")[0], p_h - 0.02)
