"""Recorded ball flights: ball.csv in both forms, validation, triangulation, strokelab predict."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from mocap.base import InputError
from mocap.io import read_ball, read_recording
from playback import ball as B
from strokelab.cli import main


@pytest.fixture(scope="module")
def fs():
    return B.incoming_flights(3, seed=8)


def _points_frame(fs):
    rows = [[t + 2.0 * i, *p, i] for i in range(len(fs)) for t, p in zip(fs.t[i], fs.p[i])]
    return pd.DataFrame(rows, columns=["t", "x", "y", "z", "flight"])


def _write_recording(folder, frame):
    """The flights as ball.csv beside an IMU at rest over their span (recording v1: a ball stream alone
    is not a recording, it needs an imu or optical stream)."""
    folder.mkdir()
    frame.to_csv(folder / "ball.csv", index=False)
    t = np.arange(0.0, frame["t"].max() + 0.01, 0.01)
    pd.DataFrame({"t": t, "gx": 0.0, "gy": 0.0, "gz": 0.0, "ax": 0.0, "ay": 0.0, "az": 9.81}).to_csv(
        folder / "imu.csv", index=False)
    (folder / "session.json").write_text(json.dumps({
        "format": "strokelab-recording", "version": 1, "imu": {"rate_hz": 100},
        "paddle": {"imu": {"position": [0, 0, 0], "quaternion": [1, 0, 0, 0]}},
        "files": {"imu": "imu.csv", "ball": "ball.csv"}}))
    return folder


def test_points_form_reads_into_flights(tmp_path, fs):
    rec = read_recording(_write_recording(tmp_path / "rec", _points_frame(fs)))
    got = B.recorded_flights(rec.streams["ball"])
    assert [g[0] for g in got] == [0, 1, 2]
    np.testing.assert_allclose(got[1][2], fs.p[1])
    # without the flight column, the 2 s gaps split the flights
    frame = _points_frame(fs).drop(columns="flight")
    frame.attrs["form"] = "points"
    assert [len(g[1]) for g in B.recorded_flights(frame)] == [len(t) for t in fs.t]


@pytest.mark.parametrize("edit, field", [(lambda f: f.assign(t=f["t"][::-1].to_numpy()), "t"),
                                         (lambda f: f.assign(flight=f["flight"] - 0.5), "flight"),
                                         (lambda f: f.drop(columns=["x"]).assign(q=1.0), "x")])
def test_bad_ball_csv_names_the_field(tmp_path, fs, edit, field):
    path = tmp_path / "ball.csv"
    edit(_points_frame(fs)).to_csv(path, index=False)
    with pytest.raises(InputError) as err:
        read_ball(path)
    assert field in str(err.value)


def test_pixels_form_is_triangulated_with_the_cameras(tmp_path, fs):
    cams = B.default_stereo()
    t, p = fs.t[0], fs.p[0]
    rows = []
    for cam in cams:
        uv = cam.project(p)
        rows += [[tk, cam.name, *uvk] for tk, uvk in zip(t, uv)]
    rows.append([t[0], "ball_left", np.nan, np.nan])                       # a missed detection row
    path = tmp_path / "ball.csv"
    pd.DataFrame(rows, columns=["t", "camera", "u", "v"]).sort_values("t", kind="stable").to_csv(path, index=False)
    frame = read_ball(path)
    assert frame.attrs["form"] == "pixels"
    (_, tt, pp), = B.recorded_flights(frame, cams)
    np.testing.assert_allclose(tt, t)
    np.testing.assert_allclose(pp, p, atol=1e-6)


def test_predict_command_writes_predictions_and_a_figure(tmp_path, fs):
    rec = _write_recording(tmp_path / "rec", _points_frame(fs))
    out = tmp_path / "out"
    assert main(["-q", "predict", str(rec), "--hit-x", "-0.1", "--out", str(out)]) == 0
    table = pd.read_csv(out / "predictions.csv")
    assert list(table.columns) == B.PREDICTION_COLUMNS
    assert set(table["flight"]) <= {0, 1, 2} and len(table) > 10
    assert (out / "predictions.png").stat().st_size > 1000
    scored = table.dropna(subset=["err_mm"])
    assert len(scored) and scored["err_mm"].median() < 30
    # each flight's own plane, 40 ms before its last observation (issue 15's real-flight measure)
    out2 = tmp_path / "own"
    assert main(["-q", "predict", str(rec), "--hit-before", "0.04", "--out", str(out2)]) == 0
    own = pd.read_csv(out2 / "predictions.csv")
    for i in range(len(fs)):
        want = np.interp(fs.t[i][-1] - 0.04, fs.t[i], fs.p[i][:, 0])
        np.testing.assert_allclose(own[own["flight"] == i]["x_hit"], want)
    assert own["err_mm"].notna().any()
    assert main(["-q", "predict", str(rec), "--hit-before", "0.04", "--hit-x", "0", "--out", str(out2),
                 "--force"]) == 2
    empty = tmp_path / "noball"
    empty.mkdir()
    (empty / "session.json").write_text(json.dumps({"format": "strokelab-recording", "version": 1, "files": {}}))
    assert main(["-q", "predict", str(empty), "--out", str(out)]) == 2
    # the report of that folder shows the predictions (and a folder without them has no such section)
    assert main(["-q", "report", str(out)]) == 0
    page = (out / "report.html").read_text(encoding="utf-8")
    assert 'id="predictions"' in page and "median error 50" in page and (out / "figures" / "predictions.png").is_file()
    (out / "predictions.csv").unlink()
    assert main(["-q", "report", str(out), "--force"]) == 0
    assert "Predictions" not in (out / "report.html").read_text(encoding="utf-8")
    assert not (out / "figures" / "predictions.png").exists()
