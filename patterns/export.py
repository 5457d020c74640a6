"""Export a pattern for a robot controller: the trajectory sampled at the servo rate.

The paper's robot runs a 5 ms servo loop, so the default rate is 200 Hz: sample ``i`` is at
``t = i / rate`` exactly (stroke-relative, s). Columns ``t,px,py,pz,qw,qx,qy,qz,vx,vy,vz,wx,wy,wz``:
paddle-origin position (m), orientation ``[w, x, y, z]`` (paddle → world), velocity (m/s) and
angular velocity (rad/s), all in the world (table) frame. Velocities are the spline's analytic
derivatives, so they agree with the differentiated positions.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from mocap.base import write_text
from mocap.base import InputError
from mocap.base import TRAJECTORY_COLUMNS as COLUMNS, Trajectory

from .generalize import check_hit
from .pattern import StrokePattern
from .patternset import FRAME, UNITS, PatternSet

FORMATS = ("csv", "json")
SERVO_RATE_HZ = 200.0


def select_pattern(patternset: PatternSet, pattern: int | None = None, hit=None,
                   at: float | None = None) -> StrokePattern:
    """The pattern to send: demonstrated pattern ``pattern``, retargeted or synthesised.

    With neither ``pattern`` nor ``hit`` the set's representative pattern is returned (retimed
    when ``at`` is given).

    Parameters
    ----------
    patternset : PatternSet
    pattern : int, optional
        Index into ``patternset.patterns``. With ``hit`` it is retargeted to hit there (hitting
        orientation kept); without ``pattern`` and with ``hit`` a stroke is synthesised.
    hit : array (3,), optional
        Hitting position (m, world frame).
    at : float, optional
        Stroke-relative hitting time (s); the post-hit duration is kept.
    """
    if pattern is not None:
        if not (0 <= int(pattern) < len(patternset.patterns)):
            raise InputError(f"pattern {pattern} does not exist (0 .. {len(patternset.patterns) - 1})",
                             field="pattern")
        base = patternset.patterns[int(pattern)]
    elif hit is None:
        base = patternset.representative()
    if hit is not None:
        hit = np.asarray(hit, dtype=float).reshape(-1)
        if hit.shape != (3,) or not np.isfinite(hit).all():
            raise InputError("hitting point must be three finite numbers X,Y,Z (m)", field="hit")
    if at is not None and not (np.isfinite(at) and at > 0):
        raise InputError(f"hitting time must be a positive number of seconds, got {at}", field="at")
    if pattern is None and hit is not None:
        pat = patternset.synthesize(hit)
        if at is not None:
            pat = pat.retarget(hit_time=at, duration=at + pat.duration - pat.hit_time)
        return pat
    if hit is None and at is None:
        return base
    if hit is not None:
        check_hit(patternset.hit_positions, hit)
    hit_time = base.hit_time if at is None else float(at)
    return base.retarget(hit_pose=None if hit is None else (hit, None), hit_time=hit_time,
                         duration=hit_time + base.duration - base.hit_time)


def servo_trajectory(pattern: StrokePattern, rate_hz: float = SERVO_RATE_HZ) -> Trajectory:
    """The pattern sampled every ``1 / rate_hz`` s from 0 (stroke-relative times)."""
    rate_hz = float(rate_hz)
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise InputError(f"rate must be a positive number of Hz, got {rate_hz}", field="rate")
    return pattern.sample(rate_hz)


def write_trajectory(traj: Trajectory, path: str | Path, fmt: str = "csv", rate_hz: float = SERVO_RATE_HZ,
                     meta: dict | None = None) -> Path:
    """Write a servo trajectory atomically as CSV (the v1 columns) or JSON.

    The JSON form is ``{"format": "strokelab-servo-trajectory", "version": 1, "rate_hz", "dt",
    "units", "frame", "columns", "samples": [[t, px, ...], ...], ...meta}``.
    """
    if fmt not in FORMATS:
        raise InputError(f"format must be one of {FORMATS}, got {fmt!r}", field="format")
    if fmt == "csv":
        return traj.to_csv(path)
    data = traj.to_frame().to_numpy()
    doc = {"format": "strokelab-servo-trajectory", "version": 1, "rate_hz": float(rate_hz),
           "dt": 1.0 / float(rate_hz), "units": UNITS, "frame": FRAME, "columns": COLUMNS}
    doc.update(meta or {})
    doc["samples"] = [[float(f"{x:.9g}") for x in row] for row in data]
    return write_text(path, json.dumps(doc, allow_nan=False) + "\n")


def export(patternset: PatternSet, path: str | Path, pattern: int | None = None, hit=None,
           at: float | None = None, rate_hz: float = SERVO_RATE_HZ, fmt: str = "csv") -> Path:
    """Select (retarget / synthesise) a pattern, sample it at the servo rate and write it."""
    pat = select_pattern(patternset, pattern, hit, at)
    traj = servo_trajectory(pat, rate_hz)
    meta = {"source": pat.source, "hit_time": pat.hit_time, "duration": pat.duration,
            "hit_position": pat.knot_positions[pat.hit_knot].tolist(),
            "hit_quaternion": pat.knot_quaternions[pat.hit_knot].tolist()}
    return write_trajectory(traj, path, fmt, rate_hz, meta)
