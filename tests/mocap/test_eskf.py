"""Error-state Kalman filter: camera Jacobian, update and smoother algebra (against filterpy),
preintegration, and filter consistency on closed-form motion (NEES / NIS, bias convergence,
gating, clipping)."""
from __future__ import annotations

import numpy as np
import pytest

from mocap.base import rotations as quat
from mocap.fusion import initial_state
from mocap.fusion import StackedCameras
from mocap.fusion import imu_rate_states, paddle_trajectory
from mocap.inertial import build_grid, preintegrate
from .synth import RestThenMove, observe
from mocap.fusion import IBA, IBG, IP, ErrorStateKF, kalman_update
from mocap.io import load_rig
from mocap.fusion import rts_corrections, rts_gain, smooth
from mocap.inertial import integrate

RIG = load_rig()
PAD = RIG.paddle
G = RIG.gravity
GN, AN = 8.7e-5, 1.2e-3                           # white-noise densities of the synthetic IMU
BG = np.deg2rad([1.0, -1.5, 0.7])                  # true biases (rad/s, m/s²)
BA = np.array([0.2, -0.1, 0.15])


def _session(T=8.0, seed=1, pixel_sigma=0.3, gyro_scale=1.0, **motion):
    rng = np.random.default_rng(seed)
    m = RestThenMove(rest=1.0, **motion)
    t = np.arange(0.0, T, 1 / 400)
    gyro, accel = m.imu(t, G, PAD.imu_position, PAD.imu_quaternion)
    gyro = gyro * gyro_scale + BG + GN * 20 * rng.standard_normal(gyro.shape)
    accel = accel + BA + AN * 20 * rng.standard_normal(accel.shape)
    obs = observe(m, np.arange(0.004, T, 1 / 60), RIG, pixel_sigma=pixel_sigma, marker_sigma=1e-3,
                  pos_sigma=1e-3, rot_sigma=np.deg2rad(0.3), seed=seed + 1)
    return m, t, gyro, accel, obs


def _filter(t, gyro, accel, obs, kind="pixels", **kw):
    init, _ = initial_state(t, gyro, accel, obs, PAD, G, np.deg2rad(2.0), 0.3)
    # the synthetic IMU has exactly these noises and no scale-factor error: a matched model
    params = dict(gyro_noise=GN, accel_noise=AN, pixel_sigma=0.3, marker_sigma=1e-3,
                  pose_sigma=[1e-3] * 3 + [np.deg2rad(0.3)] * 3, scale_sigma=0.0)
    params.update(kw)
    ekf = ErrorStateKF(**params)
    return ekf, ekf.run(t, gyro, accel, obs, kind, PAD, RIG.cameras, G, init)


def _traj(fwd, st, blend):
    s = imu_rate_states(fwd.grid, st["p"], st["v"], st["R"], st["bg"], st["ba"], G, blend)
    return paddle_trajectory(fwd.grid.t, s, PAD, fwd.grid.original)


def _rmse_mm(traj, motion, after=0.2):
    sel = traj.t > after
    ref = motion.truth(traj.t[sel])
    return 1e3 * np.sqrt(np.mean(np.sum((traj.p[sel] - ref.p) ** 2, axis=1)))


# ---------------------------------------------------------------- camera model
def test_projection_matches_camera_and_jacobian_matches_finite_differences():
    cams = StackedCameras(RIG.cameras)
    x = np.array([[-0.3, 0.15, 0.25], [-0.1, 0.3, 0.5], [-0.5, -0.05, 0.1]])
    uv, J, z = cams.project(x)
    for c, cam in enumerate(RIG.cameras):
        assert np.allclose(uv[:, c], cam.project(x), atol=1e-9)
    h = 1e-6
    Jn = np.stack([(cams.project(x + h * e)[0] - cams.project(x - h * e)[0]) / (2 * h) for e in np.eye(3)], -1)
    assert np.abs(J - Jn).max() < 1e-5 * np.abs(J).max()
    # undistortion inverts the distortion; pixel Jacobian = D · normalised Jacobian
    cam_idx = np.array([0, 1, 0])
    n, D, ok = cams.undistort(cam_idx, uv[np.arange(3), cam_idx])
    n_pred, Jnorm, _ = cams.project_normalized(x)
    assert ok.all()
    assert np.abs(n - n_pred[np.arange(3), cam_idx]).max() < 1e-10
    assert np.allclose(D @ Jnorm[np.arange(3), cam_idx], J[np.arange(3), cam_idx], rtol=1e-9, atol=1e-6)


