"""Recording format v1, continued: markers3d, poses and frames streams, the JSON Schema and `strokelab validate`."""
from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mocap.io import SCHEMA_PATH, read_frame, read_recording, session_schema
from mocap.base import InputError
from mocap.io import Recording
from strokelab.cli import main as cli_main
from tests.helpers.recordings import expect_error, optical_variant, read_rows, snapshot, write_rows


# ------------------------------------------------------------------------------------------------
# markers3d, poses and frames

def test_markers3d_stream(rec_dir):
    optical_variant(rec_dir, "markers3d")
    rec = read_recording(rec_dir)
    assert rec.optical_kind == "markers3d" and rec.markers3d["marker"].dtype == np.int64
    rows = read_rows(rec_dir / "markers3d.csv")
    rows[5][2:5] = ["", "", ""]  # a missing marker may have empty x, y, z
    write_rows(rec_dir / "markers3d.csv", rows)
    read_recording(rec_dir)
    bad = [r[:] for r in rows]
    bad[4][1] = "3"  # only markers 0..2 exist
    write_rows(rec_dir / "markers3d.csv", bad)
    expect_error(rec_dir, "markers3d.csv", row=4, field="marker")
    bad = [r[:] for r in rows]
    bad[2][1] = bad[1][1]  # the same marker twice at one time
    write_rows(rec_dir / "markers3d.csv", bad)
    expect_error(rec_dir, "markers3d.csv", row=2, field="marker")


def test_poses_stream(rec_dir):
    optical_variant(rec_dir, "poses")
    rec = read_recording(rec_dir)
    assert rec.optical_kind == "poses" and len(rec.poses) > 10
    rows = read_rows(rec_dir / "poses.csv")
    rows[3][4] = "2.0"
    write_rows(rec_dir / "poses.csv", rows)
    expect_error(rec_dir, "poses.csv", row=3, field="qw,qx,qy,qz")


def _write_frames(rec_dir: Path, camera: str, n: int = 3, size=(480, 640), dtype=np.uint8) -> None:
    import cv2

    folder = rec_dir / "frames" / camera
    folder.mkdir(parents=True, exist_ok=True)
    pd.DataFrame({"index": np.arange(n), "t": np.arange(n) / 60.0}).to_csv(folder / "times.csv", index=False)
    for k in range(n):
        image = np.full(size, 7 + k, dtype=dtype)
        cv2.imwrite(str(folder / f"{k:06d}.png"), image)


def test_frames_are_indexed_and_read_lazily_with_checks(rec_dir):
    _write_frames(rec_dir, "ir0")
    _write_frames(rec_dir, "ir1", n=2, size=(480, 640, 3))
    rec = read_recording(rec_dir)
    assert set(rec.frames) == {"ir0", "ir1"} and rec.frames["ir0"]["index"].dtype == np.int64
    image = read_frame(rec, "ir0", 2)
    assert image.shape == (480, 640) and image.dtype == np.uint8 and image[0, 0] == 9
    assert rec.read_frame("ir0", 1)[5, 5] == 8
    with pytest.raises(InputError, match="grayscale"):
        read_frame(rec, "ir1", 0)
    with pytest.raises(InputError, match="not listed"):
        read_frame(rec, "ir0", 3)
    _write_frames(rec_dir, "ir1", n=2, size=(240, 320))
    with pytest.raises(InputError, match="does not match"):
        read_frame(read_recording(rec_dir), "ir1", 1)
    _write_frames(rec_dir, "ir1", n=2, dtype=np.uint16)
    with pytest.raises(InputError, match="8-bit"):
        read_frame(read_recording(rec_dir), "ir1", 1)


def test_frames_folder_checks(rec_dir):
    _write_frames(rec_dir, "ir0")
    (rec_dir / "frames" / "ir0" / "000001.png").unlink()
    expect_error(rec_dir, "times.csv", row=2, field="index")
    _write_frames(rec_dir, "ir0")
    _write_frames(rec_dir, "ir7")
    expect_error(rec_dir, "ir7", field="camera")
    shutil.rmtree(rec_dir / "frames" / "ir7")
    rows = read_rows(rec_dir / "frames" / "ir0" / "times.csv")
    rows[3][1] = rows[2][1]
    write_rows(rec_dir / "frames" / "ir0" / "times.csv", rows)
    expect_error(rec_dir, "times.csv", row=3, field="t")


# ------------------------------------------------------------------------------------------------
# JSON Schema and the command line

