"""Recording format v1: the validating reader, the summary, `strokelab validate`, the JSON Schema.

The helpers (a small simulated recording, text-level CSV edits, a folder snapshot) are in
tests/helpers/recordings.py; the markers3d, poses, frames and schema checks in test_recording_streams.py.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mocap.base import rotations as quat
from mocap.io import read_recording
from mocap.base import InputError
from mocap.io import STREAM_COLUMNS, Recording, summarize
from tests.helpers.recordings import edit_session, expect_error, read_rows, snapshot, write_rows


# ------------------------------------------------------------------------------------------------
# valid recordings

def test_round_trip_keeps_values_dtypes_and_extra_keys(tmp_path):
    from mocap.sim import simulate_session

    rec = simulate_session(n_strokes=2, seed=5)
    rec.session["source"] = "test rig"
    rec.session.setdefault("optical", {})["kind"] = "markers"
    rec.save(tmp_path / "rec")
    back = Recording.load(tmp_path / "rec")
    assert back.session["source"] == "test rig" and back.session["optical"]["kind"] == "markers"
    assert set(back.streams) == set(rec.streams)
    for role, frame in rec.streams.items():
        got = back.streams[role]
        assert list(got.columns) == STREAM_COLUMNS[role]
        assert len(got) == len(frame)
        for col in STREAM_COLUMNS[role]:
            if col == "camera":
                assert isinstance(got[col].dtype, pd.CategoricalDtype)
                assert (got[col].astype(str).to_numpy() == frame[col].astype(str).to_numpy()).all()
            elif col in ("marker", "stroke"):
                assert got[col].dtype == np.int64
                np.testing.assert_array_equal(got[col].to_numpy(), frame[col].to_numpy())
            else:
                assert got[col].dtype == np.float64
                # written with 9 significant digits
                np.testing.assert_allclose(got[col].to_numpy(), frame[col].to_numpy(), rtol=1e-8, atol=1e-12)
    assert back.imu is back.streams["imu"] and back.poses is None
    assert back.optical_kind == "markers"
    assert back.rig.camera_names == rec.rig.camera_names


def test_loading_writes_nothing_into_the_folder(rec_dir):
    before = snapshot(rec_dir)
    read_recording(rec_dir)
    with pytest.raises(InputError):
        (rec_dir / "imu.csv").write_text("t,gx\n")
        before = snapshot(rec_dir)
        read_recording(rec_dir)
    assert snapshot(rec_dir) == before


def test_session_json_path_is_accepted(base):
    assert read_recording(base / "session.json").path == base


def test_sample_recording_loads(sample_path):
    rec = Recording.load(sample_path)
    assert rec.imu is not None and rec.optical_kind is not None
    s = rec.summary()
    assert abs(s["streams"]["imu"]["rate_hz"] - rec.rig.imu.rate_hz) < 0.01 * rec.rig.imu.rate_hz


REAL = ["broad-09-fast-rotation", "broad-14-slow-translation", "applewatch-fast-backhand-topspin",
        "applewatch-slow-block"]


@pytest.mark.parametrize("name", REAL)
def test_real_recordings_load(shared_data, name):
    folder = shared_data / name
    if not folder.is_dir():
        pytest.skip(f"{name} not present")
    rec = Recording.load(folder)
    imu = rec.imu
    assert len(imu) > 1000
    # physics sanity of what was accepted: a resting accelerometer reads about |g| in m/s²
    assert 8.0 < np.median(np.linalg.norm(imu[["ax", "ay", "az"]].to_numpy(), axis=1)) < 20.0
    s = summarize(rec)
    nominal = rec.session["imu"]["rate_hz"]
    assert abs(s["streams"]["imu"]["rate_hz"] - nominal) < 0.02 * nominal
    if "poses" in rec.streams:
        q = rec.poses[["qw", "qx", "qy", "qz"]].to_numpy()
        assert np.abs(np.linalg.norm(q, axis=1) - 1).max() < 1e-3
        assert s["strokes"] == len(rec.strokes) > 0
    # the extra keys of these sessions (source, play, placement, optical.kind) are kept
    assert set(rec.session) >= {"format", "version", "files"}


def test_summary_measures_rates_gaps_and_blobs(rec_dir):
    rows = read_rows(rec_dir / "imu.csv")
    rate = json.loads((rec_dir / "session.json").read_text())["imu"]["rate_hz"]
    gap = 40  # remove 40 samples → a gap of 41 periods
    write_rows(rec_dir / "imu.csv", rows[:201] + rows[201 + gap:])
    rec = read_recording(rec_dir)
    s = rec.summary(gap_periods=3)
    imu = s["streams"]["imu"]
    assert imu["rows"] == len(rows) - 1 - gap
    assert abs(imu["rate_hz"] - rate) < 0.01 * rate
    assert imu["gaps"] == 1
    assert abs(imu["longest_gap_s"] - (gap + 1) / rate) < 0.2 / rate
    markers = rec.markers
    for name, cam in s["cameras"].items():
        m = markers[markers["camera"] == name]
        frames = m.groupby("t")["u"].count()
        assert cam["frames"] == len(frames)
        assert cam["blobs_per_frame"] == pytest.approx(frames.mean())
        assert sum(cam["blob_histogram"].values()) == cam["frames"]
        assert abs(cam["rate_hz"] - rec.rig.camera(name).rate_hz) < 0.5
    t_all = np.concatenate([rec.imu.t, rec.markers.t, rec.truth.t])
    assert s["duration_s"] == pytest.approx(t_all.max() - t_all.min())


def test_summary_of_an_in_memory_recording_matches_the_loaded_one(tmp_path):
    from mocap.io import format_summary
    from mocap.sim import simulate_session

    rec = simulate_session(n_strokes=1, seed=2)
    mem = rec.summary()
    rec.save(tmp_path / "rec")
    disk = Recording.load(tmp_path / "rec").summary()
    assert "not validated" in format_summary(mem) and "valid (format v1)" in format_summary(disk)
    for name, cam in mem["cameras"].items():
        assert cam["frames"] == disk["cameras"][name]["frames"]
        assert cam["blob_histogram"] == disk["cameras"][name]["blob_histogram"]
    assert mem["duration_s"] == pytest.approx(disk["duration_s"], abs=1e-6)


def test_unknown_roles_are_ignored_but_must_be_plain_names(rec_dir):
    edit_session(rec_dir, lambda s: s["files"].update(video="not-there.mp4"))
    rec = read_recording(rec_dir)
    assert rec.summary()["ignored_files"] == {"video": "not-there.mp4"}
    edit_session(rec_dir, lambda s: s["files"].update(video="../video.mp4"))
    expect_error(rec_dir, "session.json", field="files.video")


def test_markers_camera_saw_nothing_row(rec_dir):
    rows = read_rows(rec_dir / "markers.csv")
    t_last = float(rows[-1][0])
    cams = sorted({r[1] for r in rows[1:]})
    write_rows(rec_dir / "markers.csv", rows + [[f"{t_last + 1 / 60:.9g}", cams[0], "", ""]])
    rec = read_recording(rec_dir)
    summary = rec.summary()["cameras"][cams[0]]
    assert summary["blob_histogram"]["0"] == 1
    # the empty row must be alone in its frame
    write_rows(rec_dir / "markers.csv", rows + [[rows[-1][0], rows[-1][1], "", ""]])
    expect_error(rec_dir, "markers.csv", row=len(rows), field="u")
    # u and v are empty together or not at all
    write_rows(rec_dir / "markers.csv", rows + [[f"{t_last + 1 / 60:.9g}", cams[0], "12.5", ""]])
    expect_error(rec_dir, "markers.csv", row=len(rows), field="v")


def test_markers_rows_are_in_time_order_over_all_cameras(rec_dir):
    """recording-v1: within a stream times strictly increase, the rows of one camera frame sharing a
    time; so markers.csv is in time order as a whole, not only per camera."""
    rows = read_rows(rec_dir / "markers.csv")
    header, body = rows[0], rows[1:]
    # the cameras of one time in any order (the last camera's rows first): valid
    write_rows(rec_dir / "markers.csv", [header] + sorted(body, key=lambda r: (float(r[0]), r[1] != body[-1][1])))
    read_recording(rec_dir)
    # grouped by camera (times restart for the second camera): invalid, at the second camera's first row
    by_camera = sorted(body, key=lambda r: r[1])
    second = next(i for i, r in enumerate(by_camera) if r[1] != by_camera[0][1])
    write_rows(rec_dir / "markers.csv", [header] + by_camera)
    expect_error(rec_dir, "markers.csv", row=second + 1, field="t")
    # one camera's frame moved after a later frame of the same camera: invalid
    cam = body[0][1]
    idx = [i for i, r in enumerate(body) if r[1] == cam]
    later = next(i for i in idx if body[i][0] != body[idx[0]][0])
    moved = body[:]
    moved.insert(later, moved.pop(idx[0]))
    write_rows(rec_dir / "markers.csv", [header] + moved)
    expect_error(rec_dir, "markers.csv", field="t")


# ------------------------------------------------------------------------------------------------
# session.json

@pytest.mark.parametrize("text, field", [
    ("{not json", None),
    ("[1, 2, 3]", None),
    ('{"format": "strokelab-recording", "version": 1, "files": {"imu": "imu.csv"}, "gravity": [0, 0, NaN]}', None),
])
def test_session_not_json_or_not_an_object(rec_dir, text, field):
    (rec_dir / "session.json").write_text(text)
    expect_error(rec_dir, "session.json", field=field)


@pytest.mark.parametrize("key", ["format", "version", "files"])
def test_session_missing_required_key(rec_dir, key):
    edit_session(rec_dir, lambda s: s.pop(key))
    expect_error(rec_dir, "session.json", field=key)


@pytest.mark.parametrize("edit, field", [
    (lambda s: s.update(version=2), "version"),
    (lambda s: s.update(version=True), "version"),
    (lambda s: s.update(format="other"), "format"),
    (lambda s: s["imu"].pop("rate_hz"), "imu.rate_hz"),
    (lambda s: s["paddle"].pop("imu"), "paddle.imu"),
    (lambda s: (s["paddle"].pop("markers"), s["paddle"].pop("led_axis", None)), "paddle.markers"),
    (lambda s: s.update(cameras=s["cameras"][:1]), "cameras"),
    (lambda s: s.update(gravity=[0, 0, -1.0]), "gravity"),
    (lambda s: s["files"].update(poses="truth.csv"), "files"),
    (lambda s: s.update(files={"strokes": "truth_strokes.csv"}), "files"),
    (lambda s: s["cameras"][0].update(dist=["a", "b", "c", "d", "e"]), "cameras[0].dist"),
    (lambda s: s["cameras"][0].update(width=-3), "cameras[0].width"),
    (lambda s: s["cameras"][1].update(name="../ir1"), "cameras[1].name"),
])
def test_session_bad_content(rec_dir, edit, field):
    edit_session(rec_dir, edit)
    expect_error(rec_dir, "session.json", field=field)


@pytest.mark.parametrize("name", ["../imu.csv", "sub/imu.csv", "/etc/passwd", "..", "C:imu.csv", "", 3])
def test_files_entry_must_be_a_plain_name(rec_dir, name):
    (rec_dir / "sub").mkdir()
    shutil.copy(rec_dir / "imu.csv", rec_dir / "sub" / "imu.csv")
    edit_session(rec_dir, lambda s: s["files"].update(imu=name))
    expect_error(rec_dir, "session.json", field="files.imu")


def test_files_symlink_out_of_the_folder_is_not_followed(rec_dir, tmp_path):
    outside = tmp_path / "outside.csv"
    shutil.move(rec_dir / "imu.csv", outside)
    (rec_dir / "imu.csv").symlink_to(outside)
    expect_error(rec_dir, "session.json", field="files.imu")
    # a link inside the folder is harmless
    (rec_dir / "imu.csv").unlink()
    shutil.move(outside, rec_dir / "imu-real.csv")
    (rec_dir / "imu.csv").symlink_to("imu-real.csv")
    read_recording(rec_dir)


def test_missing_file(rec_dir):
    (rec_dir / "truth.csv").unlink()
    expect_error(rec_dir, "session.json", field="files.truth")


# ------------------------------------------------------------------------------------------------
# stream content

def test_missing_column(rec_dir):
    rows = read_rows(rec_dir / "imu.csv")
    k = rows[0].index("gy")
    write_rows(rec_dir / "imu.csv", [r[:k] + r[k + 1:] for r in rows])
    expect_error(rec_dir, "imu.csv", field="gy")


@pytest.mark.parametrize("file, value", [("imu.csv", "abc"), ("truth.csv", "1.2.3"), ("markers.csv", "x1"),
                                         ("imu.csv", ""), ("imu.csv", "nan"), ("imu.csv", "inf"),
                                         ("truth_strokes.csv", "-inf")])
def test_bad_cell_is_reported_with_row_and_field(rec_dir, file, value):
    rows = read_rows(rec_dir / file)
    r = min(2, len(rows) - 1)
    c = len(rows[0]) - 1  # last column: numeric in every stream
    rows[r][c] = value
    write_rows(rec_dir / file, rows)
    expect_error(rec_dir, file, row=r, field=rows[0][c])


def test_duplicate_and_backward_timestamps(rec_dir):
    rows = read_rows(rec_dir / "imu.csv")
    write_rows(rec_dir / "imu.csv", rows[:11] + [rows[10]] + rows[11:])
    exc = expect_error(rec_dir, "imu.csv", row=11, field="t")
    assert "duplicate" in exc.message
    rows[5][0], rows[6][0] = rows[6][0], rows[5][0]
    write_rows(rec_dir / "imu.csv", rows)
    exc = expect_error(rec_dir, "imu.csv", row=6, field="t")
    assert "backwards" in exc.message


def _scale_columns(path: Path, columns, factor: float) -> None:
    frame = pd.read_csv(path)
    frame[list(columns)] *= factor
    frame.to_csv(path, index=False, float_format="%.9g")


def test_gyro_in_degrees_per_second_is_rejected(rec_dir):
    _scale_columns(rec_dir / "imu.csv", ["gx", "gy", "gz"], np.rad2deg(1.0))
    exc = expect_error(rec_dir, "imu.csv")
    assert exc.field in ("gx", "gy", "gz") and "deg/s" in exc.message and exc.row is not None


def test_gyro_in_degrees_per_second_at_rest_is_rejected(tmp_path):
    """A session that never exceeds the range: caught by the resting-gyro plausibility test."""
    from mocap.io import DEFAULT_RIG, load_rig

    rig = load_rig(DEFAULT_RIG)
    n, rate = 4000, 400.0
    rng = np.random.default_rng(0)
    t = np.arange(n) / rate
    up_sensor = quat.rotate_inverse(rig.paddle.imu_quaternion, np.array([0.0, 0.0, 9.81]))
    accel = up_sensor + 0.01 * rng.standard_normal((n, 3))
    gyro_dps = np.array([1.5, -2.0, 0.8]) + 0.05 * rng.standard_normal((n, 3))  # bias in °/s
    imu = pd.DataFrame(np.column_stack([t, gyro_dps, accel]), columns=STREAM_COLUMNS["imu"])
    Recording(rig.to_session(), rig, {"imu": imu}).save(tmp_path / "rest")
    exc = expect_error(tmp_path / "rest", "imu.csv", field="gx,gy,gz")
    assert "deg/s" in exc.message
    imu[["gx", "gy", "gz"]] = np.deg2rad(gyro_dps)  # the same data in rad/s is fine
    Recording(rig.to_session(), rig, {"imu": imu}).save(tmp_path / "rest", overwrite=True)
    read_recording(tmp_path / "rest")


def test_accelerometer_in_g_is_rejected(rec_dir):
    _scale_columns(rec_dir / "imu.csv", ["ax", "ay", "az"], 1 / 9.81)
    exc = expect_error(rec_dir, "imu.csv", field="ax,ay,az")
    assert "looks like g" in exc.message


def test_accelerometer_beyond_declared_range(rec_dir):
    rows = read_rows(rec_dir / "imu.csv")
    rows[7][rows[0].index("ay")] = str(20 * 9.81)  # declared ±16 g
    write_rows(rec_dir / "imu.csv", rows)
    expect_error(rec_dir, "imu.csv", row=7, field="ay")


def test_unknown_camera(rec_dir):
    rows = read_rows(rec_dir / "markers.csv")
    rows[4][1] = "ir9"
    write_rows(rec_dir / "markers.csv", rows)
    exc = expect_error(rec_dir, "markers.csv", row=4, field="camera")
    assert "ir9" in exc.message


def test_blob_outside_the_image(rec_dir):
    rows = read_rows(rec_dir / "markers.csv")
    rows[3][2] = "0.52"  # normalised coordinates, not pixels, would be inside; -3 px is not
    rows[3][3] = "-3"
    write_rows(rec_dir / "markers.csv", rows)
    expect_error(rec_dir, "markers.csv", row=3, field="v")


@pytest.mark.parametrize("factor", [1.01, 0.5, 0.0])
def test_non_unit_quaternion(rec_dir, factor):
    rows = read_rows(rec_dir / "truth.csv")
    for col in ("qw", "qx", "qy", "qz"):
        k = rows[0].index(col)
        rows[9][k] = repr(float(rows[9][k]) * factor)
    write_rows(rec_dir / "truth.csv", rows)
    expect_error(rec_dir, "truth.csv", row=9, field="qw,qx,qy,qz")


def test_strokes_checks(rec_dir):
    rows = read_rows(rec_dir / "truth_strokes.csv")
    bad = [r[:] for r in rows]
    bad[1][2] = bad[1][1]
    write_rows(rec_dir / "truth_strokes.csv", bad)
    expect_error(rec_dir, "truth_strokes.csv", row=1, field="t_end")
    bad = [r[:] for r in rows]
    bad[1][0] = "0.5"
    write_rows(rec_dir / "truth_strokes.csv", bad)
    expect_error(rec_dir, "truth_strokes.csv", row=1, field="stroke")
