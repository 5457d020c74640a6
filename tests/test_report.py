"""The report of every kind of recording shows only panels that have data, and its main result.

One short simulated session (3 strokes) is written as each kind of recording the toolkit reads:
IMU only, labelled 3-D markers (what import-c3d writes), optical poses only, 2-D blobs with IMU,
and raw frames only (frames/ listed, the blobs the fuse stage detected in OUT/markers.csv).
Each report is parsed for its section titles, figures and captions.
"""
from __future__ import annotations

import json

import re
from dataclasses import replace
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mocap.base import rotations as quat
from mocap.io import Recording
from mocap.sim import simulate_session
from strokelab.pipeline import process
from strokelab.report import NIS_CONSISTENT, _consistency_note, _nis_verdict, build_report


class _Report(HTMLParser):
    """Section titles (h2), figures (id → caption) and the "not in this report" items of a report."""

    def __init__(self, text: str):
        super().__init__()
        self.sections, self.figures, self.absent, self.notes = [], {}, [], []
        self._tag, self._figure, self._in_absent = None, None, False
        self.feed(text)

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        self._tag = tag
        if tag == "figure":
            self._figure = attrs["id"].removeprefix("fig-")
            self.figures[self._figure] = ""
        if tag == "div" and attrs.get("id") == "not-shown":
            self._in_absent = True
        if tag == "p" and attrs.get("class") == "note":
            self.notes.append("")

    def handle_endtag(self, tag):
        if tag == "div":
            self._in_absent = False
        if tag == "figure":
            self._figure = None
        self._tag = None

    def handle_data(self, data):
        if self._tag == "h2":
            self.sections.append(data)
        elif self._tag == "figcaption" and self._figure:
            self.figures[self._figure] += data
        elif self._tag == "b" and self._in_absent:
            self.absent.append(data)
        elif self._tag == "p" and self.notes:
            self.notes[-1] += data


