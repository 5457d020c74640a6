"""The validating reader behind :meth:`mocap.io.Recording.load` (recording format v1).

Everything a recording folder holds is checked where it is read, and the first problem raises
:class:`mocap.base.InputError` naming the file, the 1-based data row (the CSV header is row 0)
and the field. The folder is only read, never written; files named in ``session.json`` must be
plain file names inside the folder (no path separators, no ``..``, no symbolic link out of it).

Reading is single-pass: each CSV is parsed once by pandas with explicit ``float64`` dtypes (the
``camera`` column as a category), and the checks work column by column on views of the parsed
arrays, so no second full copy of a stream is made. Only when parsing fails is the offending file
parsed a second time, as text, to find the row and field of the bad value.

Frame images are read lazily, one at a time, with :func:`read_frame`.
"""
from __future__ import annotations

import json
import os
import re
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from ..base import InputError
from ._jsonio import read_json_object
from ._ball import ROLE_FORMS, read_ball
from ._pixels import check_pixel_stream
from ._hints import not_a_recording_hint
from ._imu_poses import check_poses_against_imu
from ._plausible import MERGE_RATIO, check_overlap, check_positions, check_rate, rest_windows
from ._recording import OPTICAL_ROLES, STREAM_COLUMNS, Recording
from ._rig import Rig
from ._csv import (all_or_none_empty, first_true, read_csv, require_finite, require_increasing, require_integers,
                   require_no_origin_placeholder, require_unit_quaternions)

SESSION_FILE = "session.json"
SCHEMA_PATH = Path(__file__).resolve().parent / "schemas" / "session.schema.json"
"""JSON Schema (draft 2020-12) of session.json, shipped as package data."""
FORMAT_NAME = "strokelab-recording"
FORMAT_VERSION = 1
BALL_ROLES = tuple(ROLE_FORMS)
"""The ball stream's roles: ``ball`` (ball.csv, 3-D points), ``ball2d`` (ball2d.csv, pixels per camera)."""
GRAVITY_RANGE = (9.5, 10.1)
"""Accepted ``|gravity|`` (m/s²): Earth's gravity; anything else is a unit slip."""
GRAVITY_TILT_DEG = 15.0
"""Largest accepted angle (degrees) between ``gravity`` and the world's -z axis: the world frame is
z up (a table a little off level tilts it by a degree or two; a y-up tracker's world by 90)."""
GYRO_DEFAULT_LIMIT = np.deg2rad(4000.0)
"""Largest plausible gyro reading (rad/s) when session.json declares no ``gyro_range_dps``."""
RANGE_MARGIN = 1.1
"""A reading may exceed the declared full-scale range by this factor (clipping, rounding)."""
REST_MIN_S = 1.0
"""Least total rest (s) before the resting-sensor plausibility tests are applied."""
REST_GYRO_MAX = 0.5
"""Largest plausible median gyro magnitude at rest (rad/s, ≈ 29 °/s)."""
REST_ACCEL_TOLERANCE = 0.2
"""Largest relative deviation of the resting accelerometer magnitude from ``|gravity|``."""
ACCEL_MEDIAN_MIN = 0.35
"""Smallest plausible median ``|a| / |gravity|`` over a whole IMU stream."""

_NAN_OK = {"markers": ("u", "v"), "markers3d": ("x", "y", "z")}
"""Columns that may be empty, per role (each with its own rule)."""
_MISSING = {"poses": " (a sample without a pose has no row: leave the row out)",
            "imu": " (a sample the IMU did not deliver has no row: leave the row out)"}
"""What to write instead of an empty cell, per role where none is allowed."""
_INTEGER_COLUMNS = {"markers3d": ("marker",), "strokes": ("stroke",)}
_OWN_COLUMNS = {"imu": ("t",)}
_ROW_MAJOR = {"imu": (("gx", "gy", "gz"), ("ax", "ay", "az"))}
"""imu.csv is stored as the fusion reads it (``t`` (N,), gyro and accelerometer (N, 3) each,
C-contiguous: :func:`mocap.io.stream_arrays` hands them out without a copy, 84 MB an hour)."""
_FRAME_TIMES = "times.csv"
_FRAME_COLUMNS = ["index", "t"]


# --------------------------------------------------------------------------------------------
# entry points