# ---------------------------------------------------------------- algebra vs filterpy
def test_update_matches_filterpy():
    from filterpy.kalman import KalmanFilter
    rng = np.random.default_rng(3)
    A = rng.standard_normal((15, 15))
    P = A @ A.T / 15 + 0.1 * np.eye(15)
    H6 = rng.standard_normal((4, 6))
    nu = rng.standard_normal(4)
    r = np.array([0.5, 0.7, 0.2, 0.9])
    res = kalman_update(P, H6, nu, r, 2, 1e9)
    dx, nis, dof, ok, P_post = res.dx, res.nis, res.dof, res.ok, res.P
    kf = KalmanFilter(dim_x=15, dim_z=4)
    kf.x = np.zeros(15)
    kf.P = P.copy()
    kf.H = np.hstack([H6, np.zeros((4, 9))])
    kf.R = np.diag(r)
    kf.update(nu)
    assert np.allclose(dx, kf.x, atol=1e-12)
    assert np.allclose(P_post, kf.P, atol=1e-10)
    assert np.isclose(nis, nu @ np.linalg.solve(kf.S, nu)) and dof == 4 and ok.all()


def test_gate_rejects_only_the_outlying_block():
    P = np.eye(15) * 1e-4
    H6 = np.hstack([np.eye(6), np.zeros((6, 0))])
    nu = np.array([0.001, -0.002, 0.5, 0.4, 0.0005, 0.001])     # block 1 (rows 2, 3) is an outlier
    res = kalman_update(P, H6, nu, np.full(6, 1e-4), 2, 13.8)
    dx, ok, dof = res.dx, res.ok, res.dof
    assert ok.tolist() == [True, False, True] and dof == 4
    assert abs(dx[2]) < 1e-12 and abs(dx[3]) < 1e-12


def test_rts_corrections_match_filterpy_smoother():
    # linear constant-velocity model with position measurements: no reset, so the error-state
    # recursion must reproduce filterpy.kalman.rts_smoother exactly
    from filterpy.kalman import KalmanFilter, rts_smoother
    rng = np.random.default_rng(0)
    dt, n = 0.1, 60
    F = np.array([[1, dt], [0, 1]])
    Q = np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]]) * 0.5
    kf = KalmanFilter(dim_x=2, dim_z=1)
    kf.F, kf.Q, kf.H, kf.R = F, Q, np.array([[1.0, 0.0]]), np.array([[0.04]])
    kf.x, kf.P = np.array([0.0, 1.0]), np.eye(2)
    zs = np.cumsum(rng.standard_normal(n)) * 0.1 + 0.2 * rng.standard_normal(n)
    xs, ps, dxs, gains = [], [], [], []
    for k, z in enumerate(zs):
        if k:
            P_post_prev = kf.P.copy()
            kf.predict()
            gains.append(rts_gain(P_post_prev, F, kf.P))
            x_prior = kf.x.copy()
            kf.update(z)
            dxs.append(kf.x - x_prior)
        else:
            kf.update(z)
            dxs.append(np.zeros(2))
        xs.append(kf.x.copy())
        ps.append(kf.P.copy())
    xs, ps = np.array(xs), np.array(ps)
    ref, _, _, _ = rts_smoother(xs, ps, [F] * n, [Q] * n)
    e = rts_corrections(np.array(gains), np.array(dxs))
    assert np.allclose(xs + e, ref, atol=1e-10)


# ---------------------------------------------------------------- preintegration
def test_preintegrated_deltas_reproduce_strapdown():
    m = RestThenMove(rest=0.2)
    t = np.arange(0.0, 1.0, 1 / 400)
    gyro, accel = m.imu(t, G)
    truth = m.truth(t)
    grid = build_grid(t, gyro, accel, np.zeros(len(t), bool), np.arange(0.01, 1.0, 1 / 60), 0.0, 12)
    d = preintegrate(grid, np.zeros(3), np.zeros(3))
    R = quat.to_matrix(truth.q[0])
    p, v = truth.p[0].copy(), truth.v[0].copy()
    for k in range(len(d.dt)):
        p = p + v * d.dt[k] + 0.5 * G * d.dt[k] ** 2 + R @ d.dp[k]
        v = v + G * d.dt[k] + R @ d.dv[k]
        R = R @ d.dR[k]
    ref = integrate(t, gyro, accel, truth.p[0], truth.v[0], truth.q[0], G)
    assert np.abs(p - ref.p[-1]).max() < 2e-5 and np.abs(p - truth.p[-1]).max() < 2e-5
    assert quat.angle_between(quat.from_matrix(R), truth.q[-1]) < 1e-6


