"""Recording format v1: what a well-formed file can still get wrong (time unit, declared rate, two
clocks, length unit) is refused with one line naming the file and field."""
from __future__ import annotations

import pandas as pd
import pytest

from mocap.io import read_recording
from tests.helpers.recordings import edit_session, expect_error, optical_variant


def _scale(path, columns, factor=1.0, offset=0.0):
    frame = pd.read_csv(path)
    frame[columns] = frame[columns] * factor + offset
    frame.to_csv(path, index=False, float_format="%.9g")


def test_times_in_milliseconds_name_the_time_column(rec_dir):
    _scale(rec_dir / "imu.csv", ["t"], factor=1000.0)
    exc = expect_error(rec_dir, "imu.csv", field="t")
    assert "milliseconds" in exc.message and "imu.rate_hz = 400 Hz" in exc.message


def test_a_declared_rate_the_samples_do_not_follow(rec_dir):
    edit_session(rec_dir, lambda s: s["imu"].update(rate_hz=4000))
    exc = expect_error(rec_dir, "session.json", field="imu.rate_hz")
    assert "4000 Hz, but imu.csv has a sample every 0.0025 s (400 Hz)" in exc.message
    edit_session(rec_dir, lambda s: (s["imu"].update(rate_hz=400), s["cameras"][1].update(rate_hz=15)))
    expect_error(rec_dir, "session.json", field="cameras[1].rate_hz")


@pytest.mark.parametrize("kind, columns", [("poses", ["px", "py", "pz"]), ("markers3d", ["x", "y", "z"])])
def test_positions_in_millimetres(rec_dir, kind, columns):
    optical_variant(rec_dir, kind)
    _scale(rec_dir / f"{kind}.csv", columns, factor=1000.0)
    exc = expect_error(rec_dir, f"{kind}.csv", field=",".join(columns))
    assert "looks like mm" in exc.message


def test_streams_on_two_clocks(rec_dir):
    optical_variant(rec_dir, "poses")
    _scale(rec_dir / "poses.csv", ["t"], offset=3600.0)       # a tracker's own clock against the IMU's
    exc = expect_error(rec_dir, "poses.csv", field="t")
    assert "never overlaps imu.csv" in exc.message


def test_an_undeclared_optical_rate_is_held_only_where_frames_would_merge(rec_dir):
    optical_variant(rec_dir, "markers3d")                        # every 7th IMU sample: 57 Hz
    edit_session(rec_dir, lambda s: s.pop("optical"))
    read_recording(rec_dir)
    frame = pd.read_csv(rec_dir / "markers3d.csv")
    frame["t"] = frame["t"] / 7.0                                 # 400 Hz: a quarter of 60 Hz's period merges
    frame.to_csv(rec_dir / "markers3d.csv", index=False, float_format="%.9g")
    exc = expect_error(rec_dir, "session.json", field="optical.rate_hz")
    assert "not given (default 60 Hz)" in exc.message


def test_an_optical_stream_without_rows(rec_dir):
    """validate passed a header-only poses.csv that fuse then refused ('no optical frame gave a pose')."""
    optical_variant(rec_dir, "poses")
    (rec_dir / "poses.csv").write_text("t,px,py,pz,qw,qx,qy,qz\n")
    assert "has no rows" in expect_error(rec_dir, "poses.csv").message
