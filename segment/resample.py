"""Equal-length piece records (the paper's Eq. 11).

Every stroke ``[t_start, t_end]`` is resampled to ``n`` points at equally spaced normalised times
``τ = 0, 1/(n-1), …, 1`` (``t = t_start + τ · duration``): positions, velocities and angular
velocities linearly, orientations by slerp (:meth:`mocap.base.Trajectory.interpolate`).
Quaternions are made sign-continuous along each stroke; the Euler angles of the records follow
:data:`segment.strokes.EULER_SEQ` (scipy ``"xyz"``: extrinsic x, y, z) and are unwrapped along
each stroke. Near θ = ±π/2 (gimbal lock) Euler angles are ill-conditioned whatever is done; the
quaternion variant is exact there.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from mocap.base import rotations as quat
from mocap.base import InputError
from mocap.base import Trajectory

from .strokes import EULER_SEQ, StrokeSet


def resample_strokes(traj: Trajectory, segments: pd.DataFrame, n: int = 100) -> StrokeSet:
    """Resample every segment of ``traj`` to ``n`` points by normalised time.

    Parameters
    ----------
    traj : Trajectory
        Paddle trajectory (world frame) the segments were found in.
    segments : DataFrame
        Columns ``stroke, t_start, t_end`` (s) at least, ``hit_time`` (s) if present
        (:func:`segment.segmentation.segment`); default hit time: time of the peak speed.
    n : int
        Points per stroke (≥ 2).

    Returns
    -------
    StrokeSet
        ``records`` (k, n, 6) ``[px, py, pz, φ, θ, ψ]`` (m, world frame; rad, ``EULER_SEQ``,
        unwrapped), ``quaternions`` (k, n, 4), ``times`` (k, n), ``velocities`` (k, n, 3),
        ``angular_velocities`` (k, n, 3), ``hit_times`` (k,), ``segment_ids`` (k,).

    Raises
    ------
    InputError
        On missing columns, ``n < 2``, a segment outside the trajectory or with
        ``t_end <= t_start``.
    """
    n = int(n)
    if n < 2:
        raise InputError(f"n must be at least 2, got {n}")
    for c in ("stroke", "t_start", "t_end"):
        if c not in segments.columns:
            raise InputError("missing column", field=c)
    t0 = segments["t_start"].to_numpy(dtype=float)
    t1 = segments["t_end"].to_numpy(dtype=float)
    k = len(t0)
    if k and len(traj) < 2:
        raise InputError("trajectory too short to resample")
    bad = ~(np.isfinite(t0) & np.isfinite(t1) & (t1 > t0))
    if bad.any():
        raise InputError("segment with t_end <= t_start or NaN times", row=int(np.argmax(bad)) + 1, field="t_end")
    if k:
        out = (t0 < traj.t[0] - 1e-9) | (t1 > traj.t[-1] + 1e-9)
        if out.any():
            raise InputError(f"segment outside the trajectory's time span [{traj.t[0]:.3f}, {traj.t[-1]:.3f}] s",
                             row=int(np.argmax(out)) + 1, field="t_start")
    tau = np.linspace(0.0, 1.0, n)
    times = t0[:, None] + (t1 - t0)[:, None] * tau[None, :]
    if k == 0:
        z = np.zeros((0, n))
        return StrokeSet(np.zeros((0, n, 6)), np.zeros((0, n, 4)), z, np.zeros((0, n, 3)),
                         np.zeros((0, n, 3)), np.zeros(0), np.zeros(0, dtype=int))
    sampled = traj.interpolate(times.reshape(-1))
    # sign-continuous along each stroke (continuity across stroke boundaries is harmless)
    q = quat.make_continuous(sampled.q).reshape(k, n, 4)
    euler = quat.to_scipy(q.reshape(-1, 4)).as_euler(EULER_SEQ).reshape(k, n, 3)
    euler = np.unwrap(euler, axis=1)
    records = np.concatenate([sampled.p.reshape(k, n, 3), euler], axis=2)
    if "hit_time" in segments.columns:
        hit = segments["hit_time"].to_numpy(dtype=float)
    else:
        i0 = np.searchsorted(traj.t, t0)
        i1 = np.searchsorted(traj.t, t1, side="right")
        speed = traj.speed
        hit = np.array([traj.t[a + int(np.argmax(speed[a:b]))] if b > a else 0.5 * (s + e)
                        for a, b, s, e in zip(i0, i1, t0, t1)])
    return StrokeSet(records=records, quaternions=q, times=times,
                     velocities=sampled.v.reshape(k, n, 3), angular_velocities=sampled.w.reshape(k, n, 3),
                     hit_times=hit, segment_ids=segments["stroke"].to_numpy(dtype=int))