def test_bias_jacobians_predict_rebiased_deltas():
    m = RestThenMove(rest=0.0, ramp=0.3)
    t = np.arange(0.5, 0.6, 1 / 400)
    gyro, accel = m.imu(t, G)
    grid = build_grid(t, gyro, accel, np.zeros(len(t), bool), [], t[0], 100)
    d0 = preintegrate(grid, np.zeros(3), np.zeros(3))
    res = []
    for scale in (1.0, 0.1):
        dbg, dba = scale * np.array([0.01, -0.02, 0.015]), scale * np.array([0.1, 0.05, -0.08])
        d1 = preintegrate(grid, dbg, dba, jacobians=False)
        R_pred = d0.dR[0] @ quat.to_matrix(quat.exp(d0.J_Rg[0] @ dbg))
        r_R = quat.angle_between(quat.from_matrix(R_pred), quat.from_matrix(d1.dR[0]))
        r_v = np.abs(d0.dv[0] + d0.J_vg[0] @ dbg + d0.J_va[0] @ dba - d1.dv[0]).max()
        r_p = np.abs(d0.dp[0] + d0.J_pg[0] @ dbg + d0.J_pa[0] @ dba - d1.dp[0]).max()
        res.append((r_R, r_v, r_p))
    assert res[0][0] < 1e-6 and res[0][1] < 5e-5 and res[0][2] < 2e-6
    # first-order Jacobians: the residual is quadratic in the bias change
    assert res[1][1] < 0.02 * res[0][1] and res[1][2] < 0.02 * res[0][2]



@pytest.mark.parametrize("jacobians, partial", [(True, False), (False, True)])
def test_rotation_only_preintegration_is_the_full_ones_rotation(jacobians, partial):
    """``rotation_only`` gives the full preintegration's ``dR``, ``J_Rg``, ``part_R`` bit for bit
    (a per-interval gyro bias, a grid without accel), and nothing else."""
    m = RestThenMove(rest=0.0, ramp=0.3)
    t = np.arange(0.4, 0.7, 1 / 400)
    gyro, accel = m.imu(t, G)
    frames = np.arange(0.41, 0.7, 1 / 60)
    grid = build_grid(t, gyro, accel, np.zeros(len(t), bool), frames, t[0], 12)
    bias = np.random.default_rng(1).normal(0, 0.01, (len(grid.epochs) - 1, 3))
    full = preintegrate(grid, bias, np.zeros(3), jacobians=jacobians, partial=partial)
    rot_grid = build_grid(t, gyro, None, np.zeros(len(t), bool), frames, t[0], 12)
    assert rot_grid.accel is None and np.array_equal(rot_grid.gyro, grid.gyro)
    rot = preintegrate(rot_grid, bias, None, jacobians=jacobians, partial=partial, rotation_only=True)
    for name in ["dR"] + (["J_Rg"] if jacobians else []) + (["part_R"] if partial else []):
        assert np.array_equal(getattr(rot, name), getattr(full, name)), name
    assert not rot.dv.any() and not rot.dp.any() and rot.J_vg is None and rot.cov is None
    if partial:
        assert not rot.part_v.any() and not rot.part_p.any()

# ---------------------------------------------------------------- filter consistency
@pytest.fixture(scope="module")
def pixel_run():
    m, t, gyro, accel, obs = _session()
    ekf, fwd = _filter(t, gyro, accel, obs, pose_covariance=True)
    return m, t, gyro, accel, obs, ekf, fwd


