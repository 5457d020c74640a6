"""Memory-bounded paths give the same numbers as the whole-session computation they replace
(issue 18): chunked preintegration, the mount-rotation pairs block by block, the trajectory
assembled in place, the block-wise trajectory writer, and the RTS gains kept in a file."""
from __future__ import annotations

import numpy as np
import pandas as pd

from mocap.base import Trajectory, write_numeric_csv
from mocap.fusion import GainStore, estimate_mount_rotation, rts_corrections, smooth
from mocap.inertial import build_grid, deltas_in_chunks, preintegrate
from mocap.fusion import _pixels, _report
from mocap.io import load_rig, read_recording, stream_arrays
from .synth import RestThenMove, observe

RIG = load_rig()


def _imu(T=3.0, gaps=False):
    m = RestThenMove(rest=0.3)
    t = np.arange(0.0, T, 1 / 400)
    gyro, accel = m.imu(t, RIG.gravity, RIG.paddle.imu_position, RIG.paddle.imu_quaternion)
    tf = np.arange(0.004, T, 1 / 60)
    if gaps:                                     # long gaps: virtual epochs, invalid spans
        tf = tf[(tf < 1.0) | (tf > 1.4)]
    return m, t, gyro, accel, tf


def test_deltas_in_chunks_equal_one_preintegration():
    _, t, gyro, accel, tf = _imu(gaps=True)
    grid = build_grid(t, gyro, accel, np.zeros(len(t), bool), tf, 0.1, 12)
    C = len(grid.epochs) - 1
    rng = np.random.default_rng(0)
    bg, ba = 1e-3 * rng.standard_normal((C, 3)), 1e-2 * rng.standard_normal((C, 3))
    qg, qa = np.full(len(grid.t) - 1, 1e-8), np.full(len(grid.t) - 1, 1e-5)
    whole = preintegrate(grid, bg, ba, qg, qa, jacobians=True, partial=True)
    for chunk in (1, 7, C):
        parts = list(deltas_in_chunks(grid, bg, ba, chunk, qg, qa, jacobians=True, partial=True))
        for name in ("dt", "dR", "dv", "dp", "J_Rg", "J_vg", "J_va", "J_pg", "J_pa", "cov"):
            assert np.array_equal(np.concatenate([getattr(d, name) for _, _, d in parts]), getattr(whole, name)), name
        for c0, c1, d in parts:
            a, b = grid.epochs[c0], grid.epochs[c1]
            assert np.array_equal(d.part_R[1:-1], whole.part_R[a + 1:b])      # inside the chunk's intervals
            assert np.array_equal(d.part_p[-1], whole.dp[c1 - 1])


def test_mount_rotation_block_by_block_equals_whole_session():
    m, t, gyro, _, tf = _imu(T=4.0, gaps=True)
    obs = observe(m, tf, RIG, rot_sigma=np.deg2rad(0.2), seed=3)
    gyro = gyro + [2e-3, -1e-3, 5e-4]                  # a bias: the refits preintegrate again
    stated = np.array([0.9, 0.1, -0.3, 0.2]) / np.linalg.norm([0.9, 0.1, -0.3, 0.2])
    ref = estimate_mount_rotation(t, gyro, obs, stated, min_pairs=50, blocks=5, chunk=10 ** 9)
    assert ref["pairs"] > 500 and ref["identified"]
    for chunk in (5, 64):
        got = estimate_mount_rotation(t, gyro, obs, stated, min_pairs=50, blocks=5, chunk=chunk)
        assert got.keys() == ref.keys()
        assert all(np.array_equal(np.asarray(got[k]), np.asarray(ref[k])) for k in ref)


def test_trajectory_csv_is_the_text_pandas_writes(tmp_path):
    rng = np.random.default_rng(1)
    n = 2500
    q = rng.standard_normal((n, 4))
    t = np.cumsum(rng.uniform(1e-4, 3e-3, n)) - 0.01
    traj = Trajectory(t, 1e3 * rng.standard_normal((n, 3)), q / np.linalg.norm(q, axis=1, keepdims=True),
                      rng.standard_normal((n, 3)) * 10.0 ** rng.integers(-12, 6, (n, 3)), np.zeros((n, 3)) - 0.0)
    path = traj.to_csv(tmp_path / "trajectory.csv")
    ref = traj.to_frame().to_csv(index=False, float_format="%.9g", lineterminator="\n")
    assert path.read_text() == ref
    back = Trajectory.read_csv(path)
    assert np.allclose(back.p, traj.p, rtol=1e-8, atol=0) and np.allclose(back.t, t, rtol=1e-8, atol=1e-12)


def test_numeric_csv_blocks_and_non_finite_values(tmp_path):
    x = np.array([[1.0, np.nan], [np.inf, -0.0], [1e-300, 2.5]])
    for block in (1, 2, 10):
        write_numeric_csv(tmp_path / "a.csv", ["a", "b"], [x[:, :1], x[:, 1]], block=block)
        assert (tmp_path / "a.csv").read_text() == pd.DataFrame(x, columns=["a", "b"]).to_csv(
            index=False, float_format="%.9g", lineterminator="\n")
    assert [p.name for p in tmp_path.iterdir()] == ["a.csv"]          # atomic: no temporary left


