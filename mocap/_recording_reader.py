"""The validating reader behind :meth:`mocap.recording.Recording.load` (recording format v1).

Everything a recording folder holds is checked where it is read, and the first problem raises
:class:`mocap.errors.InputError` naming the file, the 1-based data row (the CSV header is row 0)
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

import numpy as np
import pandas as pd

from .errors import InputError
from .recording import STREAM_COLUMNS, Recording
from .rig import Rig

SESSION_FILE = "session.json"
SCHEMA_PATH = Path(__file__).resolve().parent / "schemas" / "session.schema.json"
"""JSON Schema (draft 2020-12) of session.json, shipped as package data."""
FORMAT_NAME = "strokelab-recording"
FORMAT_VERSION = 1
OPTICAL_ROLES = ("markers", "markers3d", "poses")
QUATERNION_TOLERANCE = 1e-3
"""Largest accepted ``| |q| - 1 |`` of a quaternion in poses.csv / truth.csv."""
GRAVITY_RANGE = (9.5, 10.1)
"""Accepted ``|gravity|`` (m/s²): Earth's gravity; anything else is a unit slip."""
GYRO_DEFAULT_LIMIT = np.deg2rad(4000.0)
"""Largest plausible gyro reading (rad/s) when session.json declares no ``gyro_range_dps``."""
RANGE_MARGIN = 1.1
"""A reading may exceed the declared full-scale range by this factor (clipping, rounding)."""
REST_WINDOW_S = 0.25
"""Window (s) over which the accelerometer must be steady for a sample to count as rest."""
REST_ACCEL_STD = 0.2
"""Largest per-axis standard deviation (m/s²) of the accelerometer in a rest window."""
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
_INTEGER_COLUMNS = {"markers3d": ("marker",), "strokes": ("stroke",)}
_FRAME_TIMES = "times.csv"
_FRAME_COLUMNS = ["index", "t"]


# --------------------------------------------------------------------------------------------
# entry points

