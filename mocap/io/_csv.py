"""Validated CSV reading for the recording reader: one pandas pass with explicit dtypes, and the
column checks that name the file, the 1-based data row (the header is row 0) and the field."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd

from ..base import InputError
from ._jsonio import short_message

QUATERNION_TOLERANCE = 1e-3
"""Largest accepted ``| |q| - 1 |`` of a quaternion in poses.csv / truth.csv."""


def _read_header(path: Path) -> list:
    try:
        header = pd.read_csv(path, nrows=0)
    except pd.errors.EmptyDataError:
        raise InputError("empty file (no header row)", file=path) from None
    except OSError as exc:
        raise InputError(f"cannot be read ({exc.strerror or exc})", file=path) from None
    except UnicodeDecodeError:
        raise InputError("not a UTF-8 text CSV file", file=path) from None
    except (pd.errors.ParserError, ValueError) as exc:
        raise InputError(f"cannot read the header ({short_message(exc, 160)})", file=path) from None
    return [str(c) for c in header.columns]


def _missing_column(header: list, col: str, columns: list) -> str:
    """Why column ``col`` of the required ``columns`` is not in ``header``: a name with spaces
    around it or in another case, a file separated by something other than commas, or simply what
    was found."""
    spaced = [h for h in header if h.strip() == col]
    if spaced:
        return (f"the column is named {spaced[0]!r} (a space around the name: the header must read "
                f"{','.join(columns)})")
    cased = [h for h in header if h.strip().lower() == col.lower()]
    if cased:
        return (f"the column is named {cased[0]!r} (names are lower case, as written: the header must read "
                f"{','.join(columns)})")
    if len(header) == 1 and any(sep in header[0] for sep in ";\t|"):
        return f"missing column (found one column, {header[0]!r}: the separator must be a comma)"
    return "missing column (found: " + ", ".join(header[:12]) + (", ...)" if len(header) > 12 else ")")


CHUNK_ROWS = 1 << 18
"""Rows parsed per chunk: the parser's working memory is bounded by one chunk."""


def _count_lines(path: Path) -> tuple:
    """Number of lines of a text file (a last line without a newline counts), and how many of them
    are empty lines at its end (``\n`` or ``\r\n`` alone, after the last row)."""
    n, tail = 0, b"\n"
    with open(path, "rb") as fh:
        while block := fh.read(1 << 24):
            n += block.count(b"\n")
            tail = (tail + block[-4096:])[-4096:]
    trimmed = tail.rstrip(b"\r\n")
    end = tail[len(trimmed):].replace(b"\r\n", b"\n")
    blank = end.count(b"\n") - 1 if trimmed and b"\r" not in end else 0
    return n + (tail[-1:] != b"\n"), max(blank, 0)