def _report(out: Path) -> _Report:
    return _Report((out / "report.html").read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def session():
    return simulate_session(n_strokes=3, seed=3)


def _write(rec: Recording, folder: Path, keep: tuple, extra=None) -> Path:
    replace(rec, streams={k: v for k, v in rec.streams.items() if k in keep}).save(folder, extra=extra)
    return folder


def _markers3d(rec: Recording, rate_hz: float = 100.0) -> pd.DataFrame:
    """The paddle markers in the world frame (m) at ``rate_hz``, from the truth: a C3D-like stream."""
    truth = rec.truth[::round(1.0 / (rate_hz * np.median(np.diff(rec.truth["t"]))))]
    p, q = truth[["px", "py", "pz"]].to_numpy(), truth[["qw", "qx", "qy", "qz"]].to_numpy()
    body = np.asarray(rec.rig.paddle.markers)                                   # (M, 3), paddle frame
    world = p[:, None, :] + quat.rotate(np.repeat(q[:, None, :], len(body), axis=1), body[None, :, :])
    m = len(body)
    return pd.DataFrame({"t": np.repeat(truth["t"].to_numpy(), m), "marker": np.tile(np.arange(m), len(truth)),
                         "x": world[..., 0].ravel(), "y": world[..., 1].ravel(), "z": world[..., 2].ravel()})


def _poses(rec: Recording, rate_hz: float = 100.0) -> pd.DataFrame:
    step = round(1.0 / (rate_hz * np.median(np.diff(rec.truth["t"]))))
    return rec.truth[["t", "px", "py", "pz", "qw", "qx", "qy", "qz"]][::step].reset_index(drop=True)


def _process(rec_path: Path, out: Path, stages: tuple) -> _Report:
    process(rec_path, out, stages=stages)
    return _report(out)


def _assert_figures_written(out: Path, report: _Report) -> None:
    assert {p.stem for p in (out / "figures").glob("*.png")} == set(report.figures)


def test_imu_only_shows_its_segmentation_and_no_optical_panel(session, tmp_path):
    rec = _write(session, tmp_path / "rec", ("imu",))
    out = tmp_path / "out"
    report = _process(rec, out, ("fuse", "segment", "learn", "report"))
    assert report.sections == ["Recording", "Stopping detector", "Segments", "Metrics"]
    assert set(report.figures) == {"recording", "marginals", "segments"}
    assert "Gyro norm" in report.figures["segments"] and "optical" not in report.figures["recording"].lower()
    assert report.absent == ["Fusion", "Patterns", "Replay"]
    html = (out / "report.html").read_text(encoding="utf-8")
    assert "no optical stream" in html                          # the fuse stage's own reason is shown
    assert "optical stream: none" not in html and 'class="missing"' not in html
    _assert_figures_written(out, report)
    assert len(pd.read_csv(out / "segments.csv")) >= 2


@pytest.mark.parametrize("kind", ["markers3d", "poses"])
def test_optical_only_names_only_the_optical_estimate(session, tmp_path, kind):
    optical = _markers3d(session) if kind == "markers3d" else _poses(session)
    rec = _write(replace(session, streams={**session.streams, kind: optical}), tmp_path / "rec", (kind,))
    out = tmp_path / "out"
    report = _process(rec, out, ("fuse", "segment", "report"))
    assert report.sections == ["Recording", "Fusion", "Stopping detector", "Segments", "Metrics"]
    assert report.absent == ["Patterns", "Replay"]
    assert set(report.figures) == {"recording", "fusion", "marginals", "segments"}
    caption = report.figures["fusion"]
    assert caption.startswith("Position per axis (world frame): optical-only.")
    assert "inertial" not in caption and "fused" not in caption and "IMU" not in report.figures["recording"]
    assert re.search(r"Shows 2\.5 s of \d+(\.\d)? s \(", caption)
    _assert_figures_written(out, report)


def test_blobs_with_imu_fuses_and_learns(session, tmp_path):
    rec = _write(session, tmp_path / "rec", ("imu", "markers", "truth", "strokes"))
    out = tmp_path / "out"
    report = _process(rec, out, ("fuse", "segment", "learn", "report"))
    assert report.sections == ["Recording", "Fusion", "Stopping detector", "Segments", "Patterns", "Metrics"]
    assert report.absent == ["Replay"]
    caption = report.figures["fusion"]
    assert "optical-only, inertial-only" in caption and "fused, truth" in caption
    duration = session.imu["t"].iloc[-1] - session.imu["t"].iloc[0]
    assert f"2.5 s of {duration:.1f} s" in caption or f"2.5 s of {duration:.0f} s" in caption
    assert "all 3 strokes" in report.figures["patterns"]
    assert "NIS" in report.notes[0] and "noise model" in report.notes[0]
    assert "IMU magnitudes and IR blobs per camera frame" in report.figures["recording"]
    _assert_figures_written(out, report)


def test_raw_frames_only_shows_the_detected_blobs(session, tmp_path):
    """No markers.csv but frames/: the blobs the fuse stage detected (OUT/markers.csv) are shown as such
    (the detection itself is tested in tests/mocap; here only the report's side, on an OUT with nothing else)."""
    frames = _write(session, tmp_path / "rec", ("imu", "truth", "strokes"),
                    extra=lambda tmp: _frame_index(session, tmp))
    out = tmp_path / "out"
    out.mkdir()
    session.markers.to_csv(out / "markers.csv", index=False)
    (out / "figures").mkdir()
    (out / "figures" / "patterns.png").write_bytes(b"from an earlier run")    # its input is gone now
    build_report(out, recording=Recording.load(frames))
    assert sorted(p.name for p in (out / "figures").iterdir()) == ["recording.png"]
    report = _report(out)
    assert report.sections == ["Recording"]
    assert report.absent == ["Fusion", "Stopping detector", "Segments", "Patterns", "Replay", "Metrics"]
    assert report.figures["recording"].startswith("IMU magnitudes and IR blobs per camera frame")
    html = (out / "report.html").read_text(encoding="utf-8")
    assert "markers (detected in frames/ → OUT/markers.csv)" in html and "frames/ir0/" in html


def _frame_index(rec: Recording, folder: Path) -> None:
    """frames/<camera>/times.csv with (empty) images for the camera frames of ``rec.markers``."""
    for cam, group in rec.markers.groupby("camera"):
        times = np.unique(group["t"].to_numpy())
        path = folder / "frames" / str(cam)
        path.mkdir(parents=True)
        pd.DataFrame({"index": np.arange(len(times)), "t": times}).to_csv(path / "times.csv", index=False)
        for k in range(len(times)):
            (path / f"{k:06d}.png").touch()


def test_more_strokes_than_shown_says_how_many(tmp_path):
    from patterns.plots import plot_strokes_vs_patterns, spread_indices
    from patterns.patternset import learn
    from segment.segmentation import segment_trajectory
    from mocap.base import Trajectory

    rec = simulate_session(n_strokes=7, seed=1)
    strokes = segment_trajectory(Trajectory.from_frame(rec.truth)).strokes
    ps = learn(strokes)
    idx = spread_indices(len(strokes), 4)
    assert idx == [0, 2, 4, 6]
    fig = plot_strokes_vs_patterns(strokes, ps, indices=idx)
    titles = [ax.get_title() for ax in fig.axes]
    assert titles[0] == "raw strokes (4 of 7 strokes)"
    assert [t.get_text() for t in fig.axes[0].get_legend().get_texts()] == [f"stroke {i}" for i in
                                                                            strokes.segment_ids[idx]]


@pytest.mark.parametrize("nis, word", [(0.37, "pessimistic"), (1.02, "right"), (2.4, "optimistic")])
def test_nis_is_explained(nis, word):
    assert _nis_verdict(nis)[0].startswith(word)
    note = _consistency_note({"innovations": {"nis_per_dof": nis, "nis_within_95": 0.5}})
    assert f"{nis:.2f}" in note and "≈ 1 when the stated noise is right" in note and "50 %" in note
    assert (NIS_CONSISTENT[0] <= nis <= NIS_CONSISTENT[1]) == ("matches the data" in note)
    assert _consistency_note({"mode": "optical"}) is None


def test_fusion_warnings_are_shown_at_the_top(tmp_path):
    warning = {"code": "time_offset_applied", "message": "IMU clock offset -30.0 ms found and applied", "value": -0.03}
    (tmp_path / "fusion.json").write_text(json.dumps({"format": "strokelab-fusion", "warnings": [warning]}))
    page = build_report(tmp_path).read_text()
    assert "time_offset_applied" in page and "IMU clock offset -30.0 ms" in page
    assert page.index("</nav>") < page.index("Fusion warnings") < page.index("Not in this report")


def test_no_warnings_box_without_warnings(tmp_path):
    (tmp_path / "fusion.json").write_text(json.dumps({"format": "strokelab-fusion", "warnings": []}))
    assert "Fusion warnings" not in build_report(tmp_path).read_text()


@pytest.mark.slow
def test_optical_curve_from_the_fuse_stage_observations_is_the_same(session, tmp_path):
    """process hands the report the observations fuse tracked (issue 18): the optical-only curve is
    the one the report tracked itself before, without tracking the session a second time."""
    from mocap.base import Trajectory
    from mocap.optical import optical_observations
    from strokelab.report import _fusion_curves

    rec = Recording.load(_write(session, tmp_path / "rec", ("imu", "markers", "truth")))
    reference = Trajectory.from_frame(rec.truth)          # stands in for the fused estimate
    a = _fusion_curves(rec, reference, "fused")
    b = _fusion_curves(rec, reference, "fused", optical_observations(rec))
    checked = _fusion_curves(rec, reference, "fused", checked=optical_observations(rec))   # cameras passed the check
    assert a.keys() == b.keys() == checked.keys() and "optical" in a
    for name in a:
        assert all(np.array_equal(getattr(a[name], k), getattr(b[name], k)) for k in ("t", "p", "q", "v", "w")), name
        assert all(np.array_equal(getattr(a[name], k), getattr(checked[name], k)) for k in "tpqvw"), name
