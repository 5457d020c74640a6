"""Segmentation: hysteresis rules, segments table, simulated and real sessions, CLI."""
from __future__ import annotations

import logging
import warnings

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from matplotlib.patches import Polygon, Rectangle

from mocap.base import InputError
from mocap.io import Recording
from mocap.base import Trajectory
from segment.features import lagged_features, speed_features
from segment.plots import plot_class_marginals, plot_speed_segments
from segment.segmentation import (MIN_BLIP, apply_hysteresis, inside_segments, runs, score_segments,
                                  segment_features, segment_imu, segment_recording, segment_trajectory,
                                  segments_from_mask)
from segment.strokes import SEGMENT_COLUMNS, StrokeSet
from strokelab.cli import main

DT = 0.01


def _labels(*pieces):
    """Label sequence from (value, seconds) pieces at 100 Hz."""
    return np.concatenate([np.full(int(round(d / DT)), v) for v, d in pieces])


@pytest.fixture
def session(six_strokes):
    """The simulated 6-stroke session of conftest (built once per test session)."""
    return six_strokes


def test_runs_and_breaks():
    a, b = runs(np.array([0, 1, 1, 0, 1, 1, 1, 0], bool))
    assert a.tolist() == [1, 4] and b.tolist() == [3, 7]
    a, b = runs(np.array([1, 1, 1, 1], bool), breaks=np.array([False, True, False]))
    assert a.tolist() == [0, 2] and b.tolist() == [2, 4]


def test_turnaround_is_bridged_and_sway_is_dropped():
    lab = _labels((0, 1.0), (1, 0.4), (0, 0.1), (1, 0.6), (0, 1.0), (1, 0.1), (0, 1.0))
    t = np.arange(len(lab)) * DT
    mask = apply_hysteresis(lab, t, min_rest=0.25, min_stroke=0.2)
    a, b = runs(mask)
    assert len(a) == 1                                    # one stroke: the 0.1 s turnaround bridged
    np.testing.assert_allclose([t[a[0]], t[b[0] - 1]], [1.0, 2.09])
    assert not mask[int(2.6 / DT):].any()                 # the 0.1 s sway blip is no stroke


def test_rest_longer_than_min_rest_splits():
    lab = _labels((0, 1.0), (1, 0.5), (0, 0.3), (1, 0.5), (0, 1.0))
    t = np.arange(len(lab)) * DT
    assert len(runs(apply_hysteresis(lab, t, min_rest=0.25, min_stroke=0.2))[0]) == 2


def test_flicker_next_to_a_stroke_is_not_bridged_into_it():
    lab = _labels((0, 1.0), (1, MIN_BLIP / 3), (0, 0.15), (1, 0.8), (0, 1.0))
    t = np.arange(len(lab)) * DT
    a, _ = runs(apply_hysteresis(lab, t, min_rest=0.25, min_stroke=0.2))
    assert len(a) == 1 and t[a[0]] == pytest.approx(1.0 + round(MIN_BLIP / 3 / DT) * DT + 0.15)


def test_a_long_time_gap_ends_a_stroke():
    lab = _labels((0, 1.0), (1, 1.0), (0, 1.0))
    t = np.arange(len(lab)) * DT
    t[150:] += 3.0                                        # 3 s without samples in mid-stroke
    mask = apply_hysteresis(lab, t)
    a, b = runs(mask, np.diff(t) > 1.0)
    assert len(a) == 2
    seg = segments_from_mask(t, mask, mask.astype(float))
    assert len(seg) == 0 and seg.attrs["dropped_partial"] == 2     # both halves incomplete


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.booleans(), st.integers(1, 80)), min_size=1, max_size=30))
def test_hysteresis_invariants(pieces):
    """No stroke shorter than min_stroke; no interior rest shorter than min_rest."""
    lab = np.concatenate([np.full(n, v) for v, n in pieces]).astype(int)
    t = np.arange(len(lab)) * DT
    mask = apply_hysteresis(lab, t, min_rest=0.25, min_stroke=0.2)
    a, b = runs(mask)
    assert ((b - a) * DT >= 0.2 - 1e-9).all()
    ra, rb = runs(~mask)
    interior = (ra > 0) & (rb < len(mask))
    assert ((rb - ra)[interior] * DT >= 0.25 - 1e-9).all()
    assert not (mask & ~lab.astype(bool) & ~_fill_rests(lab, t)).any()


