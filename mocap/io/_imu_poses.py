"""poses.csv against imu.csv: what the gyro and the accelerometer show about the poses' convention
and clock.

A tracker's quaternions read in the wrong order (``[x, y, z, w]``) or the wrong direction (world →
paddle), a tracker on its own clock seconds away from the IMU's, or an accelerometer with its sign
flipped (CoreMotion's −1 g on the up axis) all give well-formed files that the fusion can only
diverge on, blaming the IMU mount. The gyro sees each: the paddle's turn rates between consecutive
poses must match the gyro's (turned into the paddle frame by ``paddle.imu.quaternion``), and at rest
the accelerometer, turned into the world by the pose, must point up. Each check raises
:class:`mocap.base.InputError` naming the file and field.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.signal import correlate

from ..base import InputError, rotations
from ._plausible import rest_windows

POSE_RATE_CLEAR = 0.1
"""Relative disagreement (RMS of the difference over RMS of the gyro) between the paddle's turn rates
from poses.csv and from the gyro up to which the poses are taken as written."""
POSE_RATE_MATCH = 0.35
"""Largest relative disagreement of a convention or clock shift that explains the gyro (real poses as
written: 0.03–0.16); it must also disagree at most half as much as the poses as written."""
MOVING_RAD_S = 1.0
"""Pose intervals turning faster than this (rad/s) are compared."""
MOVING_MIN = 50
"""Fewest turning pose intervals needed before the poses are judged."""
_MOST_COMPARED = 20000
LAG_MAX_S = 0.5
"""Largest IMU–optical lag (s) the fusion corrects (a constant offset within ±0.5 s)."""
LAG_SEARCH_S = 10.0
"""Largest clock offset (s) looked for beyond :data:`LAG_MAX_S`."""
_GRID_S = 0.01
UP_MAX_DEG = 120.0
"""Largest median angle (deg) between the resting specific force in the world and up."""
REST_MIN_WINDOWS = 4
_CONVENTIONS = {
    "as [x, y, z, w] (vector first)": lambda q: q[:, [3, 0, 1, 2]],
    "conjugated (world → paddle)": lambda q: q * np.array([1.0, -1.0, -1.0, -1.0]),
    "as [x, y, z, w] and conjugated": lambda q: q[:, [3, 0, 1, 2]] * np.array([1.0, -1.0, -1.0, -1.0]),
}
"""Ways a tracker's quaternion can be misread, each mapping the file's columns (N, 4) to the
quaternion [w, x, y, z] it would then be."""


def check_poses_against_imu(imu, poses, rig, imu_path: Path, poses_path: Path) -> None:
    """InputError if poses.csv and imu.csv disagree in a way one slip explains.

    The paddle's body turn rate between consecutive poses (rad/s, paddle frame) is compared with the
    gyro (turned into the paddle frame by ``paddle.imu.quaternion``) at the interval's middle, over
    the intervals turning faster than :data:`MOVING_RAD_S`. Poses that disagree (relative RMS
    difference above :data:`POSE_RATE_CLEAR`) are refused when, within :data:`POSE_RATE_MATCH` and
    half as far off, their turn rates match the gyro's shifted by more than ±0.5 s (the streams are on
    two clocks: field ``t``), or read as ``[x, y, z, w]`` or conjugated (field ``qw,qx,qy,qz``).
    Poses that agree must also put the resting accelerometer pointing up (within
    :data:`UP_MAX_DEG`): else its sign is flipped (imu.csv, field ``ax,ay,az``). A disagreement no
    slip explains (a wrong IMU mount, say) is left to the fusion.

    Parameters
    ----------
    imu, poses : DataFrame
        imu.csv (``t`` s; ``gx,gy,gz`` rad/s and ``ax,ay,az`` m/s², sensor frame) and poses.csv
        (``t`` s, ``qw,qx,qy,qz`` paddle → world).
    rig : Rig
        ``paddle.imu_quaternion`` (sensor → paddle) and ``gravity`` (world, m/s²).
    imu_path, poses_path : Path
        The files, for the message.
    """
    tp, tg = poses["t"].to_numpy(), imu["t"].to_numpy()
    q = np.stack([poses[c].to_numpy() for c in ("qw", "qx", "qy", "qz")], axis=1)
    if len(tp) <= MOVING_MIN or len(tg) < 2:
        return
    dt, mid = np.diff(tp), 0.5 * (tp[1:] + tp[:-1])
    stated = _turn_rates(q, dt)
    speed = np.linalg.norm(stated, axis=1)                 # the same in every convention
    keep = (dt <= 1.5 * float(np.median(dt))) & (speed > MOVING_RAD_S)
    idx = np.flatnonzero(keep & (mid >= tg[0] + LAG_MAX_S) & (mid <= tg[-1] - LAG_MAX_S))
    if len(idx) < MOVING_MIN:
        return
    idx = idx[np.linspace(0, len(idx) - 1, min(len(idx), _MOST_COMPARED)).astype(int)]
    mount = rig.paddle.imu_quaternion
    gyro_at = lambda times: rotations.rotate(mount, np.stack(
        [np.interp(times, tg, imu[c].to_numpy()) for c in ("gx", "gy", "gz")], axis=1))
    mismatch = lambda w, g: float(np.sqrt(np.sum((w - g) ** 2) / max(np.sum(g * g), 1e-12)))
    own = mismatch(stated[idx], gyro_at(mid[idx]))
    if own > POSE_RATE_CLEAR:
        lag = _lag(tp, speed, tg, imu, keep)
        if abs(lag) > LAG_MAX_S:
            moved = np.flatnonzero(keep & (mid + lag >= tg[0]) & (mid + lag <= tg[-1]))
            if len(moved) >= MOVING_MIN:
                shifted = mismatch(stated[moved], gyro_at(mid[moved] + lag))
                if shifted < POSE_RATE_MATCH and shifted < 0.5 * own:
                    raise InputError(
                        f"the paddle turns as {imu_path.name}'s gyro says only {abs(lag):.2f} s "
                        f"{'later' if lag < 0 else 'earlier'} "
                        f"(turn rates {shifted:.0%} off, against {own:.0%} as written): the two files are on "
                        f"different clocks (the fusion corrects at most ±{LAG_MAX_S:g} s); put them on one "
                        f"clock, e.g. {'subtract' if lag < 0 else 'add'} {abs(lag):.3f} s {'from' if lag < 0 else 'to'} "
                        f"{poses_path.name} t",
                        file=poses_path, field="t")
        g = gyro_at(mid[idx] + (lag if abs(lag) <= LAG_MAX_S else 0.0))
        own = mismatch(stated[idx], g)
        fits = {name: mismatch(_turn_rates(convert(q), dt)[idx], g) for name, convert in _CONVENTIONS.items()}
        name = min(fits, key=fits.get)
        if fits[name] < POSE_RATE_MATCH and fits[name] < 0.5 * own:
            raise InputError(f"the quaternions turn as {imu_path.name}'s gyro does only when read {name} "
                             f"(turn rates {fits[name]:.0%} off, against {own:.0%} as written): they must be "
                             "[w, x, y, z] (scalar first), rotating paddle → world", file=poses_path,
                             field="qw,qx,qy,qz")
    if own <= POSE_RATE_MATCH:                  # the mount and the poses agree with the gyro
        _check_up(imu, tp, q, rig, imu_path, poses_path)


def _lag(tp, speed, tg, imu, keep) -> float:
    """The shift (s) of the gyro's time axis, within ±:data:`LAG_SEARCH_S`, that best lines up its
    magnitude with the poses' turn speed ``speed`` (rad/s, at the middles of the pose intervals
    ``tp``; ``keep``: the intervals to trust), by cross-correlation on a uniform grid."""
    mid = 0.5 * (tp[1:] + tp[:-1])
    grid_p = np.arange(mid[0], mid[-1], _GRID_S)
    grid_g = np.arange(tg[0], tg[-1], _GRID_S)
    if len(grid_p) < 2 or len(grid_g) < 2:
        return 0.0
    a = np.interp(grid_p, mid[keep | (speed <= MOVING_RAD_S)], speed[keep | (speed <= MOVING_RAD_S)])
    g = np.sqrt(sum(np.interp(grid_g, tg, imu[c].to_numpy()) ** 2 for c in ("gx", "gy", "gz")))
    c = correlate(g - g.mean(), a - a.mean(), mode="full", method="fft")
    lags = (np.arange(len(c)) - (len(a) - 1)) * _GRID_S + (grid_g[0] - grid_p[0])
    inside = np.abs(lags) <= LAG_SEARCH_S
    if not inside.any():
        return 0.0
    return float(lags[inside][np.argmax(c[inside])])


def _check_up(imu, tp, q, rig, imu_path: Path, poses_path: Path) -> None:
    """InputError if, at rest, the accelerometer turned into the world by the nearest pose points
    down rather than up: its sign is flipped."""
    tg = imu["t"].to_numpy()
    accel = tuple(imu[c].to_numpy() for c in ("ax", "ay", "az"))
    w, steady = rest_windows(tg, accel)
    k = np.flatnonzero(steady)
    if len(k) < REST_MIN_WINDOWS:
        return
    mean = np.stack([a[:len(steady) * w].reshape(-1, w)[k].mean(axis=1) for a in accel], axis=1)
    t_mid = tg[k * w + w // 2]
    near = np.clip(np.searchsorted(tp, t_mid), 1, len(tp) - 1)
    near -= (t_mid - tp[near - 1]) < (tp[near] - t_mid)
    close = np.abs(tp[near] - t_mid) <= 2.0 * float(np.median(np.diff(tp)))
    if close.sum() < REST_MIN_WINDOWS:
        return
    world = rotations.rotate(q[near[close]], rotations.rotate(rig.paddle.imu_quaternion, mean[close]))
    up = -np.asarray(rig.gravity, dtype=float) / np.linalg.norm(rig.gravity)
    cos = world @ up / np.maximum(np.linalg.norm(world, axis=1), 1e-12)
    angle = float(np.degrees(np.arccos(np.clip(np.median(cos), -1.0, 1.0))))
    if angle > UP_MAX_DEG:
        raise InputError(f"at rest the accelerometer, turned into the world by {poses_path.name}'s orientations "
                         f"(which match the gyro), points {angle:.0f}° away from up: its sign is flipped (some "
                         "devices, CoreMotion among them, report -1 g on the up axis); negate ax, ay, az: a "
                         "specific force reads +|g| on the axis pointing up", file=imu_path,
                         row=int(k[close][0] * w + 1), field="ax,ay,az")


def _turn_rates(q: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """Body turn rates (rad/s, body frame), shape (N-1, 3), between consecutive unit quaternions
    ``q`` [w, x, y, z] (N, 4) taken ``dt`` (N-1,) s apart (the short way round)."""
    step = rotations.multiply(rotations.conjugate(q[:-1]), q[1:])
    step = step * np.where(step[:, :1] < 0, -1.0, 1.0)
    return rotations.log(step) / dt[:, None]
