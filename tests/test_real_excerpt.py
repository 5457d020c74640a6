"""Real data that ships with the project: a 48 s excerpt of BROAD trial 14 (tests/data/README.md).

Runs where ../shared/data is absent too, so a fresh clone is checked against reality.
"""
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from mocap.base import trajectory_errors
from mocap.fusion import fuse
from mocap.io import Recording
from mocap.base import Trajectory
from segment.features import trajectory_from_poses
from segment.segmentation import inside_segments, segment_recording

EXCERPT = Path(__file__).resolve().parent / "data" / "broad-14-excerpt"


@pytest.fixture(scope="module")
def rec():
    return Recording.load(EXCERPT)


@pytest.mark.parametrize("source", ["imu", "poses"])
def test_movement_phase_is_found(rec, source):
    seg = segment_recording(rec, source).segments
    t = rec.imu["t"].to_numpy()
    assert (inside_segments(t, seg) == inside_segments(t, rec.strokes)).mean() >= 0.97


def test_fusion_bridges_optical_gaps_on_real_data(rec):
    """Optical thinned to 30 Hz with a 2 s gap: fused (smoothed) beats interpolating the optics."""
    poses = rec.poses
    t = poses["t"].to_numpy()
    keep = np.zeros(len(t), bool)
    keep[::10] = True                                            # 285.7 Hz → ~28.6 Hz
    keep &= ~((t > 55.0) & (t < 57.0))                            # a 2 s gap inside the bout
    thin = replace(rec, streams={**rec.streams, "poses": poses[keep].reset_index(drop=True)})
    reference = trajectory_from_poses(poses)
    inside = (reference.t > 52.0) & (reference.t < 60.0)
    fused = fuse(thin).trajectory
    optical = fuse(thin, mode="optical").trajectory
    truth = reference.interpolate(reference.t[inside])
    fused_err = trajectory_errors(fused.interpolate(truth.t), truth)
    optical_err = trajectory_errors(optical.interpolate(truth.t), truth)
    assert fused_err["position_mm"] < 0.5 * optical_err["position_mm"]
    assert fused_err["orientation_deg"] < 1.0