def _fill_rests(lab, t):
    """Samples a bridged rest may cover: static runs bounded by motion on both sides."""
    ra, rb = runs(~lab.astype(bool))
    out = np.zeros(len(lab), bool)
    for x, y in zip(ra, rb):
        if x > 0 and y < len(lab):
            out[x:y] = True
    return out


def test_segments_table_hit_time_is_peak_speed():
    t = np.arange(0, 4, DT)
    speed = np.where((t > 1) & (t < 2), np.sin(np.pi * (t - 1)) * 3.0, 0.0)
    mask = speed > 0.05
    seg = segments_from_mask(t, mask, speed)
    assert list(seg.columns) == SEGMENT_COLUMNS and len(seg) == 1
    assert seg.hit_time[0] == pytest.approx(1.5, abs=DT) and seg.peak_speed[0] == pytest.approx(3.0, abs=1e-3)
    assert seg.duration[0] == pytest.approx(seg.t_end[0] - seg.t_start[0])


def test_simulated_session_every_stroke_within_60_ms(session):
    traj = Trajectory.from_frame(session.truth)
    found = segment_trajectory(traj)
    seg, det = found.segments, found.detector
    score = score_segments(seg, session.strokes)
    assert score["matched"] == score["n_true"] == score["n_detected"] == 6
    assert score["boundary_error_max_ms"] < 60
    assert (seg.hit_time > seg.t_start).all() and (seg.hit_time < seg.t_end).all()
    assert det.means_[0, 0] < 0.05 < det.means_[1, 0]     # static below sway level, dynamic above
    # the one result type: per-sample arrays aligned with the trajectory, strokes resampled from seg
    assert len(found) == 6 and np.array_equal(found.t, traj.t)
    assert found.features.shape == (len(traj), 4) and found.mask.shape == found.dynamic.shape == (len(traj),)
    assert (inside_segments(traj.t, seg) == found.mask).all()
    assert found.strokes.records.shape == (6, 100, 6)
    np.testing.assert_array_equal(found.strokes.segment_ids, seg.stroke)
    assert segment_trajectory(traj, n=None).strokes is None
    pd.testing.assert_frame_equal(segment_trajectory(traj, n=None).segments, seg)


def test_imu_only_segmentation_finds_the_strokes(session):
    seg = segment_imu(session.imu, session.rig.gravity).segments
    score = score_segments(seg, session.strokes)
    assert score["matched"] == 6 and score["boundary_error_max_ms"] < 60


def test_score_segments_counts_errors():
    truth = pd.DataFrame({"t_start": [0.0, 2.0, 4.0, 8.0], "t_end": [1.0, 3.0, 5.0, 9.0]})
    det = pd.DataFrame({"t_start": [0.02, 1.9, 2.6, 3.9, 6.0], "t_end": [0.95, 2.4, 3.1, 9.1, 6.5]})
    s = score_segments(det, truth)
    assert (s["matched"], s["split"], s["merged"], s["invented"], s["missed"]) == (1, 1, 1, 1, 0)
    assert s["boundary_error_max_ms"] == pytest.approx(50.0)


def test_bad_input_is_loud(session):
    traj = Trajectory.from_frame(session.truth)
    with pytest.raises(InputError, match="too short"):
        segment_trajectory(traj.slice(0, 5))
    v = traj.v.copy()
    v[100, 0] = np.nan
    with pytest.raises(InputError, match="row 101"):
        segment_trajectory(Trajectory(traj.t, traj.p, traj.q, v, traj.w))
    with pytest.raises(InputError, match="strictly increase"):
        segment_features(traj.t[::-1], speed_features(traj))
    with pytest.raises(InputError, match="no poses stream"):
        segment_recording(session, "poses")


def test_no_motion_says_so(session, caplog):
    """The ready-position sway before the first stroke: no stroke, and the log says so. (Its slow
    and quicker sway are two well separated classes, expected misclassification 3 %, so the
    one-class warning rightly stays quiet; one class of noise warns, tests/segment/test_detector.py.)"""
    rest = Trajectory.from_frame(session.truth).between(0.0, session.strokes.t_start[0] - 0.05)
    with caplog.at_level(logging.WARNING):
        seg = segment_trajectory(rest).segments
    assert len(seg) == 0 and "no stroke found" in caplog.text


