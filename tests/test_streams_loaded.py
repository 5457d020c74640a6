"""Commands read only the streams they use (issue 18: a stream a stage does not use is not loaded)."""
from __future__ import annotations

import pandas as pd
import pytest

import mocap.io._reader as reader
from mocap.io import STREAM_COLUMNS, roles_except
from strokelab.cli import main


def test_roles_except_names_every_other_role():
    assert roles_except() == tuple(STREAM_COLUMNS)
    assert set(roles_except("imu", "ball")) == set(STREAM_COLUMNS) - {"imu", "ball"}
    with pytest.raises(ValueError, match="unknown stream role 'frames'"):
        roles_except("frames")


@pytest.fixture
def roles_read(monkeypatch):
    """The stream roles the reader parses while the test runs, in order."""
    seen = []
    parse = reader.read_stream

    def spy(path, role, rig, session):
        seen.append(role)
        return parse(path, role, rig, session)

    monkeypatch.setattr(reader, "read_stream", spy)
    return seen


@pytest.mark.parametrize("source", ["imu", "truth"])
def test_segment_reads_only_the_stream_it_segments(tmp_path, sample_path, roles_read, source):
    # the sample recording also has markers.csv and truth_strokes.csv (and truth.csv or imu.csv)
    assert main(["-q", "segment", str(sample_path), "--source", source, "--out", str(tmp_path / "out")]) == 0
    assert roles_read == [source]
    assert (tmp_path / "out" / "segments.csv").is_file()


def test_segment_output_is_the_same_as_with_every_stream_read(tmp_path, sample_path, monkeypatch):
    assert main(["-q", "segment", str(sample_path), "--source", "imu", "--out", str(tmp_path / "only")]) == 0
    monkeypatch.setattr("mocap.io.roles_except", lambda *keep: ())           # as before: everything read
    assert main(["-q", "segment", str(sample_path), "--source", "imu", "--out", str(tmp_path / "all")]) == 0
    assert (tmp_path / "only" / "segments.csv").read_bytes() == (tmp_path / "all" / "segments.csv").read_bytes()


def test_with_streams_reads_the_skipped_streams_as_a_full_load(sample_path):
    from mocap.io import Recording
    full = Recording.load(sample_path)
    later = Recording.load(sample_path, skip=("truth", "strokes")).with_streams(("truth", "strokes", "ball"))
    assert list(later.streams) == list(full.streams)              # STREAM_COLUMNS order, no ball (none named)
    for role, frame in full.streams.items():
        pd.testing.assert_frame_equal(later.streams[role], frame)


def test_process_reads_truth_only_for_the_report(tmp_path, sample_path, roles_read):
    from strokelab.pipeline import process
    # learn alone skips at once (no strokes.npz): only the streams every stage may use are read
    process(sample_path, tmp_path / "learn", stages=("learn",))
    assert roles_read == ["imu", "markers"]
    roles_read.clear()
    process(sample_path, tmp_path / "report", stages=("report",))
    assert roles_read == ["imu", "markers", "truth", "strokes"]
    assert "truth (paddle pose)" in (tmp_path / "report" / "report.html").read_text(encoding="utf-8")
