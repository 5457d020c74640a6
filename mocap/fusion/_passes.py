"""Filter passes turned into trajectories: forward (+ smoother) to the IMU-rate output, the part
before the first optical pose (the same filter run backwards in time), and strapdown only."""
from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from ..base import Trajectory
from ..base import rotations as quat
from ..inertial import integrate, integrate_backward
from ._initialisation import initial_state
from ._output import imu_rate_trajectory
from ._smoother import smooth
from ._state import InitialState


@dataclass
class FilterPass:
    """One run of the filter turned into a trajectory.

    Attributes
    ----------
    forward : ForwardPass
    states : dict
        Epoch states used for the output: smoothed (:func:`mocap.fusion.smooth`) or, causal, the
        forward posteriors (``p``, ``v``, ``R``, ``bg``, ``ba``).
    trajectory : Trajectory
        Paddle origin at the IMU samples from the start state on (with ``before``: also those
        before it).
    smoother_s, output_s, before_s : float
        CPU seconds of the smoother, of the IMU-rate output and of ``before``.
    lead : Trajectory or None
        ``before``'s samples until :func:`add_output` puts them at the head of the trajectory.
    """

    forward: object
    states: dict
    trajectory: Trajectory | None
    smoother_s: float
    output_s: float
    before_s: float = 0.0
    lead: Trajectory | None = None


def run_pass(ekf, t, gyro, accel, obs, kind, rig, init, blobs, causal, progress, before=None,
             output=True, share=None) -> FilterPass:
    """Forward filter (+ smoother unless causal) and the IMU-rate paddle trajectory from ``init.t``.

    ``before(done)`` (optional, given this pass without its trajectory) returns the samples before
    ``init.t`` (:func:`before_first_pose`); they head the trajectory, which is assembled once.
    Once smoothed, the forward pass's RTS gains, corrections ``dx`` and posteriors ``p``, ``v``,
    ``R`` are dropped (left empty; the smoothed states replace them, and the smoother's
    corrections ``e`` are not kept): they are most of its history and nothing needs them
    afterwards, while the IMU-rate output is the largest array of the run. For the same reason
    the innovations' ``hph`` are dropped, and after the output the grid's readings. ``output=False``:
    without the trajectory yet (:func:`add_output` adds it; the caller can first free what only
    the filter needed). ``share``: a :class:`mocap.fusion.SharedPreintegration` kept by an earlier
    run over the same ``t`` (the innovation timing's unshifted run), whose preintegration it uses.
    """
    fwd = ekf.run(t, gyro, accel, obs, kind, rig.paddle, rig.cameras, rig.gravity, init,
                  progress=progress, blobs=blobs, gains_until=ekf.causal_gains_s if causal else None, share=share)
    fwd.innov.pop("hph", None)          # only the calibration and timing passes read it (20 MB an hour)
    c0 = time.process_time()
    if causal:
        states = {"p": fwd.p, "v": fwd.v, "R": fwd.R, "bg": fwd.bg, "ba": fwd.ba}
    else:
        states = smooth(fwd)
        del states["e"]
        _drop_smoothed(fwd)
    c1 = time.process_time()
    done = FilterPass(fwd, states, None, c1 - c0, 0.0)
    done.lead = before(done) if before is not None else None
    done.before_s = time.process_time() - c1
    return add_output(done, rig, init, causal) if output else done


def add_output(done: FilterPass, rig, init, causal) -> FilterPass:
    """:func:`run_pass`'s IMU-rate trajectory (from ``init.t``, headed by ``done.lead``) into ``done``."""
    c2, fwd = time.process_time(), done.forward
    keep = fwd.grid.original & (fwd.grid.t >= init.t - 1e-12)
    done.trajectory = imu_rate_trajectory(fwd.grid, done.states, rig.gravity, not causal, rig.paddle, keep,
                                          lead=done.lead)
    # the grid's readings: nothing reads them after the output (82 MB an hour, beside the trajectory)
    fwd.grid = replace(fwd.grid, gyro=fwd.grid.gyro[:0].copy(), accel=fwd.grid.accel[:0].copy())
    done.lead, done.output_s = None, time.process_time() - c2
    return done


def _drop_smoothed(fwd) -> None:
    """Empty the parts of a smoothed forward pass that only the smoother reads (see :func:`run_pass`)."""
    if hasattr(fwd.gain, "close"):
        fwd.gain.close()
    fwd.gain = np.zeros((0,) + fwd.gain.shape[1:], np.float32)
    for name in ("dx", "p", "v", "R"):
        a = getattr(fwd, name)
        setattr(fwd, name, a[:0].copy())