def read_recording(path: str | Path, skip=()) -> Recording:
    """Read and validate a v1 recording folder.

    Parameters
    ----------
    path : str or Path
        The recording folder (or its ``session.json``).
    skip : iterable of str
        Stream roles not to read (nor validate), e.g. ``("truth", "strokes")`` for a stage that never
        uses them; they are absent from ``streams``.

    Returns
    -------
    Recording
        ``session`` as read (unknown keys kept), the parsed ``rig``, one DataFrame per present
        stream (v1 columns in spec order; float64 SI values, ``markers.camera`` categorical,
        ``markers3d.marker`` and ``strokes.stroke`` int64), ``frames`` (camera → ``index, t``
        DataFrame of ``frames/<camera>/times.csv``) and ``path``.

    Raises
    ------
    InputError
        On the first problem found, naming file, row and field.
    """
    folder = Path(path)
    if folder.name == SESSION_FILE and folder.is_file():
        folder = folder.parent
    if not folder.is_dir():
        raise InputError("recording folder not found" if not folder.exists() else
                         "is not a folder" + not_a_recording_hint(folder), file=folder)
    session_path = folder / SESSION_FILE
    _inside(folder, session_path, session_path, "")
    session = read_session(session_path)
    files = _check_files(session, folder, session_path)
    has_frames = (folder / "frames").exists()
    rig = _check_rig(session, files, has_frames, session_path)

    streams = {}
    for role in STREAM_COLUMNS:
        if role in files and role not in skip:
            streams[role] = read_stream(files[role], role, rig, session)
    optical = next((r for r in OPTICAL_ROLES if r in streams), None)
    reference = "imu" if "imu" in streams else optical          # the paddle's clock
    for role in (optical,) + BALL_ROLES:
        if role in streams and reference in streams and role != reference:
            check_overlap(streams, files, reference, role)
    if "imu" in streams and "poses" in streams:
        check_poses_against_imu(streams["imu"], streams["poses"], rig, files["imu"], files["poses"])
    frames = read_frame_index(folder, rig) if has_frames else {}
    return Recording(session=session, rig=rig, streams=streams, frames=frames, path=folder)


def read_session(path: Path) -> dict:
    """Parse ``session.json`` into a dict; InputError if missing, not JSON or not an object."""
    return read_json_object(path, missing="missing file (every recording needs a session.json)"
                            + not_a_recording_hint(path.parent))


def session_schema() -> dict:
    """The JSON Schema of ``session.json`` (draft 2020-12) as a dict."""
    return json.loads(SCHEMA_PATH.read_text(encoding="utf-8"))


def read_frame(rec: Recording, camera: str, index: int) -> np.ndarray:
    """Read one raw IR frame, checking it is 8-bit grayscale of the camera's size.

    Parameters
    ----------
    rec : Recording
        A recording read from a folder (``rec.path`` set).
    camera : str
        Camera name (one of ``rec.rig.camera_names``, with a ``frames/<camera>/`` folder).
    index : int
        Frame index, as listed in ``frames/<camera>/times.csv``.

    Returns
    -------
    ndarray, shape (height, width), uint8
        The image, rows top → bottom (OpenCV pixel convention).
    """
    if camera not in rec.frames:
        raise InputError(f"no raw frames for camera {camera!r}", file=_frames_folder(rec), field="camera")
    times = rec.frames[camera]
    path = rec.frame_path(camera, index)
    if not np.any(times["index"].to_numpy() == int(index)):
        raise InputError(f"frame index {int(index)} is not listed in times.csv", file=path)
    if not path.is_file():
        raise InputError("missing frame image", file=path)
    _inside(rec.path, path, path, "")
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise InputError("not a readable image", file=path)
    cam = rec.rig.camera(camera)
    if image.dtype != np.uint8:
        raise InputError(f"must be 8-bit grayscale, got dtype {image.dtype}", file=path)
    if image.ndim != 2:
        raise InputError(f"must be 8-bit grayscale (one channel), got shape {image.shape}", file=path)
    if image.shape != (cam.height, cam.width):
        raise InputError(f"size {image.shape[1]}x{image.shape[0]} does not match camera "
                         f"{camera!r} ({cam.width}x{cam.height})", file=path)
    return image


# --------------------------------------------------------------------------------------------
# session.json

