"""The compiled filter (issue 18) against the numpy reference code, side by side.

``ErrorStateKF(compiled=False)`` runs the numpy implementation the kernels replaced (the
propagation of :class:`mocap.fusion.Propagation`, :func:`mocap.fusion.kalman_update`, the models'
numpy linearisations); both must give the same forward pass, smoothed trajectory and innovation
record to rounding (1e-9 in every state), for each measurement model; the causal pass keeps the
RTS gains of its first seconds only, and its start (smoothed over those) stays within 1 mm / 0.05°
of the start smoothed over the whole session.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from mocap.fusion import (KINDS, ErrorStateKF, SharedPreintegration, compiled_loop_signatures, fuse, imu_noise,
                          imu_rate_states, imu_rate_trajectory, initial_state, innovation_timing, paddle_trajectory,
                          rest_mask)
from mocap.base import Trajectory
from mocap.base import rotations as quat
from mocap.inertial import interpolate_cubic, preintegrate, sensor_to_paddle
from mocap.optical import blob_table, optical_observations
from mocap.sim import simulate_session


@pytest.fixture(scope="module")
def session():
    rec = simulate_session(n_strokes=2, seed=5)
    return rec, optical_observations(rec)


def _run(rec, obs, kind, compiled, blobs=None):
    imu = rec.imu
    t, gyro, accel = imu["t"].to_numpy(), imu[["gx", "gy", "gz"]].to_numpy(), imu[["ax", "ay", "az"]].to_numpy()
    rig = rec.rig
    init, _ = initial_state(t, gyro, accel, obs, rig.paddle, rig.gravity, rig.imu.gyro_bias_sigma,
                            rig.imu.accel_bias_sigma)
    ekf = ErrorStateKF(gyro_range=rig.imu.gyro_range, accel_range=rig.imu.accel_range, compiled=compiled)
    return ekf.run(t, gyro, accel, obs, kind, rig.paddle, rig.cameras, rig.gravity, init, blobs=blobs)


def test_compiled_labelling_of_raw_blobs_equals_the_numpy_reference(session):
    """Frames the optical tracker left unlabelled are labelled from their raw blobs by the compiled
    pixel update as by ``PixelModel.associate`` (the same pixels, the same forward pass)."""
    rec, obs = session
    t_blobs, blobs, _ = blob_table(rec)
    assert np.allclose(t_blobs, obs.t)
    a, b = _run(rec, obs, "pixels", True, blobs), _run(rec, obs, "pixels", False, blobs)
    assert a.associated == b.associated > 10
    for name in ("p", "v", "R", "bg", "ba", "dx", "nis"):
        assert np.allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-9), name
    for name in ("dof", "n_obs", "n_gated"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


@pytest.mark.parametrize("kind", ["pixels", "markers3d", "pose"])
def test_compiled_forward_pass_equals_the_numpy_reference(session, kind):
    rec, obs = session
    a, b = _run(rec, obs, kind, True), _run(rec, obs, kind, False)
    assert len(a.t) == len(b.t) > 100 and (a.dof > 0).sum() > 100
    for name in ("p", "v", "R", "bg", "ba", "dx", "nis"):
        assert np.allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-9), name
    for name in ("dof", "n_obs", "n_gated"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert np.allclose(a.gain, b.gain, rtol=1e-4, atol=1e-5)            # float32 storage
    assert np.allclose(a.P_diag, b.P_diag, rtol=1e-5, atol=1e-12)
    for key in ("nu", "hph"):
        assert np.allclose(a.innov[key], b.innov[key], rtol=0, atol=1e-9, equal_nan=True), key
    assert np.array_equal(a.innov["ok"], b.innov["ok"])
    assert (a.recoveries, a.associated) == (b.recoveries, b.associated)


def test_one_compiled_loop_serves_every_measurement_model(session):
    """The compiled loop and the gated update are compiled once for every measurement model (each
    model's kernel arrays of its placeholder's types, the block size an int64), not once per kind."""
    rec, obs = session
    for kind in KINDS:
        _run(rec, obs, kind, True)
    signatures = compiled_loop_signatures()
    assert signatures["epoch_loop"] == 1 and signatures["gated_update"] <= 1, signatures


@pytest.mark.parametrize("causal", [False, True])
def test_compiled_fuse_equals_the_numpy_reference(session, causal):
    rec, obs = session
    # the checks and estimates before the filter are the same code in both modes: the smoothed case
    # runs them, the causal case (which differs in its last pass only) skips them (0.3 s, not 7 s)
    kw = dict(calibration_window=0, estimate_offset=False, estimate_lever=False, estimate_gyro_scale=False,
              estimate_mount_rotation=False, check_cameras=False) if causal else {}
    a = fuse(rec, observations=obs, causal=causal, **kw).trajectory
    b = fuse(rec, observations=obs, causal=causal, compiled=False, **kw).trajectory
    assert np.array_equal(a.t, b.t)
    assert np.abs(a.p - b.p).max() < 1e-9 and np.abs(a.v - b.v).max() < 1e-9
    assert np.abs(a.q - b.q).max() < 1e-9 and np.abs(a.w - b.w).max() < 1e-9


def test_causal_pass_smooths_its_start_over_its_first_seconds_only(session):
    rec, obs = session
    short = fuse(rec, observations=obs, causal=True)
    assert short.info["before_first_pose"]["t_end"] > rec.imu["t"].iloc[0]
    full = fuse(rec, observations=obs, causal=True, causal_gains_s=None)     # every gain, as before issue 18
    a, b = short.trajectory, full.trajectory
    pre = a.t < short.info["before_first_pose"]["t_end"]
    assert pre.sum() >= 5
    assert np.abs(a.p[pre] - b.p[pre]).max() < 1e-3
    angle = 2 * np.arccos(np.clip(np.abs(np.sum(a.q[pre] * b.q[pre], axis=1)), 0, 1))
    assert np.degrees(angle).max() < 0.05
    after = ~pre
    assert np.array_equal(a.p[after], b.p[after]) and np.array_equal(a.q[after], b.q[after])


@pytest.mark.parametrize("jacobians, partial", [(True, False), (False, True)])
def test_compiled_preintegration_equals_the_numpy_loop(session, jacobians, partial):
    rec, obs = session
    fwd = _run(rec, obs, "pixels", True)
    grid = fwd.grid
    q = np.full(len(grid.t) - 1, 1e-6)
    kw = dict(jacobians=jacobians, partial=partial, q_gyro=q if jacobians else None, q_accel=q if jacobians else None)
    a = preintegrate(grid, fwd.bg[:-1], fwd.ba[:-1], compiled=True, **kw)
    b = preintegrate(grid, fwd.bg[:-1], fwd.ba[:-1], compiled=False, **kw)
    names = ["dR", "dv", "dp"] + (["J_Rg", "J_vg", "J_va", "J_pg", "J_pa", "cov"] if jacobians else []) + \
        (["part_R", "part_v", "part_p"] if partial else [])
    for name in names:
        x, y = getattr(a, name), getattr(b, name)
        assert np.allclose(x, y, rtol=1e-12, atol=1e-14 * max(np.abs(y).max(), 1.0)), name


@pytest.mark.parametrize("blend", [True, False])
def test_chunked_imu_rate_output_equals_one_chunk(session, blend):
    rec, obs = session
    fwd = _run(rec, obs, "pixels", True)
    st = {"p": fwd.p, "v": fwd.v, "R": fwd.R, "bg": fwd.bg, "ba": fwd.ba}
    keep = fwd.grid.original
    whole = imu_rate_trajectory(fwd.grid, st, rec.rig.gravity, blend, rec.rig.paddle, keep, chunk=10**9)
    one = paddle_trajectory(fwd.grid.t, imu_rate_states(fwd.grid, *st.values(), rec.rig.gravity, blend, chunk=10**9),
                            rec.rig.paddle, keep)
    small = imu_rate_trajectory(fwd.grid, st, rec.rig.gravity, blend, rec.rig.paddle, keep, chunk=7)
    for a in (one, small):
        for name in ("t", "p", "q", "v", "w"):
            assert np.allclose(getattr(a, name), getattr(whole, name), rtol=0, atol=1e-12), name


@pytest.mark.parametrize("blend", [True, False])
def test_imu_rate_output_ends_at_the_last_epoch_state(session, blend):
    """The last IMU-rate sample is the last epoch's own state (it was epoch E-2's propagated with no
    deltas), in the compiled and the numpy code, and agrees with truth as well as the samples before it."""
    rec, obs = session
    fwd = _run(rec, obs, "pixels", True)
    st = {"p": fwd.p, "v": fwd.v, "R": fwd.R, "bg": fwd.bg, "ba": fwd.ba}
    paddle, keep = rec.rig.paddle, fwd.grid.original
    assert fwd.grid.epochs[-1] == len(fwd.grid.t) - 1 and keep[-1]
    compiled = imu_rate_trajectory(fwd.grid, st, rec.rig.gravity, blend, paddle, keep)
    numpy = paddle_trajectory(fwd.grid.t, imu_rate_states(fwd.grid, *st.values(), rec.rig.gravity, blend), paddle, keep)
    p_end, _, q_end = sensor_to_paddle(fwd.p[-1:], fwd.v[-1:], quat.from_matrix(fwd.R[-1:]), np.zeros((1, 3)),
                                       paddle.imu_position, paddle.imu_quaternion)
    truth = Trajectory.from_frame(rec.truth).interpolate(compiled.t[-30:])
    for out in (compiled, numpy):
        np.testing.assert_allclose(out.p[-1], p_end[0], rtol=0, atol=1e-12)
        assert abs(out.q[-1] @ q_end[0]) > 1 - 1e-15
        err = np.linalg.norm(out.p[-30:] - truth.p, axis=1)
        assert err[-1] < 1.2 * err[:-1].max()


def test_compiled_cubic_interpolation_is_exact_for_cubics():
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.001, 0.004, 500))
    c = rng.normal(size=(4, 3))
    cubic = lambda x: ((c[0] * (x - 1)[:, None] + c[1]) * (x - 1)[:, None] + c[2]) * (x - 1)[:, None] + c[3]
    tq = rng.uniform(t[0], t[-1], 300)
    assert np.allclose(interpolate_cubic(t, cubic(t), tq), cubic(tq), rtol=0, atol=1e-9)


def test_interp_columns_is_np_interp():
    """The 3-column interpolation equals np.interp per column (inside, outside, on the knots, any
    query order, a Fortran-ordered table)."""
    from mocap.fusion import interp_columns
    rng = np.random.default_rng(8)
    xp = np.cumsum(rng.uniform(0.001, 0.003, 2000))
    fp = np.asfortranarray(rng.normal(size=(2000, 3)).cumsum(axis=0))
    x = np.concatenate([rng.uniform(xp[0] - 0.1, xp[-1] + 0.1, 700), xp[[0, 1, 500, -1]]])
    for q in (x, np.sort(x)):
        want = np.column_stack([np.interp(q, xp, fp[:, k]) for k in range(3)])
        np.testing.assert_array_equal(interp_columns(q, xp, fp), want)


def _huber_numpy(A, y, k=1.5, iterations=8):
    """The numpy Huber loop with np.linalg.lstsq that huber_lstsq replaced (the reference)."""
    T, _, n = A.shape
    w, x = np.ones(T), np.zeros(n)
    for _ in range(iterations):
        sw = np.sqrt(w)
        x = np.linalg.lstsq((A * sw[:, None, None]).reshape(-1, n), (y * sw[:, None]).reshape(-1), rcond=None)[0]
        e = np.linalg.norm(y - A @ x, axis=1)
        u = e / (k * (1.4826 * np.median(e) / np.sqrt(2.0) + 1e-12) * np.sqrt(3.0))
        w = np.where(u <= 1.0, 1.0, 1.0 / np.maximum(u, 1e-12))
    return x, y - A @ x, w


def test_huber_lstsq_matches_the_numpy_loop():
    """The compiled Huber loop gives the numpy loop's (lstsq) estimate, residuals and weights, with
    outliers and badly scaled columns; dependent columns (its fall-back) give lstsq's solution."""
    from mocap.fusion import huber_lstsq
    rng = np.random.default_rng(9)
    A = rng.normal(size=(400, 3, 4))
    A[:, :, 1] *= 300.0                                  # badly scaled columns, as the drift's
    y = A @ np.array([1.0, -2e-3, 0.5, 3.0]) + 1e-3 * rng.normal(size=(400, 3))
    y[::37] += 5.0                                       # outlying blocks
    for got, want in zip(huber_lstsq(A, y, iterations=6), _huber_numpy(A, y, iterations=6)):
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
    A[:, :, 3] = A[:, :, 2]                              # dependent columns: min-norm lstsq solution
    np.testing.assert_allclose(huber_lstsq(A, y, iterations=2)[0], _huber_numpy(A, y, iterations=2)[0], atol=1e-9)


