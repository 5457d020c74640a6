"""poses.csv against imu.csv: quaternions in another convention ([x, y, z, w], or world → paddle),
a tracker clock seconds off the IMU's and an accelerometer with its sign flipped are refused, naming
file and field, when the gyro shows it. Each validated silently and then made the fusion diverge,
blaming the IMU mount (found by the newcomer pass on BROAD-09)."""
from __future__ import annotations

import pandas as pd
import pytest

from mocap.io import read_recording
from mocap.sim import player, simulate_session
from tests.helpers.recordings import expect_error, optical_variant

CONVERT = {"xyzw": lambda q: q[:, [1, 2, 3, 0]], "conjugate": lambda q: q * [1.0, -1.0, -1.0, -1.0],
           "xyzw_conjugate": lambda q: q[:, [1, 2, 3, 0]] * [-1.0, -1.0, -1.0, 1.0]}
SAYS = {"xyzw": "read as [x, y, z, w] (vector first)", "conjugate": "read conjugated (world → paddle)",
        "xyzw_conjugate": "read as [x, y, z, w] and conjugated"}


def _rewrite(path, convention):
    frame = pd.read_csv(path)
    cols = ["qw", "qx", "qy", "qz"]
    frame[cols] = CONVERT[convention](frame[cols].to_numpy())
    frame.to_csv(path, index=False, float_format="%.9g")


@pytest.fixture(scope="module", params=[("default", 3), ("tall", 8), ("left", 11)])
def session(request, tmp_path_factory):
    """A 2-stroke session of a few players and seeds, its optical stream as poses.csv."""
    name, seed = request.param
    folder = tmp_path_factory.mktemp(f"{name}{seed}") / "rec"
    simulate_session(n_strokes=2, seed=seed, player=player(name)).save(folder)
    optical_variant(folder, "poses")
    return folder


@pytest.fixture
def rec(session, tmp_path):
    import shutil
    return shutil.copytree(session, tmp_path / "rec")


def test_poses_as_written_pass(rec):
    read_recording(rec)


@pytest.mark.parametrize("convention", sorted(CONVERT))
def test_another_convention_is_named(rec, convention):
    _rewrite(rec / "poses.csv", convention)
    exc = expect_error(rec, "poses.csv", field="qw,qx,qy,qz")
    assert SAYS[convention] in exc.message and "[w, x, y, z]" in exc.message


def test_an_imu_clock_offset_is_allowed_for(rec):
    """The fusion corrects a constant IMU–optical offset within ±0.5 s: the check looks for the lag."""
    frame = pd.read_csv(rec / "poses.csv")
    frame["t"] += 0.3
    frame.to_csv(rec / "poses.csv", index=False, float_format="%.9g")
    read_recording(rec)
    _rewrite(rec / "poses.csv", "xyzw")
    expect_error(rec, "poses.csv", field="qw,qx,qy,qz")


@pytest.mark.parametrize("offset, says", [(2.0, "only 2.00 s later"), (-3.5, "only 3.50 s earlier")])
def test_a_tracker_on_another_clock_is_refused(rec, offset, says):
    frame = pd.read_csv(rec / "poses.csv")
    frame["t"] += offset
    frame.to_csv(rec / "poses.csv", index=False, float_format="%.9g")
    exc = expect_error(rec, "poses.csv", field="t")
    assert says in exc.message and "different clocks" in exc.message


def test_an_accelerometer_with_its_sign_flipped_is_refused(rec):
    frame = pd.read_csv(rec / "imu.csv")
    frame[["ax", "ay", "az"]] *= -1.0
    frame.to_csv(rec / "imu.csv", index=False, float_format="%.9g")
    exc = expect_error(rec, "imu.csv", field="ax,ay,az")
    assert "sign is flipped" in exc.message