def _plain_name_problem(name) -> str | None:
    if not isinstance(name, str) or not name:
        return "must be a non-empty file name"
    if "/" in name or "\\" in name or os.sep in name or (os.altsep and os.altsep in name):
        return f"{name!r} is not a plain file name (path separators are not allowed)"
    if name == "." or ".." in name:
        return f"{name!r} is not a plain file name ('..' is not allowed)"
    if os.path.isabs(name) or re.match(r"^[A-Za-z]:", name) or "\x00" in name:
        return f"{name!r} is not a plain file name (absolute paths are not allowed)"
    return None


def _inside(folder: Path, path: Path, source: Path, field: str) -> None:
    """InputError if ``path`` (a symbolic link) resolves outside ``folder``."""
    if path.is_symlink():
        target = path.resolve()
        root = folder.resolve()
        if target != root and root not in target.parents:
            raise InputError("is a symbolic link out of the recording folder (not followed)",
                             file=source if field else path, field=field or None)


def _check_files(session: dict, folder: Path, source: Path) -> dict:
    """Check ``format``, ``version`` and ``files``; return role → Path of the known roles."""
    for key in ("format", "version", "files"):
        if key not in session:
            raise InputError("missing required key", file=source, field=key)
    if session["format"] != FORMAT_NAME:
        raise InputError(f"must be {FORMAT_NAME!r}, got {session['format']!r}", file=source, field="format")
    version = session["version"]
    if isinstance(version, str) and version.strip() == str(FORMAT_VERSION):
        raise InputError(f"must be the number {FORMAT_VERSION}, not the string {version!r}", file=source,
                         field="version")
    if isinstance(version, bool) or not isinstance(version, (int, float)) or version != FORMAT_VERSION:
        raise InputError(f"unsupported version {version!r} (this reader reads version {FORMAT_VERSION})",
                         file=source, field="version")
    entries = session["files"]
    if not isinstance(entries, dict):
        raise InputError("must be an object mapping stream roles to file names", file=source, field="files")
    paths = {}
    for role, name in entries.items():
        problem = _plain_name_problem(name)
        if problem:
            raise InputError(problem, file=source, field=f"files.{role}")
        if role not in STREAM_COLUMNS:
            continue  # unknown roles are a rig's own metadata: ignored, never read
        path = folder / name
        _inside(folder, path, source, f"files.{role}")
        if not path.exists():
            raise InputError(f"names {name!r}, which is missing", file=source, field=f"files.{role}")
        if not path.is_file():
            raise InputError(f"names {name!r}, which is not a file", file=source, field=f"files.{role}")
        paths[role] = path
    optical = [r for r in OPTICAL_ROLES if r in paths]
    if len(optical) > 1:
        raise InputError(f"at most one optical stream is allowed, got {', '.join(optical)}",
                         file=source, field="files")
    if "imu" not in paths and not optical:
        balls = " (a ball stream alone is not a recording)" if any(r in paths for r in BALL_ROLES) else ""
        raise InputError(f"needs an imu stream, an optical stream (markers, markers3d, poses) or both{balls}",
                         file=source, field="files")
    return paths


def _check_rig(session: dict, files: dict, has_frames: bool, source: Path) -> Rig:
    """Parse the rig and check the parts the present streams require."""
    rig = Rig.from_session(session, source=source)
    g = float(np.linalg.norm(rig.gravity))
    if not GRAVITY_RANGE[0] <= g <= GRAVITY_RANGE[1]:
        raise InputError(f"|gravity| = {g:.4g} m/s² is not Earth's gravity (must be m/s², e.g. "
                         "[0, 0, -9.81])", file=source, field="gravity")
    tilt = float(np.degrees(np.arccos(np.clip(-rig.gravity[2] / g, -1.0, 1.0))))
    if tilt > GRAVITY_TILT_DEG:
        fix = (f"gravity points down: write [0, 0, {-g:.4g}]" if tilt > 180.0 - GRAVITY_TILT_DEG else
               "rotate a y-up tracker's data into a z-up frame")
        raise InputError(f"{np.round(rig.gravity, 4).tolist()} points {tilt:.0f} deg away from -z: the world frame "
                         f"is z up ({fix})", file=source, field="gravity")
    paddle = session.get("paddle")
    if "imu" in files:
        imu = session.get("imu")
        if not isinstance(imu, dict) or "rate_hz" not in imu:
            raise InputError("required with an imu stream", file=source, field="imu.rate_hz")
        mount = paddle.get("imu") if isinstance(paddle, dict) else None
        if not isinstance(mount, dict):
            raise InputError("required with an imu stream", file=source, field="paddle.imu")
        for key in ("position", "quaternion"):
            if key not in mount:
                raise InputError("required with an imu stream", file=source, field=f"paddle.imu.{key}")
    if "markers" in files or "markers3d" in files:
        if not isinstance(paddle, dict) or not paddle.get("markers"):
            raise InputError("required with markers.csv or markers3d.csv", file=source, field="paddle.markers")
        rig.paddle.check_geometry(source)
    if "markers" in files or has_frames or "ball2d" in files:
        if len(rig.cameras) < 2:
            why = "markers.csv" if "markers" in files else "frames/" if has_frames else "ball2d.csv"
            raise InputError(f"two or more cameras are required with {why}, got {len(rig.cameras)}",
                             file=source, field="cameras")
    return rig


