"""Property tests: random corruptions of a valid recording always give a clean InputError.

The base recording is a small simulated one (2 strokes, about 8000 rows, in the format of data/sample):
every example copies, corrupts and reads it, so its size sets the module's run time. Every corruption
must be reported as :class:`mocap.base.InputError` with a one-line message naming the broken file
(and the row and field where the corruption is one cell) — never any other exception — and
`strokelab validate` must exit 2 with one line on stderr and write nothing.
"""
from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mocap.io import read_recording
from mocap.base import InputError
from strokelab.cli import main as cli_main
from tests.helpers.examples import examples, full_in_slow
from tests.helpers.recordings import make_recording, optical_variant, read_rows, snapshot, write_rows


SETTINGS = settings(max_examples=examples(25, fast=10), deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

NUMERIC = {  # stream file → columns that hold numbers (and may not be made empty)
    "imu.csv": ["t", "gx", "gy", "gz", "ax", "ay", "az"],
    "markers.csv": ["t"],
    "truth.csv": ["t", "px", "py", "pz", "qw", "qx", "qy", "qz", "vx", "vy", "vz", "wx", "wy", "wz"],
    "truth_strokes.csv": ["stroke", "t_start", "t_end"],
}
REQUIRED = {"imu.csv": NUMERIC["imu.csv"], "markers.csv": ["t", "camera", "u", "v"],
            "truth.csv": NUMERIC["truth.csv"], "truth_strokes.csv": NUMERIC["truth_strokes.csv"]}
NOT_A_NUMBER = st.text(alphabet="abcdxyzQ_-+#:", min_size=1, max_size=6).filter(
    lambda s: not any(ch.isdigit() for ch in s))


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Path:
    base = make_recording(tmp_path_factory.mktemp("prop") / "base", n_strokes=2)
    files = json.loads((base / "session.json").read_text())["files"]
    assert {"imu", "markers", "truth", "strokes"} <= set(files), files
    read_recording(base)  # valid before corruption
    return base


class Copy:
    """A fresh copy of the base recording in a temporary folder (one per hypothesis example)."""

    def __init__(self, base: Path):
        self.base = base

    def __enter__(self) -> Path:
        self.tmp = tempfile.mkdtemp(prefix="strokelab-prop-")
        return Path(shutil.copytree(self.base, Path(self.tmp) / "rec"))

    def __exit__(self, *exc):
        shutil.rmtree(self.tmp, ignore_errors=True)


def assert_clean_error(folder: Path, file: str, row=None, field=None) -> InputError:
    try:
        read_recording(folder)
    except InputError as exc:
        line = exc.one_line()
        assert "\n" not in line and exc.file is not None and Path(exc.file).name == file, line
        if row is not None:
            assert exc.row == row, line
        if field is not None:
            assert exc.field == field, line
        return exc
    raise AssertionError(f"corruption of {file} was accepted")


def n_rows(folder: Path, file: str) -> int:
    return len(read_rows(folder / file)) - 1


# ------------------------------------------------------------------------------------------------

@full_in_slow
@SETTINGS
@given(data=st.data())
def test_bad_cell(base, data):
    """Text, NaN, inf or an empty value in a numeric cell: reported at that row and field."""
    file = data.draw(st.sampled_from(sorted(NUMERIC)))
    with Copy(base) as rec:
        rows = read_rows(rec / file)
        r = data.draw(st.integers(1, len(rows) - 1))
        col = data.draw(st.sampled_from(NUMERIC[file]))
        c = rows[0].index(col)
        value = data.draw(st.one_of(NOT_A_NUMBER, st.sampled_from(["", "nan", "NaN", "NA", "inf", "-inf", "1e999"])))
        rows[r][c] = value
        write_rows(rec / file, rows)
        assert_clean_error(rec, file, row=r, field=col)


@full_in_slow
@SETTINGS
@given(data=st.data())
def test_inf_or_half_empty_pixel(base, data):
    """markers.csv u, v: both empty is 'camera saw nothing'; inf or only one empty is an error."""
    with Copy(base) as rec:
        rows = read_rows(rec / "markers.csv")
        r = data.draw(st.integers(1, len(rows) - 1))
        col = data.draw(st.sampled_from(["u", "v"]))
        rows[r][rows[0].index(col)] = data.draw(st.sampled_from(["", "inf", "-inf", "nan"]) | NOT_A_NUMBER)
        write_rows(rec / "markers.csv", rows)
        assert_clean_error(rec, "markers.csv", row=r, field=col)


@full_in_slow
@SETTINGS
@given(data=st.data())
def test_missing_column(base, data):
    file = data.draw(st.sampled_from(sorted(REQUIRED)))
    with Copy(base) as rec:
        rows = read_rows(rec / file)
        col = data.draw(st.sampled_from(REQUIRED[file]))
        rename = data.draw(st.booleans())  # drop the column, or misspell its header
        c = rows[0].index(col)
        if rename:
            rows[0][c] = col.upper() + "_"
        else:
            rows = [r[:c] + r[c + 1:] for r in rows]
        write_rows(rec / file, rows)
        assert_clean_error(rec, file, field=col)


@full_in_slow
@SETTINGS
@given(data=st.data())
def test_duplicate_or_shuffled_time(base, data):
    file = data.draw(st.sampled_from(["imu.csv", "truth.csv", "markers.csv"]))
    with Copy(base) as rec:
        rows = read_rows(rec / file)
        header, body = rows[0], rows[1:]
        if data.draw(st.booleans()):
            i = data.draw(st.integers(0, len(body) - 1))
            body.insert(i + 1, list(body[i]))  # an exact duplicate row
        else:
            same_stream = [k for k in range(len(body)) if file != "markers.csv" or body[k][1] == body[0][1]]
            i = data.draw(st.sampled_from(same_stream))
            later = [k for k in same_stream if float(body[k][0]) != float(body[i][0])]
            j = data.draw(st.sampled_from(later))
            body[i][0], body[j][0] = body[j][0], body[i][0]
        write_rows(rec / file, [header] + body)
        exc = assert_clean_error(rec, file)
        assert exc.field in ("t", "u")  # u: a duplicate blob in markers.csv


@full_in_slow
@SETTINGS
@given(data=st.data())
def test_dropped_file(base, data):
    with Copy(base) as rec:
        files = json.loads((rec / "session.json").read_text())["files"]
        role = data.draw(st.sampled_from(sorted(files)))
        (rec / files[role]).unlink()
        assert_clean_error(rec, "session.json", field=f"files.{role}")


@full_in_slow
@SETTINGS
@given(data=st.data())
def test_broken_session_json(base, data):
    with Copy(base) as rec:
        path = rec / "session.json"
        text = path.read_text()
        session = json.loads(text)
        kind = data.draw(st.sampled_from(["truncate", "garbage", "not-object", "drop-key", "version", "format"]))
        if kind == "truncate":
            path.write_text(text[:data.draw(st.integers(0, len(text.rstrip()) - 1))])
        elif kind == "garbage":  # inserted at a line start: outside any JSON string
            k = data.draw(st.sampled_from([0] + [i + 1 for i, ch in enumerate(text) if ch == "\n"]))
            path.write_bytes(text[:k].encode() + data.draw(st.sampled_from([b"\xff\xfe", b"}{", b",,", b"'"])) +
                             text[k:].encode())
        elif kind == "not-object":
            path.write_text(json.dumps(data.draw(st.one_of(st.lists(st.integers(), max_size=3), st.integers(),
                                                           st.text(max_size=5), st.none()))))
        elif kind == "drop-key":
            session.pop(data.draw(st.sampled_from(["format", "version", "files"])))
            path.write_text(json.dumps(session))
        elif kind == "version":
            session["version"] = data.draw(st.one_of(st.integers().filter(lambda v: v != 1), st.text(max_size=3),
                                                     st.just(1.5), st.just("1"), st.none()))
            path.write_text(json.dumps(session))
        else:
            session["format"] = data.draw(st.text(max_size=8).filter(lambda s: s != "strokelab-recording"))
            path.write_text(json.dumps(session))
        assert_clean_error(rec, "session.json")


@full_in_slow
@SETTINGS
@given(data=st.data())
def test_path_traversal_in_files(base, data):
    with Copy(base) as rec:
        session = json.loads((rec / "session.json").read_text())
        role = data.draw(st.sampled_from(sorted(session["files"]) + ["video"]))
        name = session["files"].get(role, "imu.csv")
        bad = data.draw(st.sampled_from([f"../{name}", f"./{name}", f"sub/{name}", f"/tmp/{name}", "..", ".",
                                         f"..\\{name}", f"C:\\{name}", "", "symlink"]))
        if bad == "symlink":
            outside = Path(tempfile.gettempdir()) / f"strokelab-outside-{os.getpid()}.csv"
            shutil.copy(rec / name, outside)
            try:
                (rec / name).unlink()
                (rec / name).symlink_to(outside)
                assert_clean_error(rec, "session.json", field=f"files.{role}" if role != "video" else None)
            finally:
                outside.unlink()
            return
        session["files"][role] = bad
        (rec / "session.json").write_text(json.dumps(session))
        assert_clean_error(rec, "session.json", field=f"files.{role}")


@full_in_slow
@SETTINGS
@given(data=st.data())
def test_unit_slips(base, data):
    """A gyro in deg/s (any of its axes) or an accelerometer in g."""
    with Copy(base) as rec:
        frame = pd.read_csv(rec / "imu.csv")
        deg = data.draw(st.booleans())
        cols = data.draw(st.sets(st.sampled_from(["gx", "gy", "gz"]), min_size=1)) if deg else ["ax", "ay", "az"]
        cols = sorted(cols)
        frame[cols] *= np.rad2deg(1.0) if deg else 1 / 9.81
        frame.to_csv(rec / "imu.csv", index=False, float_format="%.9g")
        exc = assert_clean_error(rec, "imu.csv")
        assert ("deg/s" in exc.message) if deg else ("like g" in exc.message)


@full_in_slow
@SETTINGS
@given(data=st.data())
def test_unknown_camera(base, data):
    with Copy(base) as rec:
        rows = read_rows(rec / "markers.csv")
        known = {r[1] for r in rows[1:]}
        r = data.draw(st.integers(1, len(rows) - 1))
        name = data.draw(st.text(alphabet="abcirxyz0123456789 ", min_size=1, max_size=6).filter(
            lambda s: s not in known))
        rows[r][1] = name
        write_rows(rec / "markers.csv", rows)
        first = min(k for k in range(1, len(rows)) if rows[k][1] == name)
        assert_clean_error(rec, "markers.csv", row=first, field="camera")


@full_in_slow
@SETTINGS
@given(data=st.data())
def test_non_unit_quaternion(base, data):
    with Copy(base) as rec:
        rows = read_rows(rec / "truth.csv")
        r = data.draw(st.integers(1, len(rows) - 1))
        scale = data.draw(st.one_of(st.floats(0.0, 0.99), st.floats(1.01, 100.0)))
        for col in ("qw", "qx", "qy", "qz"):
            c = rows[0].index(col)
            rows[r][c] = repr(float(rows[r][c]) * scale)
        write_rows(rec / "truth.csv", rows)
        assert_clean_error(rec, "truth.csv", row=r, field="qw,qx,qy,qz")


@full_in_slow
@settings(max_examples=examples(12, fast=5), deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_cli_validate_corrupted_exits_2_one_line_nothing_written(base, data, capsys, tmp_path_factory):
    work = tmp_path_factory.mktemp("cwd")
    file = data.draw(st.sampled_from(sorted(NUMERIC)))
    with Copy(base) as rec:
        rows = read_rows(rec / file)
        r = data.draw(st.integers(1, len(rows) - 1))
        rows[r][rows[0].index(data.draw(st.sampled_from(NUMERIC[file])))] = data.draw(NOT_A_NUMBER)
        write_rows(rec / file, rows)
        before = snapshot(rec)
        old = os.getcwd()
        os.chdir(work)
        try:
            code = cli_main(["validate", str(rec)])
        finally:
            os.chdir(old)
        captured = capsys.readouterr()
        assert code == 2 and captured.out == ""
        lines = captured.err.splitlines()
        assert len(lines) == 1 and file in lines[0] and f"row {r}" in lines[0]
        assert snapshot(rec) == before and not os.listdir(work)


@pytest.fixture(scope="module")
def optical_variants(base, tmp_path_factory) -> dict:
    """The base recording with poses.csv, and with markers3d.csv, instead of markers.csv."""
    out = {}
    for kind in ("poses", "markers3d"):
        folder = Path(shutil.copytree(base, tmp_path_factory.mktemp(kind) / "rec"))
        optical_variant(folder, kind)
        read_recording(folder)  # valid before corruption
        out[kind] = folder
    return out


@full_in_slow
@SETTINGS
@given(data=st.data())
def test_optical_stream_corruptions(optical_variants, data):
    kind = data.draw(st.sampled_from(sorted(optical_variants)))
    file = f"{kind}.csv"
    with Copy(optical_variants[kind]) as rec:
        rows = read_rows(rec / file)
        header = rows[0]
        r = data.draw(st.integers(1, len(rows) - 1))
        what = data.draw(st.sampled_from(["text", "duplicate", "special"]))
        if what == "text":
            col = data.draw(st.sampled_from(header))
            rows[r][header.index(col)] = data.draw(NOT_A_NUMBER)
            expected = dict(row=r, field=col)
        elif what == "duplicate":
            rows.insert(r + 1, list(rows[r]))
            expected = dict(row=r + 1, field="t" if kind == "poses" else "marker")
        elif kind == "poses":  # a non-unit quaternion
            scale = data.draw(st.one_of(st.floats(0.0, 0.99), st.floats(1.01, 10.0)))
            for col in ("qw", "qx", "qy", "qz"):
                c = header.index(col)
                rows[r][c] = repr(float(rows[r][c]) * scale)
            expected = dict(row=r, field="qw,qx,qy,qz")
        else:  # markers3d: a marker index that does not exist, or a half-empty position
            if data.draw(st.booleans()):
                rows[r][1] = data.draw(st.sampled_from(["3", "-1", "0.5", "17"]))
                expected = dict(row=r, field="marker")
            else:
                col = data.draw(st.sampled_from(["x", "y", "z"]))
                rows[r][header.index(col)] = ""
                expected = dict(row=r, field=col)
        write_rows(rec / file, rows)
        assert_clean_error(rec, file, **expected)
