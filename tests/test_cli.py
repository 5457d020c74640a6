"""The CLI: reference docs in sync with --help, error conventions."""
import os
import signal
import subprocess
import sys
import time

import pytest

from strokelab.cli import main
from strokelab.cli_reference import DOC, render, subcommands

from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def test_cli_reference_is_in_sync_with_parsers():
    assert DOC.is_file(), "run python -m strokelab.cli_reference"
    assert DOC.read_text() == render(), "docs/cli.md is stale: run python -m strokelab.cli_reference"


def test_readme_names_every_subcommand():
    readme = (REPO / "README.md").read_text()
    missing = [name for name in subcommands() if f"`strokelab {name}" not in readme]
    assert not missing, f"README.md does not describe: {missing}"


def test_python_dash_m_works():
    out = subprocess.run([sys.executable, "-m", "strokelab", "--help"], capture_output=True, text=True, cwd=REPO)
    assert out.returncode == 0 and "process" in out.stdout


def test_missing_recording_exits_2_with_one_line(tmp_path, capsys):
    code = main(["process", str(tmp_path / "nope"), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and "nope" in err
    assert not (tmp_path / "out").exists()


def test_unknown_stage_is_bad_input(tmp_path, capsys, sample_path):
    code = main(["process", str(sample_path), "--out", str(tmp_path / "out"), "--stages", "fuse,dance"])
    assert code == 2 and "dance" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_existing_output_is_refused(tmp_path, capsys, sample_path):
    (tmp_path / "out").mkdir()
    assert main(["process", str(sample_path), "--out", str(tmp_path / "out")]) == 2
    assert "--force" in capsys.readouterr().err


@pytest.mark.parametrize("argv, quiet, verbose", [
    (["validate", "REC"], False, 0), (["validate", "REC", "-q"], True, 0), (["-q", "validate", "REC"], True, 0),
    (["validate", "REC", "-vv"], False, 2), (["-v", "validate", "-v", "REC"], False, 2)])
def test_quiet_and_verbose_also_after_the_command(argv, quiet, verbose):
    from strokelab.cli import build_parser, parse_args

    args = parse_args(build_parser("validate"), argv)
    assert (args.quiet, args.verbose, args.rec) == (quiet, verbose, "REC")


@pytest.mark.parametrize("argv", [["fuse", "{rec}", "--out", "{rec}"], ["fuse", "{rec}", "--out", "{rec}/sub"],
                                  ["report", "{rec}"], ["rally", "{rec}", "--balls", "1"], ["learn", "{rec}"],
                                  ["segment", "{rec}"], ["export", "{rec}", "--out", "{rec}/stroke.csv"]])
def test_no_command_writes_into_a_recording(tmp_path, capsys, argv):
    rec = tmp_path / "rec"
    rec.mkdir()
    (rec / "session.json").write_text("{}")
    code = main([a.format(rec=rec) for a in argv])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and ("never written into" in err or "never modified" in err), err
    assert sorted(p.name for p in rec.iterdir()) == ["session.json"]


def test_learn_names_strokes_npz_and_says_why_it_is_missing(tmp_path, capsys):
    import numpy as np

    from segment.strokes import StrokeSet

    out = tmp_path / "out"
    out.mkdir()
    (out / "segments.csv").write_text("stroke,t_start,t_end\n0,1.0,1.5\n")     # as segment --source imu leaves it
    assert main(["learn", str(out)]) == 2
    assert "IMU features" in capsys.readouterr().err
    n = 10
    q = np.tile([1.0, 0.0, 0.0, 0.0], (1, n, 1))
    StrokeSet(np.zeros((1, n, 6)), q, np.linspace(0, 1, n)[None], np.zeros((1, n, 3)), np.zeros((1, n, 3)),
              np.array([0.5]), np.array([0])).save(out / "strokes.npz")
    assert main(["learn", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith(f"{out / 'strokes.npz'}: need at least 3 strokes, got 1"), err


def test_export_joint_refuses_a_trajectory_through_the_body(tmp_path, capsys, monkeypatch):
    """A robot controller never gets a joint trajectory that touches the arm's body (BROAD's 20 s motion
    bouts as patterns: 144 contact samples, written with exit 0 before)."""
    import types

    import patterns.patternset
    import playback.robot

    rep = types.SimpleNamespace(metrics={"joint_limit_violations": 0, "body_contacts": 144})
    monkeypatch.setattr(patterns.patternset.PatternSet, "load", classmethod(lambda cls, path: types.SimpleNamespace(patterns=[])))
    monkeypatch.setattr(playback.robot, "embodied_stroke", lambda *a, **k: None)
    monkeypatch.setattr(playback.robot, "replay_embodied", lambda *a, **k: rep)
    target = tmp_path / "stroke.yaml"
    code = main(["-q", "export", str(tmp_path), "--space", "joint", "--format", "yaml", "--out", str(target)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "into its own body (144 samples): not written" in err, err
    assert not target.exists()


def test_patterns_longer_than_a_stroke_are_warned_about(caplog):
    """replay, rally and export took BROAD-14's 20-30 s motion bouts as strokes without a word."""
    import types

    from strokelab.commands._args import warn_long_patterns

    caplog.set_level("WARNING")                  # an earlier main(["-q", ...]) leaves the root logger at ERROR
    bouts = types.SimpleNamespace(patterns=[types.SimpleNamespace(duration=d) for d in (1.2, 30.5)])
    warn_long_patterns(bouts)
    warn_long_patterns(types.SimpleNamespace(patterns=bouts.patterns[:1]))
    assert [r.getMessage()[:50] for r in caplog.records] == ["patterns last up to 30.5 s: not table-tennis strok"]


def test_sigterm_leaves_no_temporary_output(tmp_path):
    """``kill`` (SIGTERM) ended a command without the atomic writers' clean-up: process left
    OUT/.<name>.<random>.tmp behind; now it ends like Ctrl-C, exit code 143."""
    code = ("import os, signal, sys, time\n"
            "from pathlib import Path\n"
            "from mocap.base import atomic_dir\n"
            "from strokelab.cli import exit_on_sigterm\n"
            "exit_on_sigterm()\n"
            "with atomic_dir(Path(sys.argv[1])) as tmp:\n"
            "    (tmp / 'trajectory.csv').write_text('t\\n')\n"
            "    os.kill(os.getpid(), signal.SIGTERM)\n"
            "    time.sleep(10)\n")
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "out")], cwd=REPO, timeout=60,
                         env={**os.environ, "PYTHONPATH": str(REPO)})
    assert out.returncode == 143 and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("value", ["-1", "0", "1", "nan"])
def test_validate_refuses_a_gap_threshold_that_makes_every_interval_a_gap(tmp_path, capsys, value):
    assert main(["validate", str(tmp_path), "--gap-periods", value]) == 2
    assert "--gap-periods" in capsys.readouterr().err


_SLOW_BATCH = """
import os, sys, time
from pathlib import Path
import strokelab.pipeline
from mocap.base import atomic_dir
from strokelab.cli import entry

PIDS, OUT = Path(sys.argv[1]), sys.argv[2]


def process(recording, out, force=False):      # stands in for a long pipeline run: writes, then waits
    with atomic_dir(Path(out)) as tmp:
        (tmp / "trajectory.csv").write_text("t\\n")
        (PIDS / f"{os.getpid()}.pid").write_text("")
        time.sleep(60)
    return []

strokelab.pipeline.process = process
sys.argv = ["strokelab", "-q", "batch", "a", "b", "c", "--out", OUT, "--workers", "2"]
entry()
"""


@pytest.mark.slow
@pytest.mark.parametrize("signum, group", [(signal.SIGTERM, False), (signal.SIGINT, False), (signal.SIGINT, True)])
def test_batch_ends_its_workers_on_sigterm_and_ctrl_c(tmp_path, signum, group):
    """``kill`` on ``strokelab batch`` ended the main process at once and left its workers running
    their recordings to the end, orphaned (and, killed in turn, their OUT/.<name>.<random>.tmp
    behind); Ctrl-C waited for every queued recording. Now the workers stop with it, clean up,
    and the batch exits 143 (130 for Ctrl-C) with no partial output (not even the --out folder it made). ``group``: the signal goes to
    every process of the batch, as a terminal's Ctrl-C does."""
    pids, out = tmp_path / "pids", tmp_path / "out"
    pids.mkdir()
    proc = subprocess.Popen([sys.executable, "-c", _SLOW_BATCH, str(pids), str(out)], cwd=REPO,
                            env={**os.environ, "PYTHONPATH": str(REPO)}, start_new_session=True,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while len(list(pids.iterdir())) < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
        workers = [int(p.stem) for p in pids.iterdir()]
        assert len(workers) == 2, "the stand-in jobs did not start"
        os.killpg(proc.pid, signum) if group else proc.send_signal(signum)
        err = proc.communicate(timeout=30)[1]
        code = proc.returncode
    finally:
        proc.kill()
        proc.wait()
    time.sleep(0.5)
    alive = [pid for pid in workers if _alive(pid)]
    for pid in alive:
        os.kill(pid, signal.SIGKILL)
    assert alive == [], "batch workers outlived the batch"
    assert code == 128 + signum and "Traceback" not in err, err
    # no recording's output existed yet: the --out folder the batch made is gone too (no partial output)
    assert not out.exists(), [p.name for p in out.iterdir()]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as stat:                 # a zombie is dead, only not yet reaped
        return stat.read().split(") ")[-1][0] != "Z"


def test_ctrl_c_before_the_command_runs_exits_130_without_traceback(monkeypatch, capsys):
    """Ctrl-C while the parser imports the commands (the first second of a run) ends quietly."""
    import strokelab.cli as cli

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "build_parser", interrupted)
    monkeypatch.setattr(sys, "argv", ["strokelab", "validate", "x"])
    monkeypatch.setattr(cli.gc, "freeze", lambda: None)     # entry() freezes what is alive: not this test process
    with pytest.raises(SystemExit) as stop:
        cli.entry()
    assert stop.value.code == 130
    assert "Traceback" not in capsys.readouterr().err