# --------------------------------------------------------------------------------------------
# CSV parsing

def read_stream(path: Path, role: str, rig: Rig, session: dict) -> pd.DataFrame:
    """Read and validate one stream file of the given role (``imu``, ``markers``, ...)."""
    if role in BALL_ROLES:
        return read_ball(path, rig, form=ROLE_FORMS[role], session=session)
    columns = STREAM_COLUMNS[role]
    frame = read_csv(path, columns, categorical=("camera",) if role == "markers" else (),
                     separate=_INTEGER_COLUMNS.get(role, ()) + _OWN_COLUMNS.get(role, ()),
                     row_major=_ROW_MAJOR.get(role, ()))
    if role in OPTICAL_ROLES and len(frame) == 0:
        raise InputError("has no rows (a camera frame that saw nothing is a row too): leave an optical stream "
                         "without samples out of session.json files", file=path)
    nan_ok = _NAN_OK.get(role, ())
    require_finite(frame, path, [c for c in columns if c not in nan_ok and c != "camera"], _MISSING.get(role, ""))
    for col in _INTEGER_COLUMNS.get(role, ()):
        high = len(rig.paddle.markers) if col == "marker" else None
        require_integers(frame, path, col, low=0 if col == "marker" else None, high=high)
    check = _CHECKS[role]
    check(frame, path, rig, session)
    for col in _INTEGER_COLUMNS.get(role, ()):
        frame[col] = frame[col].astype(np.int64)
    return frame


def _check_imu(frame, path, rig, session):
    t = frame["t"].to_numpy()
    require_increasing(t, path)
    if len(t) < 2:
        raise InputError(f"needs at least 2 samples, got {len(t)}", file=path)
    check_rate(t, rig.imu.rate_hz, path, path.parent / SESSION_FILE, "imu.rate_hz")
    declared = session.get("imu", {}).get("gyro_range_dps")
    limit = rig.imu.gyro_range * RANGE_MARGIN if declared is not None else GYRO_DEFAULT_LIMIT
    for col in ("gx", "gy", "gz"):
        a = frame[col].to_numpy()
        if (i := first_true(np.abs(a) > limit)) is not None:
            raise InputError(f"{a[i]:.5g} exceeds the gyro range ±{limit:.4g} rad/s "
                             f"(±{np.rad2deg(limit):.0f} °/s): is the gyro in deg/s? It must be rad/s",
                             file=path, row=i + 1, field=col)
    if session.get("imu", {}).get("accel_range_g") is not None:
        limit = rig.imu.accel_range * RANGE_MARGIN
        for col in ("ax", "ay", "az"):
            a = frame[col].to_numpy()
            if (i := first_true(np.abs(a) > limit)) is not None:
                raise InputError(f"{a[i]:.5g} exceeds the accelerometer range ±{limit:.4g} m/s²",
                                 file=path, row=i + 1, field=col)
    _check_imu_at_rest(frame, path, rig)


