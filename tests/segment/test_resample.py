"""Equal-length records (Eq. 11): resampling by normalised time, Euler convention, quaternions."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from mocap.base import rotations as quat
from mocap.base import InputError
from mocap.base import Trajectory
from segment.resample import resample_strokes
from segment.segmentation import segment_trajectory
from segment.strokes import EULER_SEQ, StrokeSet


def _spinning_line(duration=4.0, rate=200.0, yaw_rate=2.5):
    """Constant velocity (1, 0.5, 0) m/s and a constant yaw rate about world z (rad/s)."""
    t = np.arange(0, duration, 1 / rate)
    v = np.tile([1.0, 0.5, 0.0], (len(t), 1))
    p = t[:, None] * v
    q = quat.from_scipy(Rotation.from_euler("z", (yaw_rate * t)[:, None]))
    w = np.tile([0.0, 0.0, yaw_rate], (len(t), 1))
    return Trajectory(t, p, q, v, w)


SEGMENTS = pd.DataFrame({"stroke": [4, 7], "t_start": [0.5, 1.0], "t_end": [1.5, 3.9],
                         "hit_time": [1.0, 2.0]})


def test_positions_are_linear_in_normalised_time():
    traj = _spinning_line()
    s = resample_strokes(traj, SEGMENTS, n=50)
    assert s.records.shape == (2, 50, 6) and len(s) == 2 and s.n_points == 50
    np.testing.assert_allclose(s.times[:, 0], [0.5, 1.0])
    np.testing.assert_allclose(s.times[:, -1], [1.5, 3.9])
    np.testing.assert_allclose(np.diff(s.times, axis=1), np.tile(np.diff(s.times[:, :2]), (1, 49)), rtol=1e-9)
    np.testing.assert_allclose(s.records[..., :3], s.times[..., None] * [1.0, 0.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(s.velocities, np.broadcast_to([1.0, 0.5, 0.0], (2, 50, 3)))
    np.testing.assert_array_equal(s.segment_ids, [4, 7])
    np.testing.assert_allclose(s.hit_times, [1.0, 2.0])


def test_euler_angles_are_unwrapped_and_match_the_quaternions():
    """Yaw 2.5 rad/s over 2.9 s sweeps 7.25 rad: ψ must be continuous, not wrapped to (-π, π]."""
    traj = _spinning_line()
    s = resample_strokes(traj, SEGMENTS, n=100)
    psi = s.records[1, :, 5]
    assert np.abs(np.diff(psi)).max() < 0.1
    np.testing.assert_allclose(psi - psi[0], 2.5 * (s.times[1] - s.times[1, 0]), atol=1e-9)
    back = Rotation.from_euler(EULER_SEQ, s.records[..., 3:].reshape(-1, 3))
    np.testing.assert_allclose(quat.angle_between(quat.from_scipy(back), s.quaternions.reshape(-1, 4)), 0, atol=1e-9)
    dots = np.sum(s.quaternions[:, 1:] * s.quaternions[:, :-1], axis=-1)
    assert (dots > 0).all()                                 # sign-continuous along each stroke


def test_simulated_strokes_round_trip_through_npz(tmp_path, six_strokes):
    traj = Trajectory.from_frame(six_strokes.truth)
    found = segment_trajectory(traj)
    seg, s = found.segments, found.strokes
    np.testing.assert_array_equal(resample_strokes(traj, seg).records, s.records)
    assert s.records.shape == (6, 100, 6)
    # the resampled peak speed is close to the segment's peak speed
    np.testing.assert_allclose(np.linalg.norm(s.velocities, axis=2).max(axis=1), seg.peak_speed, rtol=0.05)
    back = StrokeSet.load(s.save(tmp_path / "strokes.npz"))
    np.testing.assert_array_equal(back.records, s.records)
    np.testing.assert_array_equal(back.segment_ids, s.segment_ids)


def test_bad_segments_are_input_errors():
    traj = _spinning_line()
    with pytest.raises(InputError, match="t_end"):
        resample_strokes(traj, SEGMENTS.assign(t_end=[0.5, 3.9]))
    with pytest.raises(InputError, match="outside"):
        resample_strokes(traj, SEGMENTS.assign(t_end=[1.5, 9.0]))
    with pytest.raises(InputError, match="t_start"):
        resample_strokes(traj, SEGMENTS.drop(columns="t_start"))
    with pytest.raises(InputError, match="at least 2"):
        resample_strokes(traj, SEGMENTS, n=1)
    empty = resample_strokes(traj, SEGMENTS.iloc[:0])
    assert empty.records.shape == (0, 100, 6)


def test_subset_takes_the_strokes_asked_for(six_strokes):
    s = segment_trajectory(Trajectory.from_frame(six_strokes.truth)).strokes
    part = s.subset([4, 1])
    np.testing.assert_array_equal(part.segment_ids, s.segment_ids[[4, 1]])
    np.testing.assert_array_equal(part.records, s.records[[4, 1]])
    np.testing.assert_array_equal(s.subset(slice(2, 4)).hit_times, s.hit_times[2:4])
    part.records[0] = 0.0
    assert (s.records[4] != 0.0).any()                              # a copy, not a view
