"""Rules of recording-v1 (shared/spec/recording-v1.md) the reader once bent: each test writes a tiny
recording (an IMU at rest, 2 s) in tmp_path and checks one rule, naming file, row and field.

The spec's words each test holds the reader to are quoted in its docstring.
"""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from mocap.io import read_json_object, read_recording
from strokelab.cli import main
from tests.helpers.recordings import edit_session, expect_error, snapshot

RATE = 100.0
CAMERAS = [{"name": name, "rate_hz": 60, "width": 640, "height": 480,
            "K": [[600, 0, 320], [0, 600, 240], [0, 0, 1]], "dist": [-0.1, 0.02, 0, 0, 0],
            "R": R, "t": t} for name, R, t in (("ir0", [[1, 0, 0], [0, 1, 0], [0, 0, 1]], [0, 0, 2]),
                                               ("ir1", [[0, 1, 0], [-1, 0, 0], [0, 0, 1]], [0.3, 0, 2]))]


def tiny(folder, files=None, imu=True, **session):
    """A recording folder: imu.csv (2 s at rest, 100 Hz, unless not ``imu``), ``files`` (name → CSV
    text, role from the name) and ``session`` keys; returns the folder."""
    folder.mkdir()
    roles = {}
    if imu:
        t = np.arange(0.0, 2.0, 1.0 / RATE)
        pd.DataFrame({"t": t, "gx": 0.0, "gy": 0.0, "gz": 0.0, "ax": 0.0, "ay": 0.0, "az": 9.81}).to_csv(
            folder / "imu.csv", index=False)
        roles["imu"] = "imu.csv"
    for name, text in (files or {}).items():
        (folder / name).write_text(text)
        roles[name.removesuffix(".csv")] = name
    doc = {"format": "strokelab-recording", "version": 1, "imu": {"rate_hz": RATE},
           "paddle": {"imu": {"position": [0, 0, 0], "quaternion": [1, 0, 0, 0]}}, "files": roles, **session}
    (folder / "session.json").write_text(json.dumps(doc))
    return folder


# ------------------------------------------------------------------------------------------------
# session.json

def test_a_session_json_with_a_byte_order_mark_is_read(tmp_path):
    """The spec says nothing of encodings; JSON (RFC 8259) lets a parser ignore a BOM, and Windows
    editors write one: session.json (and the CSV header) with a UTF-8 BOM read as without."""
    rec = tiny(tmp_path / "rec")
    for name in ("session.json", "imu.csv"):
        path = rec / name
        path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes())
    loaded = read_recording(rec)
    assert loaded.session["format"] == "strokelab-recording" and list(loaded.imu.columns)[0] == "t"
    assert read_json_object(rec / "session.json")["version"] == 1
    (rec / "session.json").write_bytes(b"\xff\xfe{}")                   # UTF-16: still not UTF-8
    expect_error(rec, "session.json")


def test_empty_lines_at_the_end_of_a_csv_are_not_rows(tmp_path):
    """The spec is silent; editors leave empty lines at the end: ignored there (with CRLF too, and in
    markers-like files with a categorical column), but an empty line between rows is a row of empty
    cells, refused at its row."""
    rec = tiny(tmp_path / "rec", {"ball2d.csv": GOOD_2D.replace("\n", "\r\n") + "\r\n\r\n"}, cameras=CAMERAS)
    text = (rec / "imu.csv").read_text()
    (rec / "imu.csv").write_text(text + "\n\n")
    loaded = read_recording(rec)
    assert len(loaded.imu) == 200 and len(loaded.streams["ball2d"]) == 4
    lines = text.splitlines()
    (rec / "imu.csv").write_text("\n".join(lines[:3] + [""] + lines[3:]) + "\n")
    expect_error(rec, "imu.csv", row=3, field="t")


def test_a_ball_stream_alone_is_not_a_recording(tmp_path):
    """"imu.csv (optional when an optical stream is present)", the optical streams "(optional when
    imu.csv is present)": one of them is required, a ball.csv does not stand in for both."""
    rec = tiny(tmp_path / "rec", {"ball.csv": "t,x,y,z\n0.0,1.0,0.1,0.3\n0.01,0.99,0.1,0.3\n"}, imu=False)
    exc = expect_error(rec, "session.json", field="files")
    assert "ball stream alone" in exc.message


@pytest.mark.parametrize("name", ["imu..csv", "..imu.csv", "a..b"])
def test_a_file_name_with_dot_dot_is_an_error(tmp_path, name):
    """files: "a name with a path separator or `..` is an error, never followed"."""
    rec = tiny(tmp_path / "rec")
    (rec / "imu.csv").rename(rec / name)
    edit_session(rec, lambda s: s["files"].update(imu=name))
    expect_error(rec, "session.json", field="files.imu")


