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

from ..base import InputError

RATE_FACTOR = 2.0
"""A stream's median sample interval may differ from its nominal period by up to this factor."""
MERGE_RATIO = 0.27
"""Rows closer than a quarter of the nominal period are grouped as one frame (``group_times``): a
stream whose median interval is below this fraction of a default period needs its rate given."""
MAX_POSITION_M = 50.0
"""Largest plausible median distance (m) of the paddle or a marker from the world origin."""
REST_WINDOW_S = 0.25
"""Window (s) over which the accelerometer must be steady for a sample to count as rest."""
REST_ACCEL_STD = 0.2
"""Largest per-axis standard deviation (m/s²) of the accelerometer in a rest window."""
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
        unit = "mm" if median > 5000.0 else "mm or cm"       # in cm the paddle would be over 50 m away
        hint = f" (looks like {unit}: positions must be metres)" if median > 100.0 else ""
        raise InputError(f"the median distance from the world origin is {median:.4g} m{hint}",
                         file=path, field=",".join(columns))


def rest_windows(t: np.ndarray, accel: tuple) -> tuple:
    """The IMU's rest windows: ``(w, steady)`` with ``w`` samples per window (non-overlapping, from the
    first sample, about :data:`REST_WINDOW_S` long) and ``steady`` (M,) bool, True where no
    accelerometer axis of ``accel`` (three (N,) arrays, m/s²) varies by :data:`REST_ACCEL_STD` or more
    (``t`` (N,) s)."""
    dt = float((t[-1] - t[0]) / (len(t) - 1)) if len(t) > 1 else 0.0
    w = max(5, int(round(REST_WINDOW_S / dt))) if dt > 0 else 5
    m = len(t) // w
    steady = np.ones(m, dtype=bool)
    for a in accel:
        steady &= a[:m * w].reshape(m, w).std(axis=1) < REST_ACCEL_STD
    return w, steady
