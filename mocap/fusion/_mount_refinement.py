"""The IMU mount refined from the filter's own innovations, once a mount fault has been found.

The estimates before the filter find a wrong mount (:func:`mocap.fusion.estimate_mount_rotation`,
:func:`mocap.fusion.estimate_mount`) to about 0.1–0.4° and a few millimetres. The filter trusts the
gyro far more than one optical orientation, so the fused orientation inherits most of what is left:
on a short session 0.3° of mount error costs 0.08° against 0.02° with the right mount. The forward
filter's innovations pin the mount much better (the prediction-error method; Ljung, *System
Identification*, ch. 7): every innovation of a rotating paddle depends on the gyro's rotation seen
through the mount, and on the IMU point's lever arm through ``ω × (ω × r)`` and ``α × r``.

So the forward filter (gating nothing, no RTS gains, no blob relabelling) is run with the mount
perturbed, and the innovations normalised by their predicted standard deviation (``hph + r``, ``r``
matched on the first run) are fitted by Gauss-Newton with forward-difference Jacobians and Huber
weights. The unknowns are a rotation ``δθ`` of the sensor → paddle rotation (sensor frame;
``R_ps ← R_ps exp(δθ)``) and a lever-arm correction ``δr`` (paddle frame; ``imu_position ← + δr``),
each only where the earlier estimate corrected it. Its uncertainty is the Gauss-Newton covariance
(innovations of a consistent filter are white).

What limits it (fast-forehand 6-stroke sessions on the forehand rig, seeds 3-5, where a mount fault costs
2.05-2.40x the fault-free orientation error): the mount alone. Fusing the fault-free recording with
session.json's mount typed as the one the faulty run refined to, mount estimation off, gives the faulty
run's error to 4 digits (0.0576 / 0.0627 / 0.0449 deg): nothing else of the corrected run (provisional
correction, passes, noise calibration, timing) differs. That mount is the innovations' own optimum (the
fault-free session's check of the true mount points to it within 0.001 deg), 0.044-0.066 deg from the
truth, at chi2 2.1-6.5 (3 dof) against this covariance. The optimum's offset is pixel noise: at a fifth and
a 25th of the pixel noise it is 0.013 / 0.016 / 0.008 and 0.003 / 0.006 / 0.004 deg, so no lever arm,
gyro scale, clock or accelerometer effect left out of the model moves it by more than a few thousandths
of a degree; over seeds 3-22 the offsets average [-0.002, 0.002, 0.002] ± [0.007, 0.008, 0.004] deg
(sensor frame; no bias), RMS [0.032, 0.035, 0.015] against sigmas [0.030, 0.033, 0.014], mean chi2 3.3.
The filter's ``scale_sigma`` (5e-4, 1e-4 or 0 here) moves the estimate by < 0.001 deg and its sigma by
0.2 %. An efficient estimate of a mount the session must find itself: the sessions pin it only so well.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..base import rotations as quat
from ._filter import SharedPreintegration
from ._gyro_scale import symmetric
from ._initialisation import initial_state, rest_mask
from ._noise import matched_variances


def perturbed_paddle(paddle, x, which):
    """``paddle`` with the mount moved by ``x`` over the unknowns ``which`` (indices into
    ``[δθ (3, rad, sensor frame), δr (3, m, paddle frame)]``)."""
    full = np.zeros(6)
    full[which] = x
    R = quat.to_matrix(np.asarray(paddle.imu_quaternion, float)) @ quat.to_matrix(quat.exp(full[:3]))
    return replace(paddle, imu_quaternion=quat.from_matrix(R),
                   imu_position=np.asarray(paddle.imu_position, float) + full[3:])


class _Innovations:
    """Normalised forward-filter innovations (flattened, NaN where none) for a perturbed mount."""

    def __init__(self, ekf, t, gyro, accel, obs, kind, rig, noise, which, max_span, scale_sigma, window=None,
                 exact_biases=True, gyro_scale=False):
        if window is not None:              # (t0, t1): the IMU samples from half a second before t0 to t1
            keep = (t >= window[0] - 0.5) & (t <= window[1])
        else:
            keep = t <= t[0] + max_span if max_span else np.ones(len(t), bool)
        # gate (nearly) nothing: the residuals are smooth
        self.ekf = replace(ekf, gate_prob=1.0 - 1e-9, scale_sigma=min(scale_sigma, ekf.scale_sigma))
        self.t, self.gyro, self.accel = t[keep], gyro[keep], accel[keep]
        self.obs, self.kind, self.rig, self.noise, self.which = obs, kind, rig, noise, which
        self.rest = rest_mask(self.t, self.gyro, self.accel, float(np.linalg.norm(rig.gravity)))   # every run's start
        self.share = SharedPreintegration(exact_biases)   # the runs' preintegration (see its exact_biases)
        self.scale = None
        self.runs = 0
        self.gyro_scale = gyro_scale        # six more unknowns: a symmetric gyro correction M, gyro ← (I + M) ω

    def __call__(self, x) -> np.ndarray:
        k = len(self.which)
        paddle = perturbed_paddle(self.rig.paddle, x[:k], self.which)
        rig, gyro, share = self.rig, self.gyro, self.share
        if self.gyro_scale and np.any(x[k:]):           # other gyro samples: their own preintegration
            gyro, share = gyro @ (np.eye(3) + symmetric(x[k:])).T, None
        init = initial_state(self.t, gyro, self.accel, self.obs, paddle, rig.gravity,
                             self.noise["gyro_bias_sigma"], self.noise["accel_bias_sigma"], rest=self.rest)[0]
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):      # a bad step may lose track
            fwd = self.ekf.run(self.t, gyro, self.accel, self.obs, self.kind, paddle, rig.cameras, rig.gravity,
                               init, blobs=None, gains_until=0.0, share=share)
        self.runs += 1
        nu, hph = fwd.innov["nu"], fwd.innov["hph"]
        if self.scale is None:                            # predicted sd of the unperturbed run, kept fixed
            self.scale = np.sqrt(hph + matched_variances(nu, hph, 1e-6))
        with np.errstate(invalid="ignore"):
            return (nu / self.scale).ravel()


def _normal_equations(res, x, e0, steps, huber) -> tuple:
    """Gauss-Newton normal matrix, gradient and the robust cost at ``x`` (residuals ``e0``)."""
    cols = []
    for k, h in enumerate(steps):
        dx = np.zeros(len(x))
        dx[k] = h
        cols.append((res(x + dx) - e0) / h)
    J = np.stack(cols, axis=1)
    m = np.isfinite(e0) & np.isfinite(J).all(axis=1)
    e, J = e0[m], J[m]
    w = np.minimum(1.0, huber / np.maximum(np.abs(e), 1e-12))       # Huber weights
    return (J * w[:, None]).T @ J, (J * w[:, None]).T @ e, int(m.sum())


def _gauss_newton(res, steps, iterations, huber) -> tuple:
    """Gauss-Newton on the robust cost of ``res(x)`` from ``x = 0`` (forward-difference ``steps``, step
    halving while the cost rises; ``iterations`` 0: one linearisation, its step and the cost it
    predicts returned unevaluated). Returns x, the last normal matrix (None if none), the innovations
    used, the cost at 0 and at x."""
    x = np.zeros(len(steps))
    e = res(x)
    cost0 = cost = robust_cost(e, huber)
    H, n = None, 0
    for _ in range(max(iterations, 1)):
        H, g, n = _normal_equations(res, x, e, steps, huber)
        try:
            dx = -np.linalg.solve(H, g)
        except np.linalg.LinAlgError:
            break
        if iterations == 0:              # one linearisation: the step and cost it predicts, not evaluated
            x, cost = x + dx, cost + 0.5 * float(g @ dx)
            break
        for _halving in range(4):                         # step halving while the cost rises
            e_new = res(x + dx)
            c_new = robust_cost(e_new, huber)
            if c_new < cost:
                break
            dx = 0.5 * dx
        else:
            break
        x, e, cost = x + dx, e_new, c_new
        if np.all(np.abs(dx) < 0.01 * steps):
            break
    return x, H, n, cost0, cost


def robust_cost(e, huber=3.0) -> float:
    """Huber cost of normalised residuals ``e`` (NaN ignored): ``½e²`` within ``huber``, linear beyond."""
    a = np.abs(e[np.isfinite(e)])
    return float(np.sum(np.where(a <= huber, 0.5 * a * a, huber * a - 0.5 * huber * huber)))


def refine_mount(ekf, t, gyro, accel, obs, kind, rig, noise, rotation=True, lever=True, iterations=3,
                 rot_step=1e-3, lever_step=1e-3, huber=3.0, max_rotation=np.deg2rad(2.0), max_lever=0.02,
                 max_span=60.0, scale_sigma=0.0005, window=None) -> dict:
    """Refine the IMU mount rotation and / or lever arm from the forward filter's innovations.

    Parameters
    ----------
    ekf : ErrorStateKF
        The filter with its calibrated noise.
    t : ndarray (N,)
        IMU times on the optical clock (s). gyro, accel (N, 3): rad/s, m/s², sensor frame (gyro
        already scale-corrected).
    obs, kind, rig : as for :meth:`ErrorStateKF.run` (``rig`` gives paddle, cameras, gravity).
    noise : dict
        IMU noise (``gyro_bias_sigma``, ``accel_bias_sigma`` for the start state).
    rotation, lever : bool
        Which unknowns: the sensor → paddle rotation (3) and the lever arm (3).
    iterations : int
        Gauss-Newton steps at most (each ``1 + unknowns`` forward passes; halved while the cost rises);
        0: one linearisation at the start, its step and the cost it predicts returned unevaluated
        (``1 + unknowns`` passes; with ``covariance`` a score test of the start value).
    rot_step, lever_step : float
        Forward-difference steps (rad, m).
    huber : float
        Huber threshold on the normalised innovations.
    max_rotation, max_lever : float
        A refinement beyond these (rad, m) is not a refinement: not identified.
    max_span : float
        Only the first ``max_span`` s of IMU data are filtered (0: all).
    window : (float, float), optional
        Filter only this time window (s) instead, from its own start state.

    Returns
    -------
    dict
        ``identified``; ``rotation_correction_rad`` (3,) δθ (sensor frame) and
        ``lever_correction_paddle_m`` (3,) δr with their sigmas ``rotation_sigma_rad`` /
        ``lever_sigma_m``, ``covariance`` (6, 6) of ``[δθ, δr]`` (zero rows for unknowns not
        fitted); ``paddle`` the refined mount; ``cost_before`` / ``cost_after`` (robust
        cost of the normalised innovations); ``innovations`` used, ``filter_runs``.
    """
    which = ([0, 1, 2] if rotation else []) + ([3, 4, 5] if lever else [])
    out = {"identified": False, "filter_runs": 0}
    if not which:
        return out
    # one linearisation (a score test): one preintegration for every perturbed mount, though a start at
    # rest moves its accelerometer bias with the mount (the test moves by ~0.4 % of its sigma)
    res = _Innovations(ekf, np.asarray(t, float), np.asarray(gyro, float), np.asarray(accel, float), obs, kind, rig,
                       noise, which, max_span, scale_sigma, window, exact_biases=iterations > 0)
    steps = np.array([rot_step if k < 3 else lever_step for k in which])
    x, H, n, cost0, cost = _gauss_newton(res, steps, iterations, huber)
    out.update(filter_runs=res.runs, cost_before=cost0, cost_after=cost)
    if H is None or not np.isfinite(x).all():
        return out
    full, cov = np.zeros(6), np.zeros((6, 6))
    full[which] = x
    try:
        cov[np.ix_(which, which)] = np.linalg.inv(H)
    except np.linalg.LinAlgError:
        return out
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    small = np.linalg.norm(full[:3]) <= max_rotation and np.linalg.norm(full[3:]) <= max_lever
    out.update(rotation_correction_rad=full[:3], rotation_sigma_rad=sd[:3], lever_correction_paddle_m=full[3:],
               lever_sigma_m=sd[3:], covariance=cov, innovations=n, paddle=perturbed_paddle(rig.paddle, x, which),
               identified=bool(small and cost < cost0))
    return out


def stated_rotation_fits(ekf, t, gyro, accel, obs, kind, rig, noise, q_estimated, significance=25.0,
                         max_angle=np.deg2rad(0.5)) -> dict:
    """Check an estimated mount rotation before it replaces the session's: refined from the
    innovations (:func:`refine_mount`, rotation only, starting at ``q_estimated``), does it still
    disagree with ``rig.paddle.imu_quaternion``?

    Returns
    -------
    dict
        ``identified`` (the refinement converged); ``difference_rad`` (3,) the refined rotation
        relative to the stated one (sensor frame), ``chi2`` its Wald statistic against the
        refinement's sigmas and ``agrees``: ``chi2 < significance`` and the angle below
        ``max_angle`` (rad) — the stated mount fits the data and the estimate should not replace it.
    """
    start = replace(rig, paddle=replace(rig.paddle, imu_quaternion=np.asarray(q_estimated, float)))
    est = refine_mount(ekf, t, gyro, accel, obs, kind, start, noise, rotation=True, lever=False)
    out = {"identified": est["identified"], "filter_runs": est["filter_runs"], "agrees": False}
    if not est["identified"]:
        return out
    R_stated = quat.to_matrix(np.asarray(rig.paddle.imu_quaternion, float))
    d = quat.log(quat.from_matrix(R_stated.T @ quat.to_matrix(est["paddle"].imu_quaternion)))
    chi2 = float(np.sum((d / np.maximum(est["rotation_sigma_rad"], 1e-9)) ** 2))
    out.update(difference_rad=d, sigma_rad=est["rotation_sigma_rad"], chi2=chi2,
               agrees=bool(chi2 < significance and np.linalg.norm(d) < max_angle))
    return out