def test_pixel_rows_are_prepared_once_per_session_and_intrinsics(session):
    """The pixel model prepares (undistorts) a short session's rows once: a second model over the same
    frames reuses them, one over part of the frames gets a slice of them, bit for bit a fresh
    preparation of that part alone; other intrinsics prepare their own."""
    from dataclasses import replace

    from mocap.fusion import PaddleInSensorFrame, PixelModel
    from mocap.fusion import _pixels
    rec, obs = session
    geometry, cams, F = PaddleInSensorFrame.of(rec.rig.paddle), rec.rig.cameras, len(obs.t)
    a = PixelModel(obs, geometry, cams, 0.5, 0.999, frames=(0, F))
    b = PixelModel(obs, geometry, cams, 0.5, 0.999, frames=(0, F))
    assert np.shares_memory(b.normalised, a.normalised) and np.shares_memory(b.D, a.D)
    part = PixelModel(obs, geometry, cams, 0.5, 0.999, frames=(F // 3, F // 2))
    assert part.row0 > 0 and np.shares_memory(part.normalised, a.normalised)
    alone = _pixels._prepare(obs, part.cams, _pixels.frame_order(obs.pix_frame)[part.row0:part.row0 + len(part.D)])
    for got, fresh in zip((part.marker_camera, part.normalised, part.D, part.converged), alone):
        np.testing.assert_array_equal(got, fresh)
    K = cams[0].K.copy()
    K[0, 0] *= 1.01
    moved = [replace(cams[0], K=K)] + list(cams[1:])
    c = PixelModel(obs, geometry, moved, 0.5, 0.999, frames=(0, F))
    first = np.asarray(obs.pix_camera)[np.argsort(np.asarray(obs.pix_frame), kind="stable")] == 0
    assert not np.shares_memory(c.normalised, a.normalised)
    assert not np.allclose(c.normalised[first], a.normalised[first])
    np.testing.assert_array_equal(c.normalised[~first], a.normalised[~first])


def test_long_session_ranges_and_slivers_are_prepared_alone(session, monkeypatch):
    """Of a session longer than ``_CACHED_ROWS`` rows a range is prepared alone and kept (a second
    model over it, or over part of it, reuses it); a sliver of a short session (the part before the
    first pose) is prepared alone and not kept. Both bit for bit a fresh preparation."""
    from mocap.fusion import PaddleInSensorFrame, PixelModel
    from mocap.fusion import _pixels
    rec, obs = session
    geometry, cams, F = PaddleInSensorFrame.of(rec.rig.paddle), rec.rig.cameras, len(obs.t)
    order = _pixels.frame_order(obs.pix_frame)
    monkeypatch.setattr(_pixels, "_LAST_ROWS", [])

    def fresh(model):
        return _pixels._prepare(obs, model.cams, order[model.row0:model.row0 + len(model.D)])

    sliver = PixelModel(obs, geometry, cams, 0.5, 0.999, frames=(F - 2, F))
    assert _pixels._LAST_ROWS == [] and sliver.row0 > 0
    monkeypatch.setattr(_pixels, "_CACHED_ROWS", len(order) // 2)
    window = PixelModel(obs, geometry, cams, 0.5, 0.999, frames=(F // 4, F // 2))
    again = PixelModel(obs, geometry, cams, 0.5, 0.999, frames=(F // 3, F // 2))
    assert len(_pixels._LAST_ROWS) == 1 and np.shares_memory(again.D, window.D)
    whole = PixelModel(obs, geometry, cams, 0.5, 0.999, frames=(0, F))        # longer than _CACHED_ROWS: not kept
    assert len(_pixels._LAST_ROWS) == 1 and not np.shares_memory(whole.D, window.D)
    for model in (sliver, window, again, whole):
        for got, want in zip((model.marker_camera, model.normalised, model.D, model.converged), fresh(model)):
            np.testing.assert_array_equal(got, want)


def test_rank_update_jackknife_equals_weighted_refits():
    """weighted_jackknife_covariance (block normal equations subtracted from the whole's) is the
    delete-one-block jackknife of weighted least-squares refits with the weights held."""
    from mocap.fusion import jackknife_covariance, weighted_jackknife_covariance
    rng = np.random.default_rng(3)
    A = rng.normal(size=(203, 3, 4)) * [1.0, 1e-3, 50.0, 1.0]     # badly scaled columns
    y = A @ np.array([1.0, -2.0, 0.5, 3.0]) + rng.standard_t(3, size=(203, 3))
    w = rng.uniform(0.2, 1.0, 203)

    def refit(keep):
        s = np.sqrt(w[keep])[:, None, None]
        return np.linalg.lstsq((A[keep] * s).reshape(-1, 4), (y[keep] * s[:, :, 0]).reshape(-1), rcond=None)[0]

    np.testing.assert_allclose(weighted_jackknife_covariance(A, y, w, 10), jackknife_covariance(refit, 203, 10),
                               rtol=1e-8, atol=1e-14)


def test_jackknife_wald_statistic_has_the_hotelling_p_value():
    """A mean of 3 parameters over 10 blocks, its covariance the blocks' jackknife: the Wald statistic is
    Hotelling's T² (p ≈ 0.02 at 25, not χ²'s 4e-6), and jackknife_p_value's levels hold."""
    from mocap.fusion import jackknife_p_value
    rng = np.random.default_rng(5)
    blocks = rng.normal(size=(8000, 10, 3)) @ np.array([[1.0, 0.5, 0.0], [0.0, 2.0, 0.0], [0.0, 0.3, 0.1]])
    loo = (blocks.sum(axis=1, keepdims=True) - blocks) / 9.0             # the estimate with each block left out
    dev = loo - loo.mean(axis=1, keepdims=True)
    cov = 0.9 * np.einsum("nbi,nbj->nij", dev, dev)                     # (B - 1) / B sum dev devᵀ
    x = blocks.mean(axis=1)
    stats = np.einsum("ni,ni->n", x, np.linalg.solve(cov, x[:, :, None])[:, :, 0])
    p = np.array([jackknife_p_value(s, 3, 10) for s in stats])
    for level in (0.2, 0.05, 0.01):
        assert abs(np.mean(p < level) - level) < 4 * np.sqrt(level * (1 - level) / len(p))
    assert np.mean(stats > 25.0) > 0.01 and 0.015 < jackknife_p_value(25.0, 3, 10) < 0.025
    assert jackknife_p_value(100.0, 3, 3) == 1.0


def _imu(rec):
    imu = rec.imu
    return imu["t"].to_numpy(), imu[["gx", "gy", "gz"]].to_numpy(), imu[["ax", "ay", "az"]].to_numpy()


def test_a_shared_preintegration_gives_each_run_its_own_results(session):
    """Runs over the same samples that differ in the measurement noise share one preintegration
    (``ErrorStateKF.run(share=...)``) and give what they give alone, bit for bit; a start with other
    biases gets its own (``exact_biases``) or, without, the kept one corrected to first order."""
    rec, obs = session
    t, gyro, accel = _imu(rec)
    n = int(np.searchsorted(t, t[0] + 3.0))                  # 3 s are enough
    t, gyro, accel = t[:n], gyro[:n], accel[:n]
    rig = rec.rig
    init, _ = initial_state(t, gyro, accel, obs, rig.paddle, rig.gravity, rig.imu.gyro_bias_sigma,
                            rig.imu.accel_bias_sigma)
    ekf = ErrorStateKF(gyro_range=rig.imu.gyro_range, accel_range=rig.imu.accel_range)
    args = (obs, "pixels", rig.paddle, rig.cameras, rig.gravity)
    share = SharedPreintegration()
    for sigma in (0.5, 0.3):
        alone = replace(ekf, pixel_sigma=sigma).run(t, gyro, accel, *args, init, gains_until=0.0)
        shared = replace(ekf, pixel_sigma=sigma).run(t, gyro, accel, *args, init, gains_until=0.0, share=share)
        for name in ("p", "v", "R", "bg", "ba", "dx", "nis"):
            assert np.array_equal(getattr(alone, name), getattr(shared, name)), name
    assert len(share.kept) == 1
    other = replace(init, ba=init.ba + 0.01)
    own = ekf.run(t, gyro, accel, *args, other, gains_until=0.0, share=share)
    assert len(share.kept) == 2                      # exact biases: its own preintegration, on the kept grid
    assert len(share.grids) == 1
    alone = ekf.run(t, gyro, accel, *args, other, gains_until=0.0)
    for name in ("p", "v", "R", "bg", "ba", "dx", "nis", "P_diag"):
        assert np.array_equal(getattr(alone, name), getattr(own, name)), name
    loose = SharedPreintegration(exact_biases=False)
    ekf.run(t, gyro, accel, *args, init, gains_until=0.0, share=loose)
    alone = ekf.run(t, gyro, accel, *args, other, gains_until=0.0)
    first_order = ekf.run(t, gyro, accel, *args, other, gains_until=0.0, share=loose)
    assert len(loose.kept) == 1
    # 1 cm/s² of accelerometer bias (a mount perturbed by 1 mrad at rest) over 3 s: µm, µrad
    assert np.abs(first_order.p - alone.p).max() < 1e-5 and np.abs(first_order.R - alone.R).max() < 1e-5
    assert np.abs(first_order.p - alone.p).max() > 0          # not the same preintegration


def test_a_given_rest_mask_is_the_one_computed(session):
    """``initial_state`` and ``imu_noise`` with the caller's rest mask (``rest=``, as ``fuse`` passes
    it) give what they compute themselves; a time-offset correction of the times leaves the mask."""
    rec, obs = session
    t, gyro, accel = _imu(rec)
    rig = rec.rig
    rest = rest_mask(t, gyro, accel, float(np.linalg.norm(rig.gravity)))
    assert rest.any() and not rest.all()
    assert np.array_equal(rest_mask(t + 0.03 + 60e-6 * (t - t[0]), gyro, accel, float(np.linalg.norm(rig.gravity))),
                          rest)
    sig = (rig.imu.gyro_bias_sigma, rig.imu.accel_bias_sigma)
    a, info_a = initial_state(t, gyro, accel, obs, rig.paddle, rig.gravity, *sig)
    b, info_b = initial_state(t, gyro, accel, obs, rig.paddle, rig.gravity, *sig, rest=rest)
    assert info_a == info_b and np.array_equal(a.ba, b.ba) and np.array_equal(a.P, b.P)
    assert imu_noise(rec, t, gyro, accel) == imu_noise(rec, t, gyro, accel, rest)



def test_time_shifted_blocks_are_a_shifted_preintegration_to_first_order():
    """``Propagation.time_shifted`` (the innovation timing's side runs): the deltas of IMU stamps
    moved by ``s`` from the unshifted preintegration, within second order of preintegrating the moved
    stamps (smooth readings: noise would add the trapezoid rule's own first-order change)."""
    from types import SimpleNamespace
    t = np.arange(0.0, 2.0, 1 / 400)
    gyro = np.column_stack([3 * np.sin(5 * t), 2 * np.cos(3 * t), np.sin(7 * t + 1)])
    accel = np.column_stack([5 * np.sin(4 * t), 9.8 + np.cos(6 * t), 3 * np.sin(2 * t + 0.5)])
    frames = np.arange(0.1, 1.9, 1 / 60) + 0.0013
    init = SimpleNamespace(t=frames[0], bg=np.full(3, 0.01), ba=np.full(3, -0.02))
    ekf = ErrorStateKF()

    def blocks(stamps):
        grid, qg, qa = ekf._preintegrated(stamps, gyro, accel, frames, init)
        (_, _, prop), = ekf._propagation_chunks(grid, qg, qa, np.array([0.0, 0.0, -9.81]), init, 10**6)
        return grid, prop
    grid, prop = blocks(t)
    between_frames = (grid.epoch_frame[:-1] >= 0) & (grid.epoch_frame[1:] >= 0)
    for s, worst in ((2.5e-4, 0.01), (-5e-4, 0.02)):
        moved = prop.time_shifted(grid.gyro[grid.epochs], grid.accel[grid.epochs], s)
        exact = blocks(t + s)[1]
        for name in ("dR", "dv", "dp"):
            a, b, c = (getattr(x, name)[between_frames].reshape(between_frames.sum(), -1) for x in (prop, exact, moved))
            rel = np.abs(c - b).max(axis=1) / np.abs(b - a).max(axis=1)
            assert rel.max() < worst and np.median(rel) < worst / 4, name


def test_first_order_side_runs_give_the_innovation_timing_of_full_runs(session):
    """The innovation timing with its side runs shifted to first order (the default) against every
    run preintegrated in full, with the IMU stamps 0.4 ms and 30 ppm off: the same rounds, offset and
    drift within a few hundredths of their sigma."""
    rec, obs = session
    stamps, gyro, accel = _imu(rec)
    t = stamps - 4e-4 + 30e-6 * (stamps - stamps[0])
    rig = rec.rig
    init, _ = initial_state(t, gyro, accel, obs, rig.paddle, rig.gravity, rig.imu.gyro_bias_sigma,
                            rig.imu.accel_bias_sigma)
    ekf = ErrorStateKF(gyro_range=rig.imu.gyro_range, accel_range=rig.imu.accel_range)
    full, first = (innovation_timing(ekf, t, gyro, accel, obs, "pixels", rig, init, first_order=f) for f in (False, True))
    assert full["identified"] and first["identified"] and first["filter_runs"] == full["filter_runs"] > 3
    assert abs(first["offset_s"] - full["offset_s"]) < 0.05 * full["offset_sigma_s"]
    assert abs(first["drift_ppm"] - full["drift_ppm"]) < 0.05 * full["drift_sigma_ppm"]
    true = 4e-4 - 30e-6 * (full["t_ref_s"] - stamps[0])              # true time - t at t_ref
    assert abs(full["offset_s"] - true) < 4 * full["offset_sigma_s"]


def test_matched_variances_pools_per_marker_rows():
    """``(N, M, C)`` innovations (one row per marker) give the variances of their ``(N·M, C)`` stack."""
    from mocap.fusion import matched_variances
    rng = np.random.default_rng(3)
    nu = rng.normal(0.0, [1e-3, 2e-3, 3e-3], size=(200, 4, 3))
    hph = np.full_like(nu, 1e-7)
    nu[::7, 1] = np.nan
    r3 = matched_variances(nu, hph, 1e-6)
    np.testing.assert_array_equal(r3, matched_variances(nu.reshape(-1, 3), hph.reshape(-1, 3), 1e-6))
    np.testing.assert_allclose(np.sqrt(r3), [1e-3, 2e-3, 3e-3], rtol=0.1)


def _matched_variances_bisection(nu, hph, floor, cap=25.0):
    """The 60-step bisection in log r that ``matched_variances`` replaced (all columns side by side)."""
    C = nu.shape[-1]
    nu, hph = nu.reshape(-1, C), hph.reshape(-1, C)
    floor = np.broadcast_to(np.asarray(floor, float), (C,))
    rows, col = np.nonzero(np.isfinite(nu) & np.isfinite(hph))
    nu2, hph = nu[rows, col] ** 2, np.maximum(hph[rows, col], 0.0)
    n = np.bincount(col, minlength=C)
    f = lambda r: np.bincount(col, np.minimum(nu2 / (hph + r[col]), cap), minlength=C) / np.maximum(n, 1) - 1.0
    f2, top = floor ** 2, np.zeros(C)
    np.maximum.at(top, col, nu2)
    lo, hi = np.log(f2), np.log(np.maximum(top, f2 * 4))
    at_floor = f(f2) <= 0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        up = f(np.exp(mid)) > 0
        lo, hi = np.where(up, mid, lo), np.where(up, hi, mid)
    return np.where(n < 10, np.nan, np.where(at_floor, f2, np.exp(0.5 * (lo + hi))))


def test_matched_variances_equal_the_bisection():
    """The Illinois root of ``matched_variances`` is the 60-step bisection's to 1e-12 relative, on
    columns of every kind: outliers beyond the cap, at the floor, too few finite rows."""
    from mocap.fusion import matched_variances
    rng = np.random.default_rng(0)
    for _ in range(60):
        N, C = int(rng.integers(5, 2000)), int(rng.integers(1, 7))
        scale = 10 ** rng.uniform(-4, 1, C)
        nu = rng.normal(0, scale, (N, C)) * np.where(rng.random((N, C)) < 0.05, rng.uniform(1, 30), 1)
        hph = 10 ** rng.uniform(-10, 0, (N, C)) * scale ** 2 * rng.uniform(0, 3)
        nu[rng.random((N, C)) < rng.uniform(0, 0.9)] = np.nan
        floor = 10 ** rng.uniform(-6, 0, C) * scale * rng.uniform(0, 2)
        got, want = matched_variances(nu, hph, floor), _matched_variances_bisection(nu, hph, floor)
        np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
        np.testing.assert_allclose(got, want, rtol=1e-12)


def test_bundle_products_equal_einsum():
    """The camera check's bundle adjustment forms its per-observation products by broadcasting
    instead of einsum: the same values, bit for bit."""
    from mocap.optical import _bundle
    _outer_sum, _rows_times = _bundle._outer_sum, _bundle._rows_times
    rng = np.random.default_rng(4)
    K = 500
    W, Jp, dX, S = (rng.normal(size=(K,) + s) * 10 ** rng.uniform(-3, 3) for s in ((2, 2), (2, 6), (2, 3), (3, 3)))
    np.testing.assert_array_equal(_rows_times(W, Jp), np.einsum("kab,kbi->kai", W, Jp))
    np.testing.assert_array_equal(_rows_times(dX, S), np.einsum("kai,kij->kaj", dX, S))
    np.testing.assert_array_equal(_outer_sum(Jp, Jp), np.einsum("kai,kaj->kij", Jp, Jp))


def test_row_norms_and_even_indices_equal_numpy():
    """``row_norms`` is ``np.linalg.norm(x, axis=1)`` bit for bit (rows of 1-7 columns summed as numpy
    sums them, longer ones handed to it; tiny and huge magnitudes), ``even_indices`` the unique
    rounded ``linspace`` grid."""
    from mocap.base import even_indices, row_norms
    rng = np.random.default_rng(3)
    for columns in range(0, 10):
        for scale in (1e-160, 1e-3, 1.0, 1e150):
            x = rng.standard_normal((2000, columns)) * scale * np.exp(rng.standard_normal((2000, 1)))
            np.testing.assert_array_equal(row_norms(x), np.linalg.norm(x, axis=1))
    strided = rng.standard_normal((500, 3, 4))[:, :, 1]
    np.testing.assert_array_equal(row_norms(strided), np.linalg.norm(strided, axis=1))
    for count, n in ((1, 1), (5, 3), (300, 300), (301, 300), (12345, 20000), (40000, 20000), (7, 0)):
        grid = np.unique(np.linspace(0, count - 1, n).round().astype(int))
        np.testing.assert_array_equal(even_indices(count, n), grid)


def test_nis_band_fraction_takes_each_dof_quantile_once():
    """The report's fraction of NIS inside the 95 % band: the per-dof table of quantiles gives what
    ``chdtri`` of every update's dof gives (float dof take that way)."""
    from mocap.fusion import _report
    _chi2_fraction = _report._chi2_fraction
    rng = np.random.default_rng(4)
    dof = 2 * rng.integers(0, 9, 5000)
    nis = rng.chisquare(np.maximum(dof, 1))
    assert _chi2_fraction(nis, dof) == _chi2_fraction(nis, dof.astype(float))
    assert 0.9 < _chi2_fraction(nis, dof) < 1.0 and _chi2_fraction(nis, np.zeros(5, np.int64)) is None


@pytest.mark.parametrize("rate, min_interval", [(60.0, 0.025), (100.0, 0.015), (100.0, 0.025), (120.0, 0.025)])
def test_frame_thinning_is_the_same_for_times_read_back_from_csv(rate, min_interval):
    # a stride ratio on a half (1/60 s against 25 ms is 1.5) rounded 2 on the exact period and 1 on the
    # period of times written to 8 decimals: a recording fused from its CSVs got another mount estimate
    from mocap.fusion import _thinning
    t = np.arange(600) / rate
    ok = np.arange(len(t))
    exact = _thinning.thin_frames(t, ok, min_interval, 0.05)
    csv = _thinning.thin_frames(np.round(t, 8), ok, min_interval, 0.05)
    assert exact[2] == csv[2] == int(np.floor(min_interval * rate + 0.5 + 1e-6))
    assert np.array_equal(exact[0], csv[0]) and exact[1] == pytest.approx(csv[1], rel=1e-6)