def test_interpolate_block_by_block_equals_all_at_once():
    from scipy.spatial.transform import Slerp
    from mocap.base import rotations as quat
    rng = np.random.default_rng(2)
    n = 400
    t = np.cumsum(rng.uniform(1e-3, 3e-3, n))
    q = quat.make_continuous(quat.normalize(rng.standard_normal((n, 4)) * 0.1 + [1, 0, 0, 0]))
    traj = Trajectory(t, rng.standard_normal((n, 3)), q, rng.standard_normal((n, 3)), rng.standard_normal((n, 3)))
    tq = np.sort(np.concatenate([rng.uniform(t[0] - 0.01, t[-1] + 0.01, 700), t[::7], t[-1:], t[:1], t[:1]]))
    tc = np.clip(tq, t[0], t[-1])                 # the reference: one slerp over every sample
    ref_q = quat.slerp(t, q, tc)
    assert np.allclose(ref_q, quat.from_scipy(Slerp(t, quat.to_scipy(q))(tc)), atol=1e-12)
    for block in (1, 5, 64, 10 ** 6):
        got = traj.interpolate(tq, block=block)
        assert np.array_equal(got.q, ref_q)
        assert np.array_equal(got.p[:, 1], np.interp(tc, t, traj.p[:, 1]))
        p, q_at = traj.poses_at(tq, block=block)             # the poses alone: the same values
        assert np.array_equal(p, got.p) and np.array_equal(q_at, got.q)


def test_gain_store_reads_back_what_the_filter_wrote():
    rng = np.random.default_rng(2)
    C = 700
    gains = (0.2 * rng.standard_normal((C, 15, 15))).astype(np.float32)
    dx = rng.standard_normal((C + 1, 15))
    dx[rng.random(C + 1) < 0.3] = 0.0                 # epochs without an update
    store = GainStore(C, 15)
    for c0 in range(0, C, 64):                        # as the compiled loop fills and spills them
        store.array[c0:c0 + 64] = gains[c0:c0 + 64]
        store.spill(min(c0 + 64, C - 30))             # the last 30 stay in memory
    assert store.spilled == C - 30
    released = ~store.array[:C - 30].any(axis=(1, 2))  # spilled pages released (read as zeros) but the
    assert released.mean() > 0.8                       # pages shared across a chunk boundary
    blocks = list(store.blocks_reversed(block=97))
    assert [k1 for _, k1, _ in blocks] == sorted({k1 for _, k1, _ in blocks}, reverse=True)
    assert all(np.array_equal(b, gains[k0:k1]) for k0, k1, b in blocks)
    assert np.array_equal(rts_corrections(store, dx), rts_corrections(gains, dx))   # bit for bit
    store.close()
    assert len(store) == 0


def test_filter_with_spilled_gains_smooths_to_the_same_states(monkeypatch):
    from .test_eskf import _filter, _session
    import mocap.fusion._filter as filt

    _, t, gyro, accel, obs = _session(T=3.0)
    _, ref = _filter(t, gyro, accel, obs, spill_gains_mb=None)
    monkeypatch.setattr(filt, "_CHUNK", 50)           # several chunks, each spilled when done
    _, fwd = _filter(t, gyro, accel, obs, spill_gains_mb=0.0)
    assert isinstance(fwd.gain, GainStore) and fwd.gain.spilled == len(ref.gain)
    assert len(fwd.P_pose) == 0 and len(ref.P_pose) == 0          # not kept unless asked
    a, b = smooth(ref), smooth(fwd)
    assert all(np.array_equal(a[k], b[k]) for k in a)


def test_imu_arrays_are_the_readers_own_and_equal_the_columns(base):
    imu = read_recording(base, skip=("truth", "strokes")).imu
    t, gyro, accel = stream_arrays(imu, "t", ("gx", "gy", "gz"), ("ax", "ay", "az"))
    for a, cols in ((t, ["t"]), (gyro, ["gx", "gy", "gz"]), (accel, ["ax", "ay", "az"])):
        assert a.flags.c_contiguous and a.flags.writeable and a.dtype == np.float64
        assert np.shares_memory(a, imu[cols[0]].to_numpy())                  # no second copy of the stream
        assert np.array_equal(a.reshape(len(imu), -1), imu[cols].to_numpy())
    other = pd.DataFrame(imu.to_numpy().copy(), columns=imu.columns)          # one block: copied, same values
    g2 = stream_arrays(other, ("gx", "gy", "gz"))[0]
    assert not np.shares_memory(g2, other.to_numpy()) and np.array_equal(g2, gyro) and g2.flags.c_contiguous


def test_pixels_undistorted_block_by_block_equal_all_at_once(monkeypatch):
    cams = _pixels.StackedCameras(RIG.cameras)
    rng = np.random.default_rng(2)
    uv = rng.uniform([0, 0], [640, 480], (1000, 2))
    uv[::17] = np.nan
    cam = rng.integers(0, cams.n, len(uv))
    whole = cams.undistort(cam, uv)
    monkeypatch.setattr(_pixels, "_UNDISTORT_ROWS", 64)
    parts = cams.undistort(cam, uv)
    for a, b in zip(whole, parts):
        np.testing.assert_array_equal(a, b)


def test_innovation_rms_equals_nanmean():
    x = np.random.default_rng(3).standard_normal((5001, 2))
    x[::7, 0], x[::11] = np.nan, np.nan
    assert np.array_equal(_report._rms(x.copy()), np.sqrt(np.nanmean(x**2, axis=0)))