def test_gravity_points_down_the_world_z_axis(tmp_path):
    """"World frame: right-handed, z up": a y-up world's gravity is an error; a table a degree off
    level is not."""
    rec = tiny(tmp_path / "rec", gravity=[0.0, -9.81, 0.0])
    exc = expect_error(rec, "session.json", field="gravity")
    assert "z up" in exc.message
    g = 9.81 * np.array([np.sin(np.radians(2.0)), 0.0, -np.cos(np.radians(2.0))])
    edit_session(rec, lambda s: s.update(gravity=g.tolist()))
    read_recording(rec)


def test_distortion_is_the_five_coefficient_model(tmp_path):
    """cameras: "`dist` OpenCV distortion [k1, k2, p1, p2, k3]": an 8-vector of OpenCV's rational
    model is read only when k4..k6 are zero (dropping them would move the pixels)."""
    cams = json.loads(json.dumps(CAMERAS))
    cams[1]["dist"] = [-0.1, 0.02, 0, 0, 0, 0.0, 0.0, 0.0]
    rec = tiny(tmp_path / "rec", cameras=cams)
    assert read_recording(rec).rig.cameras[1].dist.tolist() == [-0.1, 0.02, 0, 0, 0]
    cams[1]["dist"][5] = 0.3
    edit_session(rec, lambda s: s.update(cameras=cams))
    exc = expect_error(rec, "session.json", field="cameras[1].dist")
    assert "k4" in exc.message


# ------------------------------------------------------------------------------------------------
# ball.csv: "t,x,y,z then optional flight", "a frame without a ball has no row"

def ball_rows(n=6, t0=0.0, flight=None):
    return "".join(f"{t0 + k / 100:.2f},{1.5 - 0.05 * k:.3f},0.1,0.3" + ("" if flight is None else f",{flight}")
                   + "\n" for k in range(n))


def test_ball_csv_is_the_points_form(tmp_path):
    """ball.csv is "ball-centre position in the world (table) frame"; per-camera pixels are
    ball2d.csv's: a pixel-form ball.csv is an error that says where pixels go."""
    rec = tiny(tmp_path / "rec", {"ball.csv": "t,x,y,z,flight\n" + ball_rows(flight=-3)})
    frame = read_recording(rec).streams["ball"]
    assert frame.attrs["form"] == "points" and frame["flight"].tolist() == [-3] * 6   # "an integer id"
    (rec / "ball.csv").write_text("t,camera,u,v\n0.0,ir0,320,240\n0.0,ir1,300,200\n")
    edit_session(rec, lambda s: s.update(cameras=CAMERAS))
    exc = expect_error(rec, "ball.csv", field="x")
    assert "ball2d.csv" in exc.message


def test_ball_csv_has_no_empty_rows(tmp_path):
    """"a frame without a ball has no row": empty x,y,z cells are an error at their row."""
    rec = tiny(tmp_path / "rec", {"ball.csv": "t,x,y,z\n" + ball_rows(3) + "0.03,,,\n" + ball_rows(2, 0.04)})
    expect_error(rec, "ball.csv", row=4, field="x")


def test_ball_csv_times_strictly_increase_over_the_file(tmp_path):
    """"within a stream they strictly increase": over the whole file, not only within a flight."""
    text = "t,x,y,z,flight\n" + ball_rows(4, 0.0, flight=0) + ball_rows(4, 0.02, flight=1)
    rec = tiny(tmp_path / "rec", {"ball.csv": text})
    expect_error(rec, "ball.csv", row=5, field="t")


def test_ball_flights_are_consecutive_integers(tmp_path):
    """"a flight runs from one hit to the next": a flight whose rows come back after another's is an
    error at its returning row; a non-integer id is one too."""
    text = "t,x,y,z,flight\n" + ball_rows(2, 0.0, 0) + ball_rows(2, 0.1, 1) + ball_rows(2, 0.2, 0)
    rec = tiny(tmp_path / "rec", {"ball.csv": text})
    exc = expect_error(rec, "ball.csv", row=5, field="flight")
    assert "flight 0 starts again after flight 1" in exc.message
    (rec / "ball.csv").write_text("t,x,y,z,flight\n" + ball_rows(2, 0.0, 0.5))
    expect_error(rec, "ball.csv", row=1, field="flight")


def test_ball_csv_in_millimetres(tmp_path):
    """SI units: a ball.csv in mm (the table several hundred "metres" away) is an error."""
    rows = "".join(f"{k / 100:.2f},{1500 - 50 * k},100,300\n" for k in range(5))
    exc = expect_error(tiny(tmp_path / "rec", {"ball.csv": "t,x,y,z\n" + rows}), "ball.csv", field="x,y,z")
    assert "mm" in exc.message


