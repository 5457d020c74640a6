"""The pipeline on every kind of v1 recording, and batch processing."""
import json
import shutil

import pandas as pd
import pytest

from mocap.base import trajectory_errors
from mocap.io import Recording
from mocap.sim import simulate
from mocap.base import Trajectory
from strokelab.batch import run_batch
from strokelab.cli import main
from strokelab.pipeline import process


def _status(out):
    return {s["stage"]: (s["status"], s["message"]) for s in json.loads((out / "process.json").read_text())["stages"]}


def test_imu_only_recording_is_segmented_from_imu_features(tmp_path, shared_data):
    out = tmp_path / "out"
    process(shared_data / "applewatch-slow-block", out)
    status = _status(out)
    assert status["fuse"][0] == "skipped" and "no optical stream" in status["fuse"][1]
    assert status["segment"][0] == "done"
    assert status["learn"][0] == "skipped" and status["replay"][0] == "skipped"
    assert len(pd.read_csv(out / "segments.csv")) > 20
    assert (out / "report.html").is_file()


def test_process_uses_the_stroke_model_like_segment(tmp_path):
    """A wrist-IMU recording: process's segment stage applies the shipped wrist model (as segment does)."""
    from pathlib import Path

    rec = Path(__file__).resolve().parent / "data" / "applewatch-topspin-excerpt"
    out = tmp_path / "out"
    process(rec, out, stages=("segment",))
    seg = pd.read_csv(out / "segments.csv")
    assert {"stroke_type", "stroke_type_p"} <= set(seg.columns) and len(seg) > 5
    assert (out / "rejected.csv").is_file() and "stroke model" in _status(out)["segment"][1]
    segmented = tmp_path / "seg"
    assert main(["-q", "segment", str(rec), "--source", "imu", "--out", str(segmented)]) == 0
    pd.testing.assert_frame_equal(seg, pd.read_csv(segmented / "segments.csv"))
    # --stroke-model none: no decision, no rejected.csv, no type columns
    out2 = tmp_path / "out2"
    assert main(["-q", "process", str(rec), "--out", str(out2), "--stages", "segment", "--stroke-model", "none"]) == 0
    assert not (out2 / "rejected.csv").exists() and "stroke_type" not in pd.read_csv(out2 / "segments.csv").columns


@pytest.mark.slow
def test_raw_frames_are_detected_then_fused(tmp_path):
    rec_path = tmp_path / "rec"
    simulate(rec_path, n_strokes=1, seed=4, frames=True)
    session = json.loads((rec_path / "session.json").read_text())
    del session["files"]["markers"]          # a rig that recorded frames only
    (rec_path / "session.json").write_text(json.dumps(session))
    (rec_path / "markers.csv").unlink()
    before = sorted(p.name for p in rec_path.rglob("*"))
    out = tmp_path / "out"
    process(rec_path, out, stages=("fuse", "segment"))
    assert "blobs detected" in _status(out)["fuse"][1]
    assert (out / "markers.csv").is_file()
    rec = Recording.load(rec_path)
    errors = trajectory_errors(Trajectory.read_csv(out / "trajectory.csv"), Trajectory.from_frame(rec.truth))
    assert errors["position_mm"] < 2.0 and errors["orientation_deg"] < 0.5
    assert len(pd.read_csv(out / "segments.csv")) == 1
    assert sorted(p.name for p in rec_path.rglob("*")) == before      # the recording is untouched


