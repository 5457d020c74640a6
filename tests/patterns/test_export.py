"""Export at the servo rate and the learn / export commands."""
import json

import numpy as np
import pandas as pd
import pytest

from mocap.base import TRAJECTORY_COLUMNS as COLUMNS, Trajectory
from patterns.export import export
from patterns.patternset import learn
from strokelab.cli import main
from tests.helpers.stroke_family import make_strokes


@pytest.fixture(scope="module")
def learned():
    s = make_strokes(12, seed=21, n=70)
    return s, learn(s, n_knots=9)


def _check_servo(traj: Trajectory, rate=200.0):
    np.testing.assert_array_equal(np.round(np.diff(traj.t), 12), 1.0 / rate)
    np.testing.assert_allclose(traj.t, np.arange(len(traj)) / rate, atol=1e-12)
    v_num = np.gradient(traj.p, traj.t, axis=0)
    assert np.abs(v_num[2:-2] - traj.v[2:-2]).max() < 0.02 * np.abs(traj.v).max()


def test_csv_and_json_export_at_200_hz(learned, tmp_path):
    _, ps = learned
    csv = export(ps, tmp_path / "k3.csv", pattern=3)
    frame = pd.read_csv(csv)
    assert list(frame.columns) == COLUMNS
    traj = Trajectory.read_csv(csv)
    _check_servo(traj)
    assert traj.duration == pytest.approx(ps.patterns[3].duration, abs=0.005)
    doc = json.loads(export(ps, tmp_path / "k3.json", pattern=3, fmt="json").read_text())
    assert doc["columns"] == COLUMNS and doc["dt"] == 0.005
    np.testing.assert_allclose(np.array(doc["samples"]), frame.to_numpy(), rtol=1e-8, atol=1e-12)


def test_retargeted_export_hits_the_point_at_the_time(learned, tmp_path):
    _, ps = learned
    hit = ps.hit_positions.mean(axis=0) + [0.01, -0.01, 0.02]
    path = export(ps, tmp_path / "r.csv", pattern=1, hit=hit, at=0.75)
    traj = Trajectory.read_csv(path)
    _check_servo(traj)
    i = int(round(0.75 * 200))
    assert np.linalg.norm(traj.p[i] - hit) < 1e-4
    syn = Trajectory.read_csv(export(ps, tmp_path / "s.csv", hit=hit, at=0.7))
    assert np.linalg.norm(syn.p[140] - hit) < 1e-4


def test_learn_and_export_commands(learned, tmp_path):
    s, _ = learned
    s.save(tmp_path / "strokes.npz")
    assert main(["-q", "learn", str(tmp_path), "--knots", "8"]) == 0
    doc = json.loads((tmp_path / "patterns.json").read_text())
    assert doc["format"] == "strokelab-patterns" and len(doc["knots"]["indices"]) == 8
    out = tmp_path / "servo.csv"
    assert main(["-q", "export", str(tmp_path), "--pattern", "2", "--format", "csv", "--rate", "200",
                 "--out", str(out)]) == 0
    _check_servo(Trajectory.read_csv(out))
    assert main(["-q", "export", str(tmp_path), "--pattern", "99", "--out", str(out)]) == 2
    assert main(["-q", "export", str(tmp_path), "--pattern", "1", "--hit", "1,2", "--out", str(out)]) == 2
    assert main(["-q", "learn", str(tmp_path / "nowhere")]) == 2


def test_export_errors_name_the_option_typed(learned, tmp_path, capsys):
    """export() checks its keyword arguments (pattern, at); the user typed --pattern and --at."""
    s, _ = learned
    s.save(tmp_path / "strokes.npz")
    assert main(["-q", "learn", str(tmp_path), "--knots", "8"]) == 0
    out = str(tmp_path / "servo.csv")
    capsys.readouterr()
    for option, value in (("--pattern", "99"), ("--at", "-1")):
        assert main(["-q", "export", str(tmp_path), option, value, "--out", out]) == 2
        err = capsys.readouterr().err
        assert f"field '{option}'" in err and len(err.strip().splitlines()) == 1, err
