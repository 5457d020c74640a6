"""What a new user gets wrong, run through the CLI as they run it (found by the newcomer pass on
shared/data): quaternions in [x, y, z, w] order, misspelt session.json keys, unlisted stream files,
units (cm, gravity-free acceleration, normalised pixels, upper-case headers), a tracker's lost-sample
marks, epoch clocks, paths that are not a recording, out-of-range segment options, a report for the
wrong recording, a refused batch. Each was accepted silently or answered with a line that did not
say what to do."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pandas as pd
import pytest

from strokelab.cli import main
from tests.helpers.recordings import edit_session, optical_variant


def _xyzw(path):
    frame = pd.read_csv(path)
    q = frame[["qw", "qx", "qy", "qz"]].to_numpy()
    frame[["qw", "qx", "qy", "qz"]] = q[:, [1, 2, 3, 0]]
    frame.to_csv(path, index=False, float_format="%.9g")


@pytest.fixture
def rec(sample_path, tmp_path):
    return shutil.copytree(sample_path, tmp_path / "rec")


def _error(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def test_real_poses_in_xyzw_order_are_refused_naming_the_columns(shared_data, tmp_path, capsys):
    """BROAD-14 (slow translations, little turning) with its OptiTrack quaternions as [x, y, z, w]."""
    rec = shutil.copytree(shared_data / "broad-14-slow-translation", tmp_path / "rec")
    for p in rec.iterdir():
        p.chmod(0o644)
    assert main(["validate", str(rec)]) == 0
    capsys.readouterr()
    _xyzw(rec / "poses.csv")
    assert main(["validate", str(rec)]) == 2
    line = _error(capsys)
    assert "poses.csv, field 'qw,qx,qy,qz'" in line and "read as [x, y, z, w]" in line


def test_simulated_poses_in_xyzw_order_are_refused(rec, capsys):
    optical_variant(rec, "poses")
    _xyzw(rec / "poses.csv")
    assert main(["validate", "--json", str(rec)]) == 2
    error = json.loads(capsys.readouterr().out)["error"]
    assert error["file"].endswith("poses.csv") and error["field"] == "qw,qx,qy,qz"


@pytest.mark.parametrize("edit, says", [
    (lambda s: s["imu"].update(Placement="wrist"), "'imu.Placement' is not a key strokelab reads, so it is ignored: "
                                                   "did you mean 'imu.placement'?"),
    (lambda s: s["imu"].update(gyro_range_DPS=s["imu"].pop("gyro_range_dps")), "did you mean 'imu.gyro_range_dps'?"),
    (lambda s: s["cameras"][1].update(rate_Hz=s["cameras"][1].pop("rate_hz")),
     "'cameras[1].rate_Hz' is not a key strokelab reads"),
    (lambda s: s["files"].update(truht=s["files"].pop("truth")), "did you mean 'files.truth'?"),
])
def test_a_misspelt_session_key_is_warned_about(rec, capsys, edit, says):
    edit_session(rec, edit)
    assert main(["validate", str(rec)]) == 0
    assert says in capsys.readouterr().out


def test_own_keys_and_known_keys_are_not_warned_about(rec, capsys):
    edit_session(rec, lambda s: s.update(operator="me", play={"stroke_type": "block"}))
    assert main(["validate", str(rec)]) == 0
    assert "warning" not in capsys.readouterr().out


def test_a_stream_file_left_out_of_files_is_warned_about(rec, capsys):
    edit_session(rec, lambda s: s["files"].pop("truth"))
    assert main(["validate", str(rec)]) == 0
    assert ('truth.csv is in the folder but session.json files does not list it, so it is ignored: add "truth": '
            '"truth.csv" to files to use it') in capsys.readouterr().out


def test_process_into_the_recording_itself_never_suggests_force(rec, capsys):
    """`process REC --out REC` said "REC: already exists (use --force to replace it)"; with --force it
    was then refused for another reason."""
    before = sorted(p.name for p in rec.iterdir())
    for argv in (["process", str(rec), "--out", str(rec)], ["process", str(rec), "--out", str(rec), "--force"]):
        assert main(argv) == 2
        line = _error(capsys)
        assert "must not be inside the recording" in line and "--force" not in line
    assert sorted(p.name for p in rec.iterdir()) == before


def test_a_refused_batch_leaves_no_empty_output_folder(sample_path, tmp_path, capsys):
    """batch --out NEW refused (or stopped with Ctrl-C) before any recording was done left NEW/ empty."""
    try:
        import distributed  # noqa: F401
        pytest.skip("the Dask extra is installed: the scheduler refusal cannot be provoked")
    except ImportError:
        pass
    out = tmp_path / "new"
    assert main(["batch", str(sample_path), "--out", str(out), "--scheduler", "tcp://127.0.0.1:9"]) == 2
    assert "'distributed' extra" in _error(capsys)
    assert not out.exists()


def test_acceleration_without_gravity_is_named_as_such(rec, capsys):
    """A watch's 'user acceleration' (gravity taken out) was called 'looks like g'."""
    from mocap.base import rotations
    from mocap.io import read_recording

    loaded = read_recording(rec)
    imu, truth = pd.read_csv(rec / "imu.csv"), loaded.truth
    q = truth[["qw", "qx", "qy", "qz"]].to_numpy()[np.searchsorted(truth["t"].to_numpy(), imu["t"].to_numpy())
                                                   .clip(0, len(truth) - 1)]
    mount = loaded.rig.paddle.imu_quaternion
    up = rotations.rotate_inverse(mount, rotations.rotate_inverse(q, -loaded.rig.gravity))    # sensor frame
    imu[["ax", "ay", "az"]] = imu[["ax", "ay", "az"]].to_numpy() - up
    imu.to_csv(rec / "imu.csv", index=False, float_format="%.9g")
    assert main(["validate", str(rec)]) == 2
    line = _error(capsys)
    assert "imu.csv, field 'ax,ay,az'" in line and "without gravity" in line and "looks like g" not in line