def test_bad_recording_exits_2_and_leaves_no_output(tmp_path, sample_path, capsys):
    rec = tmp_path / "rec"
    shutil.copytree(sample_path, rec)
    lines = (rec / "imu.csv").read_text().splitlines()
    lines[5] = lines[5].replace(lines[5].split(",")[2], "abc", 1)
    (rec / "imu.csv").write_text("\n".join(lines) + "\n")
    out = tmp_path / "out"
    assert main(["process", str(rec), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "imu.csv" in err[0] and "row 5" in err[0]
    assert not out.exists() and [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


@pytest.mark.slow
def test_batch_reports_a_failed_recording_and_goes_on(tmp_path, three_stroke_recording):
    """Every stage on the smallest recording that has them all (3 strokes), then a missing one."""
    missing = tmp_path / "no-such-recording"
    summary = run_batch([three_stroke_recording, missing], tmp_path / "batch", workers=2)
    assert list(summary["status"]) == ["ok", "bad input"]
    assert summary.loc[0, "strokes"] == len(Recording.load(three_stroke_recording).strokes) == 3
    assert summary.loc[0, "patterns"] == 3                     # learn ran in the worker too
    assert "no-such-recording" in summary.loc[1, "message"]
    assert (tmp_path / "batch" / "summary.csv").is_file()
    assert _status(tmp_path / "batch" / "three-strokes")["replay"][0] == "done"
    assert (tmp_path / "batch" / "three-strokes" / "report.html").is_file()


def test_stage_libraries_are_frozen_out_of_the_collector_only_while_the_pipeline_runs():
    import gc

    from strokelab.pipeline import _long_lived

    assert gc.get_freeze_count() == 0
    with _long_lived() as settle:
        settle()
        assert gc.get_freeze_count() > 0
    assert gc.get_freeze_count() == 0           # a library caller's collector is as it was
    gc.freeze()
    try:
        with _long_lived() as settle:
            settle()
        assert gc.get_freeze_count() > 0        # a caller's own freeze is not undone
    finally:
        gc.unfreeze()


def test_a_long_optical_gap_is_warned_about():
    """fuse and process wrote BROAD-09 with poses.csv cut at 81 s of 188 s (a truncated copy) without a
    word: the last 107 s were the IMU's dead reckoning, 600 m from the table; fusion.json listed the gap."""
    from mocap.fusion import _warnings

    def warned(info):
        _warnings.warn_optical_gaps(info)
        return info.get("warnings", [])

    gaps = [{"t_start": 10.0, "t_end": 12.1, "duration_s": 2.1}, {"t_start": 81.137, "t_end": 187.98, "duration_s": 106.843}]
    (w,) = warned({"optical_gaps": gaps, "duration_s": 188.0})
    assert w["code"] == "optical_gap" and w["value"] == 106.843
    text = w["message"]
    assert text.startswith("no optical update for 106.8 s (t = 81.1 … 188.0 s; 57 % of the recording)"), text
    assert warned({"optical_gaps": gaps[:1], "duration_s": 188.0}) == []
    assert warned({"used_mode": "inertial"}) == []


@pytest.mark.slow
def test_fuse_of_a_cut_short_optical_stream_warns(tmp_path, sample_path, capsys):
    rec = tmp_path / "rec"
    shutil.copytree(sample_path, rec)
    markers = pd.read_csv(rec / "markers.csv")
    markers[markers.t < 12.0].to_csv(rec / "markers.csv", index=False)       # as if the file were cut short
    assert main(["-q", "fuse", str(rec), "--out", str(tmp_path / "out")]) == 0
    assert "warning: optical_gap: no optical update for 10.6 s (t = 12.0 … 22.6 s" in capsys.readouterr().err


def test_learn_skip_counts_one_stroke_in_the_singular(tmp_path):
    """process of the imported C3D box said 'learn skipped only 1 strokes: ...'."""
    import types

    from strokelab.pipeline import Skip, _stage_learn

    ctx = types.SimpleNamespace(strokes=[object()], work=tmp_path)
    with pytest.raises(Skip, match="^only 1 stroke: at least 3"):
        _stage_learn(ctx)


def test_fuse_stage_keeps_only_the_optical_curve_for_the_report(tmp_path):
    """After fuse, the stages in between hold the report's optical-only curve, not the observations it
    is made of (issue 18: ~115 MB an hour); without a report stage, neither."""
    import numpy as np

    from mocap.optical import optical_observations, optical_trajectory
    from mocap.sim import simulate_session
    from strokelab.pipeline import Context, _keep_optical_curve

    rec = simulate_session(n_strokes=1, seed=4)
    checked = optical_observations(rec)
    ctx = Context(tmp_path, tmp_path, recording=rec, observations=checked, checked_observations=checked)
    _keep_optical_curve(ctx)
    assert ctx.observations is None and ctx.checked_observations is None
    expected = optical_trajectory(checked)
    assert all(np.array_equal(getattr(ctx.optical, k), getattr(expected, k)) for k in "tpqvw")
    ctx = Context(tmp_path, tmp_path, recording=rec, observations=checked, checked_observations=checked,
                  stages=("fuse", "segment"))
    _keep_optical_curve(ctx)
    assert ctx.optical is None and ctx.observations is None and ctx.checked_observations is None
