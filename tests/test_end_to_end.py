"""End to end on data/sample: content, not just existence."""
import json

import numpy as np
import pandas as pd
import pytest

from mocap.base import trajectory_errors
from mocap.io import Recording
from mocap.base import Trajectory
from strokelab.report import SECTIONS


@pytest.fixture
def processed(processed_sample):
    """The full pipeline run on data/sample (once per test session; marks these tests slow)."""
    return processed_sample


def test_every_stage_ran(processed):
    stages = json.loads((processed / "process.json").read_text())["stages"]
    assert [s["stage"] for s in stages] == ["fuse", "segment", "learn", "replay", "report"]
    assert all(s["status"] == "done" for s in stages), stages


def test_stroke_count_matches_truth(processed, sample_path):
    truth = Recording.load(sample_path).strokes
    segments = pd.read_csv(processed / "segments.csv")
    assert len(segments) == len(truth)
    # every detected stroke overlaps exactly one true stroke, boundaries within 60 ms
    np.testing.assert_allclose(segments["t_start"], truth["t_start"], atol=0.06)
    np.testing.assert_allclose(segments["t_end"], truth["t_end"], atol=0.06)


def test_fusion_is_accurate(processed, sample_path):
    rec = Recording.load(sample_path)
    errors = trajectory_errors(Trajectory.read_csv(processed / "trajectory.csv"), Trajectory.from_frame(rec.truth))
    assert errors["position_mm"] < 2.0
    assert errors["orientation_deg"] < 0.6
    assert errors["velocity_mps"] < 0.08


def test_patterns_and_replay(processed):
    patterns = json.loads((processed / "patterns.json").read_text())
    assert len(patterns["patterns"]) == len(pd.read_csv(processed / "segments.csv"))   # one per stroke
    replay = pd.read_csv(processed / "replay.csv")
    assert np.isfinite(replay.filter(like="q").to_numpy()).all()
    assert np.sqrt(np.mean(replay["pos_err"] ** 2)) < 0.01


def test_report_has_all_sections(processed):
    html = (processed / "report.html").read_text()
    for title in SECTIONS:
        assert f">{title}</h2>" in html, title
    assert html.count("data:image/png;base64,") >= 6
    assert 'class="missing"' not in html
