"""Error-state (indirect, complementary) Kalman filter fusing the paddle IMU with optical data.

Nominal state: IMU-point position ``p`` and velocity ``v`` (world, m, m/s), orientation ``R``
(sensor → world), gyro bias ``b_g`` (rad/s) and accelerometer bias ``b_a`` (m/s²), both sensor
frame. Error state (15, stored in the order ``[δp, δθ, δb_g, δb_a, δv]``) with ``R_true = R Exp(δθ)`` (Solà 2017,
"Quaternion kinematics for the error-state Kalman filter"; Roetenberg et al. 2007).

Propagation covers every IMU sample: the samples between two epochs (optical frames, plus virtual
epochs in long gaps) are preintegrated for all intervals at once (:mod:`mocap._fusion_preint`), so
the Python loop runs at the epoch rate (60–120 Hz) rather than the IMU rate. Updates:

- ``pixels`` (tightly coupled): each labelled marker's distorted pixel in each camera, so frames
  with one marker or one camera still correct the filter; per-observation Mahalanobis gate;
- ``markers3d``: each labelled triangulated marker, per-marker gate;
- ``pose`` (loosely coupled): the optical paddle pose (position + rotation), one 6-D gate.

All use the IMU lever arm and mount. Clipped IMU samples (at the sensor range) get inflated noise.
The first frame after a long optical gap is not gated (``gap_ungated_s``); a restart after frames
were rejected for too long is recorded as that epoch's correction, so the smoother sees it.

filterpy: the update is the textbook one of ``filterpy.kalman.KalmanFilter.update`` /
``filterpy.kalman.update`` (``K = P Hᵀ S⁻¹``, ``x += K ν``, ``P -= K S Kᵀ``); we go around it
because (a) the error state is reset into the nominal state after every update, which filterpy's
classes do not model, (b) H touches only 6 of 15 columns, which we exploit, and (c) filterpy's
per-call overhead (attribute bookkeeping, copies, ``inv``) would dominate at 60–120 updates per
second of recording. ``tests/mocap/test_eskf.py`` checks our update against filterpy's.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from . import quaternion as quat
from scipy.linalg.lapack import dposv as _dposv

from ._fusion_clip import reconstruct_clipped
from ._fusion_meas import StackedCameras, chi2_gate
from ._fusion_preint import Grid, build_grid, preintegrate

IP, IT, IBG, IBA, IV = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15)
"""Error-state layout: ``[δp, δθ, δb_g, δb_a, δv]`` (δp and δθ first: every measurement touches only
those six columns, so ``P[:, :6]`` is a view; δθ, δb_g, δb_a are contiguous for Φ)."""

KINDS = ("pixels", "markers3d", "pose")


def _skew(v):
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def _exp_small(phi):
    """Rotation matrix of a small rotation vector (second-order series; callers re-orthonormalise)."""
    K = _skew(phi)
    return np.eye(3) + K + 0.5 * (K @ K)


def _log_so3(M):
    """Rotation vector of a rotation matrix (rad)."""
    c = 0.5 * (M[0, 0] + M[1, 1] + M[2, 2] - 1.0)
    w = 0.5 * np.array([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]])
    s = math.sqrt(float(w @ w))
    a = math.atan2(s, max(min(c, 1.0), -1.0))
    if s < 1e-9:
        return w
    if a > 3.0:  # near π: fall back to the robust conversion
        return quat.log(quat.from_matrix(M))
    return w * (a / s)


def _orthonormalize(R):
    return R @ (1.5 * np.eye(3) - 0.5 * (R.T @ R))


def _solve_spd(A, B):
    """``A⁻¹ B`` for symmetric positive-definite ``A`` (LAPACK posv; least squares if not PD)."""
    c, x, info = _dposv(A, B)
    return x if info == 0 else np.linalg.lstsq(A, B, rcond=None)[0]


def kalman_update(P, H6, nu, rdiag, block, gate, rfull=None) -> tuple:
    """Kalman measurement update of the error state with a per-block Mahalanobis gate.

    The measurement touches only ``[δp, δθ]`` (the first 6 error-state columns).

    Parameters
    ----------
    P : ndarray (15, 15)
        Prior covariance.
    H6 : ndarray (m, 6)
        Measurement Jacobian w.r.t. ``[δp, δθ]``.
    nu : ndarray (m,)
        Innovation ``z - h(x)``.
    rdiag : ndarray (m,)
        Measurement noise variances (used unless ``rfull``).
    block : int
        Size of an independently gated observation (2 pixel, 3 marker, 6 pose); ``m % block == 0``.
    gate : float
        Chi-square threshold on each block's ``νᵀ S⁻¹ ν``.
    rfull : ndarray (m, m), optional
        Full measurement covariance.

    Returns
    -------
    dx : ndarray (15,) or None
        Correction (None if every block was gated).
    nis : float
        ``νᵀ S⁻¹ ν`` of the accepted blocks. dof : int, their dimension.
    ok : ndarray (m // block,) bool
        Accepted blocks.
    hph : ndarray (m,)
        Diagonal of ``H P Hᵀ`` (predicted part of the innovation variance).
    P_post : ndarray (15, 15) or None
        Posterior covariance.
    """
    PHt = P[:, 0:6] @ H6.T                      # (15, m)
    HPHt = H6 @ PHt[0:6]
    S = HPHt + (np.diag(rdiag) if rfull is None else rfull)
    nb = len(nu) // block
    if nb > 1:
        ar = np.arange(nb)
        Sb = S.reshape(nb, block, nb, block)[ar, :, ar, :]
        nub = nu.reshape(nb, block)
        if block == 2:
            a_, b_, c_ = Sb[:, 0, 0], Sb[:, 0, 1], Sb[:, 1, 1]
            x_, y_ = nub[:, 0], nub[:, 1]
            d2 = (c_ * x_ * x_ - 2 * b_ * x_ * y_ + a_ * y_ * y_) / (a_ * c_ - b_ * b_)
        else:
            d2 = np.einsum("ki,ki->k", nub, np.linalg.solve(Sb, nub[:, :, None])[:, :, 0])
    else:
        d2 = np.array([nu @ _solve_spd(S, nu)])
    ok = d2 <= gate
    hph = HPHt.diagonal()
    if not ok.any():
        return None, 0.0, 0, ok, hph, None
    if not ok.all():
        rows = np.repeat(ok, block)
        S = S[rows][:, rows]
        PHt = PHt[:, rows]
        nu = nu[rows]
    X = _solve_spd(S, np.column_stack([nu, PHt.T]))
    dx = PHt @ X[:, 0]
    P = P - PHt @ X[:, 1:]
    return dx, float(nu @ X[:, 0]), len(nu), ok, hph, 0.5 * (P + P.T)


@dataclass
class InitialState:
    """Nominal state and covariance at the first epoch (IMU point, world frame)."""

    t: float
    p: np.ndarray
    v: np.ndarray
    R: np.ndarray
    bg: np.ndarray
    ba: np.ndarray
    P: np.ndarray


@dataclass
class ForwardPass:
    """What the forward filter leaves for the smoother and the output stage.

    Attributes (E = number of epochs)
    ----------
    grid : Grid
        IMU samples with the epoch times inserted.
    t : ndarray (E,)
        Epoch times (s).
    p, v : ndarray (E, 3)
        Posterior nominal IMU-point position / velocity, world (m, m/s).
    R : ndarray (E, 3, 3)
        Posterior nominal sensor → world rotation.
    bg, ba : ndarray (E, 3)
        Posterior nominal biases, sensor frame.
    dx : ndarray (E, 15)
        Error-state correction applied at each epoch (zero without an update).
    gain : ndarray (E-1, 15, 15) float32
        RTS gain ``C_k = P⁺_k Φ_kᵀ (P⁻_{k+1})⁻¹``.
    P_diag : ndarray (E, 15) float32
        Posterior variances.
    P_pose : ndarray (E, 6, 6) float32
        Posterior covariance of ``[δp, δθ]``.
    nis, dof : ndarray (E,)
        Normalised innovation squared of each epoch's update and its degrees of freedom (0: none).
    n_obs, n_gated : ndarray (E,) int
        Observation blocks offered and rejected by the gate at each epoch.
    innov : dict
        Per-kind innovation records for statistics / noise calibration.
    recoveries : int
        Times the filter reopened its covariance after consecutive fully rejected frames.
    associated : int
        Pixel observations the filter labelled itself from raw blobs.
    """

    grid: Grid
    t: np.ndarray
    p: np.ndarray
    v: np.ndarray
    R: np.ndarray
    bg: np.ndarray
    ba: np.ndarray
    dx: np.ndarray
    gain: np.ndarray
    P_diag: np.ndarray
    P_pose: np.ndarray
    nis: np.ndarray
    dof: np.ndarray
    n_obs: np.ndarray
    n_gated: np.ndarray
    innov: dict = field(default_factory=dict)
    recoveries: int = 0
    associated: int = 0


class ErrorStateKF:
    """Error-state Kalman filter for the paddle (sklearn-style: parameters here, results in ``.run``).

    Parameters
    ----------
    gyro_noise, accel_noise : float
        White-noise densities (rad/s/√Hz, m/s²/√Hz).
    gyro_walk, accel_walk : float
        Bias random-walk densities (rad/s²/√Hz, m/s³/√Hz).
    gyro_range, accel_range : float or None
        Sensor full-scale ranges (rad/s, m/s²); readings within ``clip_margin`` of them are clipped.
    clip_sigma : float
        Smallest standard deviation of a clipped reading's error after bridging (see
        :mod:`mocap._fusion_clip`), as a fraction of the range.
    pixel_sigma : float
        Pixel noise (px).
    marker_sigma : ndarray (3,) or float
        Triangulated-marker noise per world axis (m).
    pose_sigma : ndarray (6,)
        Optical pose noise: position and rotation (``R_meas = Exp(δθ) R``) per world axis (m, rad).
    gate_prob : float
        Mahalanobis gate probability (chi-square quantile).
    recover_after : int
        Consecutive frames with every observation gated after which the covariance is reopened.
    max_steps : int
        Longest interval between epochs, in IMU samples.
    scale_sigma : float
        Unmodelled scale-factor / misalignment error of both sensors, as a fraction of the
        reading (0.5 %: typical MEMS scale-factor accuracy); enters as extra white noise
        proportional to |ω| and |f|.
    gap_ungated_s : float
        After this long (s) without an accepted optical update, the next frame is not gated
        (0 = always gate). Through a gap the prediction's covariance is only as good as the IMU
        error model, and unmodelled scale-factor, misalignment or lever-arm errors accumulate
        there; gating the first frames after it and then reopening the covariance would restart
        the filter, and the smoother could not carry the correction back into the gap. Accepted,
        the update goes through the ordinary gain chain, so the smoothed gap ends where the
        optical data resume.

    Attributes
    ----------
    timing_ : dict
        CPU seconds of the last :meth:`run`: ``preintegration_s``, ``filter_loop_s``.
    """

    def __init__(self, gyro_noise=8.7e-5, accel_noise=1.2e-3, gyro_walk=3.5e-5, accel_walk=5e-4,
                 gyro_range=None, accel_range=None, clip_margin=0.995, clip_sigma=0.05,
                 pixel_sigma=0.5, marker_sigma=1e-3, pose_sigma=(1e-3, 1e-3, 1e-3, 5e-3, 5e-3, 5e-3),
                 gate_prob=0.9995, recover_after=6, max_steps=12, scale_sigma=0.005, gap_ungated_s=0.5):
        self.gyro_noise = gyro_noise
        self.accel_noise = accel_noise
        self.gyro_walk = gyro_walk
        self.accel_walk = accel_walk
        self.gyro_range = gyro_range
        self.accel_range = accel_range
        self.clip_margin = clip_margin
        self.clip_sigma = clip_sigma
        self.pixel_sigma = pixel_sigma
        self.marker_sigma = marker_sigma
        self.pose_sigma = pose_sigma
        self.gate_prob = gate_prob
        self.recover_after = recover_after
        self.max_steps = max_steps
        self.scale_sigma = scale_sigma
        self.gap_ungated_s = gap_ungated_s

    def get_params(self) -> dict:
        """The constructor parameters (current values), scikit-learn style."""
        import inspect
        return {k: getattr(self, k) for k in inspect.signature(type(self).__init__).parameters if k != "self"}

    # ------------------------------------------------------------------ helpers
    def clipped(self, gyro, accel) -> tuple:
        """Boolean masks (N,) of gyro / accelerometer samples at the sensor range."""
        g = np.zeros(len(gyro), bool)
        a = np.zeros(len(accel), bool)
        if self.gyro_range:
            g = (np.abs(gyro) >= self.clip_margin * self.gyro_range).any(axis=1)
        if self.accel_range:
            a = (np.abs(accel) >= self.clip_margin * self.accel_range).any(axis=1)
        return g, a

    def step_noise(self, grid: Grid, sigma_g, sigma_a) -> tuple:
        """Per-step white-noise PSDs (N-1,) of gyro and accelerometer.

        ``sigma_g``, ``sigma_a`` (N,) are the extra standard deviations of clipped readings (rad/s,
        m/s²); over a step of length ``h`` a reading error ``σ`` is a PSD of ``σ² h``.
        """
        h = np.diff(grid.t)
        sg = np.maximum(sigma_g[:-1], sigma_g[1:])
        sa = np.maximum(sigma_a[:-1], sigma_a[1:])
        return self.gyro_noise**2 + sg**2 * h, self.accel_noise**2 + sa**2 * h

    @staticmethod
    def _associate(p, R, P, s_mT, s_skew, cams, uv_blobs, sigma2, gate):
        """Label a frame's raw blobs with the filter's prediction (mutually unique gated matches).

        Parameters: uv_blobs (C, B, 2) raw pixels of each camera (NaN = none). Returns the stacked
        pixel-update Jacobian (2K, 6) and innovation (2K,), or (None, None).
        """
        xw = p + (R @ s_mT).T
        uv, J, z = cams.project(xw)                                   # (M, C, 2), (M, C, 2, 3)
        H = np.concatenate([J, -(J @ (R @ s_skew)[:, None])], axis=3)  # (M, C, 2, 6)
        S = H @ P[0:6, 0:6] @ np.swapaxes(H, -1, -2) + sigma2 * np.eye(2)
        r = uv_blobs[None] - uv[:, :, None]                           # (M, C, B, 2)
        a_, b_, c_ = S[..., 0, 0, None], S[..., 0, 1, None], S[..., 1, 1, None]
        x_, y_ = r[..., 0], r[..., 1]
        d2 = (c_ * x_ * x_ - 2 * b_ * x_ * y_ + a_ * y_ * y_) / (a_ * c_ - b_ * b_)
        inside = np.isfinite(d2) & (d2 <= gate) & (z[..., None] > 1e-3)
        # unique both ways: one blob per (marker, camera) and one marker per blob
        unique = inside & (inside.sum(axis=2, keepdims=True) == 1) & (inside.sum(axis=0, keepdims=True) == 1)
        m, c, bl = np.nonzero(unique)
        if len(m) == 0:
            return None, None
        return H[m, c].reshape(-1, 6), r[m, c, bl].reshape(-1)

    def run(self, t_imu, gyro, accel, obs, kind, paddle, cameras, gravity, init: InitialState,
            progress=None, blobs=None) -> ForwardPass:
        """Run the forward filter.

        Parameters
        ----------
        t_imu : ndarray (N,)
            IMU times (s). gyro (N, 3) rad/s, accel (N, 3) m/s², sensor frame.
        obs : OpticalObservations-like or None
            Optical observations (``t``, ``p``, ``q``, ``pose_ok``, ``markers3d``, ``pix_*``).
        kind : {"pixels", "markers3d", "pose"} or None
            Which measurement model to use.
        paddle : mocap.rig.Paddle
            Marker positions and IMU mount.
        cameras : list of mocap.rig.Camera
        gravity : ndarray (3,)
            World gravity (m/s²).
        init : InitialState
        progress : callable, optional
            ``progress(done, total)`` over the optical epochs.
        blobs : ndarray (F, C, B, 2), optional
            Raw blobs of every optical frame (``mocap.optical.blob_table``); frames without any
            labelled observation are then labelled here by the prediction, so the filter keeps
            correcting where the optical tracker could not label (e.g. one camera, two markers).
        """
        t_imu = np.asarray(t_imu, float)
        gyro = np.asarray(gyro, float)
        accel = np.asarray(accel, float)
        g = np.asarray(gravity, float)
        # clipped samples: bridged, and their remaining error becomes extra sensor noise
        gyro, sig_g, cg = reconstruct_clipped(t_imu, gyro, self.gyro_range, self.clip_margin,
                                              floor=self.clip_sigma)
        accel, sig_a, ca = reconstruct_clipped(t_imu, accel, self.accel_range, self.clip_margin,
                                               floor=self.clip_sigma)
        t_frames = np.zeros(0) if obs is None or kind is None else np.asarray(obs.t, float)
        grid = build_grid(t_imu, gyro, accel, cg | ca, t_frames, init.t, self.max_steps)
        # unmodelled scale-factor / misalignment errors: a reading error proportional to the reading
        sig_g = np.hypot(sig_g, self.scale_sigma * np.linalg.norm(gyro, axis=1))
        sig_a = np.hypot(sig_a, self.scale_sigma * np.linalg.norm(accel, axis=1))
        qg, qa = self.step_noise(grid, np.interp(grid.t, t_imu, sig_g), np.interp(grid.t, t_imu, sig_a))
        bbar_g, bbar_a = init.bg.copy(), init.ba.copy()
        clock = time.process_time()
        d = preintegrate(grid, bbar_g, bbar_a, qg, qa, jacobians=True)
        t_pre = time.process_time() - clock
        E = len(grid.epochs)
        C = E - 1
        # per-interval blocks for Φ: rows p and v over columns [δθ, δb_g, δb_a] (= 3:12)
        Bpv = np.zeros((C, 2, 3, 9))
        Bpv[:, 0, :, 0:3] = -quat.skew(d.dp)
        Bpv[:, 0, :, 3:6] = d.J_pg
        Bpv[:, 0, :, 6:9] = d.J_pa
        Bpv[:, 1, :, 0:3] = -quat.skew(d.dv)
        Bpv[:, 1, :, 3:6] = d.J_vg
        Bpv[:, 1, :, 6:9] = d.J_va
        # bias corrections of the deltas: [dθ; dv; dp] = Jb @ [δb_g; δb_a]
        Jb = np.zeros((C, 9, 6))
        Jb[:, 0:3, 0:3] = d.J_Rg
        Jb[:, 3:6, 0:3] = d.J_vg
        Jb[:, 3:6, 3:6] = d.J_va
        Jb[:, 6:9, 0:3] = d.J_pg
        Jb[:, 6:9, 3:6] = d.J_pa
        dRs, dvs, dps, JRg = d.dR, d.dv, d.dp, d.J_Rg
        # delta covariance reordered [p, v, θ] → [p, θ, v] and its place in P
        perm = np.r_[0:3, 6:9, 3:6]
        cov = d.cov[:, perm][:, :, perm]
        idx9 = np.r_[0:6, 12:15]
        flat9 = (idx9[:, None] * 15 + idx9[None, :]).ravel()
        flat_bg = np.array([6 * 16, 7 * 16, 8 * 16])
        flat_ba = np.array([9 * 16, 10 * 16, 11 * 16])
        dts = d.dt
        qbg = self.gyro_walk**2 * dts
        qba = self.accel_walk**2 * dts
        gdt = g[None, :] * dts[:, None]
        gdt2 = 0.5 * g[None, :] * dts[:, None] ** 2

        # measurement set-up
        m_p = paddle.markers
        M = len(m_p)
        R_ps = quat.to_matrix(np.asarray(paddle.imu_quaternion, float))
        r_p = np.asarray(paddle.imu_position, float)
        r_s = R_ps.T @ r_p                                   # IMU origin in sensor frame
        s_m = (m_p - r_p) @ R_ps if M else np.zeros((0, 3))  # markers rel. IMU, sensor frame
        s_mT = s_m.T.copy()
        s_skew = quat.skew(s_m) if M else np.zeros((0, 3, 3))
        r_skew = _skew(r_s)
        frame_of_epoch = grid.epoch_frame
        if obs is not None and kind is not None:
            obs_p = np.asarray(obs.p, float)
            obs_q = np.asarray(obs.q, float)
            obs_ok = np.asarray(obs.pose_ok, bool) & np.isfinite(obs_p).all(1) & np.isfinite(obs_q).all(1)
            obs_R = quat.to_matrix(np.where(obs_ok[:, None], obs_q, [1.0, 0.0, 0.0, 0.0]))
        if kind == "pixels":
            cams = StackedCameras(cameras)
            nc = cams.n
            pf = np.asarray(obs.pix_frame, np.int64)
            order = np.argsort(pf, kind="stable")
            pf = pf[order]
            pflat = (np.asarray(obs.pix_marker, np.int64) * nc + np.asarray(obs.pix_camera, np.int64))[order]
            puv = np.asarray(obs.pix_uv, float)[order]
            # undistort once; per frame only the pinhole part is linearised (see StackedCameras)
            pn, pD, pgood = cams.undistort(np.asarray(obs.pix_camera, np.int64)[order], puv)
            F = len(obs.t)
            starts = np.searchsorted(pf, np.arange(F + 1))
            sigma2 = float(self.pixel_sigma) ** 2
            gate = chi2_gate(2, self.gate_prob)
            rec_nu = np.full((len(pf), 2), np.nan)
            rec_hph = np.full((len(pf), 2), np.nan)
            rec_ok = np.zeros(len(pf), bool)
            if blobs is not None:
                blobs = np.asarray(blobs, float)
                if blobs.shape[0] != F:
                    raise ValueError("blobs must have one entry per optical frame")
                blob_any = np.isfinite(blobs).all(-1).any(axis=(1, 2))
        elif kind == "markers3d":
            m3 = np.asarray(obs.markers3d, float)
            ms = np.broadcast_to(np.asarray(self.marker_sigma, float), (3,))
            rdiag3 = np.tile(ms**2, M)
            gate = chi2_gate(3, self.gate_prob)
            rec_nu = np.full(m3.shape, np.nan)
            rec_hph = np.full(m3.shape, np.nan)
            rec_ok = np.zeros(m3.shape[:2], bool)
            H3 = np.zeros((M, 3, 6))
            H3[:, :, 0:3] = np.eye(3)
        elif kind == "pose":
            op = np.asarray(obs.p, float)
            oq = np.asarray(obs.q, float)
            ook = np.asarray(obs.pose_ok, bool) & np.isfinite(op).all(1) & np.isfinite(oq).all(1)
            R_meas = quat.to_matrix(np.where(np.isfinite(oq), oq, [1.0, 0, 0, 0])) @ R_ps
            pose_cov = getattr(obs, "pose_cov", None)
            rdiag6 = np.asarray(self.pose_sigma, float) ** 2
            gate = chi2_gate(6, self.gate_prob)
            rec_nu = np.full((len(op), 6), np.nan)
            rec_hph = np.full((len(op), 6), np.nan)
            rec_ok = np.zeros(len(op), bool)
            H6p = np.zeros((6, 6))
            H6p[0:3, 0:3] = np.eye(3)

        # storage
        out_p = np.empty((E, 3))
        out_v = np.empty((E, 3))
        out_R = np.empty((E, 3, 3))
        out_bg = np.empty((E, 3))
        out_ba = np.empty((E, 3))
        out_dx = np.zeros((E, 15))
        gains = np.empty((max(C, 0), 15, 15), np.float32)
        P_diag = np.empty((E, 15), np.float32)
        P_pose = np.empty((E, 6, 6), np.float32)
        nis = np.zeros(E)
        dof = np.zeros(E, np.int64)
        n_obs = np.zeros(E, np.int64)
        n_gated = np.zeros(E, np.int64)
        recoveries = 0
        rejected_run = 0
        n_assoc = 0

        p, v, R = init.p.astype(float).copy(), init.v.astype(float).copy(), init.R.astype(float).copy()
        bg, ba = init.bg.astype(float).copy(), init.ba.astype(float).copy()
        P = init.P.astype(float).copy()
        I3 = np.eye(3)
        G9 = np.zeros((9, 9))
        G9[3:6, 3:6] = I3
        Phi = np.eye(15)
        db = np.empty(6)
        dvp = np.empty((3, 2))
        eye_diag = np.arange(15) * 16
        reopen = np.zeros(15)
        reopen[IP] = 0.05**2
        reopen[IT] = np.deg2rad(10.0) ** 2
        reopen[IV] = 1.0**2

        def store(j):
            out_p[j], out_v[j], out_R[j], out_bg[j], out_ba[j] = p, v, R, bg, ba
            P_diag[j] = P.diagonal()
            P_pose[j] = P[0:6, 0:6]

        def gated_update(H6, nu, rdiag, block, gate_val, rfull=None):
            nonlocal P
            if self.gap_ungated_s and t_ep[k] - t_last[0] > self.gap_ungated_s:
                gate_val = np.inf          # first frame after a long optical gap: see gap_ungated_s
            out = kalman_update(P, H6, nu, rdiag, block, gate_val, rfull)
            if out[0] is not None:
                P = out[5]
            return out

        t_ep = grid.t[grid.epochs]
        t_last = [t_ep[0]]                 # time of the last accepted update (list: set in the loop)
        store(0)
        report = max(C // 50, 1)
        for j in range(C):
            # ---- propagation over interval j
            dtj = dts[j]
            db[0:3] = bg - bbar_g
            db[3:6] = ba - bbar_a
            corr = Jb[j] @ db
            dRc = dRs[j] @ _exp_small(corr[0:3])
            dvp[:, 0] = dvs[j] + corr[3:6]
            dvp[:, 1] = dps[j] + corr[6:9]
            RD = R @ dvp
            p = p + v * dtj + gdt2[j] + RD[:, 1]
            v = v + gdt[j] + RD[:, 0]
            RB = R @ Bpv[j]
            Phi[0:3, 3:12] = RB[0]
            Phi[12:15, 3:12] = RB[1]
            Phi[0:3, 12:15] = dtj * I3
            Phi[3:6, 3:6] = dRc.T
            Phi[3:6, 6:9] = JRg[j]
            G9[0:3, 0:3] = R
            G9[6:9, 6:9] = R
            R = R @ dRc
            if j % 16 == 0:
                R = _orthonormalize(R)
            FP = Phi @ P
            P = FP @ Phi.T
            Pf = P.reshape(-1)
            Pf[flat9] += (G9 @ cov[j] @ G9.T).reshape(-1)
            Pf[flat_bg] += qbg[j]
            Pf[flat_ba] += qba[j]
            Pminus = P
            # ---- update at epoch j+1
            k = j + 1
            f = frame_of_epoch[k]
            if f >= 0:
                res = None
                restarted = None
                for attempt in (0, 1):
                    if kind == "pixels":
                        a, b = starts[f], starts[f + 1]
                        if b <= a:
                            if blobs is None or not blob_any[f]:
                                break
                            # no labelled observation: label the raw blobs by the prediction
                            H6, nu = self._associate(p, R, P, s_mT, s_skew, cams, blobs[f], sigma2, gate)
                            if H6 is None:
                                break
                            res = gated_update(H6, nu, np.full(len(nu), sigma2), 2, gate)
                            n_assoc += len(nu) // 2
                        else:
                            sel = pflat[a:b]
                            xw = p + (R @ s_mT).T                            # (M, 3)
                            npred, Jn, z = cams.project_normalized(xw)       # (M, C, ...)
                            JRS = Jn @ (R @ s_skew)[:, None]                 # (M, C, 2, 3)
                            nb = b - a
                            Dk = pD[a:b]
                            H6 = Dk @ np.concatenate([Jn.reshape(-1, 2, 3)[sel], -JRS.reshape(-1, 2, 3)[sel]], axis=2)
                            nu = (Dk @ (pn[a:b] - npred.reshape(-1, 2)[sel])[:, :, None])[:, :, 0]
                            good = (z.reshape(-1)[sel] > 1e-3) & pgood[a:b]
                            if not good.all():
                                nu = np.where(good[:, None], nu, 0.0)
                                H6 = np.where(good[:, None, None], H6, 0.0)
                            res = gated_update(H6.reshape(2 * nb, 6), nu.reshape(-1), np.full(2 * nb, sigma2),
                                               2, gate)
                            rec_nu[a:b] = nu
                            rec_hph[a:b] = res[4].reshape(nb, 2)
                            rec_ok[a:b] = res[3] & good
                    elif kind == "markers3d":
                        x = m3[f]
                        okm = np.isfinite(x).all(1)
                        if not okm.any():
                            break
                        mk = np.nonzero(okm)[0]
                        H3[:, :, 3:6] = -(R @ s_skew)
                        xw = p + (R @ s_mT).T
                        nu = (x[mk] - xw[mk])
                        res = gated_update(H3[mk].reshape(-1, 6), nu.reshape(-1), rdiag3[: 3 * len(mk)], 3, gate)
                        rec_nu[f, mk] = nu
                        rec_hph[f, mk] = res[4].reshape(-1, 3)
                        rec_ok[f, mk] = res[3]
                    else:  # pose
                        if not ook[f]:
                            break
                        # rotation residual in the world frame: R_meas = Exp(ν) R_wp
                        nu = np.concatenate([op[f] - (p - R @ r_s), _log_so3(R_meas[f] @ R.T)])
                        H6p[0:3, 3:6] = R @ r_skew
                        H6p[3:6, 3:6] = R
                        rfull = None
                        if pose_cov is not None and np.isfinite(pose_cov[f]).all():
                            rfull = np.asarray(pose_cov[f], float)
                        res = gated_update(H6p, nu, rdiag6, 6, gate, rfull)
                        rec_nu[f] = nu
                        rec_hph[f] = res[4]
                        rec_ok[f] = bool(res[3][0])
                    n_obs[k] = len(res[3])
                    n_gated[k] = int((~res[3]).sum())
                    if res[0] is not None:
                        rejected_run = 0
                        t_last[0] = t_ep[k]
                        break
                    rejected_run += 1
                    if rejected_run < self.recover_after or attempt == 1:
                        break
                    # every observation gated for too long: reopen the covariance, restart the
                    # pose from the optical one when this frame has it, and retry once
                    P = P.copy()
                    P.reshape(-1)[eye_diag] += reopen
                    Pminus = P
                    if obs_ok[f]:
                        restarted = (p, R)
                        R = obs_R[f] @ R_ps
                        p = obs_p[f] + obs_R[f] @ r_p
                    recoveries += 1
                    rejected_run = 0
                if res is not None and res[0] is not None:
                    dx = res[0]
                    nis[k], dof[k] = res[1], res[2]
                    out_dx[k] = dx
                    p = p + dx[IP]
                    v = v + dx[IV]
                    R = R @ _exp_small(dx[IT])
                    if dx[IT] @ dx[IT] > 1e-8:
                        R = _orthonormalize(R)
                    bg = bg + dx[IBG]
                    ba = ba + dx[IBA]
                if restarted is not None:
                    # the restart moved the nominal pose: the smoother must see that jump as part of
                    # this epoch's correction, or it cannot carry it back into the gap before
                    p0, R0 = restarted
                    out_dx[k, IP] = p - p0
                    out_dx[k, IT] = _log_so3(R0.T @ R)
            # RTS gain for this interval (P⁺_j Φᵀ (P⁻_{j+1})⁻¹); Pminus is the prior at j+1
            gains[j] = _solve_spd(Pminus, FP).T
            store(k)
            if progress is not None and j % report == 0:
                progress(j, max(C, 1))
        if progress is not None:
            progress(max(C, 1), max(C, 1))
        self.timing_ = {"preintegration_s": t_pre, "filter_loop_s": time.process_time() - clock - t_pre}
        innov = {}
        if kind is not None and obs is not None:
            innov = {"kind": kind, "nu": rec_nu, "hph": rec_hph, "ok": rec_ok}
        return ForwardPass(grid, grid.t[grid.epochs], out_p, out_v, out_R, out_bg, out_ba, out_dx, gains,
                           P_diag, P_pose, nis, dof, n_obs, n_gated, innov, recoveries, n_assoc)
