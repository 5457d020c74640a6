"""Lever-arm (mount) estimation: where the IMU origin sits relative to the optical body origin.

The recording states the IMU mount in the paddle frame (``paddle.imu_position``); a tracker whose
body origin is not where the session says (e.g. an OptiTrack rigid body defined from its
markers' centroid) adds a rotation-dependent position error ``R(t) δ`` that the filter cannot
explain: it shows up wherever the paddle rotates fast, worst inside optical gaps.

The estimate uses only the optical poses and the IMU, before filtering. For three consecutive
optical frames ``0, 1, 2`` (intervals ``h₀``, ``h₁``) the IMU point ``p = o + R r`` (``o`` optical
position, ``R`` sensor → world, ``r`` the IMU origin relative to the optical origin, sensor frame)
obeys, with the preintegrated deltas ``Δv``, ``Δp`` of :func:`mocap.inertial.preintegrate`::

    (p₂ − p₁)/h₁ − (p₁ − p₀)/h₀ = g h₀ + ½ g (h₁ − h₀) + R₀ Δv₀ + R₁ Δp₁/h₁ − R₀ Δp₀/h₀

(the velocities cancel). This is linear in the lever-arm correction ``δ`` (through
``D = (R₂ − R₁)/h₁ − (R₁ − R₀)/h₀``) and, via the bias Jacobians of the deltas, in a correction of
the accelerometer bias: a 6-parameter robust (Huber) least-squares problem over all
frame triplets. Its uncertainty is a delete-one-block jackknife over contiguous blocks of
triplets, which stays honest when residuals are correlated (shared frames) or the IMU model is
imperfect (scale factors, timing); the correction is applied only when it is significant (as
Hotelling's T², the covariance being estimated from the blocks), large enough to matter and
improves the fit of the blocks it was not fitted on (see :func:`estimate_mount`).

Gyro-scale estimation (:func:`mocap.fusion.estimate_gyro_scale`) runs on frame pairs of the same
pass, so :func:`estimate_mount` returns both.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..base import rotations as quat
from ..inertial import build_grid, preintegrate
from ._gyro_scale import estimate_gyro_scale
from ._robust import held_out_test, huber_lstsq
from ._thinning import thin_frames
from ._warnings import warn


def _windows(t_imu, t_frames, max_span, window, margin=0.02):
    """IMU samples (N,) and frames (F,) inside ``ceil(max_span / window)`` evenly spaced windows of
    ``window`` s (all of them when the recording is shorter than 1.5 ``max_span``); frames keep
    ``margin`` s from the window edges so every used interval has its IMU stencil inside."""
    dur = float(t_imu[-1] - t_imu[0])
    if not max_span or dur <= 1.5 * max_span:
        return np.ones(len(t_imu), bool), np.ones(len(t_frames), bool)
    n = int(np.ceil(max_span / window))
    starts = t_imu[0] + (np.arange(n) + 0.5) * dur / n - 0.5 * window
    k = np.clip(np.searchsorted(starts, t_imu, side="right") - 1, 0, n - 1)
    imu = (t_imu >= starts[k]) & (t_imu <= starts[k] + window)
    j = np.clip(np.searchsorted(starts, t_frames, side="right") - 1, 0, n - 1)
    fr = (t_frames >= starts[j] + margin) & (t_frames <= starts[j] + window - margin)
    return imu, fr


@dataclass
class MountData:
    """What one pass over the optical poses and the IMU gives the mount and gyro-scale estimates.

    Attributes
    ----------
    A : ndarray (T, 3, 6)
        Design of the frame-triplet relation over ``[δr, δb_a, δt']``; ``y`` (T, 3) its data (m/s).
        ``δt'`` is a clock drift (s/s) of the IMU left in the times: a nuisance column
        (:func:`_clock_columns`).
    t : ndarray (T,)
        Time of each triplet's middle frame (s).
    lever_stated : ndarray (3,)
        The session's IMU origin relative to the optical origin, sensor frame (m).
    th_opt, th_gyro : ndarray (P, 3)
        Rotation vectors between consecutive frames from the optical poses and from the gyro,
        sensor frame (rad); ``h`` (P,) their intervals (s); ``pair_index`` (P,) each pair's interval
        on the preintegration grid (consecutive pairs differ by one).
    """

    A: np.ndarray
    y: np.ndarray
    t: np.ndarray
    lever_stated: np.ndarray
    th_opt: np.ndarray
    th_gyro: np.ndarray
    h: np.ndarray
    pair_index: np.ndarray


def _rotation_columns(R0, R1, D, dv0, dp0, dp1, h0, h1, r0) -> np.ndarray:
    """The frame-triplet relation's columns (T, 3, 3) for a small error ``δθ`` of the mount rotation
    (sensor frame: the true sensor → paddle rotation is ``R_ps exp([δθ]×)``): the derivatives of the
    IMU side and of the stated lever arm's term ``D r0``. R0, R1 (T, 3, 3) sensor → world, D (T, 3, 3),
    dv0, dp0, dp1 (T, 3) the preintegrated deltas, h0, h1 (T, 1) s, r0 (3,) m.

    Used when the mount rotation was corrected before the filter: that estimate is good to about a
    degree, and a rotation error of a degree turns the accelerometer against the optical
    accelerations by up to 1.7 m/s² in a stroke, which looks like a lever arm (5-8 mm 'corrections'
    on a left-forehand session, undone by the refinement afterwards).
    """
    sk = quat.skew
    return (-R0 @ sk(dv0) - R1 @ sk(dp1) / h1[:, :, None] + R0 @ sk(dp0) / h0[:, :, None]
            + D @ sk(np.broadcast_to(r0, dv0.shape)))


def _clock_columns(imu, t) -> np.ndarray:
    """The frame-triplet relation's column (T, 3, 1) for a clock drift ``δt'`` (s/s) of the IMU left
    in the times ``t`` (T,) of the triplets' middle frames (s).

    A drift shifts the IMU side ``imu`` (T, 3) in time by ``δt' (t − t̄)``: to first order that times
    its time derivative (central differences between neighbouring triplets, one-sided at the ends
    and at gaps longer than twice the median spacing). The lever arm is estimated before the
    innovation timing, which finds the drift: left out of the fit, a drift looks like a lever arm (on
    a fast 6-stroke session 200 ppm gave a 19 mm 'correction' at p 6e-6, which threw the timing
    off: 7.7x nominal). A constant offset is left out (the coarse timing before has removed it;
    as a column it took the power to find a 20 mm lever arm on fast forehands).
    """
    T = len(t)
    if T < 2:
        return np.zeros((T, 3, 1))
    dt = np.diff(t)
    gap = dt > 2.0 * np.median(dt)
    slope = np.diff(imu, axis=0) / dt[:, None]                       # (T-1, 3) between neighbours
    slope[gap] = np.nan
    left = np.vstack([np.full((1, 3), np.nan), slope])
    right = np.vstack([slope, np.full((1, 3), np.nan)])
    n = np.isfinite(left[:, :1]) + 0.0 + np.isfinite(right[:, :1])
    rate = (np.nan_to_num(left) + np.nan_to_num(right)) / np.maximum(n, 1.0)   # isolated triplet: 0 (no clock information)
    return (rate * (t - t.mean())[:, None])[:, :, None]


def _mount_data(t_imu, gyro, accel, obs, paddle, gravity, bias_g, bias_a, max_gap, min_interval, max_span,
                window, rotation=False) -> MountData | None:
    """The frame triplets (lever arm) and frame pairs (gyro scale) of a session; None if too few frames."""
    ok = np.asarray(obs.pose_ok, bool) & np.isfinite(obs.p).all(1) & np.isfinite(obs.q).all(1) \
        & (obs.t >= t_imu[0]) & (obs.t <= t_imu[-1])
    # the IMU rate of the whole session: over the windows' samples and the whole span it is windows / span
    # of it, the grid's longest interval as short, and every frame interval split (no pairs, no triplets)
    rate = (len(t_imu) - 1) / (t_imu[-1] - t_imu[0])
    use_imu, use_fr = _windows(t_imu, np.asarray(obs.t, float), max_span, window)
    t_imu, gyro, accel = t_imu[use_imu], gyro[use_imu], accel[use_imu]
    ok = np.flatnonzero(ok & use_fr)
    if len(ok) < 10:
        return None
    # frames at least ``min_interval`` apart: the lever arm shows as ``Ω² h`` against position noise
    # ``σ / h``, so very close frames carry almost no information
    ok, max_gap, _ = thin_frames(obs.t, ok, min_interval, max_gap)
    tf = np.asarray(obs.t, float)[ok]
    grid = build_grid(t_imu, gyro, accel, np.zeros(len(t_imu), bool), tf, tf[0],
                      int(np.ceil(max_gap * rate)) + 2)
    d = preintegrate(grid, bias_g, bias_a, jacobians=True)
    fr = grid.epoch_frame
    te = grid.t[grid.epochs]
    R_ps = quat.to_matrix(np.asarray(paddle.imu_quaternion, float))
    r0 = R_ps.T @ np.asarray(paddle.imu_position, float)          # IMU origin rel. optical origin, sensor
    o_all = np.asarray(obs.p, float)[ok]
    R_all = quat.to_matrix(np.asarray(obs.q, float)[ok]) @ R_ps   # sensor → world at each frame
    # consecutive intervals (c, c+1) between three frame epochs, none longer than max_gap
    c = np.arange(len(d.dt) - 1)
    good = (fr[c] >= 0) & (fr[c + 1] >= 0) & (fr[c + 2] >= 0) & (d.dt[c] <= max_gap) & (d.dt[c + 1] <= max_gap)
    c = c[good]
    g = np.asarray(gravity, float)
    h0, h1 = d.dt[c][:, None], d.dt[c + 1][:, None]
    f0, f1, f2 = fr[c], fr[c + 1], fr[c + 2]
    o0, o1, o2 = o_all[f0], o_all[f1], o_all[f2]
    # the rotations about the middle frame come from the gyro: the optical orientation noise,
    # second-differenced, would otherwise sit in both ``D`` and the data (errors in variables,
    # biasing the estimate towards cancelling the stated lever arm)
    R1 = R_all[f1]
    R0 = R1 @ np.swapaxes(d.dR[c], 1, 2)
    R2 = R1 @ d.dR[c + 1]
    D = (R2 - R1) / h1[:, :, None] - (R1 - R0) / h0[:, :, None]
    lhs = (o2 - o1) / h1 - (o1 - o0) / h0 + D @ r0
    imu = (g * h0 + 0.5 * g * (h1 - h0) + np.einsum("tij,tj->ti", R0, d.dv[c])
           + np.einsum("tij,tj->ti", R1, d.dp[c + 1]) / h1 - np.einsum("tij,tj->ti", R0, d.dp[c]) / h0)
    # accelerometer-bias column (the gyro bias hardly shows in a velocity difference over tens of
    # ms: it is left to the filter, which sees it in the rotations)
    B = R0 @ d.J_va[c] + R1 @ d.J_pa[c + 1] / h1[:, :, None] - R0 @ d.J_pa[c] / h0[:, :, None]
    A = np.concatenate([-D, B, _clock_columns(imu, te[c + 1])]
                       + ([_rotation_columns(R0, R1, D, d.dv[c], d.dp[c], d.dp[c + 1], h0, h1, r0)] if rotation else []),
                       axis=2)                                      # unknowns [δr, δb_a, δt'(, δθ)]
    y = lhs - imu
    # frame pairs for the gyro scale check: optical rotation vs gyro rotation (sensor frame)
    cp = np.arange(len(d.dt))
    pair = (fr[cp] >= 0) & (fr[cp + 1] >= 0) & (d.dt[cp] <= max_gap)
    cp = cp[pair]
    th_opt = quat.log(quat.from_matrix(np.swapaxes(R_all[fr[cp]], 1, 2) @ R_all[fr[cp + 1]]))
    th_gyro = quat.log(quat.from_matrix(d.dR[cp]))
    return MountData(A, y, te[c + 1], r0, th_opt, th_gyro, d.dt[cp], cp)


def estimate_mount(t_imu, gyro, accel, obs, paddle, gravity, bias_g, bias_a, max_gap=0.1, min_interval=0.025,
                    max_span=60.0, window=3.0, blocks=20, gyro_blocks=40, min_triplets=200, alpha=1e-3,
                    min_correction=3e-3, rotation_uncertain=False, gyro_span=300.0, gyro_screen=0.05) -> dict:
    """Estimate the IMU lever-arm correction and the gyro scale / misalignment from optical poses.

    Parameters
    ----------
    t_imu : ndarray (N,)
        IMU times (s), on the optical clock. gyro (N, 3) rad/s, accel (N, 3) m/s², sensor frame.
    obs : OpticalObservations-like
        Uses ``t``, ``p``, ``q``, ``pose_ok`` (optical paddle pose, world frame).
    paddle : mocap.io.Paddle
        The stated IMU mount (``imu_position``, ``imu_quaternion``).
    gravity : ndarray (3,)
        World gravity (m/s²).
    bias_g, bias_a : ndarray (3,)
        Bias estimates subtracted before preintegration (rad/s, m/s², sensor frame).
    max_gap : float
        Longest frame interval used (s); at least 2.5 strides.
    min_interval : float
        Frames are taken every ``stride`` frames, the stride making them about this far apart (s).
    max_span, window : float
        Longer recordings use only ``max_span`` s of data, in evenly spaced windows of ``window`` s
        (bounds the cost: the estimate needs a minute of motion, not an hour).
    blocks, gyro_blocks : int
        Contiguous blocks of the lever arm's jackknife, and the most of the gyro scale's
        (:func:`mocap.fusion.estimate_gyro_scale`).
    min_triplets : int
        Fewer frame triplets (or 10 per block): not identifiable.
    alpha : float
        Lever arm: the correction must differ from zero (session.json's value) beyond its
        uncertainty, at this p-value of ``δᵀ Σ⁻¹ δ`` (``Σ`` the jackknife covariance: Hotelling's
        T², :func:`mocap.fusion.jackknife_p_value`).
    min_correction : float
        Lever arm: smaller corrections (m) are not applied. On simulated rigs whose mount is stated right,
        the optical pose's own systematic errors (three nearby markers) give significant-looking 1–2 mm.
    rotation_uncertain : bool
        The mount rotation was estimated from the data before (good to about a degree): a small rotation
        error is fitted with the lever arm (:func:`_rotation_columns`). Not by default: it costs power
        (20 mm on two of four fast-forehand 6-stroke sessions went unfound).
    gyro_span, gyro_screen : float
        A longer session's gyro scale, not identified on ``max_span`` s, is estimated again on up to
        ``gyro_span`` s (0: never) when its p-value is below ``gyro_screen`` (:func:`_longer_gyro_look`).

    The correction must also improve the fit where it was not fitted: with each jackknife block left
    out, the fits with and without the lever arm predict that block, and the robust (Huber) loss of the
    held-out residuals, summed over the blocks, must be lower with it by more than its own standard
    error (``held_out_gain`` > ``held_out_gain_sigma``, from the blocks' spread). Three extra parameters
    always lower the in-sample residuals; held out, a lever arm the motion does not identify (a paddle
    that hardly turns the IMU about the optical origin) predicts worse. On 128 fault-free 6- and 10-stroke sessions (8 players on 4 rigs, 30
    of them the left-forehand player on the turned default rig) 4 had p < 1e-3 (down to 3e-9: the
    optical poses' own systematic errors, 3-6 mm) and none a held-out gain beyond 0.72 standard
    errors (the rule before, χ² ≥ 25 against 10 blocks and a lower in-sample RMS, corrected 2); with
    a lever arm 20-50 mm off (45 sessions) p ≤ 5e-4 and gains ≥ 1.77 standard errors.

    Returns
    -------
    dict
        ``lever_arm``: ``correction_sensor_m`` δ (3,) (the IMU origin relative to the optical
        origin is ``r + δ``, sensor frame), ``correction_paddle_m`` (the same in the paddle frame:
        add it to ``imu_position``), ``sigma_m`` (3,) jackknife standard deviations, ``chi2``
        (``δᵀ Σ⁻¹ δ``) and its ``p_value``, ``held_out_gain`` (the held-out Huber loss without
        the correction minus with it, (m/s)²) and ``held_out_gain_sigma``, ``triplets`` (untested below
        ``triplets_needed``), ``rms_m_s`` / ``rms_m_s_at_zero`` (robust residual RMS with and without
        the correction), ``identified``; ``gyro_scale``: :func:`mocap.fusion.estimate_gyro_scale`'s.
    """
    needed = int(max(min_triplets, 10 * blocks))
    lever = {"identified": False, "triplets": 0, "triplets_needed": needed}
    data = _mount_data(np.asarray(t_imu, float), np.asarray(gyro, float), np.asarray(accel, float), obs, paddle,
                     gravity, bias_g, bias_a, max_gap, min_interval, max_span, window, rotation_uncertain)
    if data is None:
        return {"lever_arm": lever, "gyro_scale": {"pairs": 0, "identified": False}}
    A, y, r0 = data.A, data.y, data.lever_stated
    gyro_out = estimate_gyro_scale(data.th_opt, data.th_gyro, data.h, data.pair_index, blocks=gyro_blocks)
    gyro_out = _longer_gyro_look(gyro_out, gyro_screen, t_imu, gyro, accel, obs, paddle, gravity, bias_g, bias_a,
                                 max_gap, min_interval, max_span, gyro_span, window, gyro_blocks)
    lever["triplets"] = T = len(y)
    if T < needed:
        return {"lever_arm": lever, "gyro_scale": gyro_out}
    x, res, w = huber_lstsq(A, y)
    # the same robust fit without the lever-arm columns: what the correction explains
    x0, res0, _ = huber_lstsq(A[:, :, 3:], y)
    e = np.linalg.norm(res, axis=1)
    rms = float(np.sqrt(np.median(e**2)))
    rms0 = float(np.sqrt(np.median(np.sum(res0**2, axis=1))))
    test = held_out_test(A, y, x, e, 3, blocks)
    cov, chi2, p_value = test["cov"], test["chi2"], test["p_value"]
    gain, gain_sigma = test["held_out_gain"], test["held_out_gain_sigma"]
    delta = x[:3]
    R_ps = quat.to_matrix(np.asarray(paddle.imu_quaternion, float))
    lever.update({
        "correction_sensor_m": delta, "correction_paddle_m": R_ps @ delta,
        "sigma_m": np.sqrt(np.diag(cov)), "chi2": chi2, "p_value": p_value, "held_out_gain": gain,
        "held_out_gain_sigma": gain_sigma,
        "lever_arm_stated_sensor_m": r0, "lever_arm_estimated_sensor_m": r0 + delta,
        "bias_correction_accel_m_s2": x[3:6], "clock_drift_ppm": 1e6 * x[6],
        "rms_m_s": rms, "rms_m_s_at_zero": rms0,
        "identified": bool(p_value < alpha and np.linalg.norm(delta) >= min_correction and gain > gain_sigma),
    })
    return {"lever_arm": lever, "gyro_scale": gyro_out}


def _longer_gyro_look(first, screen, t_imu, gyro, accel, obs, paddle, gravity, bias_g, bias_a, max_gap,
                      min_interval, max_span, span, window, blocks) -> dict:
    """The gyro scale estimated again on up to ``span`` s of a session longer than 1.5 ``max_span`` s,
    when the first look at ``max_span`` s (``first``: :func:`mocap.fusion.estimate_gyro_scale`'s result)
    did not identify it though its test points to an error (p below ``screen``) or could not be made
    (too few rotating chains). ``span`` or ``max_span`` 0: no second look.

    On the real BROAD recording (194 s, slow motion) a minute pinned the misalignment to 1-3.4 mrad:
    an injected 5 mrad misalignment had p 1.6e-3 (the test needs 1e-3; fault-free simulated sessions
    go down to 1.2e-3), found at p 2.4e-8 and a held-out gain of 3 standard errors on the whole
    recording, while its own gyro stays unidentified there (p 0.03). The second look is a second
    test at the same level (its false alarms at most double: ≤ 2e-3), paid only by a long session
    whose first test was suspicious or not possible. Returns the second look's result (``first_look``:
    the first's p-value (None: untested) and span), or ``first`` when the session is not longer than
    the first look's span.
    """
    t_imu = np.asarray(t_imu, float)
    if not (span and max_span) or first["identified"] or first.get("p_value", 0.0) >= screen:
        return first
    if t_imu[-1] - t_imu[0] <= 1.5 * max_span:                       # the first look saw it all
        return first
    data = _mount_data(t_imu, np.asarray(gyro, float), np.asarray(accel, float), obs, paddle, gravity, bias_g,
                       bias_a, max_gap, min_interval, span, window)
    if data is None:
        return first
    out = estimate_gyro_scale(data.th_opt, data.th_gyro, data.h, data.pair_index, blocks=blocks)
    out["first_look"] = {"p_value": first.get("p_value"), "span_s": float(max_span), "pairs": first["pairs"]}
    return out


def untested_warnings(info, lever, gyro_scale, alpha=1e-3) -> None:
    """Warn where the lever-arm or gyro-scale estimate (:func:`estimate_mount`'s ``lever``,
    ``gyro_scale``; either None when not estimated) could not decide: too few frame triplets or rotating
    chains to test (``lever_arm_unidentified``, ``gyro_scale_unidentified``: session.json's lever arm
    or the gyro as read is used unverified), or a gyro scale significant at ``alpha`` that is not
    applied, its held-out fits not confirming it or an entry implausibly large (``gyro_scale_suspect``).
    A tested estimate consistent with zero is no warning (its sigmas are in fusion.json)."""
    if lever is not None and lever["triplets"] < lever["triplets_needed"]:
        warn(info, "lever_arm_unidentified", f"the IMU lever arm could not be checked against the data "
             f"({lever['triplets']} optical frame triplets, {lever['triplets_needed']} needed): session.json's "
             f"paddle.imu.position used, unverified", lever["triplets"])
    if gyro_scale is None or gyro_scale["identified"]:
        return
    if "p_value" not in gyro_scale:
        warn(info, "gyro_scale_unidentified", f"the gyro scale / misalignment could not be checked against the "
             f"data ({gyro_scale.get('chains', 0)} rotating frame chains, too few for the 12 blocks the test needs): "
             f"the gyro used as read, unverified", gyro_scale.get("chains", 0))
    elif gyro_scale["p_value"] < alpha:
        gs = gyro_scale
        why = (f"the fits without each block predict it no better (held-out gain {gs['held_out_gain']:.2g} ± "
               f"{gs['held_out_gain_sigma']:.2g} rad²)" if gs["held_out_gain"] <= gs["held_out_gain_sigma"] else
               "an entry is beyond what a calibrated gyro can be off")
        warn(info, "gyro_scale_suspect", f"the gyro scale / misalignment differs from none (p {gs['p_value']:.1e}: "
             f"scale {np.round(100 * np.asarray(gs['scale_error']), 2).tolist()} %, misalignment "
             f"{1e3 * gs['misalignment_rms_rad']:.1f} mrad RMS) but is not corrected: {why}", gs["scale_error"])