@pytest.mark.parametrize("name", ["broad-14-slow-translation", "broad-09-fast-rotation"])
def test_broad_movement_phases_agree(shared_data, name):
    rec = Recording.load(shared_data / name)
    t = rec.imu["t"].to_numpy()[::10]
    for source in ("imu", "poses"):
        seg = segment_recording(rec, source).segments
        assert (inside_segments(t, seg) == inside_segments(t, rec.strokes)).mean() >= 0.97, source


def test_applewatch_block_rhythm(shared_data):
    rec = Recording.load(shared_data / "applewatch-slow-block")
    found = segment_recording(rec, "imu")
    seg = found.segments
    assert found.strokes is None                          # no pose to resample
    period = rec.session["play"]["ball_robot_period_s"]
    assert abs(np.median(np.diff(seg.hit_time)) / period - 1) < 0.05
    assert abs(len(seg) - rec.imu.t.iloc[-1] / period) < 5


def test_cli_segment_out_and_rec(tmp_path, session, capsys):
    out = tmp_path / "out"
    Trajectory.from_frame(session.truth).to_csv(out / "trajectory.csv")
    assert main(["segment", str(out)]) == 0
    seg = pd.read_csv(out / "segments.csv")
    assert list(seg.columns) == SEGMENT_COLUMNS and len(seg) == 6
    strokes = StrokeSet.load(out / "strokes.npz")
    assert strokes.records.shape == (6, 100, 6)
    np.testing.assert_array_equal(strokes.segment_ids, seg.stroke)

    rec = tmp_path / "rec"
    session.save(rec)
    before = {p.name: p.stat().st_mtime_ns for p in rec.iterdir()}
    assert main(["segment", str(rec), "--source", "imu", "--out", str(tmp_path / "o2")]) == 0
    assert (tmp_path / "o2" / "segments.csv").is_file() and not (tmp_path / "o2" / "strokes.npz").exists()
    assert main(["segment", str(rec), "--source", "truth", "--out", str(rec)]) == 2
    assert main(["segment", str(tmp_path / "nothing")]) == 2
    err = capsys.readouterr().err
    assert "trajectory.csv" in err and "recording" in err
    assert {p.name: p.stat().st_mtime_ns for p in rec.iterdir()} == before      # the recording is untouched


def test_slow_sway_drift_is_no_stroke():
    """A 0.4 s drift at 4 cm/s is longer than min_stroke but far weaker than any stroke."""
    rng = np.random.default_rng(2)
    t = np.arange(0, 12, 0.0025)
    bump = lambda t0, width, height: height * np.clip(np.sin(np.pi * (t - t0) / width), 0, None) * ((t > t0) & (t < t0 + width))
    speed = np.abs(0.005 + 0.002 * rng.standard_normal(len(t))) + bump(2, 1.2, 4.0) + bump(6, 0.4, 0.04) + bump(8, 1.5, 3.0)
    seg = segment_features(t, lagged_features(speed)).segments
    assert len(seg) == 2 and seg.attrs["dropped_weak"] == 1
    np.testing.assert_allclose(seg.hit_time, [2.6, 8.75], atol=0.01)


def test_figures_show_the_classes_and_the_segments(session):
    traj = Trajectory.from_frame(session.truth)
    found = segment_trajectory(traj, n=None)
    seg, det = found.segments, found.detector
    fig = plot_class_marginals(det, speed_features(traj, angular=True))
    panels = [ax for ax in fig.axes if ax.get_xlabel()]
    assert len(panels) == 4
    # the dynamic-class curve peaks at the dynamic mean of the speed
    line = panels[0].lines[1]
    assert line.get_xdata()[np.argmax(line.get_ydata())] == pytest.approx(det.means_[1, 0], abs=0.05)
    assert len([ax for ax in plot_class_marginals(det, speed_features(traj)).axes if ax.get_xlabel()]) == 3
    fig = plot_speed_segments(traj, seg, session.strokes)
    spans = [p for p in fig.axes[0].patches if isinstance(p, (Polygon, Rectangle))]
    assert len(spans) == len(seg) == 6
    from segment.plots import _predicted_classes     # classified in blocks: the classes of all at once
    X = speed_features(traj, angular=True)
    classes = _predicted_classes(det, X, block=97)
    assert np.array_equal(classes, det.predict(X)) and 0 < classes.mean() < 1
