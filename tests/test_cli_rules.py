"""One rule for every command (issue 16): negative coordinates as written, refuse-or---force overwrites,
exit code 2 with one line for input and output paths, quiet closed pipes, -vv tracebacks, small fixes."""
import argparse
import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mocap.io import Recording
from mocap.base import Trajectory
from segment.strokes import StrokeSet
from strokelab import __version__
from strokelab.cli import main
from strokelab.cli_reference import subcommands
from strokelab.pipeline import long_strokes_warning, process

REPO = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}


@pytest.fixture(scope="module")
def segmented(tmp_path_factory, sample_path):
    """An output folder with the sample's true trajectory, segmented (no fusion needed)."""
    out = tmp_path_factory.mktemp("rules") / "out"
    out.mkdir()
    Trajectory.from_frame(Recording.load(sample_path).truth).to_csv(out / "trajectory.csv")
    assert main(["-q", "segment", str(out)]) == 0
    return out


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0 and capsys.readouterr().out.strip() == f"strokelab {__version__}"


def _required_args(sub: argparse.ArgumentParser) -> list:
    args = []
    for a in sub._actions:
        if not a.option_strings and a.nargs not in ("?", "*"):
            args.append("X")
        elif a.option_strings and a.required:
            args += [a.option_strings[0], "X"]
    return args


def test_every_coordinate_option_takes_negative_values_as_written():
    options = 0
    for name, sub in subcommands().items():
        for a in sub._actions:
            if not a.option_strings or a.nargs == 0:
                continue
            if a.metavar and "," in str(a.metavar):
                n = str(a.metavar).count(",") + 1
                value = ",".join(["-0.15", "0.02", "0.30", "-1e-3"][:n])
                ns = sub.parse_args(_required_args(sub) + [a.option_strings[0], value])
                assert getattr(ns, a.dest) == value, (name, a.option_strings)
                options += 1
            elif a.type is float:
                ns = sub.parse_args(_required_args(sub) + [a.option_strings[0], "-1e-3"])
                assert getattr(ns, a.dest) == -1e-3, (name, a.option_strings)
    assert options >= 5     # --hit (export, replay), --target, --board-origin, --markers ...


def test_docs_show_negative_coordinates_as_written():
    for doc in ("docs/cli.md", "docs/patterns-format.md"):
        text = (REPO / doc).read_text()
        assert "--hit -0.27,0.17,0.28" in text and "--hit=" not in text, doc


def test_every_writing_command_has_force_and_import_c3d_keeps_overwrite_hidden():
    for name, sub in subcommands().items():
        flags = {s for a in sub._actions for s in a.option_strings}
        if name not in ("validate", "warm-up"):     # these write no output of their own
            assert "--force" in flags, name
    c3d = subcommands()["import-c3d"]
    assert "--overwrite" not in c3d.format_help()
    ns = c3d.parse_args(["f.c3d", "--out", "R", "--markers", "a,b,c", "--overwrite"])
    assert ns.force


@pytest.mark.parametrize("argv, output", [
    (["segment", "{out}"], "segments.csv"),
    (["learn", "{out}"], "patterns.json"),
    (["export", "{out}", "--out", "{out}/pattern.csv"], "pattern.csv"),
])
def test_one_overwrite_rule(segmented, capsys, argv, output):
    argv = [a.format(out=segmented) for a in argv]
    target = segmented / output
    if not target.exists():
        assert main(["-q"] + argv) == 0
    before = target.read_bytes()
    os.utime(target, (0, 0))
    assert main(["-q"] + argv) == 2
    line = _one_line(capsys)
    assert str(target) in line and "--force" in line
    assert target.stat().st_mtime == 0 and target.read_bytes() == before      # untouched
    assert main(["-q"] + argv + ["--force"]) == 0
    assert target.stat().st_mtime > 0
    assert not [p.name for p in segmented.iterdir() if p.name.endswith(".tmp")]


def test_output_paths_give_one_line_exit_2(tmp_path, sample_path, capsys):
    afile = tmp_path / "afile.txt"
    afile.write_text("mine\n")
    for argv in (["fuse", str(sample_path), "--out", str(afile)],
                 ["process", str(sample_path), "--out", str(afile), "--force"],
                 ["simulate", str(afile / "rec")],
                 ["export", str(tmp_path), "--out", str(tmp_path)]):
        assert main(argv) == 2, argv
        line = _one_line(capsys)
        assert "Errno" not in line and "internal" not in line and str(tmp_path) in line, line
    assert afile.read_text() == "mine\n"