def test_filter_accuracy_and_nis(pixel_run):
    m, t, gyro, accel, obs, ekf, fwd = pixel_run
    causal = _traj(fwd, {"p": fwd.p, "v": fwd.v, "R": fwd.R, "bg": fwd.bg, "ba": fwd.ba}, False)
    smoothed = _traj(fwd, smooth(fwd), True)
    assert _rmse_mm(smoothed, m) < 0.5
    assert _rmse_mm(causal, m) < 1.0
    assert _rmse_mm(smoothed, m) < _rmse_mm(causal, m)
    has = fwd.dof > 0
    # NIS: sum over updates is chi-square with sum(dof) degrees of freedom
    k = fwd.dof[has].sum()
    assert abs(fwd.nis[has].sum() / k - 1.0) < 4 * np.sqrt(2.0 / k) + 0.05


def test_nees_within_chi_square_bounds(pixel_run):
    m, t, gyro, accel, obs, ekf, fwd = pixel_run
    truth = m.state(fwd.t)
    R_ps = quat.to_matrix(PAD.imu_quaternion)
    R_true = truth["R"] @ R_ps
    p_true = truth["p"] + np.einsum("nij,j->ni", truth["R"], PAD.imu_position)
    e_p = p_true - fwd.p
    e_th = quat.log(quat.from_matrix(np.transpose(fwd.R, (0, 2, 1)) @ R_true))
    err = np.hstack([e_p, e_th])
    sel = fwd.t > 2.0                                   # after the start-up transient
    nees = np.einsum("ni,nij,nj->n", err[sel], np.linalg.inv(fwd.P_pose[sel].astype(float)), err[sel])
    from scipy.stats import chi2
    # mean NEES of the 6-D pose error; samples are correlated in time, so the bound uses an
    # effective count of one independent sample per 0.25 s
    n_eff = max(int((fwd.t[sel][-1] - fwd.t[sel][0]) / 0.25), 1)
    lo, hi = chi2.ppf([0.0005, 0.9995], 6 * n_eff) / n_eff
    assert lo <= nees.mean() <= hi


def test_biases_converge(pixel_run):
    m, t, gyro, accel, obs, ekf, fwd = pixel_run
    sd = np.sqrt(fwd.P_diag[-1].astype(float))
    assert np.all(np.abs(fwd.bg[-1] - BG) < 4 * sd[IBG] + 1e-4)
    assert np.all(np.abs(fwd.ba[-1] - BA) < 4 * sd[IBA] + 5e-3)
    assert np.abs(fwd.bg[-1] - BG).max() < 0.05 * np.abs(BG).max()
    assert np.abs(fwd.ba[-1] - BA).max() < 0.1 * np.abs(BA).max()


@pytest.mark.parametrize("kind", ["markers3d", "pose"])
def test_other_measurement_kinds(kind):
    m, t, gyro, accel, obs = _session(T=5.0, seed=4)
    ekf, fwd = _filter(t, gyro, accel, obs, kind)
    smoothed = _traj(fwd, smooth(fwd), True)
    assert _rmse_mm(smoothed, m) < 1.0
    assert fwd.n_gated.sum() <= 0.01 * fwd.n_obs.sum()


def test_outliers_are_gated_and_do_not_move_the_estimate():
    m, t, gyro, accel, obs = _session(T=5.0, seed=5)
    ekf, clean = _filter(t, gyro, accel, obs)
    rng = np.random.default_rng(9)
    bad = rng.random(len(obs.pix_uv)) < 0.03
    obs.pix_uv = obs.pix_uv + bad[:, None] * rng.uniform(15, 60, (len(bad), 2)) * rng.choice([-1, 1], (len(bad), 2))
    ekf, dirty = _filter(t, gyro, accel, obs)
    assert dirty.n_gated.sum() >= 0.9 * bad.sum()
    assert dirty.n_gated.sum() <= bad.sum() + 0.01 * len(bad)
    r_clean = _rmse_mm(_traj(clean, smooth(clean), True), m)
    r_dirty = _rmse_mm(_traj(dirty, smooth(dirty), True), m)
    assert r_dirty < 1.2 * r_clean + 0.02


