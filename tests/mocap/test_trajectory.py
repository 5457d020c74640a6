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
