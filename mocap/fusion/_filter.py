"""Error-state (indirect, complementary) Kalman filter fusing the paddle IMU with optical data.

State and error state: :mod:`mocap.fusion._state` (Solà 2017, "Quaternion kinematics for the
error-state Kalman filter"; Roetenberg et al. 2007). Propagation covers every IMU sample: the
samples between two epochs (optical frames, plus virtual epochs in long gaps) are preintegrated
for all intervals at once (:mod:`mocap.fusion._propagation`), so the Python loop runs at the epoch
rate (60–120 Hz) rather than the IMU rate. Updates come from one measurement model per kind —
``pixels`` (:mod:`mocap.fusion._pixels`), ``markers3d`` (:mod:`mocap.fusion._markers`), ``pose``
(:mod:`mocap.fusion._poses`) — each gated per observation block (:mod:`mocap.fusion._update`).

All use the IMU lever arm and mount. Clipped IMU samples (at the sensor range) get inflated noise.
The first frame after a long optical gap is not gated (``gap_ungated_s``); a restart after frames
were rejected for too long is recorded as that epoch's correction, so the smoother sees it.

filterpy: the update is the textbook one of ``filterpy.kalman.KalmanFilter.update``; we go around
it because (a) the error state is reset into the nominal state after every update, which
filterpy's classes do not model, (b) H touches only 6 of 15 columns, which we exploit, and (c)
filterpy's per-call overhead (attribute bookkeeping, copies, ``inv``) would dominate at 60–120
updates per second of recording. ``tests/mocap/test_eskf.py`` checks our update against filterpy's.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..base import rotations as quat
from ..base import row_norms, solve_spd
from ..inertial import build_grid, deltas_in_chunks, preintegrate, reconstruct_clipped
from . import _kernels
from ._epoch_loop import EXIT_GAIN, no_update, run_epochs
from ._gain_store import GainStore
from ._markers import MarkerModel
from ._measurement import MeasurementModel, PaddleInSensorFrame
from ._pixels import PixelModel
from ._poses import PoseModel
from ._propagation import Propagation
from ._state import IBA, IBG, IP, IT, IV, N_ERROR, ForwardPass, InitialState, NominalState
from ._update import UpdateResult, kalman_update, kalman_update_compiled

_REOPEN = np.zeros(N_ERROR)
_REOPEN[IP] = 0.05**2
_REOPEN[IT] = np.deg2rad(10.0) ** 2
_REOPEN[IV] = 1.0**2
"""Variances added to P when the filter reopens its covariance (5 cm, 10°, 1 m/s)."""


MODELS = {model.kind: model for model in (PixelModel, MarkerModel, PoseModel)}
"""The measurement model class of each kind (a new model registers here)."""
KINDS = tuple(MODELS)


def measurement_model(kind, obs, paddle, cameras, params, blobs=None, frames=None) -> MeasurementModel | None:
    """The measurement model of ``kind`` for observations ``obs`` (None if either is None).

    ``params`` is the :class:`ErrorStateKF` (noise and gate settings); ``frames`` ``(f0, f1)``: only
    the optical frames ``f0 ≤ f < f1`` will be linearised (the model prepares only those; None: all).
    """
    if obs is None or kind is None:
        return None
    if kind not in MODELS:
        raise ValueError(f"unknown measurement kind {kind!r}")
    return MODELS[kind].build(obs, PaddleInSensorFrame.of(paddle), cameras, params, blobs, frames=frames)


def frames_within(t_frames, t0, t1) -> tuple:
    """``(f0, f1)``: the range of optical frames with ``t0 ≤ t ≤ t1`` (the ones a run filters)."""
    inside = np.nonzero((t_frames >= t0) & (t_frames <= t1))[0]
    return (int(inside[0]), int(inside[-1]) + 1) if len(inside) else (0, 0)


@dataclass
class _Loop:
    """The filter loop's running state."""

    x: NominalState
    P: np.ndarray
    t_last_update: float
    rejected_run: int = 0
    recoveries: int = 0
    associated: int = 0