def _check_imu_at_rest(frame, path, rig):
    """Unit plausibility from a resting sensor: |a| ≈ |gravity| (m/s², not g), small gyro (rad/s).

    Rest = non-overlapping windows of ``REST_WINDOW_S`` in which every accelerometer axis varies by
    less than ``REST_ACCEL_STD``. Works on window statistics, so temporaries stay a column or two.
    """
    g = float(np.linalg.norm(rig.gravity))
    ax, ay, az = (frame[c].to_numpy() for c in ("ax", "ay", "az"))
    a_norm = np.sqrt(ax * ax + ay * ay + az * az)
    median = float(np.median(a_norm))
    t = frame["t"].to_numpy()
    w, steady = rest_windows(t, (ax, ay, az))
    m = len(steady)
    windows = lambda a: a[:m * w].reshape(m, w)
    rest = m > 0 and steady.sum() * w * float(t[-1] - t[0]) / (len(t) - 1) >= REST_MIN_S
    rest_a = float(np.median(windows(a_norm)[steady].mean(axis=1))) if rest else None
    del a_norm
    if median < ACCEL_MEDIAN_MIN * g:
        raise InputError(f"median accelerometer magnitude {median:.3g} m/s² is far below |gravity| = "
                         f"{g:.3g} m/s²{_low_accel_hint(median, rest_a)}", file=path, field="ax,ay,az")
    if not rest:
        return
    first = int(np.flatnonzero(steady)[0]) * w + 1
    if abs(rest_a - g) > REST_ACCEL_TOLERANCE * g:
        raise InputError(f"resting accelerometer magnitude {rest_a:.3g} m/s² differs from |gravity| = "
                         f"{g:.3g} m/s²{_low_accel_hint(rest_a, rest_a)}", file=path, row=first, field="ax,ay,az")
    gyro = [windows(frame[c].to_numpy())[steady] for c in ("gx", "gy", "gz")]
    rest_w = float(np.median(np.sqrt(gyro[0] ** 2 + gyro[1] ** 2 + gyro[2] ** 2)))
    if rest_w > REST_GYRO_MAX:
        raise InputError(f"resting gyro magnitude {rest_w:.3g} rad/s is implausible for a sensor at rest "
                         "(is the gyro in deg/s? It must be rad/s)", file=path, row=first, field="gx,gy,gz")


def _low_accel_hint(median: float, rest_a: float | None) -> str:
    """What a low accelerometer magnitude (m/s²: the stream's ``median``, ``rest_a`` at rest or None
    without rest) looks like: readings in g (|a| ≈ 1 at rest), or acceleration with gravity taken out
    (a phone's or watch's "user" / "linear" acceleration: ≈ 0 at rest)."""
    in_g = " (looks like g: it must be m/s²)"
    no_gravity = (" (looks like acceleration without gravity, a device's 'user' or 'linear' acceleration: "
                  "it must be specific force, gravity included, m/s²)")
    if rest_a is not None:
        return in_g if 0.5 <= rest_a < 2.0 else no_gravity if rest_a < 0.5 else ""
    return " (looks like g, or like acceleration without gravity: it must be specific force in m/s²)" \
        if 0.5 < median < 2.5 else ""


def _check_markers(frame, path, rig, session):
    check_pixel_stream(frame, path, rig, session, what="blob")


def _optical_rate(t, path, rig, session, grouped: bool) -> None:
    """markers3d.csv / poses.csv against ``optical.rate_hz``; without one only where the default
    rate would merge frames (``grouped`` rows: markers3d.csv) or the times are not seconds."""
    declared = isinstance(session.get("optical"), dict) and "rate_hz" in session["optical"]
    check_rate(t, rig.optical_rate_hz, path, path.parent / SESSION_FILE, "optical.rate_hz",
               declared=declared, default_low=MERGE_RATIO if grouped else 0.0)


def _check_markers3d(frame, path, rig, session):
    t = frame["t"].to_numpy()
    require_increasing(t, path, strict=False)
    _optical_rate(t, path, rig, session, grouped=True)
    check_positions(frame, path, ("x", "y", "z"))
    all_or_none_empty(frame, path, ("x", "y", "z"))
    require_no_origin_placeholder(frame, path, ("x", "y", "z"), "A missing marker has no row, or x,y,z empty",
                                  by="marker")
    marker = frame["marker"].to_numpy()
    if len(t) > 1:
        # rows of one time may list the markers in any order: compare within sorted groups
        order = np.lexsort((marker, t))
        dup = (np.diff(t[order]) == 0) & (np.diff(marker[order]) == 0)
        if (i := first_true(dup)) is not None:
            row = int(max(order[i], order[i + 1])) + 1
            raise InputError(f"duplicate row for marker {int(marker[order[i]])} at t = {float(t[order[i]])!r}",
                             file=path, row=row, field="marker")