def read_recording(path: str | Path) -> Recording:
    """Read and validate a v1 recording folder.

    Parameters
    ----------
    path : str or Path
        The recording folder (or its ``session.json``).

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
        raise InputError("recording folder not found" if not folder.exists() else "is not a folder",
                         file=folder)
    session_path = folder / SESSION_FILE
    session = read_session(session_path)
    files = _check_files(session, folder, session_path)
    has_frames = (folder / "frames").exists()
    rig = _check_rig(session, files, has_frames, session_path)

    streams = {}
    for role in STREAM_COLUMNS:
        if role in files:
            streams[role] = read_stream(files[role], role, rig, session)
    frames = read_frame_index(folder, rig) if has_frames else {}
    return Recording(session=session, rig=rig, streams=streams, frames=frames, path=folder)


def read_session(path: Path) -> dict:
    """Parse ``session.json`` into a dict; InputError if missing, not JSON or not an object."""
    path = Path(path)
    if not path.is_file():
        raise InputError("missing file (every recording needs a session.json)", file=path)
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError:
        raise InputError("not valid JSON (not UTF-8 text)", file=path) from None

    def no_constants(name):
        raise ValueError(f"{name} is not allowed in JSON")

    try:
        session = json.loads(text, parse_constant=no_constants)
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})",
                         file=path) from None
    except ValueError as exc:
        raise InputError(f"not valid JSON ({exc})", file=path) from None
    if not isinstance(session, dict):
        raise InputError("must be a JSON object", file=path)
    return session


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
    import cv2

    if camera not in rec.frames:
        raise InputError(f"no raw frames for camera {camera!r}", file=_frames_folder(rec), field="camera")
    times = rec.frames[camera]
    path = rec.frame_path(camera, index)
    if not np.any(times["index"].to_numpy() == int(index)):
        raise InputError(f"frame index {int(index)} is not listed in times.csv", file=path)
    if not path.is_file():
        raise InputError("missing frame image", file=path)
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
    if name in (".", ".."):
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
    if isinstance(version, bool) or not isinstance(version, int) or version != FORMAT_VERSION:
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
        raise InputError("needs an imu stream, an optical stream (markers, markers3d, poses) or both",
                         file=source, field="files")
    return paths


def _check_rig(session: dict, files: dict, has_frames: bool, source: Path) -> Rig:
    """Parse the rig and check the parts the present streams require."""
    rig = Rig.from_session(session, source=source)
    g = float(np.linalg.norm(rig.gravity))
    if not GRAVITY_RANGE[0] <= g <= GRAVITY_RANGE[1]:
        raise InputError(f"|gravity| = {g:.4g} m/s² is not Earth's gravity (must be m/s², e.g. "
                         "[0, 0, -9.81])", file=source, field="gravity")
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
    if "markers" in files or has_frames:
        if len(rig.cameras) < 2:
            why = "markers.csv" if "markers" in files else "frames/"
            raise InputError(f"two or more cameras are required with {why}, got {len(rig.cameras)}",
                             file=source, field="cameras")
    return rig


# --------------------------------------------------------------------------------------------
# CSV parsing

def _read_header(path: Path) -> list:
    try:
        header = pd.read_csv(path, nrows=0)
    except pd.errors.EmptyDataError:
        raise InputError("empty file (no header row)", file=path) from None
    except UnicodeDecodeError:
        raise InputError("not a UTF-8 text CSV file", file=path) from None
    except (pd.errors.ParserError, ValueError) as exc:
        raise InputError(f"cannot read the header ({_short(exc)})", file=path) from None
    return [str(c) for c in header.columns]


def _short(exc: Exception) -> str:
    return " ".join(str(exc).split())[:160]


def read_csv(path: Path, columns: list, categorical: tuple = ()) -> pd.DataFrame:
    """Parse the named ``columns`` of a CSV file once, as float64 (``categorical`` as category).

    Extra columns are ignored. Empty cells, ``NaN`` and ``NA`` become NaN (the stream checks
    decide where that is allowed). InputError names the row and field of the first value that
    is not a number, a missing column, or a row with too few fields.
    """
    header = _read_header(path)
    for col in columns:
        if col not in header:
            found = ", ".join(header[:12]) + (", ..." if len(header) > 12 else "")
            raise InputError(f"missing column (found: {found})", file=path, field=col)
    dtypes = {c: ("category" if c in categorical else "float64") for c in columns}
    try:
        frame = pd.read_csv(path, usecols=columns, dtype=dtypes, skip_blank_lines=False,
                            engine="c", on_bad_lines="error")
    except pd.errors.ParserError as exc:
        match = re.search(r"line (\d+)", str(exc))
        row = int(match.group(1)) - 1 if match else None
        raise InputError(f"malformed CSV row ({_short(exc)})", file=path, row=row) from None
    except UnicodeDecodeError:
        raise InputError("not a UTF-8 text CSV file", file=path) from None
    except (ValueError, TypeError, OverflowError) as exc:
        _locate_non_numeric(path, [c for c in columns if c not in categorical])
        raise InputError(f"cannot be parsed ({_short(exc)})", file=path) from None
    return frame if list(frame.columns) == columns else frame[columns]


def _locate_non_numeric(path: Path, columns: list) -> None:
    """Error path only: re-read ``columns`` as text and raise at the first non-numeric cell."""
    text = pd.read_csv(path, usecols=columns, dtype=str, skip_blank_lines=False, engine="c")
    best = None
    for col in columns:
        raw = text[col]
        number = pd.to_numeric(raw, errors="coerce")
        bad = np.flatnonzero(number.isna().to_numpy() & raw.notna().to_numpy())
        if len(bad) and (best is None or bad[0] < best[0]):
            best = (int(bad[0]), col, raw.iloc[bad[0]])
    if best is not None:
        i, col, value = best
        raise InputError(f"not a number: {str(value)[:40]!r}", file=path, row=i + 1, field=col)


# --------------------------------------------------------------------------------------------
# checks shared by the streams (vectorised; rows reported 1-based)

def _first(mask: np.ndarray):
    idx = np.flatnonzero(mask)
    return int(idx[0]) if len(idx) else None


def _require_finite(frame: pd.DataFrame, path: Path, columns) -> None:
    best = None
    for col in columns:
        i = _first(~np.isfinite(frame[col].to_numpy()))
        if i is not None and (best is None or i < best[0]):
            best = (i, col)
    if best is not None:
        i, col = best
        value = frame[col].iat[i]
        what = "empty or NaN" if np.isnan(value) else f"{value} (must be finite)"
        raise InputError(f"value is {what}", file=path, row=i + 1, field=col)


def _require_increasing(t: np.ndarray, path: Path, strict: bool = True, rows: np.ndarray | None = None,
                        what: str = "") -> None:
    """``t`` strictly increasing (``strict``) or non-decreasing; ``rows`` maps to file rows (0-based)."""
    if len(t) < 2:
        return
    d = np.diff(t)
    i = _first(d <= 0 if strict else d < 0)
    if i is None:
        return
    row = int(rows[i + 1] if rows is not None else i + 1) + 1
    kind = "duplicate timestamp" if d[i] == 0 else "time goes backwards"
    raise InputError(f"{kind}: {float(t[i + 1])!r} after {float(t[i])!r}{what}", file=path, row=row, field="t")


def _require_integers(frame: pd.DataFrame, path: Path, col: str, low: int | None = None,
                      high: int | None = None) -> None:
    a = frame[col].to_numpy()
    i = _first(a != np.round(a))
    if i is not None:
        raise InputError(f"must be an integer, got {float(a[i])!r}", file=path, row=i + 1, field=col)
    if low is not None and (i := _first(a < low)) is not None:
        raise InputError(f"must be >= {low}, got {int(a[i])}", file=path, row=i + 1, field=col)
    if high is not None and (i := _first(a >= high)) is not None:
        raise InputError(f"must be < {high}, got {int(a[i])}", file=path, row=i + 1, field=col)


def _require_unit_quaternions(frame: pd.DataFrame, path: Path) -> None:
    q = [frame[c].to_numpy() for c in ("qw", "qx", "qy", "qz")]
    norm = np.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)
    i = _first(np.abs(norm - 1.0) > QUATERNION_TOLERANCE)
    if i is not None:
        raise InputError(f"quaternion norm {norm[i]:.6g} is not 1 (tolerance {QUATERNION_TOLERANCE:g})",
                         file=path, row=i + 1, field="qw,qx,qy,qz")


def _all_or_none_empty(frame: pd.DataFrame, path: Path, columns) -> np.ndarray:
    """Bool mask of rows whose ``columns`` are all NaN; InputError where only some are, or inf."""
    nan = [np.isnan(frame[c].to_numpy()) for c in columns]
    empty = np.logical_and.reduce(nan)
    some = np.logical_or.reduce(nan) & ~empty
    if (i := _first(some)) is not None:
        col = next(c for c, m in zip(columns, nan) if m[i])
        raise InputError(f"{'/'.join(columns)} must be all given or all empty", file=path, row=i + 1, field=col)
    for col in columns:
        a = frame[col].to_numpy()
        if (i := _first(np.isinf(a))) is not None:
            raise InputError(f"value is {a[i]} (must be finite)", file=path, row=i + 1, field=col)
    return empty


def _moving_std(x: np.ndarray, w: int) -> np.ndarray:
    """Standard deviation over windows of ``w`` samples, shape ``(len(x) - w + 1,)``."""
    x = x - x.mean()
    c1 = np.concatenate([[0.0], np.cumsum(x)])
    c2 = np.concatenate([[0.0], np.cumsum(x * x)])
    s1 = c1[w:] - c1[:-w]
    s2 = c2[w:] - c2[:-w]
    return np.sqrt(np.maximum(s2 / w - (s1 / w) ** 2, 0.0))


# --------------------------------------------------------------------------------------------
# streams

def read_stream(path: Path, role: str, rig: Rig, session: dict) -> pd.DataFrame:
    """Read and validate one stream file of the given role (``imu``, ``markers``, ...)."""
    columns = STREAM_COLUMNS[role]
    frame = read_csv(path, columns, categorical=("camera",) if role == "markers" else ())
    nan_ok = _NAN_OK.get(role, ())
    _require_finite(frame, path, [c for c in columns if c not in nan_ok and c != "camera"])
    for col in _INTEGER_COLUMNS.get(role, ()):
        high = len(rig.paddle.markers) if col == "marker" else None
        _require_integers(frame, path, col, low=0 if col == "marker" else None, high=high)
    check = _CHECKS[role]
    check(frame, path, rig, session)
    for col in _INTEGER_COLUMNS.get(role, ()):
        frame[col] = frame[col].astype(np.int64)
    return frame


def _check_imu(frame, path, rig, session):
    t = frame["t"].to_numpy()
    _require_increasing(t, path)
    if len(t) < 2:
        raise InputError(f"needs at least 2 samples, got {len(t)}", file=path)
    declared = session.get("imu", {}).get("gyro_range_dps")
    limit = rig.imu.gyro_range * RANGE_MARGIN if declared is not None else GYRO_DEFAULT_LIMIT
    for col in ("gx", "gy", "gz"):
        a = frame[col].to_numpy()
        if (i := _first(np.abs(a) > limit)) is not None:
            raise InputError(f"{a[i]:.5g} exceeds the gyro range ±{limit:.4g} rad/s "
                             f"(±{np.rad2deg(limit):.0f} °/s): is the gyro in deg/s? It must be rad/s",
                             file=path, row=i + 1, field=col)
    if session.get("imu", {}).get("accel_range_g") is not None:
        limit = rig.imu.accel_range * RANGE_MARGIN
        for col in ("ax", "ay", "az"):
            a = frame[col].to_numpy()
            if (i := _first(np.abs(a) > limit)) is not None:
                raise InputError(f"{a[i]:.5g} exceeds the accelerometer range ±{limit:.4g} m/s²",
                                 file=path, row=i + 1, field=col)
    _check_imu_at_rest(frame, path, rig)


def _check_imu_at_rest(frame, path, rig):
    """Unit plausibility from a resting sensor: |a| ≈ |gravity| (m/s², not g), small gyro (rad/s)."""
    g = float(np.linalg.norm(rig.gravity))
    ax, ay, az = (frame[c].to_numpy() for c in ("ax", "ay", "az"))
    a_norm = np.sqrt(ax * ax + ay * ay + az * az)
    median = float(np.median(a_norm))
    hint = " (looks like g: it must be m/s²)" if 0.5 < median < 2.5 else ""
    if median < ACCEL_MEDIAN_MIN * g:
        raise InputError(f"median accelerometer magnitude {median:.3g} m/s² is far below |gravity| = "
                         f"{g:.3g} m/s²{hint}", file=path, field="ax,ay,az")
    t = frame["t"].to_numpy()
    dt = float(np.median(np.diff(t)))
    w = max(5, int(round(REST_WINDOW_S / dt))) if dt > 0 else 5
    if len(t) < 2 * w:
        return
    steady = np.ones(len(t) - w + 1, dtype=bool)
    for a in (ax, ay, az):
        steady &= _moving_std(a, w) < REST_ACCEL_STD
    starts = np.flatnonzero(steady)
    if len(starts) * dt < REST_MIN_S:
        return
    centre = starts + w // 2
    rest_a = float(np.median(a_norm[centre]))
    if abs(rest_a - g) > REST_ACCEL_TOLERANCE * g:
        hint = " (looks like g: it must be m/s²)" if 0.5 < rest_a < 2.0 else ""
        raise InputError(f"resting accelerometer magnitude {rest_a:.3g} m/s² differs from |gravity| = "
                         f"{g:.3g} m/s²{hint}", file=path, row=int(centre[0]) + 1, field="ax,ay,az")
    gx, gy, gz = (frame[c].to_numpy()[centre] for c in ("gx", "gy", "gz"))
    rest_w = float(np.median(np.sqrt(gx * gx + gy * gy + gz * gz)))
    if rest_w > REST_GYRO_MAX:
        raise InputError(f"resting gyro magnitude {rest_w:.3g} rad/s is implausible for a sensor at rest "
                         "(is the gyro in deg/s? It must be rad/s)", file=path, row=int(centre[0]) + 1,
                         field="gx,gy,gz")


def _check_markers(frame, path, rig, session):
    cam = frame["camera"]
    codes = cam.cat.codes.to_numpy()
    if (i := _first(codes < 0)) is not None:
        raise InputError("empty camera name", file=path, row=i + 1, field="camera")
    known = rig.camera_names
    categories = list(cam.cat.categories)
    for k, name in enumerate(categories):
        if str(name) not in known:
            i = _first(codes == k)
            raise InputError(f"unknown camera {str(name)!r} (session.json cameras: {', '.join(known)})",
                             file=path, row=i + 1, field="camera")
    empty = _all_or_none_empty(frame, path, ("u", "v"))
    t = frame["t"].to_numpy()
    u = frame["u"].to_numpy()
    v = frame["v"].to_numpy()
    for k, name in enumerate(categories):
        rows = np.flatnonzero(codes == k)
        tk = t[rows]
        _require_increasing(tk, path, strict=False, rows=rows, what=f" for camera {str(name)!r}")
        camera = rig.camera(str(name))
        uk, vk = u[rows], v[rows]
        outside = ~empty[rows] & ~((uk >= -1.5) & (uk <= camera.width + 0.5) &
                                   (vk >= -1.5) & (vk <= camera.height + 0.5))
        if (i := _first(outside)) is not None:
            field = "u" if not (-1.5 <= uk[i] <= camera.width + 0.5) else "v"
            raise InputError(f"blob ({uk[i]:.6g}, {vk[i]:.6g}) px lies outside the {camera.width}x{camera.height} "
                             f"image of camera {str(name)!r}", file=path, row=int(rows[i]) + 1, field=field)
        if len(rows) < 2:
            continue
        new_frame = np.concatenate([[True], np.diff(tk) > 0])
        frame_id = np.cumsum(new_frame) - 1
        blobs = np.bincount(frame_id)
        lonely = empty[rows] & (blobs[frame_id] > 1)
        if (i := _first(lonely)) is not None:
            raise InputError("an empty 'camera saw nothing' row shares its frame with detected blobs",
                             file=path, row=int(rows[i]) + 1, field="u")
        order = np.lexsort((vk, uk, tk))
        same = (np.diff(tk[order]) == 0) & (np.diff(uk[order]) == 0) & (np.diff(vk[order]) == 0) \
            & ~empty[rows][order][1:]
        if (i := _first(same)) is not None:
            row = int(rows[max(order[i], order[i + 1])]) + 1
            raise InputError(f"duplicate blob: camera {name!r} at t = {float(tk[order[i]])!r} already has a blob "
                             "at this pixel", file=path, row=row, field="u")


def _check_markers3d(frame, path, rig, session):
    t = frame["t"].to_numpy()
    _require_increasing(t, path, strict=False)
    _all_or_none_empty(frame, path, ("x", "y", "z"))
    marker = frame["marker"].to_numpy()
    if len(t) > 1:
        # rows of one time may list the markers in any order: compare within sorted groups
        order = np.lexsort((marker, t))
        dup = (np.diff(t[order]) == 0) & (np.diff(marker[order]) == 0)
        if (i := _first(dup)) is not None:
            row = int(max(order[i], order[i + 1])) + 1
            raise InputError(f"duplicate row for marker {int(marker[order[i]])} at t = {float(t[order[i]])!r}",
                             file=path, row=row, field="marker")


def _check_poses(frame, path, rig, session):
    _require_increasing(frame["t"].to_numpy(), path)
    _require_unit_quaternions(frame, path)


def _check_truth(frame, path, rig, session):
    _require_increasing(frame["t"].to_numpy(), path)
    _require_unit_quaternions(frame, path)


def _check_strokes(frame, path, rig, session):
    t0 = frame["t_start"].to_numpy()
    t1 = frame["t_end"].to_numpy()
    if (i := _first(t1 <= t0)) is not None:
        raise InputError(f"t_end {float(t1[i])!r} is not after t_start {float(t0[i])!r}", file=path, row=i + 1, field="t_end")
    if len(t0) > 1 and (i := _first(np.diff(t0) <= 0)) is not None:
        raise InputError(f"strokes must be listed in time order: t_start {float(t0[i + 1])!r} after {float(t0[i])!r}",
                         file=path, row=i + 2, field="t_start")
    ids = frame["stroke"].to_numpy()
    order = np.argsort(ids, kind="stable")
    if len(ids) > 1 and (i := _first(np.diff(ids[order]) == 0)) is not None:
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
        times = read_csv(times_path, _FRAME_COLUMNS)
        _require_finite(times, times_path, _FRAME_COLUMNS)
        _require_integers(times, times_path, "index", low=0)
        index = times["index"].to_numpy()
        if len(index) > 1 and (i := _first(np.diff(index) <= 0)) is not None:
            raise InputError(f"frame index {int(index[i + 1])} is not after {int(index[i])}",
                             file=times_path, row=i + 2, field="index")
        _require_increasing(times["t"].to_numpy(), times_path)
        times["index"] = times["index"].astype(np.int64)
        present = {n for n in os.listdir(path) if n.endswith(".png")}
        names = [f"{int(k):06d}.png" for k in times["index"].to_numpy()]
        missing = [k for k, n in enumerate(names) if n not in present]
        if missing:
            raise InputError(f"frame image {names[missing[0]]} is missing", file=times_path,
                             row=missing[0] + 1, field="index")
        frames[entry.name] = times
    return frames