class _Trace:
    """Per-epoch storage of the forward pass (E epochs)."""

    def __init__(self, n_epochs, n_gains, pose_covariance=False, spill_gains_mb=None):
        E, C = n_epochs, max(n_gains, 0)
        self.p, self.v, self.bg, self.ba = (np.empty((E, 3)) for _ in range(4))
        self.R = np.empty((E, 3, 3))
        self.dx = np.zeros((E, N_ERROR))
        spill = spill_gains_mb is not None and C * N_ERROR * N_ERROR * 4 > spill_gains_mb * 1e6
        self.gains = GainStore(C, N_ERROR) if spill else None     # in a temporary file as they come
        self.gain = self.gains.array if spill else np.empty((C, N_ERROR, N_ERROR), np.float32)
        self.P_diag = np.empty((E, N_ERROR), np.float32)
        self.P_pose = np.empty((E if pose_covariance else 0, 6, 6), np.float32)   # (0, 6, 6): not kept
        self.nis = np.zeros(E)
        self.dof = np.zeros(E, np.int64)
        self.n_obs = np.zeros(E, np.int64)
        self.n_gated = np.zeros(E, np.int64)

    def store(self, k, x, P):
        self.p[k], self.v[k], self.R[k], self.bg[k], self.ba[k] = x.p, x.v, x.R, x.bg, x.ba
        self.P_diag[k] = P.diagonal()
        if k < len(self.P_pose):
            self.P_pose[k] = P[0:6, 0:6]

    def spill(self, upto) -> None:
        """The gains of the intervals before ``upto`` are final: to the file (if spilling)."""
        if self.gains is not None:
            self.gains.spill(upto)

    def result(self, grid, innov, loop) -> ForwardPass:
        return ForwardPass(grid, grid.t[grid.epochs], self.p, self.v, self.R, self.bg, self.ba, self.dx,
                           self.gain if self.gains is None else self.gains, self.P_diag, self.P_pose, self.nis, self.dof, self.n_obs, self.n_gated,
                           innov, loop.recoveries, loop.associated)