def before_first_pose(ekf, t, gyro, accel, obs, kind, rig, init, blobs, causal, done: FilterPass) -> Trajectory:
    """The IMU samples before the first optical pose: the same filter, run backwards in time from
    the (smoothed) start state of the pass ``done``; returns that part of the trajectory (forward time).
    A causal pass smooths its start over its first ``ekf.causal_gains_s`` seconds only.

    It still uses the pixels / blobs seen before the first pose. Start covariance: the filter's
    settled uncertainty (median over its first seconds); the smoothed covariance at the start is not
    kept, and the initial prior is far too wide. No causal estimate exists before the filter
    starts, so this part is always smoothed.
    """
    fwd = done.forward
    settled = (fwd.t >= init.t + 0.5) & (fwd.t <= init.t + 3.0)
    P0 = np.diag(np.median(fwd.P_diag[settled], axis=0).astype(float)) if settled.any() else init.P
    s0 = smooth(fwd) if causal else done.states
    start = InitialState(-init.t, s0["p"][0], -s0["v"][0], s0["R"][0], -s0["bg"][0], s0["ba"][0], P0)
    near = t <= init.t + 0.05            # the samples before the start (+ a few for the stencils)
    t_rev, gyro_rev, accel_rev = -t[near][::-1], -gyro[near][::-1], accel[near][::-1]
    pre = run_pass(replace(ekf), t_rev, gyro_rev, accel_rev, obs.time_reversed(), kind, rig, start,
                   None if blobs is None else blobs[::-1], False, None).trajectory
    pre = pre.slice(1, len(pre)) if len(pre) and abs(pre.t[0] + init.t) < 1e-12 else pre
    rev = slice(None, None, -1)
    return Trajectory(-pre.t[rev], pre.p[rev], pre.q[rev], -pre.v[rev], -pre.w[rev])


def _paddle_state(init, paddle, gyro0):
    """Paddle-origin position, velocity (world) and orientation of the IMU-point start state."""
    R_ps = quat.to_matrix(np.asarray(paddle.imu_quaternion, float))
    R_wp = init.R @ R_ps.T
    lever = R_wp @ np.asarray(paddle.imu_position, float)
    w = init.R @ (gyro0 - init.bg)
    return init.p - lever, init.v - np.cross(w, lever), quat.from_matrix(R_wp)



def _prefix(t, gyro, accel, t0, state, bg, ba, rig) -> Trajectory | None:
    """Backward strapdown over the IMU samples before the filter start ``t0``."""
    pre = t < t0 - 1e-9
    if not pre.any():
        return None
    g0 = np.array([np.interp(t0, t, gyro[:, k]) for k in range(3)])
    a0 = np.array([np.interp(t0, t, accel[:, k]) for k in range(3)])
    tt = np.append(t[pre], t0)
    gg = np.vstack([gyro[pre], g0]) - bg
    aa = np.vstack([accel[pre], a0]) - ba
    p, v, q = state
    tr = integrate_backward(tt, gg, aa, p, v, q, gravity=rig.gravity, imu_position=rig.paddle.imu_position,
                            imu_quaternion=rig.paddle.imu_quaternion)
    return tr.slice(0, len(tt) - 1)



def concat(a: Trajectory | None, b: Trajectory) -> Trajectory:
    """``a`` then ``b`` (``a`` may be None or empty), quaternions kept continuous."""
    if a is None or len(a) == 0:
        return b
    q = quat.make_continuous(np.vstack([a.q, b.q]))
    return Trajectory(np.concatenate([a.t, b.t]), np.vstack([a.p, b.p]), q, np.vstack([a.v, b.v]),
                      np.vstack([a.w, b.w]))



def inertial_trajectory(rec, t, gyro, accel, obs, noise, info, rest=None) -> Trajectory:
    """Strapdown from the initial state (forwards) and before it (backwards); fills ``info``
    (``rest``: the samples' :func:`mocap.fusion.rest_mask`, if the caller has it)."""
    rig = rec.rig
    init, init_info = initial_state(t, gyro, accel, obs, rig.paddle, rig.gravity, noise["gyro_bias_sigma"],
                                    noise["accel_bias_sigma"], rest=rest)
    info["initialisation"] = init_info
    sel = t >= init.t - 1e-12
    ts = t[sel]
    if ts[0] > init.t + 1e-9:  # start exactly at the initial time
        g0 = np.array([np.interp(init.t, t, gyro[:, k]) for k in range(3)])
        a0 = np.array([np.interp(init.t, t, accel[:, k]) for k in range(3)])
        ts = np.append(init.t, ts)
        gs, as_ = np.vstack([g0, gyro[sel]]), np.vstack([a0, accel[sel]])
        drop = 1
    else:
        gs, as_, drop = gyro[sel], accel[sel], 0
    state = _paddle_state(init, rig.paddle, gs[0])
    tr = integrate(ts, gs - init.bg, as_ - init.ba, *state, gravity=rig.gravity,
                   imu_position=rig.paddle.imu_position, imu_quaternion=rig.paddle.imu_quaternion)
    tr = tr.slice(drop, len(tr))
    info["biases"] = {"gyro_rad_s": init.bg, "accel_m_s2": init.ba, "source": "initial rest" if
                      init_info.get("rest_s", 0) > 0 else "none (zero)"}
    return concat(_prefix(t, gyro, accel, init.t, state, init.bg, init.ba, rig), tr)