def test_schema_ships_and_agrees_with_the_reader(rec_dir, shared_data):
    jsonschema = pytest.importorskip("jsonschema")
    import importlib.resources

    assert (importlib.resources.files("mocap.io") / "schemas" / "session.schema.json").is_file()
    assert SCHEMA_PATH.is_file()
    validator = jsonschema.Draft202012Validator(session_schema())
    jsonschema.Draft202012Validator.check_schema(session_schema())
    good = json.loads((rec_dir / "session.json").read_text())
    assert not list(validator.iter_errors(good))
    for path in shared_data.glob("*/session.json"):
        assert not list(validator.iter_errors(json.loads(path.read_text()))), path
    for edit in (lambda s: s.pop("files"), lambda s: s.update(version=2),
                 lambda s: s["files"].update(imu="../imu.csv"), lambda s: s["imu"].pop("rate_hz"),
                 lambda s: s.update(cameras=s["cameras"][:1]), lambda s: s["files"].update(poses="p.csv"),
                 lambda s: s["files"].update(imu="imu..csv"), lambda s: s.update(files={"ball": "ball.csv"})):
        bad = json.loads(json.dumps(good))
        edit(bad)
        assert list(validator.iter_errors(bad))
        (rec_dir / "session.json").write_text(json.dumps(bad))
        with pytest.raises(InputError):  # the reader rejects what the schema rejects
            read_recording(rec_dir)


def test_cli_validate_ok(base, capsys):
    assert cli_main(["validate", str(base)]) == 0
    out = capsys.readouterr().out
    assert "valid" in out and "imu" in out and "blobs/frame" in out
    assert cli_main(["validate", "--json", str(base)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["streams"]["imu"]["rows"] > 0


def test_cli_validate_bad_input_one_line_exit_2_nothing_written(rec_dir, tmp_path, capsys, monkeypatch):
    rows = read_rows(rec_dir / "imu.csv")
    rows[12][3] = "oops"
    write_rows(rec_dir / "imu.csv", rows)
    monkeypatch.chdir(tmp_path)
    before, cwd_before = snapshot(rec_dir), sorted(os.listdir(tmp_path))
    assert cli_main(["validate", str(rec_dir)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "imu.csv" in lines[0] and "row 12" in lines[0] and "'gz'" in lines[0]
    assert snapshot(rec_dir) == before and sorted(os.listdir(tmp_path)) == cwd_before


def test_simulated_frames_load_and_read(tmp_path):
    from mocap.sim import render_frames, simulate_session

    rec = simulate_session(n_strokes=1, seed=4)
    rec.save(tmp_path / "rec", extra=lambda tmp: render_frames(rec, tmp, t_range=(0.0, 0.1)))
    back = Recording.load(tmp_path / "rec")
    assert set(back.frames) == set(back.rig.camera_names)
    for name, times in back.frames.items():
        first = int(times["index"].iat[0])
        image = back.read_frame(name, first)
        cam = back.rig.camera(name)
        assert image.shape == (cam.height, cam.width) and image.dtype == np.uint8
        # the frame's time is one of that camera's markers.csv frame times
        m = back.markers
        assert np.isin(times["t"].to_numpy(), m.loc[m["camera"] == name, "t"].to_numpy()).all()
    s = back.summary()
    assert s["frames"] == {n: len(f) for n, f in back.frames.items()}


def test_frame_image_symlink_out_of_the_folder_is_not_followed(rec_dir, tmp_path):
    _write_frames(rec_dir, "ir0")
    _write_frames(rec_dir, "ir1")
    outside = tmp_path / "outside.png"
    shutil.move(rec_dir / "frames" / "ir0" / "000001.png", outside)
    (rec_dir / "frames" / "ir0" / "000001.png").symlink_to(outside)
    rec = read_recording(rec_dir)
    rec.read_frame("ir0", 0)
    with pytest.raises(InputError, match="symbolic link"):
        rec.read_frame("ir0", 1)


@pytest.mark.parametrize("style, level", [("backhand", "vigorous"), ("forehand", "normal"), ("forehand", "vigorous")])
def test_simulated_sessions_of_every_kind_pass_the_unit_checks(tmp_path, style, level):
    """No false alarms of the unit-slip and range checks on fast (possibly saturating) strokes."""
    from mocap.sim import simulate_session

    rec = simulate_session(n_strokes=3, seed=7, style=style, level=level)
    rec.save(tmp_path / "rec")
    back = Recording.load(tmp_path / "rec")
    assert len(back.imu) == len(rec.imu)


@pytest.mark.slow
def test_markers3d_recording_fuses(rec_dir, tmp_path):
    """A recording with labelled 3-D markers (no pixels) fuses through the clock and mount checks,
    whose innovations then come one row per marker (``(N, M, 3)``); it crashed with an internal error."""
    optical_variant(rec_dir, "markers3d")
    assert cli_main(["fuse", str(rec_dir), "--out", str(tmp_path / "out"), "-q"]) == 0
    fused = pd.read_csv(tmp_path / "out" / "trajectory.csv")
    truth = pd.read_csv(rec_dir / "truth.csv")
    err = np.linalg.norm(fused[["px", "py", "pz"]].to_numpy()
                         - np.column_stack([np.interp(fused.t, truth.t, truth[k]) for k in ("px", "py", "pz")]), axis=1)
    assert np.sqrt(np.mean(err ** 2)) < 2e-3