@dataclass
class ErrorStateKF:
    """Error-state Kalman filter for the paddle (parameters here, results from :meth:`run`).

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
        :func:`mocap.inertial.reconstruct_clipped`), as a fraction of the range.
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
    compiled : bool
        Run the per-epoch work with the compiled kernels of :mod:`mocap.fusion._kernels` (False: the
        numpy reference code, same results to rounding).
    causal_gains_s : float or None
        A causal pass (``fuse(causal=True)``) keeps the RTS gains of its first seconds only (None:
        all): the part before the first optical pose smooths its start state over them, a short
        backward pass over the first window instead of the whole session.
    pose_covariance : bool
        Keep every epoch's posterior covariance of ``[δp, δθ]`` (``ForwardPass.P_pose``, 144 B per
        epoch, 32 MB an hour at 60 Hz); nothing in the fusion reads it (the filter tests do).
    spill_gains_mb : float or None
        RTS gains of more than this many MB (about 20 minutes at 60 Hz for the default 64) are
        written to a temporary file as the compiled loop produces them and read back by the
        smoother (:mod:`mocap.fusion._gain_store`; same values), so they do not stay in memory
        (``ForwardPass.gain`` is then a ``GainStore``). None: always in memory.

    Attributes
    ----------
    timing_ : dict
        CPU seconds of the last :meth:`run`: ``preintegration_s``, ``filter_loop_s``.
    """

    gyro_noise: float = 8.7e-5
    accel_noise: float = 1.2e-3
    gyro_walk: float = 3.5e-5
    accel_walk: float = 5e-4
    gyro_range: float | None = None
    accel_range: float | None = None
    clip_margin: float = 0.995
    clip_sigma: float = 0.05
    pixel_sigma: float = 0.5
    marker_sigma: object = 1e-3
    pose_sigma: object = (1e-3, 1e-3, 1e-3, 5e-3, 5e-3, 5e-3)
    gate_prob: float = 0.9995
    recover_after: int = 6
    max_steps: int = 12
    scale_sigma: float = 0.005
    gap_ungated_s: float = 0.5
    compiled: bool = True
    causal_gains_s: float | None = 10.0
    pose_covariance: bool = False
    spill_gains_mb: float | None = 64.0
    timing_: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    # ------------------------------------------------------------------ IMU noise
    def clipped(self, gyro, accel) -> tuple:
        """Boolean masks (N,) of gyro / accelerometer samples at the sensor range."""
        g = np.zeros(len(gyro), bool)
        a = np.zeros(len(accel), bool)
        if self.gyro_range:
            g = (np.abs(gyro) >= self.clip_margin * self.gyro_range).any(axis=1)
        if self.accel_range:
            a = (np.abs(accel) >= self.clip_margin * self.accel_range).any(axis=1)
        return g, a

    def step_noise(self, grid, sigma_g, sigma_a) -> tuple:
        """Per-step white-noise PSDs (N-1,) of gyro and accelerometer.

        ``sigma_g``, ``sigma_a`` (N,) are the extra standard deviations of clipped readings (rad/s,
        m/s²); over a step of length ``h`` a reading error ``σ`` is a PSD of ``σ² h``.
        """
        h = np.diff(grid.t)
        sg = np.maximum(sigma_g[:-1], sigma_g[1:])
        sa = np.maximum(sigma_a[:-1], sigma_a[1:])
        return self.gyro_noise**2 + sg**2 * h, self.accel_noise**2 + sa**2 * h

    def _preintegrated(self, t_imu, gyro, accel, t_frames, init):
        """The epoch grid and the white-noise PSDs of its steps (see :meth:`step_noise`)."""
        # clipped samples: bridged, and their remaining error becomes extra sensor noise
        gyro, sig_g, clip_g = reconstruct_clipped(t_imu, gyro, self.gyro_range, self.clip_margin, floor=self.clip_sigma)
        accel, sig_a, clip_a = reconstruct_clipped(t_imu, accel, self.accel_range, self.clip_margin,
                                                   floor=self.clip_sigma)
        grid = build_grid(t_imu, gyro, accel, clip_g | clip_a, t_frames, init.t, self.max_steps)
        # unmodelled scale-factor / misalignment errors: a reading error proportional to the reading
        sig_g = np.hypot(sig_g, self.scale_sigma * row_norms(gyro))
        sig_a = np.hypot(sig_a, self.scale_sigma * row_norms(accel))
        qg, qa = self.step_noise(grid, np.interp(grid.t, t_imu, sig_g), np.interp(grid.t, t_imu, sig_a))
        return grid, qg, qa

    def _propagation_chunks(self, grid, qg, qa, gravity, init, chunk):
        """:class:`Propagation` blocks ``chunk`` intervals at a time: yields ``(c0, c1, prop)``
        (all in one when not compiled), so a long session never holds every interval's blocks."""
        bg, ba = init.bg.astype(float), init.ba.astype(float)
        make = lambda d: Propagation.from_deltas(d, gravity, self.gyro_walk, self.accel_walk, bg.copy(), ba.copy())
        if not self.compiled:
            d = preintegrate(grid, bg.copy(), ba.copy(), qg, qa, jacobians=True)
            yield 0, len(d.dt), make(d)
            return
        for c0, c1, d in deltas_in_chunks(grid, bg, ba, chunk, qg, qa, jacobians=True):
            yield c0, c1, make(d)

    # ------------------------------------------------------------------ the filter
    def run(self, t_imu, gyro, accel, obs, kind, paddle, cameras, gravity, init: InitialState,
            progress=None, blobs=None, gains_until=None, share: SharedPreintegration | None = None) -> ForwardPass:
        """Run the forward filter.

        Parameters
        ----------
        t_imu : ndarray (N,)
            IMU times (s). gyro (N, 3) rad/s, accel (N, 3) m/s², sensor frame.
        obs : OpticalObservations or None
            Optical observations (``t``, ``p``, ``q``, ``pose_ok``, ``markers3d``, ``pix_*``).
        kind : {"pixels", "markers3d", "pose"} or None
            Which measurement model to use (:func:`measurement_model`).
        paddle : mocap.io.Paddle
            Marker positions and IMU mount.
        cameras : list of mocap.io.Camera
        gravity : ndarray (3,)
            World gravity (m/s²).
        init : InitialState
        progress : callable, optional
            ``progress(done, total)`` over the optical epochs.
        blobs : ndarray (F, C, B, 2), optional
            Raw blobs of every optical frame (``mocap.optical.blob_table``); frames without any
            labelled observation are then labelled here by the prediction, so the filter keeps
            updating where the optical tracker could not label a frame (pixels only).
        gains_until : float, optional
            Store the RTS gains only for the intervals ending within this many seconds of the start
            (default: all). A causal run needs them only to smooth its start state.
        share : SharedPreintegration, optional
            The IMU side of runs over the same samples (the caller's promise: same ``t_imu``,
            ``gyro``, ``accel``, ``obs`` frame times and ``gravity``), runs that differ in the mount,
            measurement noise or gate: kept there by the first and used by the next (see
            :class:`SharedPreintegration`).

        Returns
        -------
        ForwardPass
        """
        t_imu = np.asarray(t_imu, float)
        t_frames = np.zeros(0) if obs is None or kind is None else np.asarray(obs.t, float)
        clock = time.process_time()
        key = share.key(self, init) if share is not None else None
        kept = share.kept.get(key) if share is not None else None
        if kept is None:
            grid_key = share.key(self, init, biases=False) if share is not None else None
            made = share.grids.get(grid_key) if share is not None else None
            if made is None:
                made = self._preintegrated(t_imu, np.asarray(gyro, float), np.asarray(accel, float), t_frames, init)
                if share is not None and len(made[0].epochs) - 1 <= _CHUNK:    # as the kept blocks
                    share.grids[grid_key] = made
            grid, qg, qa = made
        else:
            grid, qg, qa, blocks = kept
        self.timing_ = {"preintegration_s": time.process_time() - clock}
        model = measurement_model(kind, obs, paddle, cameras, self, blobs,
                                  frames_within(t_frames, init.t - 1e-6, t_imu[-1] + 1e-6))
        restart = _OpticalRestart(obs, PaddleInSensorFrame.of(paddle)) if model is not None else None
        t_epochs = grid.t[grid.epochs]
        n_gains = self._n_gains(t_epochs, gains_until)
        trace = _Trace(len(grid.epochs), n_gains, self.pose_covariance, self.spill_gains_mb if self.compiled else None)
        loop = _Loop(NominalState.start(init), init.P.astype(float).copy(), t_epochs[0])
        trace.store(0, loop.x, loop.P)
        kernel = model.kernel() if self.compiled and model is not None else None
        n_intervals = len(grid.epochs) - 1
        chunk = min(_CHUNK, max(n_intervals // 50, 1)) if progress is not None else _CHUNK
        if kept is not None:
            chunks = iter(blocks)
        else:
            chunks = _timed(self._propagation_chunks(grid, qg, qa, gravity, init, chunk), self.timing_)
            if share is not None and n_intervals <= chunk:         # one chunk: kept for the next run
                share.kept[key] = (grid, qg, qa, list(chunks))
                chunks = iter(share.kept[key][3])
        if self.compiled and (model is None or kernel is not None):
            self._loop_compiled(chunks, grid, t_epochs, model, kernel, restart, loop, trace, progress)
        else:
            self._loop(next(chunks)[2], grid, t_epochs, model, restart, loop, trace, progress)
        self.timing_["filter_loop_s"] = time.process_time() - clock - self.timing_["preintegration_s"]
        return trace.result(grid, model.innovations() if model is not None else {}, loop)

    @staticmethod
    def _n_gains(t_epochs, gains_until) -> int:
        """How many intervals get an RTS gain (see :meth:`run`'s ``gains_until``)."""
        n = len(t_epochs) - 1
        if gains_until is None or n <= 0:
            return max(n, 0)
        return int(np.searchsorted(t_epochs[1:], t_epochs[0] + gains_until, side="right"))

    def _loop(self, prop, grid, t_epochs, model, restart, loop, trace, progress) -> None:
        """The epoch loop: propagate, update at optical epochs, RTS gain, store."""
        n_intervals = len(grid.epochs) - 1
        n_gains = len(trace.gain)
        work = prop.workspace()
        step = prop.step_compiled if self.compiled else prop.step
        posterior = np.empty((N_ERROR, N_ERROR))       # the compiled path's posterior buffer
        report = max(n_intervals // 50, 1)
        for j in range(n_intervals):
            P_prior, PhiP = step(j, loop.x, loop.P, work)
            loop.P = P_prior
            k = j + 1
            if grid.epoch_frame[k] >= 0:
                P_prior = self._update_epoch(k, grid.epoch_frame[k], t_epochs[k], model, restart, loop, trace)
            if j < n_gains:             # RTS gain for this interval (P⁺_j Φᵀ (P⁻_{j+1})⁻¹)
                if not (self.compiled and _kernels.rts_gain_into(P_prior, PhiP, trace.gain[j])):
                    trace.gain[j] = solve_spd(P_prior, PhiP).T
            if self.compiled and loop.P is not posterior:
                # the kernels overwrite the prior and ΦP buffers at the next step
                posterior[...] = loop.P
                loop.P = posterior
            trace.store(k, loop.x, loop.P)
            if progress is not None and j % report == 0:
                progress(j, max(n_intervals, 1))
        if progress is not None:
            progress(max(n_intervals, 1), max(n_intervals, 1))

    def _loop_compiled(self, chunks, grid, t_epochs, model, kernel, restart, loop, trace, progress) -> None:
        """:meth:`_loop` as the compiled kernel :func:`mocap.fusion._epoch_loop.run_epochs`, chunk by
        chunk of :class:`Propagation` blocks; the intervals it leaves to Python go through
        :meth:`_update_epoch`."""
        n_intervals = len(grid.epochs) - 1
        update, arrays = kernel if kernel is not None else (no_update, ())
        P, Pp, PhiP, Phi = loop.P, np.empty_like(loop.P), np.empty_like(loop.P), np.eye(N_ERROR)
        stored = (trace.p, trace.v, trace.R, trace.bg, trace.ba, trace.P_diag, trace.P_pose)
        records = (trace.dx, trace.gain, trace.nis, trace.dof, trace.n_obs, trace.n_gated)
        gate = model.gate if model is not None else np.inf
        ctrl = np.array([loop.t_last_update, 0.0, self.recover_after, self.gap_ungated_s or 0.0, gate, 0.0])
        for c0, end, prop in chunks:
            blocks = (prop.dt, prop.dR, prop.dv, prop.dp, prop.J_Rg, prop.pv_blocks, prop.bias_jacobian,
                      prop.delta_cov, prop.q_bg, prop.q_ba, prop.g_dt, prop.g_dt2, prop.bg_lin, prop.ba_lin)
            j = c0
            while j < end:
                x = loop.x
                j, code = run_epochs(j, end, update, arrays, grid.epoch_frame, t_epochs, blocks, c0,
                                     (x.p, x.v, x.R, x.bg, x.ba), (P, Pp, PhiP, Phi), stored, records, ctrl)
                if j < end:                 # interval j left to Python (propagated: prior in Pp)
                    self._python_epoch(j, code, grid, t_epochs, model, restart, loop, trace, ctrl, (P, Pp, PhiP))
                    j += 1
            trace.spill(end)
            if progress is not None:
                progress(end, max(n_intervals, 1))
        loop.P, loop.t_last_update, loop.rejected_run = P, ctrl[0], int(ctrl[1])
        loop.associated += int(ctrl[5])        # pixels the compiled update labelled from raw blobs

    def _python_epoch(self, j, code, grid, t_epochs, model, restart, loop, trace, ctrl, bufs) -> None:
        """The rest of interval ``j`` (propagated by the kernel) on the Python path (see
        :mod:`mocap.fusion._epoch_loop` for the exits)."""
        P, Pp, PhiP = bufs
        k = j + 1
        P_prior = Pp
        if code != EXIT_GAIN:
            loop.P, loop.t_last_update, loop.rejected_run = Pp.copy(), ctrl[0], int(ctrl[1])
            P_prior = self._update_epoch(k, grid.epoch_frame[k], t_epochs[k], model, restart, loop, trace)
            P[...] = loop.P
            ctrl[0], ctrl[1] = loop.t_last_update, loop.rejected_run
        if j < len(trace.gain) and not _kernels.rts_gain_into(P_prior, PhiP, trace.gain[j]):
            trace.gain[j] = solve_spd(P_prior, PhiP).T
        loop.P = P
        trace.store(k, loop.x, P)

    def _gated_update(self, lin, model, t_epoch, loop) -> UpdateResult:
        """Kalman update of ``loop.P`` with linearisation ``lin`` (no gate after a long optical gap)."""
        gate = model.gate
        if self.gap_ungated_s and t_epoch - loop.t_last_update > self.gap_ungated_s:
            gate = np.inf          # first frame after a long optical gap: see gap_ungated_s
        update = kalman_update_compiled if self.compiled else kalman_update
        result = update(loop.P, lin.H, lin.nu, lin.rdiag, model.block, gate, lin.rfull)
        if result.accepted:
            loop.P = result.P
        return result

    def _update_epoch(self, k, frame, t_epoch, model, restart, loop, trace) -> np.ndarray:
        """Measurement update at epoch ``k`` (optical ``frame``); returns the prior P for the RTS gain.

        When every observation has been gated for ``recover_after`` frames, the covariance is
        reopened, the pose restarted from the optical one (when this frame has it) and the update
        retried once; the restart is recorded as this epoch's correction.
        """
        P_prior = loop.P
        result, restarted = None, None
        for attempt in (0, 1):
            lin = model.linearise(frame, loop.x, loop.P)
            if lin is None:
                break
            result = self._gated_update(lin, model, t_epoch, loop)
            model.record(lin, result)
            loop.associated += lin.associated
            trace.n_obs[k] = len(result.ok)
            trace.n_gated[k] = int((~result.ok).sum())
            if result.accepted:
                loop.rejected_run = 0
                loop.t_last_update = t_epoch
                break
            loop.rejected_run += 1
            if loop.rejected_run < self.recover_after or attempt == 1:
                break
            # every observation gated for too long: reopen the covariance, restart, retry once
            loop.P = loop.P.copy()
            loop.P.reshape(-1)[np.arange(N_ERROR) * (N_ERROR + 1)] += _REOPEN
            P_prior = loop.P
            restarted = restart.apply(frame, loop.x)
            loop.recoveries += 1
            loop.rejected_run = 0
        if result is not None and result.accepted:
            trace.nis[k], trace.dof[k] = result.nis, result.dof
            trace.dx[k] = result.dx
            if self.compiled:
                x = loop.x
                _kernels.correct(x.p, x.v, x.R, x.bg, x.ba, result.dx)
            else:
                _correct(loop.x, result.dx)
        if restarted is not None:
            # the restart moved the nominal pose: the smoother must see that jump as part of this
            # epoch's correction, or it cannot carry it back into the gap before
            p0, R0 = restarted
            trace.dx[k, IP] = loop.x.p - p0
            trace.dx[k, IT] = quat.log_matrix(R0.T @ loop.x.R)
        return P_prior


_CHUNK = 4096
"""Intervals preintegrated and filtered at a time by the compiled loop."""


@dataclass
class SharedPreintegration:
    """The preintegration (epoch grid, step noise, :class:`Propagation` blocks) of forward runs over
    the same IMU samples and optical frame times, kept by the caller between runs
    (:meth:`ErrorStateKF.run`'s ``share``; runs of one ``_CHUNK`` of intervals only): the noise
    calibration's two rounds per window, the stated-mount check's four passes, and the innovation
    timing's run on the IMU times themselves with the final pass over them.

    A run uses a kept one made with the same IMU settings of the filter and the same start time and,
    with ``exact_biases``, the same start biases (then its results are those of its own
    preintegration). ``exact_biases=False``: also for other start biases — the propagation corrects
    a bias's difference from the one preintegrated with to first order through the deltas' bias
    Jacobians, as it corrects the filter's bias estimate at every step (exact for the deltas, which
    are linear in the accelerometer bias; their covariance and gyro-bias Jacobians are those of the
    kept run's biases: the stated-mount check, whose perturbed mounts move the start state's
    accelerometer bias, moves by 0.4 % of its sigma on a 30 s session). With ``exact_biases`` a run
    whose start biases differ from every kept one still takes the epoch grid and step noise kept
    (``grids``: they do not depend on the biases) and preintegrates only the deltas (the mount
    refinement's perturbed mounts move the start accelerometer bias: 2 of a run's ~20 ms on 22 s).
    """

    exact_biases: bool = True
    kept: dict = field(default_factory=dict)
    grids: dict = field(default_factory=dict)

    def key(self, ekf, init, biases=True) -> tuple:
        """What a kept preintegration depends on beyond the samples; ``biases=False``: what its epoch
        grid and step noise depend on (not the start biases: a run whose start biases differ from
        every kept one, ``exact_biases``, preintegrates on a kept grid, ``grids``; the same values)."""
        imu = (ekf.gyro_noise, ekf.accel_noise, ekf.gyro_walk, ekf.accel_walk, ekf.gyro_range, ekf.accel_range,
               ekf.clip_margin, ekf.clip_sigma, ekf.max_steps, ekf.scale_sigma, ekf.compiled)
        start = (float(init.t),)
        if self.exact_biases and biases:
            start += (np.asarray(init.bg, float).tobytes(), np.asarray(init.ba, float).tobytes())
        return start + imu


def _timed(chunks, timing):
    """``chunks`` (a generator), with the CPU time spent producing them added to
    ``timing["preintegration_s"]``."""
    while True:
        clock = time.process_time()
        item = next(chunks, None)
        timing["preintegration_s"] += time.process_time() - clock
        if item is None:
            return
        yield item


def _correct(x: NominalState, dx: np.ndarray) -> None:
    """Inject the error-state correction ``dx`` (15,) into the nominal state ``x`` (the reset)."""
    x.p = x.p + dx[IP]
    x.v = x.v + dx[IV]
    x.R = x.R @ quat.exp_small(dx[IT])
    if dx[IT] @ dx[IT] > 1e-8:
        x.R = quat.orthonormalize(x.R)
    x.bg = x.bg + dx[IBG]
    x.ba = x.ba + dx[IBA]


class _OpticalRestart:
    """Restarting the nominal pose from the optical paddle pose of a frame (after a long rejection)."""

    def __init__(self, obs, geometry: PaddleInSensorFrame):
        self.p = np.asarray(obs.p, float)
        self.q = np.asarray(obs.q, float)
        self.ok = np.asarray(obs.pose_ok, bool)       # and finite: checked per frame, when one is needed
        self.geometry = geometry

    def apply(self, frame, x: NominalState):
        """Move ``x`` to the optical pose of ``frame``; returns the previous ``(p, R)``, or None
        when the frame has no pose."""
        if not (self.ok[frame] and np.isfinite(self.p[frame]).all() and np.isfinite(self.q[frame]).all()):
            return None
        previous = (x.p, x.R)
        R_wp = quat.to_matrix(self.q[frame])           # restarts are rare: one frame's matrix, not every frame's
        x.R = R_wp @ self.geometry.R_ps
        x.p = self.p[frame] + R_wp @ self.geometry.r_p
        return previous