def test_a_header_in_upper_case_says_names_are_lower_case(rec, capsys):
    """'T,GX,GY,...' said "field 't': missing column (found: T, GX, ...)"."""
    lines = (rec / "imu.csv").read_text().splitlines()
    (rec / "imu.csv").write_text("\n".join([lines[0].upper()] + lines[1:]) + "\n")
    assert main(["validate", str(rec)]) == 2
    assert ("imu.csv, field 't': the column is named 'T' (names are lower case, as written: the header must read "
            "t,gx,gy,gz,ax,ay,az)") in _error(capsys)


def test_positions_in_cm_are_not_called_mm(rec, capsys):
    """BROAD-09's poses in cm (a median 141 m from the origin) said 'looks like mm'."""
    optical_variant(rec, "poses")
    frame = pd.read_csv(rec / "poses.csv")
    frame[["px", "py", "pz"]] *= 300.0          # a median 145 "m": a paddle 1.45 m away, written in cm
    frame.to_csv(rec / "poses.csv", index=False, float_format="%.9g")
    assert main(["validate", str(rec)]) == 2
    assert "field 'px,py,pz'" in (line := _error(capsys)) and "looks like mm or cm" in line


def test_gravity_written_upwards_says_how_to_write_it(rec, capsys):
    edit_session(rec, lambda s: s.update(gravity=[0.0, 0.0, 9.81]))
    assert main(["validate", str(rec)]) == 2
    assert "field 'gravity'" in (line := _error(capsys)) and "write [0, 0, -9.81]" in line


