"""Poses that their neighbours in time rule out (mocap.optical.inconsistent_poses)."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from mocap.base import rotations as quat
from mocap.optical import inconsistent_poses


def _swing(n=400, rate=100.0, peak=30.0, seed=0):
    """A paddle swinging about a slowly tilting axis at up to ``peak`` rad/s (angular acceleration up to
    4π ``peak`` rad/s²), with pose noise of 0.4 deg per axis (0.7 deg RMS angle, the ``sd`` returned)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    angle = peak / (2 * np.pi * 2.0) * (1 - np.cos(2 * np.pi * 2.0 * t))
    axis = np.column_stack([np.cos(0.5 * t), np.sin(0.5 * t), np.ones(n)])
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    q = quat.exp(axis * angle[:, None])
    noise = quat.exp(rng.normal(0, np.deg2rad(0.4), (n, 3)))
    return t, quat.multiply(noise, q), np.full(n, np.deg2rad(0.7))


def test_a_frame_turned_ten_degrees_is_the_one_flagged():
    t, q, sd = _swing()
    ok = np.ones(len(t), dtype=bool)
    ok[[40, 41, 200]] = False                                  # gaps elsewhere
    q[52] = quat.multiply(quat.exp(np.array([0.0, np.deg2rad(10), 0.0])), q[52])
    bad = inconsistent_poses(t, q, ok, sd)
    assert np.flatnonzero(bad).tolist() == [52]


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 10_000), st.floats(5.0, 40.0))
def test_smooth_noisy_motion_is_never_flagged(seed, peak):
    t, q, sd = _swing(seed=seed, peak=peak)
    ok = np.random.default_rng(seed).random(len(t)) > 0.1
    assert not inconsistent_poses(t, q, ok, sd).any()


def test_unposed_frames_and_short_sequences_are_left_alone():
    t, q, sd = _swing(n=2)
    assert not inconsistent_poses(t, q, np.ones(2, bool), sd).any()
    t, q, sd = _swing(n=50)
    q[10] = quat.multiply(quat.exp(np.array([np.deg2rad(20), 0.0, 0.0])), q[10])
    ok = np.ones(50, bool)
    ok[10] = False
    assert not inconsistent_poses(t, q, ok, sd).any()


@pytest.mark.parametrize("turn_deg", [15.0, 90.0, 180.0])
def test_a_turned_frame_with_posed_neighbours_on_one_side_only_is_flagged(turn_deg):
    t, q, sd = _swing(n=60, peak=5.0)
    ok = np.ones(60, bool)
    ok[31:] = False                                            # the run ends at frame 30
    q[30] = quat.multiply(quat.exp(np.array([0.0, 0.0, np.deg2rad(turn_deg)])), q[30])
    assert np.flatnonzero(inconsistent_poses(t, q, ok, sd)).tolist() == [30]