def test_clipped_gyro_is_detected_and_filter_stays_bounded():
    # fast motion, gyro range lowered so that a few percent of the samples saturate
    m, t, gyro, accel, obs = _session(T=5.0, seed=6)
    rng_ = np.percentile(np.abs(gyro), 97)
    clipped = np.clip(gyro, -rng_, rng_)
    ekf, fwd = _filter(t, clipped, accel, obs, gyro_range=rng_)
    cg, _ = ekf.clipped(clipped, accel)
    assert cg.sum() >= 0.02 * len(t)
    smoothed = _traj(fwd, smooth(fwd), True)
    causal = _traj(fwd, {"p": fwd.p, "v": fwd.v, "R": fwd.R, "bg": fwd.bg, "ba": fwd.ba}, False)
    assert _rmse_mm(smoothed, m) < 2.0
    assert _rmse_mm(causal, m) < 4.0
    # without the clipping model the filter trusts the saturated readings and does worse
    ekf2, fwd2 = _filter(t, clipped, accel, obs)
    causal2 = _traj(fwd2, {"p": fwd2.p, "v": fwd2.v, "R": fwd2.R, "bg": fwd2.bg, "ba": fwd2.ba}, False)
    assert _rmse_mm(causal, m) < _rmse_mm(causal2, m)


def _glitched_filter():
    """A pose-updated filter through a 0.1 s, 40 m/s² accelerometer glitch at t = 3 s."""
    m, t, gyro, accel, obs = _session(T=6.0, seed=8)
    glitch = (t > 3.0) & (t < 3.1)
    accel = accel.copy()
    accel[glitch, 0] += 40.0
    return m, _filter(t, gyro, accel, obs, kind="pose")[1]


def test_filter_recovers_after_an_unmodelled_imu_fault():
    # a 0.1 s accelerometer glitch of 40 m/s² that no noise model covers: the prediction leaves the
    # gate, every observation is rejected, the filter reopens its covariance, restarts from the
    # optical pose and tracks again
    m, fwd = _glitched_filter()
    assert fwd.recoveries >= 1
    causal = _traj(fwd, {"p": fwd.p, "v": fwd.v, "R": fwd.R, "bg": fwd.bg, "ba": fwd.ba}, False)
    late = causal.t > 4.5
    ref = m.truth(causal.t[late])
    assert np.abs(causal.p[late] - ref.p).max() < 5e-3


def test_each_epochs_correction_is_the_whole_change_of_the_nominal_pose():
    # the smoother carries corrections back in time: a covariance-reopening restart from the optical
    # pose must appear in the epoch's correction too, or the smoothed gap before it keeps the drift
    m, fwd = _glitched_filter()
    assert fwd.recoveries >= 1
    d = preintegrate(fwd.grid, fwd.bg[:-1], fwd.ba[:-1])
    p_pred = (fwd.p[:-1] + fwd.v[:-1] * d.dt[:, None] + 0.5 * G * d.dt[:, None] ** 2
              + np.einsum("kij,kj->ki", fwd.R[:-1], d.dp))
    R_pred = fwd.R[:-1] @ d.dR
    jump = fwd.p[1:] - p_pred
    rot = quat.log(quat.from_matrix(np.swapaxes(R_pred, 1, 2) @ fwd.R[1:]))
    assert np.abs(jump).max() > 0.05                      # the restart moved the pose by centimetres
    np.testing.assert_allclose(fwd.dx[1:, IP], jump, atol=2e-4)
    np.testing.assert_allclose(fwd.dx[1:, 3:6], rot, atol=2e-4)


def test_first_frame_after_a_long_gap_is_not_gated_so_the_smoother_closes_the_gap():
    # a 2 % gyro scale error the filter does not model: after a 1 s optical gap the prediction has
    # left its own gate; gating those frames and reopening the covariance leaves the smoothed gap
    # with the drift, accepting the first one lets the smoother carry the correction back
    from dataclasses import replace
    m, t, gyro, accel, obs = _session(T=6.0, seed=8, gyro_scale=1.02)
    gap = (obs.t > 3.0) & (obs.t < 4.0)
    obs = replace(obs, pose_ok=obs.pose_ok & ~gap)
    err = {}
    for ungated in (0.0, 0.5):
        ekf, fwd = _filter(t, gyro, accel, obs, kind="pose", gap_ungated_s=ungated)
        sm = _traj(fwd, smooth(fwd), True)
        inside = (sm.t > 3.0) & (sm.t < 4.0)
        err[ungated] = np.sqrt(np.mean(np.sum((sm.p[inside] - m.truth(sm.t[inside]).p) ** 2, axis=1)))
    assert err[0.5] < 0.6 * err[0.0]