def test_report_refuses_another_recording_than_the_one_processed(sample_path, rec, tmp_path, capsys):
    """report OUT --recording OTHER mixed BROAD-14's streams into BROAD-09's report without a word."""
    from strokelab.commands.report import _check_same_recording

    out = tmp_path / "out"
    out.mkdir()
    (out / "process.json").write_text(json.dumps({"recording": str(sample_path), "stages": []}))
    _check_same_recording(out, rec)                        # an identical copy is the same recording
    edit_session(rec, lambda s: s.update(source="another session"))
    assert main(["report", str(out), "--recording", str(rec)]) == 2
    line = _error(capsys)
    assert "field '--recording'" in line and f"made from {sample_path} (process.json)" in line
    assert not (out / "report.html").exists()


@pytest.mark.parametrize("kind, lost, says", [
    ("poses", {"px": np.nan, "py": np.nan, "pz": np.nan, "qw": np.nan, "qx": np.nan, "qy": np.nan, "qz": np.nan},
     "row 41, field 'px': value is empty or NaN (a sample without a pose has no row: leave the row out)"),
    ("poses", {"px": 0.0, "py": 0.0, "pz": 0.0, "qw": 0.0, "qx": 0.0, "qy": 0.0, "qz": 0.0},
     "row 41, field 'qw,qx,qy,qz': quaternion norm 0 is not 1 (tolerance 0.001) (all zero: a tracker's mark of a "
     "lost pose? A sample without a pose has no row)"),
    ("poses", {"px": 0.0, "py": 0.0, "pz": 0.0, "qw": 1.0, "qx": 0.0, "qy": 0.0, "qz": 0.0},
     "row 41, field 'px,py,pz': position exactly (0, 0, 0)"),
    ("markers3d", {"x": 0.0, "y": 0.0, "z": 0.0}, "row 41, field 'x,y,z': position exactly (0, 0, 0)"),
])
def test_a_lost_tracker_sample_says_to_leave_the_row_out(rec, capsys, kind, lost, says):
    """Trackers mark a lost sample with NaN, zeros or the origin: NaN said only 'value is empty or NaN',
    all-zero 'quaternion norm 0 is not 1', and a pose at the origin validated."""
    optical_variant(rec, kind)
    frame = pd.read_csv(rec / f"{kind}.csv")
    for col, value in lost.items():
        frame.loc[40, col] = value
    frame.to_csv(rec / f"{kind}.csv", index=False, float_format="%.9g")
    assert main(["validate", str(rec)]) == 2
    assert says in _error(capsys)


@pytest.mark.parametrize("option, value, says", [
    ("--points", "0", "field '--points': must be at least 2 points per stroke, got 0"),
    ("--min-stroke", "-3", "field '--min-stroke': must be a duration above 0 s, got -3"),
    ("--min-rest", "nan", "field '--min-rest': must be a duration of 0 s or more, got nan")])
def test_segment_options_out_of_range_are_named(rec, tmp_path, capsys, option, value, says):
    """--points 0 said 'n must be at least 2, got 0'; --min-stroke -3 and --min-rest nan were accepted."""
    out = tmp_path / "out"
    assert main(["segment", str(rec), "--source", "truth", "--out", str(out), option, value]) == 2
    assert says in _error(capsys)
    assert not out.exists()


def test_a_stream_too_short_to_segment_names_its_file(rec, tmp_path, capsys):
    """'too short to fit the stopping detector: 3 sample(s), need ≥ 10' named no file."""
    lines = (rec / "imu.csv").read_text().splitlines()
    (rec / "imu.csv").write_text("\n".join(lines[:4]) + "\n")
    edit_session(rec, lambda s: [s["files"].pop(r) for r in ("markers", "truth", "strokes")])
    assert main(["segment", str(rec), "--source", "imu", "--out", str(tmp_path / "out")]) == 2
    line = _error(capsys)
    assert "imu.csv: too short to fit the stopping detector" in line


