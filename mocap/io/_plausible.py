"""What a well-formed recording can still get wrong: its time unit, its declared rates, its clocks
and its length unit.

Each check raises :class:`mocap.base.InputError` naming the file and field: a stream sampled every
20 "seconds" against a 50 Hz nominal rate has its times in ms; a declared rate the samples do not
follow makes the frame grouping and the gap report nonsense; an IMU and an optical stream that
never overlap are on two clocks; a paddle hundreds of metres from the origin is in mm.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..base import InputError, rotations

RATE_FACTOR = 2.0
"""A stream's median sample interval may differ from its nominal period by up to this factor."""
MERGE_RATIO = 0.27
"""Rows closer than a quarter of the nominal period are grouped as one frame (``group_times``): a
stream whose median interval is below this fraction of a default period needs its rate given."""
MAX_POSITION_M = 50.0
"""Largest plausible median distance (m) of the paddle or a marker from the world origin."""
_TIME_UNITS = ((1e3, "milliseconds"), (1e6, "microseconds"), (1e9, "nanoseconds"))


def median_interval(t: np.ndarray) -> float | None:
    """Median interval (s) between the distinct times of ``t`` (s, shape (N,), non-decreasing);
    None with fewer than three distinct times."""
    d = np.diff(t)
    d = d[d > 0]
    return float(np.median(d)) if len(d) >= 2 else None


def check_rate(t: np.ndarray, nominal_hz: float, path: Path, session_path: Path, field: str,
               declared: bool = True, default_low: float = 0.0) -> None:
    """InputError unless the stream's times ``t`` (s, (N,)) follow ``nominal_hz`` (Hz).

    The median interval over the nominal period must lie within a factor :data:`RATE_FACTOR` of 1
    when the rate is ``declared``; a rate that is only a reader's default is held to the side where
    it matters, a ratio of at least ``default_low`` (e.g. :data:`MERGE_RATIO` where the default would
    merge frames). A ratio near 10³, 10⁶ or 10⁹ always names ``t`` in ``path`` (times in ms, µs,
    ns), any other mismatch ``field`` of ``session_path``.
    """
    median = median_interval(t)
    if median is None:
        return
    low, high = (1.0 / RATE_FACTOR, RATE_FACTOR) if declared else (default_low, np.inf)
    ratio = median * nominal_hz
    for k, unit in _TIME_UNITS:
        if k / 3.0 <= ratio <= 3.0 * k:
            raise InputError(f"times look like {unit}: the median sample interval is {median:.4g} against "
                             f"a nominal period of {1.0 / nominal_hz:.4g} s ({field} = {nominal_hz:g} Hz); "
                             "times must be seconds", file=path, field="t")
    if low <= ratio <= high:
        return
    said = f"{nominal_hz:g} Hz" if declared else f"not given (default {nominal_hz:g} Hz)"
    raise InputError(f"{said}, but {path.name} has a sample every {median:.4g} s ({1.0 / median:.4g} Hz): "
                     "give the rate the stream was recorded at", file=session_path, field=field)


def check_overlap(streams: dict, files: dict, reference: str, other: str) -> None:
    """InputError if stream ``other`` (role) shares no time with stream ``reference`` (role, the
    paddle's: ``imu``, else the optical stream): the spec puts every stream on one common clock."""
    t_ref, t_other = streams[reference]["t"].to_numpy(), streams[other]["t"].to_numpy()
    if not len(t_ref) or not len(t_other):
        return
    a, b = (float(t_ref[0]), float(t_ref[-1])), (float(np.min(t_other)), float(np.max(t_other)))
    if a[0] <= b[1] and b[0] <= a[1]:
        return
    raise InputError(f"t = {b[0]:.6g} … {b[1]:.6g} s never overlaps {files[reference].name}'s t = {a[0]:.6g} … "
                     f"{a[1]:.6g} s: all streams must be on one common clock (seconds)",
                     file=files[other], field="t")


def check_positions(frame, path: Path, columns: tuple) -> None:
    """InputError if the median distance of the positions ``columns`` (m, world) from the origin
    exceeds :data:`MAX_POSITION_M` (missing rows, NaN, ignored)."""
    x, y, z = (frame[c].to_numpy() for c in columns)
    r = np.sqrt(x * x + y * y + z * z)
    r = r[np.isfinite(r)]
    if not len(r):
        return
    median = float(np.median(r))
    if median > MAX_POSITION_M:
        hint = " (looks like mm: positions must be metres)" if median > 100.0 else ""
        raise InputError(f"the median distance from the world origin is {median:.4g} m{hint}",
                         file=path, field=",".join(columns))


