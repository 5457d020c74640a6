"""Optical tracking a block of frames at a time equals tracking the whole session at once."""
import importlib

import numpy as np
import pytest

from mocap.optical import optical_observations
from mocap.sim import make_rig, simulate_session

_blocks = importlib.import_module("mocap.optical._blocks")     # the block size is an implementation detail
blocks = _blocks.blocks

FIELDS = ("t", "p", "q", "pose_ok", "markers3d", "pix_frame", "pix_camera", "pix_marker", "pix_uv", "pose_cov")


def test_blocks_cover_the_range_once():
    for n, size in [(0, 5), (1, 5), (5, 5), (6, 5), (1000, 300), (1299, 1000), (1300, 1000), (5000, 1000)]:
        parts = blocks(n, size)
        covered = np.concatenate([np.arange(n)[s] for s in parts]) if parts else np.zeros(0, int)
        assert np.array_equal(covered, np.arange(n))
        assert all(s.stop - s.start <= size + _blocks.MIN_TAIL for s in parts)
        assert all(s.stop - s.start >= min(n, _blocks.MIN_TAIL) for s in parts)


@pytest.mark.parametrize("n_cameras", [2, 3])
def test_tracking_in_small_blocks_equals_one_block(monkeypatch, n_cameras):
    rig = make_rig("default", n_cameras=n_cameras, camera_rate_hz=60, imu_rate_hz=400)
    rec = simulate_session(rig=rig, n_strokes=5, seed=4, spurious_rate=0.3)
    monkeypatch.setattr(_blocks, "FRAME_BLOCK", 10 ** 9)
    whole = optical_observations(rec)
    monkeypatch.setattr(_blocks, "FRAME_BLOCK", 301)
    parts = optical_observations(rec)
    assert len(whole.t) > 3 * 301                      # several blocks
    for k in FIELDS:
        a, b = getattr(whole, k), getattr(parts, k)
        np.testing.assert_array_equal(a, b, err_msg=k)
    assert whole.info == parts.info