def _check_poses(frame, path, rig, session):
    require_increasing(frame["t"].to_numpy(), path)
    require_unit_quaternions(frame, path)
    _optical_rate(frame["t"].to_numpy(), path, rig, session, grouped=False)
    check_positions(frame, path, ("px", "py", "pz"))
    require_no_origin_placeholder(frame, path, ("px", "py", "pz"), "A sample without a pose has no row")


def _check_truth(frame, path, rig, session):
    require_increasing(frame["t"].to_numpy(), path)
    require_unit_quaternions(frame, path)


def _check_strokes(frame, path, rig, session):
    t0 = frame["t_start"].to_numpy()
    t1 = frame["t_end"].to_numpy()
    if (i := first_true(t1 <= t0)) is not None:
        raise InputError(f"t_end {float(t1[i])!r} is not after t_start {float(t0[i])!r}", file=path, row=i + 1, field="t_end")
    if len(t0) > 1 and (i := first_true(np.diff(t0) <= 0)) is not None:
        raise InputError(f"strokes must be listed in time order: t_start {float(t0[i + 1])!r} after {float(t0[i])!r}",
                         file=path, row=i + 2, field="t_start")
    ids = frame["stroke"].to_numpy()
    order = np.argsort(ids, kind="stable")
    if len(ids) > 1 and (i := first_true(np.diff(ids[order]) == 0)) is not None:
        raise InputError(f"duplicate stroke id {int(ids[order[i]])}", file=path,
                         row=int(max(order[i], order[i + 1])) + 1, field="stroke")


_CHECKS = {"imu": _check_imu, "markers": _check_markers, "markers3d": _check_markers3d,
           "poses": _check_poses, "truth": _check_truth, "strokes": _check_strokes}


# --------------------------------------------------------------------------------------------
# frames/

def _frames_folder(rec: Recording) -> Path:
    return (rec.path or Path(".")) / "frames"


def read_frame_index(folder: Path, rig: Rig) -> dict:
    """Validate ``frames/`` and read each camera's ``times.csv`` (``index`` int64, ``t`` float64)."""
    root = folder / "frames"
    _inside(folder, root, root, "")
    if not root.is_dir():
        raise InputError("must be a folder of frames/<camera>/", file=root)
    known = rig.camera_names
    frames = {}
    for entry in sorted(os.scandir(root), key=lambda e: e.name):
        path = Path(entry.path)
        if entry.name.startswith("."):
            continue
        if not entry.is_dir(follow_symlinks=False):
            if entry.is_symlink():
                raise InputError("is a symbolic link (not followed)", file=path)
            raise InputError("unexpected file (frames/ holds one folder per camera)", file=path)
        if entry.name not in known:
            raise InputError(f"unknown camera {entry.name!r} (session.json cameras: {', '.join(known)})",
                             file=path, field="camera")
        times_path = path / _FRAME_TIMES
        if not times_path.is_file():
            raise InputError("missing file", file=times_path)
        times = read_csv(times_path, _FRAME_COLUMNS, separate=("index",))
        require_finite(times, times_path, _FRAME_COLUMNS)
        require_integers(times, times_path, "index", low=0)
        index = times["index"].to_numpy()
        if len(index) > 1 and (i := first_true(np.diff(index) <= 0)) is not None:
            raise InputError(f"frame index {int(index[i + 1])} is not after {int(index[i])}",
                             file=times_path, row=i + 2, field="index")
        require_increasing(times["t"].to_numpy(), times_path)
        times["index"] = times["index"].astype(np.int64)
        present = {n for n in os.listdir(path) if n.endswith(".png")}
        names = [f"{int(k):06d}.png" for k in times["index"].to_numpy()]
        missing = [k for k, n in enumerate(names) if n not in present]
        if missing:
            raise InputError(f"frame image {names[missing[0]]} is missing", file=times_path,
                             row=missing[0] + 1, field="index")
        frames[entry.name] = times
    return frames