def read_csv(path: Path, columns: list, categorical: tuple = (), separate: tuple = (),
             row_major: tuple = ()) -> pd.DataFrame:
    """Parse the named ``columns`` of a CSV file once, as float64 (``categorical`` as category).

    The file is parsed in chunks straight into one preallocated ``(n_columns, n_rows)`` float64
    array that becomes the DataFrame's block without a copy, so the peak memory is the data plus
    one chunk. Columns in ``separate`` (float64) and ``categorical`` get their own arrays (so
    they can be replaced without copying the block); each group of columns in ``row_major``
    (tuples of names) is one C-contiguous ``(n_rows, k)`` array, which :func:`stream_arrays`
    hands out without a copy (e.g. imu.csv's gyro and accelerometer triples for the compiled
    filter). Extra columns are ignored. Empty cells,
    ``NaN`` and ``NA`` become NaN (the stream checks decide where that is allowed). InputError
    names the row and field of the first value that is not a number, a missing column, or a
    malformed row. Empty lines at the end of the file (an editor's) are not rows; an empty line
    before the last row is a row of empty cells.
    """
    header = _read_header(path)
    for col in columns:
        if col not in header:
            raise InputError(_missing_column(header, col, columns), file=path, field=col)
    dtypes = {c: ("category" if c in categorical else "float64") for c in columns}
    grouped = {c for g in row_major for c in g}
    block_cols = [c for c in columns if c not in categorical and c not in separate and c not in grouped]
    own_cols = [c for c in columns if c in separate]
    try:
        lines, blank = _count_lines(path)          # empty lines at the end: not rows (an editor's)
        capacity = max(lines - 1, 0)
    except OSError as exc:
        raise InputError(f"cannot be read ({exc.strerror or exc})", file=path) from None
    block = np.empty((len(block_cols), capacity))
    own = {c: np.empty(capacity) for c in own_cols}
    groups = [np.empty((capacity, len(g))) for g in row_major]
    pieces = {c: [] for c in categorical}
    n = 0
    try:
        reader = pd.read_csv(path, usecols=columns, dtype=dtypes, skip_blank_lines=False, engine="c",
                             chunksize=CHUNK_ROWS)
        for chunk in reader:
            k = len(chunk)
            if n + k > capacity:  # more rows than lines counted (e.g. '\r' line ends): grow
                capacity = 2 * (n + k)
                block = np.concatenate([block[:, :n], np.empty((len(block_cols), capacity - n))], axis=1)
                own = {c: np.concatenate([a[:n], np.empty(capacity - n)]) for c, a in own.items()}
                groups = [np.concatenate([a[:n], np.empty((capacity - n, a.shape[1]))]) for a in groups]
            for j, c in enumerate(block_cols):
                block[j, n:n + k] = chunk[c].to_numpy()
            for c in own_cols:
                own[c][n:n + k] = chunk[c].to_numpy()
            for g, a in zip(row_major, groups):
                for j, c in enumerate(g):
                    a[n:n + k, j] = chunk[c].to_numpy()
            for c in categorical:
                pieces[c].append(chunk[c].array)
            n += k
    except pd.errors.ParserError as exc:
        match = re.search(r"line (\d+)", str(exc))
        row = int(match.group(1)) - 1 if match else None
        raise InputError(f"malformed CSV row ({short_message(exc, 160)})", file=path, row=row) from None
    except UnicodeDecodeError:
        raise InputError("not a UTF-8 text CSV file", file=path) from None
    except OSError as exc:
        raise InputError(f"cannot be read ({exc.strerror or exc})", file=path) from None
    except (ValueError, TypeError, OverflowError) as exc:
        del block, own, pieces, groups
        _locate_non_numeric(path, [c for c in columns if c not in categorical])
        raise InputError(f"cannot be parsed ({short_message(exc, 160)})", file=path) from None
    for _ in range(blank):      # drop the rows of the file's trailing empty lines (all cells NaN)
        if n == 0 or not (np.isnan(block[:, n - 1]).all() and all(np.isnan(a[n - 1]) for a in own.values())
                          and all(np.isnan(a[n - 1]).all() for a in groups)
                          and all(pd.isna(pieces[c][-1][-1]) for c in categorical if len(pieces[c][-1]))):
            break
        n -= 1
    frame = pd.DataFrame(block[:, :n].T, columns=block_cols, copy=False)
    if row_major:                       # side by side without a copy (each group stays one block)
        parts = [pd.DataFrame(a[:n], columns=list(g), copy=False) for g, a in zip(row_major, groups)]
        frame = pd.concat([frame] + parts, axis=1)
        frame = frame[[c for c in columns if c not in own and c not in pieces]]
    for c in columns:
        if c in own:
            frame.insert(columns.index(c), c, own[c][:n])
        elif c in pieces:
            values = (pd.api.types.union_categoricals(pieces[c]) if pieces[c]
                      else pd.Categorical([], categories=pd.Index([], dtype=object)))
            frame.insert(columns.index(c), c, values[:n])
    return frame


def stream_arrays(frame: pd.DataFrame, *groups) -> tuple:
    """Each group of float64 columns of ``frame`` as one C-contiguous, writable array: ``(N,)`` for
    a single name, ``(N, k)`` for a tuple of ``k`` names, in that order.

    Where the frame's storage already is such an array (a ``row_major`` group or a ``separate``
    column of :func:`read_csv`, or a column of its block) that array is returned, not a copy:
    the caller must not write into it (the DataFrame would change). Otherwise a copy.
    """
    return tuple(_stored(frame, g) for g in groups)


def _stored(frame: pd.DataFrame, group) -> np.ndarray:
    """:func:`stream_arrays` of one group: the array the columns are stored in, else a copy."""
    names = [group] if isinstance(group, str) else list(group)
    shape = (len(frame),) if isinstance(group, str) else (len(frame), len(names))
    cols = [frame[c].to_numpy() for c in names]
    first = cols[0]
    if all(c.dtype == np.float64 for c in cols):
        address = first.__array_interface__["data"][0]
        base = first
        while isinstance(base, np.ndarray):     # the views pandas hands out → the array they view
            if (base.shape == shape and base.flags.c_contiguous and base.flags.writeable
                    and base.dtype == np.float64 and base.__array_interface__["data"][0] == address):
                if all(c.__array_interface__["data"][0] == address + 8 * j for j, c in enumerate(cols)):
                    return base
                break
            base = base.base
    out = np.empty(shape)
    for j, c in enumerate(cols):
        out.reshape(len(frame), -1)[:, j] = c
    return out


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


def first_true(mask: np.ndarray):
    """Index of the first True of a bool array, or None (no index array is built)."""
    if len(mask) == 0:
        return None
    i = int(np.argmax(mask))
    return i if mask[i] else None


def require_finite(frame: pd.DataFrame, path: Path, columns, missing: str = "") -> None:
    """InputError at the first row (over ``columns``) holding NaN, an empty cell or inf; ``missing`` is
    added to the message of an empty one (what to write instead)."""
    best = None
    for col in columns:
        i = first_true(~np.isfinite(frame[col].to_numpy()))
        if i is not None and (best is None or i < best[0]):
            best = (i, col)
    if best is not None:
        i, col = best
        value = frame[col].iat[i]
        what = f"empty or NaN{missing}" if np.isnan(value) else f"{value} (must be finite)"
        raise InputError(f"value is {what}", file=path, row=i + 1, field=col)


