"""Trajectory container: CSV round trip, validation, interpolation."""
import numpy as np
import pytest

from mocap.base import rotations as quat
from mocap.base import InputError
from mocap.base import TRAJECTORY_COLUMNS as COLUMNS, Trajectory


def _traj(n=50):
    t = np.linspace(0, 1, n)
    p = np.column_stack([np.sin(t), np.cos(t), t])
    q = quat.exp(np.column_stack([0 * t, 0 * t, t]))
    v = np.column_stack([np.cos(t), -np.sin(t), np.ones(n)])
    w = np.tile([0, 0, 1.0], (n, 1))
    return Trajectory(t, p, q, v, w)


def test_csv_round_trip(tmp_path):
    tr = _traj()
    path = tr.to_csv(tmp_path / "trajectory.csv")
    back = Trajectory.read_csv(path)
    assert list(back.to_frame().columns) == COLUMNS
    np.testing.assert_allclose(back.p, tr.p, atol=1e-8)
    np.testing.assert_allclose(back.q, tr.q, atol=1e-8)


def test_interpolate_slerps_orientation():
    tr = _traj()
    mid = tr.interpolate(np.array([0.5]))
    np.testing.assert_allclose(quat.log(mid.q)[0], [0, 0, 0.5], atol=1e-12)
    np.testing.assert_allclose(mid.p[0], [np.sin(0.5), np.cos(0.5), 0.5], atol=1e-3)


@pytest.mark.parametrize("corrupt, field", [
    (lambda f: f.drop(columns="vy"), "vy"),
    (lambda f: f.assign(t=f.t[::-1].to_numpy()), "t"),
    (lambda f: f.assign(qw=2.0), "qw"),
])
def test_bad_trajectory_is_named(tmp_path, corrupt, field):
    frame = corrupt(_traj().to_frame())
    path = tmp_path / "bad.csv"
    frame.to_csv(path, index=False)
    with pytest.raises(InputError) as err:
        Trajectory.read_csv(path)
    assert err.value.field == field and str(path) in str(err.value)


def test_text_cell_is_named(tmp_path):
    frame = _traj().to_frame().astype(object)
    frame.loc[3, "px"] = "abc"
    path = tmp_path / "bad.csv"
    frame.to_csv(path, index=False)
    with pytest.raises(InputError) as err:
        Trajectory.read_csv(path)
    assert err.value.row == 4 and err.value.field == "px"


def test_trajectory_errors_in_blocks_equal_all_at_once():
    """Scored a block of estimate samples at a time, the RMSEs are bit for bit those of truth
    interpolated at every estimate time at once (the formula before the blocks)."""
    from mocap.base import trajectory_errors
    rng = np.random.default_rng(3)
    truth = _traj(400)
    t = np.sort(rng.uniform(-0.05, 1.05, 1234))             # some outside truth's span (clamped)
    ref = truth.interpolate(t)
    est = Trajectory(t, ref.p + rng.normal(0, 1e-3, (len(t), 3)),
                     quat.normalize(ref.q + rng.normal(0, 1e-3, (len(t), 4))),
                     ref.v + rng.normal(0, 1e-2, (len(t), 3)), ref.w + rng.normal(0, 1e-2, (len(t), 3)))
    rms = lambda e: float(np.sqrt(np.mean(e ** 2)))
    whole = {"position_mm": rms(np.linalg.norm(est.p - ref.p, axis=1)) * 1e3,
             "orientation_deg": float(np.rad2deg(rms(quat.angle_between(est.q, ref.q)))),
             "velocity_mps": rms(np.linalg.norm(est.v - ref.v, axis=1)),
             "angular_velocity_dps": float(np.rad2deg(rms(np.linalg.norm(est.w - ref.w, axis=1))))}
    for block in (1, 7, 100, 1 << 16):
        assert trajectory_errors(est, truth, block=block) == whole
    assert whole["position_mm"] > 0.5          # the noise is seen (≈ 1.7 mm)