def test_segment_source_the_recording_lacks_names_those_it_has(shared_data, tmp_path, capsys):
    """'the recording has no truth stream' on BROAD-09 did not say which --source would do."""
    out = tmp_path / "out"
    assert main(["segment", str(shared_data / "applewatch-slow-block"), "--source", "poses", "--out", str(out)]) == 2
    assert "the recording has no poses stream (it has imu: segment one of those)" in _error(capsys)
    assert not out.exists()


def test_what_was_given_instead_of_a_recording_is_named(sample_path, tmp_path, capsys):
    """A folder of recordings, a folder with a C3D file, the C3D file itself and a file of a recording
    all said only 'session.json: missing file' or 'is not a folder'."""
    parent = tmp_path / "sessions"
    shutil.copytree(sample_path, parent / "day1")
    (tmp_path / "vicon").mkdir()
    (tmp_path / "vicon" / "trial.c3d").write_bytes(b"")
    cases = [(parent, "it holds 1 recording folder (day1): give one of them, or strokelab batch for all"),
             (tmp_path / "vicon", "it holds trial.c3d: convert it first, strokelab import-c3d trial.c3d"),
             (tmp_path / "vicon" / "trial.c3d", "is not a folder (a C3D file: convert it first"),
             (parent / "day1" / "imu.csv", f"is not a folder (a file of the recording {parent / 'day1'}: give that folder)")]
    for given, says in cases:
        assert main(["validate", str(given)]) == 2
        assert says in _error(capsys), given


def test_times_on_an_epoch_clock_are_warned_about(rec, capsys):
    """t ≈ 1.6e9 s (Unix time) validated without a word, and segments.csv then held t_start = 1.618e+09."""
    for name, cols in (("imu.csv", ["t"]), ("markers.csv", ["t"]), ("truth.csv", ["t"]),
                       ("truth_strokes.csv", ["t_start", "t_end"])):
        frame = pd.read_csv(rec / name)
        frame[cols] += 1.618e9
        frame.to_csv(rec / name, index=False, float_format="%.17g")
    assert main(["validate", str(rec)]) == 0
    assert "would be rounded to 10 s; subtract the first time from every stream's t" in capsys.readouterr().out


def test_normalised_pixel_coordinates_are_refused(rec, capsys):
    """markers.csv with u/width, v/height (0-1) validated: every blob 'inside the image'."""
    frame = pd.read_csv(rec / "markers.csv")
    frame["u"] /= 640.0
    frame["v"] /= 480.0
    frame.to_csv(rec / "markers.csv", index=False, float_format="%.9g")
    assert main(["validate", str(rec)]) == 2
    line = _error(capsys)
    assert "markers.csv, row " in line and "field 'u,v'" in line and "normalised coordinates" in line


def _repeat_a_time(frame):
    frame.loc[100, "t"] = frame.loc[99, "t"]
    return frame


def _group_by_camera(frame):
    return frame.sort_values(["camera", "t"], kind="stable")


@pytest.mark.parametrize("name, edit, says", [
    ("imu.csv", _repeat_a_time, "row 101, field 't': duplicate timestamp: "),
    ("markers.csv", _group_by_camera, "time goes backwards: 0.0 after ")])
def test_times_out_of_order_say_what_to_do(rec, capsys, name, edit, says):
    """A repeated or out-of-order time named the row but not what to change."""
    edit(pd.read_csv(rec / name)).to_csv(rec / name, index=False, float_format="%.9g")
    assert main(["validate", str(rec)]) == 2
    line = _error(capsys)
    assert says in line and ("drop the repeated sample" in line or "sort all its rows by t" in line)


def test_process_warns_about_a_misspelt_key_too(rec, tmp_path, caplog):
    """imu.Placement for imu.placement turns the shipped wrist model off; process said nothing of it."""
    edit_session(rec, lambda s: s["imu"].update(Placement="wrist"))
    with caplog.at_level("WARNING"):
        main(["process", str(rec), "--out", str(tmp_path / "out"), "--stages", "learn"])
    assert "session.json key 'imu.Placement' is not a key strokelab reads" in caplog.text