POSE_RATE_CLEAR = 0.1
"""Relative disagreement (RMS of the difference over RMS of the gyro) between the paddle's turn rates
from poses.csv and from the gyro up to which the poses' quaternions are taken as written."""
POSE_RATE_MATCH = 0.35
"""Largest relative disagreement of another convention that explains the gyro (real poses as written:
0.03–0.16); it must also disagree at most half as much as the quaternions as written."""
MOVING_RAD_S = 1.0
"""Pose intervals turning faster than this (rad/s) are compared."""
MOVING_MIN = 50
"""Fewest turning pose intervals needed before the quaternion convention is judged."""
_MOST_COMPARED = 20000
LAG_MAX_S = 0.5
"""Largest IMU–optical lag (s) searched for (the fusion corrects a constant offset within ±0.5 s)."""
_CONVENTIONS = {
    "as [x, y, z, w] (vector first)": lambda q: q[:, [3, 0, 1, 2]],
    "conjugated (world → paddle)": lambda q: q * np.array([1.0, -1.0, -1.0, -1.0]),
    "as [x, y, z, w] and conjugated": lambda q: q[:, [3, 0, 1, 2]] * np.array([1.0, -1.0, -1.0, -1.0]),
}
"""Ways a tracker's quaternion can be misread, each mapping the file's columns (N, 4) to the
quaternion [w, x, y, z] it would then be."""


def check_pose_convention(imu, poses, mount_q: np.ndarray, imu_path: Path, poses_path: Path) -> None:
    """InputError if poses.csv's quaternions turn the way the gyro does only in another convention.

    The paddle's body turn rate between consecutive poses (rad/s, paddle frame) is compared with
    the gyro (imu.csv, rotated into the paddle frame by ``paddle.imu.quaternion``) at the interval's
    middle, over the intervals turning faster than :data:`MOVING_RAD_S`. If the file's quaternions
    disagree (relative RMS difference above :data:`POSE_RATE_CLEAR`; then after the best IMU–optical
    lag within ±0.5 s) and the same columns read as ``[x, y, z, w]`` or conjugated agree (below
    :data:`POSE_RATE_MATCH` and half as far off), the quaternions are in that convention: an error
    naming the columns.
    A disagreement no convention explains (a wrong IMU mount, say) is left to the fusion.

    Parameters
    ----------
    imu, poses : DataFrame
        imu.csv (``t`` s, ``gx,gy,gz`` rad/s, sensor frame) and poses.csv (``t`` s, ``qw..qz``).
    mount_q : ndarray, shape (4,)
        ``paddle.imu.quaternion`` [w, x, y, z], sensor → paddle.
    imu_path, poses_path : Path
        The files, for the message.
    """
    tp = poses["t"].to_numpy()
    q = np.stack([poses[c].to_numpy() for c in ("qw", "qx", "qy", "qz")], axis=1)
    dt = np.diff(tp)
    if len(dt) < MOVING_MIN:
        return
    stated = _turn_rates(q, dt)
    keep = (dt > 0) & (dt <= 1.5 * float(np.median(dt))) & (np.linalg.norm(stated, axis=1) > MOVING_RAD_S)
    tg = imu["t"].to_numpy()
    mid = 0.5 * (tp[1:] + tp[:-1])
    keep &= (mid >= tg[0] + LAG_MAX_S) & (mid <= tg[-1] - LAG_MAX_S)
    idx = np.flatnonzero(keep)
    if len(idx) < MOVING_MIN:
        return
    idx = idx[np.linspace(0, len(idx) - 1, min(len(idx), _MOST_COMPARED)).astype(int)]
    gyro_at = lambda lag: rotations.rotate(mount_q, np.stack(
        [np.interp(mid[idx] + lag, tg, imu[c].to_numpy()) for c in ("gx", "gy", "gz")], axis=1))
    mismatch = lambda w, g: float(np.sqrt(np.sum((w - g) ** 2) / max(np.sum(g * g), 1e-12)))
    if mismatch(stated[idx], gyro_at(0.0)) <= POSE_RATE_CLEAR:
        return
    speed = np.linalg.norm(stated[idx], axis=1)        # the same in every convention
    off = lambda s: float(np.median(np.abs(np.linalg.norm(gyro_at(s), axis=1) - speed)))
    lag = min(np.linspace(-LAG_MAX_S, LAG_MAX_S, 51), key=off)
    lag = min(lag + np.linspace(-0.02, 0.02, 17), key=off)
    g = gyro_at(lag)
    own = mismatch(stated[idx], g)
    fits = {name: mismatch(_turn_rates(convert(q), dt)[idx], g) for name, convert in _CONVENTIONS.items()}
    name = min(fits, key=fits.get)
    if fits[name] < POSE_RATE_MATCH and fits[name] < 0.5 * own:
        raise InputError(f"the quaternions turn as {imu_path.name}'s gyro does only when read {name} "
                         f"(turn rates {fits[name]:.0%} off, against {own:.0%} as written): they must be "
                         "[w, x, y, z] (scalar first), rotating paddle → world", file=poses_path,
                         field="qw,qx,qy,qz")


def _turn_rates(q: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """Body turn rates (rad/s, body frame), shape (N-1, 3), between consecutive unit quaternions
    ``q`` [w, x, y, z] (N, 4) taken ``dt`` (N-1,) s apart (the short way round)."""
    step = rotations.multiply(rotations.conjugate(q[:-1]), q[1:])
    step = step * np.where(step[:, :1] < 0, -1.0, 1.0)
    return rotations.log(step) / dt[:, None]