def test_a_ball_stream_on_another_clock(tmp_path):
    """"All times are seconds on one common clock": flights that never overlap the paddle's streams
    (here 1000 s after a 2 s IMU, e.g. in ms) are on another clock."""
    rec = tiny(tmp_path / "rec", {"ball.csv": "t,x,y,z\n" + ball_rows(4, 1000.0)})
    exc = expect_error(rec, "ball.csv", field="t")
    assert "one common clock" in exc.message


# ------------------------------------------------------------------------------------------------
# ball2d.csv: "ball detections per camera frame in raw pixels, like markers.csv"

GOOD_2D = "t,camera,u,v\n0.0,ir0,320.5,240.25\n0.0,ir1,300,200\n0.0166667,ir0,,\n0.0166667,ir1,301,201\n"


@pytest.mark.parametrize("rows, row, field", [
    ("0.0,ir0,320,240\n0.0,ir7,300,200\n", 2, "camera"),                 # not a camera of session.json
    ("0.0,ir0,320,240\n0.0,ir1,700,200\n", 2, "u"),                      # outside the 640 x 480 image
    ("0.0,ir0,320,\n", 1, "v"),                                          # u without v
    ("0.0,ir0,320,240\n0.0,ir0,,\n", 2, "u"),                            # "nothing seen" beside a detection
    ("0.0,ir0,320,240\n0.0,ir0,320,240\n", 2, "u"),                      # the same detection twice
    ("0.0166667,ir0,320,240\n0.0,ir1,300,200\n", 2, "t"),               # time back (another camera)
])
def test_ball2d_is_checked_like_markers(tmp_path, rows, row, field):
    rec = tiny(tmp_path / "rec", {"ball2d.csv": GOOD_2D}, cameras=CAMERAS)
    assert read_recording(rec).streams["ball2d"].attrs["form"] == "pixels"
    (rec / "ball2d.csv").write_text("t,camera,u,v\n" + rows)
    expect_error(rec, "ball2d.csv", row=row, field=field)


def test_ball2d_summary_is_per_camera(tmp_path, capsys):
    """The summary measures ball2d.csv per camera, like markers.csv (over all rows, the cameras' shared
    times made every interval a "gap" and the rate n/a)."""
    rows = "".join(f"{k / 60:.6f},{c},{300 + k},{200 + k}\n" for k in range(100) for c in ("ir0", "ir1"))
    rec = tiny(tmp_path / "rec", {"ball2d.csv": "t,camera,u,v\n" + rows}, cameras=CAMERAS)
    cams = read_recording(rec).summary()["streams"]["ball2d"]["cameras"]
    assert sorted(cams) == ["ir0", "ir1"] and all(c["frames"] == 100 and c["gaps"] == 0 for c in cams.values())
    assert abs(cams["ir1"]["rate_hz"] - 60) < 0.1
    assert main(["validate", str(rec)]) == 0
    assert "1.00 balls/frame" in capsys.readouterr().out


def test_ball2d_needs_two_cameras_in_session_json(tmp_path):
    """Like markers.csv, ball2d.csv names cameras of session.json: two or more are required."""
    rec = tiny(tmp_path / "rec", {"ball2d.csv": GOOD_2D}, cameras=CAMERAS[:1])
    expect_error(rec, "session.json", field="cameras")


def test_validate_names_the_rule_in_one_line_exit_2(tmp_path, capsys):
    """The command line: one line naming file, row and field, exit code 2, the folder untouched."""
    rec = tiny(tmp_path / "rec", {"ball.csv": "t,x,y,z\n" + ball_rows(2) + "0.02,,,\n"})
    before = sorted(p.name for p in rec.iterdir())
    assert main(["validate", str(rec)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "ball.csv, row 3, field 'x'" in err, err
    assert sorted(p.name for p in rec.iterdir()) == before


def test_no_command_writes_a_file_into_a_recording(tmp_path, capsys):
    """"strokelab reads it and never changes it": an output file in a recording folder is refused,
    with --force too (train-strokes and calibrate wrote one there, even over session.json)."""
    rec = tiny(tmp_path / "rec")
    before = snapshot(rec)
    assert main(["train-strokes", str(rec), "--out", str(rec / "model.json")]) == 2
    assert main(["train-strokes", str(rec), "--out", str(rec / "session.json"), "--force"]) == 2
    assert "recordings are never written into" in capsys.readouterr().err
    assert snapshot(rec) == before