def require_increasing(t: np.ndarray, path: Path, strict: bool = True) -> None:
    """InputError unless ``t`` (s, shape (N,)) strictly increases (``strict``) or never decreases."""
    if len(t) < 2:
        return
    d = np.diff(t)
    i = first_true(d <= 0 if strict else d < 0)
    if i is None:
        return
    if d[i] == 0:
        kind, fix = "duplicate timestamp", "times strictly increase: drop the repeated sample"
    else:
        kind, fix = "time goes backwards", ("times never decrease over the file: sort all its rows by t, whatever "
                                            "the camera or marker" if not strict else "times strictly increase: "
                                            "sort the rows by t, or look for a clock reset or a second file appended")
    raise InputError(f"{kind}: {float(t[i + 1])!r} after {float(t[i])!r} ({fix})", file=path, row=i + 2, field="t")


def require_integers(frame: pd.DataFrame, path: Path, col: str, low: int | None = None,
                      high: int | None = None) -> None:
    a = frame[col].to_numpy()
    i = first_true(a != np.round(a))
    if i is not None:
        raise InputError(f"must be an integer, got {float(a[i])!r}", file=path, row=i + 1, field=col)
    if low is not None and (i := first_true(a < low)) is not None:
        raise InputError(f"must be >= {low}, got {int(a[i])}", file=path, row=i + 1, field=col)
    if high is not None and (i := first_true(a >= high)) is not None:
        raise InputError(f"must be < {high}, got {int(a[i])}", file=path, row=i + 1, field=col)


def require_unit_quaternions(frame: pd.DataFrame, path: Path) -> None:
    q = [frame[c].to_numpy() for c in ("qw", "qx", "qy", "qz")]
    norm = np.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)
    i = first_true(np.abs(norm - 1.0) > QUATERNION_TOLERANCE)
    if i is not None:
        lost = " (all zero: a tracker's mark of a lost pose? A sample without a pose has no row)" if norm[i] < 1e-9 else ""
        raise InputError(f"quaternion norm {norm[i]:.6g} is not 1 (tolerance {QUATERNION_TOLERANCE:g}){lost}",
                         file=path, row=i + 1, field="qw,qx,qy,qz")


PLACEHOLDER_JUMP_M = 0.1
"""A position exactly at the origin is a lost-sample placeholder when the previous or next sample of
the same body or marker is farther than this (m) from it."""


def require_no_origin_placeholder(frame: pd.DataFrame, path: Path, columns, instead: str, by: str | None = None) -> None:
    """InputError at the first row whose position ``columns`` (m) are all exactly 0 while the previous
    or next sample (of the same ``by`` value, e.g. the marker) lies over :data:`PLACEHOLDER_JUMP_M`
    away: trackers write (0, 0, 0) for a body or marker they lost. ``instead`` says what the file
    should hold."""
    xyz = np.stack([frame[c].to_numpy() for c in columns], axis=1)
    zero = np.flatnonzero(np.all(xyz == 0.0, axis=1))
    if not len(zero):
        return
    order = np.lexsort((frame["t"].to_numpy(), frame[by].to_numpy())) if by else np.arange(len(frame))
    rank = np.empty(len(order), dtype=np.int64)
    rank[order] = np.arange(len(order))
    key = frame[by].to_numpy() if by else np.zeros(len(frame))
    far = np.sqrt(np.nansum(xyz * xyz, axis=1)) > PLACEHOLDER_JUMP_M
    for i in zero:
        for step in (-1, 1):
            k = rank[i] + step
            if 0 <= k < len(order) and key[order[k]] == key[i] and far[order[k]]:
                raise InputError(f"position exactly (0, 0, 0), {np.linalg.norm(xyz[order[k]]):.3g} m from the "
                                 f"{'previous' if step < 0 else 'next'} sample: a tracker's mark of a lost sample? "
                                 f"{instead}", file=path, row=int(i) + 1, field=",".join(columns))


def all_or_none_empty(frame: pd.DataFrame, path: Path, columns) -> np.ndarray:
    """Bool mask of rows whose ``columns`` are all NaN; InputError where only some are, or inf."""
    nan = [np.isnan(frame[c].to_numpy()) for c in columns]
    empty = np.logical_and.reduce(nan)
    some = np.logical_or.reduce(nan) & ~empty
    if (i := first_true(some)) is not None:
        col = next(c for c, m in zip(columns, nan, strict=True) if m[i])
        raise InputError(f"{'/'.join(columns)} must be all given or all empty", file=path, row=i + 1, field=col)
    for col in columns:
        a = frame[col].to_numpy()
        if (i := first_true(np.isinf(a))) is not None:
            raise InputError(f"value is {a[i]} (must be finite)", file=path, row=i + 1, field=col)
    return empty


# --------------------------------------------------------------------------------------------
# streams