def test_os_errors_on_paths_are_bad_input(monkeypatch, capsys, tmp_path):
    from strokelab.commands import report

    def denied(args):
        raise PermissionError(13, "Permission denied", str(tmp_path / "x"))

    monkeypatch.setattr(report, "run", denied)
    assert main(["report", str(tmp_path)]) == 2
    assert _one_line(capsys) == f"strokelab report: error: {tmp_path / 'x'}: permission denied"


@pytest.mark.parametrize("verbose", [[], ["-vv"]])
def test_internal_error_hint_and_traceback(monkeypatch, capsys, tmp_path, verbose):
    from strokelab.commands import report

    def broken(args):
        raise RuntimeError("boom")

    monkeypatch.setattr(report, "run", broken)
    assert main(verbose + ["report", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "internal error: RuntimeError: boom" in err
    if verbose:
        assert "Traceback" in err and "run with -vv" not in err
    else:
        assert "Traceback" not in err and "run with -vv for a traceback" in err


def test_closed_pipe_is_silent(sample_path):
    proc = subprocess.Popen([sys.executable, "-m", "strokelab", "validate", "--json", str(sample_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=ENV, cwd=REPO)
    proc.stdout.close()                  # the reader is gone before the command writes: `| head -0`
    err = proc.stderr.read().decode()
    proc.wait(timeout=120)
    assert err == "" and proc.returncode == 141


def test_warm_up_names_an_unknown_group_with_exit_2(capsys):
    assert main(["warm-up", "fusion", "nope"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "'nope'" in err and "fusion, playback" in err


def test_validate_json_reports_bad_input_as_json(tmp_path, capsys):
    assert main(["validate", "--json", str(tmp_path / "nope")]) == 2
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert doc["valid"] is False and doc["error"]["file"] == str(tmp_path / "nope")
    assert "not found" in doc["error"]["message"]
    assert len(captured.err.strip().splitlines()) == 1


def test_validate_json_marks_a_valid_recording(sample_path, capsys):
    assert main(["validate", "--json", str(sample_path)]) == 0
    assert json.loads(capsys.readouterr().out)["valid"] is True


def test_learn_alone_on_a_new_folder_names_the_missing_segment_stage(tmp_path, sample_path):
    outcomes = process(sample_path, tmp_path / "out", stages=("learn",))
    assert outcomes[0].status == "skipped" and "segment stage has not run" in outcomes[0].message


def test_usage_never_names_an_option_like_a_positional():
    # `export OUT ... --out OUT` named the input folder and the output file alike
    for name, sub in subcommands().items():
        positional = {str(a.metavar or a.dest): a.dest for a in sub._actions if not a.option_strings}
        for a in sub._actions:
            label = str(a.metavar or a.dest.upper())
            if a.option_strings and a.nargs != 0 and label in positional:
                assert positional[label] == a.dest, (name, a.option_strings, label)


def test_every_option_has_help():
    for name, sub in subcommands().items():
        missing = [a.option_strings or a.dest for a in sub._actions if not a.help]
        assert not missing, (name, missing)


def test_pybullet_banner_is_silenced():
    code = "import strokelab.quiet_import as q; q.install(); import pybullet; print('imported')"
    quiet = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=ENV, cwd=REPO)
    loud = subprocess.run([sys.executable, "-c", "import pybullet"], capture_output=True, text=True)
    assert "pybullet build time" in loud.stderr      # the banner this guards against still exists
    assert quiet.stdout.strip() == "imported" and quiet.stderr == ""


def test_long_strokes_are_learned_with_a_warning(segmented, tmp_path, caplog):
    strokes = StrokeSet.load(segmented / "strokes.npz")
    assert long_strokes_warning(strokes) is None
    start = strokes.times[:, :1]
    stretched = dataclasses.replace(strokes, times=start + 20.0 * (strokes.times - start))
    assert "longer than 5 s" in long_strokes_warning(stretched)
    stretched.save(tmp_path / "strokes.npz")
    with caplog.at_level("WARNING"):
        assert main(["learn", str(tmp_path)]) == 0
    assert any("probably motion bouts" in r.getMessage() and r.levelname == "WARNING" for r in caplog.records)


def test_batch_counts_are_integers(tmp_path):
    from strokelab.batch import run_batch

    summary = run_batch([tmp_path / "a", tmp_path / "b"], tmp_path / "batch", workers=1)
    assert str(summary["strokes"].dtype) == "Int64" and str(summary["patterns"].dtype) == "Int64"
    assert np.all(summary["status"] == "bad input")


@pytest.mark.parametrize("header, says", [
    ("t, gx, gy, gz, ax, ay, az", "field 'gx': the column is named ' gx' (a space around the name: the header "
                                 "must read t,gx,gy,gz,ax,ay,az)"),
    ("t;gx;gy;gz;ax;ay;az", "field 't': missing column (found one column, 't;gx;gy;gz;ax;ay;az': the separator "
                            "must be a comma)")])
def test_a_header_that_is_almost_right_says_what_is_wrong(tmp_path, sample_path, capsys, header, says):
    """validate said "field 'gx': missing column (found: t, gx, gy, gz, ax, ay, az)" for a header written
    with ', ' between the names: the list it printed looked like the one it asked for."""
    import shutil

    rec = tmp_path / "rec"
    shutil.copytree(sample_path, rec)
    lines = (rec / "imu.csv").read_text().splitlines()
    sep = ";" if ";" in header else ","
    (rec / "imu.csv").write_text("\n".join([header] + [row.replace(",", sep) for row in lines[1:4]]) + "\n")
    assert main(["validate", str(rec)]) == 2
    assert says in capsys.readouterr().err


def test_a_version_written_as_a_string_says_so(tmp_path, sample_path, capsys):
    """session.json "version": "1" gave "unsupported version '1' (this reader reads version 1)"."""
    import shutil

    rec = tmp_path / "rec"
    shutil.copytree(sample_path, rec)
    session = json.loads((rec / "session.json").read_text())
    (rec / "session.json").write_text(json.dumps({**session, "version": "1"}))
    assert main(["validate", str(rec)]) == 2
    assert "field 'version': must be the number 1, not the string '1'" in capsys.readouterr().err


def test_validate_warns_when_the_optical_stream_ends_long_before_the_imu(tmp_path, sample_path, capsys):
    """BROAD-09 with poses.csv cut at 81 s of 188 s validated with "poses ... no gaps" and no word."""
    import shutil

    import pandas as pd

    rec = tmp_path / "rec"
    shutil.copytree(sample_path, rec)
    markers = pd.read_csv(rec / "markers.csv")
    markers[markers.t < 12.0].to_csv(rec / "markers.csv", index=False)
    assert main(["validate", str(rec)]) == 0
    out = capsys.readouterr().out
    assert "warning: markers.csv ends 10.6 s before imu.csv (t = 12.0 s against 22.6 s; cut short?)" in out, out


@pytest.mark.parametrize("rows, code", [("t,camera,u,v\n0.5,{cam},320.5,240.25\n0.5,{cam2},,\n", 0),
                                        ("t,x,y,z\n0.5,1.0,0.2,0.3\n", 2)])
def test_the_spec_ball2d_role_is_read(tmp_path, sample_path, capsys, rows, code):
    """recording-v1 names a ``ball2d`` role (ball2d.csv, ``t,camera,u,v``); the reader ignored it
    ("ignored (not v1 roles): ball2d=ball2d.csv"), so its rows were never checked nor given to predict."""
    import shutil

    rec = tmp_path / "rec"
    shutil.copytree(sample_path, rec)
    session = json.loads((rec / "session.json").read_text())
    cams = [c["name"] for c in session["cameras"]]
    (rec / "ball2d.csv").write_text(rows.format(cam=cams[0], cam2=cams[1]))
    session["files"]["ball2d"] = "ball2d.csv"
    (rec / "session.json").write_text(json.dumps(session))
    assert main(["validate", str(rec)]) == code
    out, err = capsys.readouterr()
    if code == 0:
        assert "ball2d" in out and "ignored" not in out, out
        assert "pixels" == Recording.load(rec).streams["ball2d"].attrs["form"]
    else:
        assert "ball2d.csv, field 'camera': missing column" in err, err
