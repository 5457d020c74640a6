"""The lever-arm and gyro-scale estimates before the filter: the gyro scale's second, longer look on a
long session, and the warnings where an estimate could not decide (issue 19: never silent)."""
from __future__ import annotations

import numpy as np
import pytest

from mocap.fusion import estimate_mount, untested_warnings
from mocap.io import load_rig

from .synth import SinusoidMotion, observe

MISALIGNED = np.array([[1e-3, 1e-3, 0.0], [1e-3, -1e-3, 1e-3], [0.0, 1e-3, 0.0]])   # symmetric, 1 mrad


@pytest.fixture(scope="module")
def motion():
    """30 s of closed-form motion at 400 Hz, its optical poses at 60 Hz (0.3° rotation noise)."""
    rig, m = load_rig(), SinusoidMotion()
    t = np.arange(0.0, 30.0, 1 / 400)
    obs = observe(m, np.arange(0.004, 30.0, 1 / 60), rig, pos_sigma=2e-4, rot_sigma=np.deg2rad(0.3), seed=4)
    return rig, m, t, obs


def _imu(rig, m, t, M):
    """The gyro reading ``(I + M)⁻¹ ω`` with noise (rad/s), the accelerometer (m/s²)."""
    rng = np.random.default_rng(3)
    gyro, accel = m.imu(t, rig.gravity, rig.paddle.imu_position, rig.paddle.imu_quaternion)
    gyro = gyro @ np.linalg.inv(np.eye(3) + M).T + 1e-3 * rng.standard_normal(gyro.shape)
    return gyro, accel + 0.02 * rng.standard_normal(accel.shape)


@pytest.mark.parametrize("M", [np.zeros((3, 3)), MISALIGNED])
def test_a_gyro_scale_the_first_look_misses_is_found_on_more_of_a_long_session(motion, M):
    rig, m, t, obs = motion
    gyro, accel = _imu(rig, m, t, M)

    def gyro_scale(gyro_span):         # the first look at 8 s of the 30 s (windows), the second at all of it
        return estimate_mount(t, gyro, accel, obs, rig.paddle, rig.gravity, np.zeros(3), np.zeros(3), max_span=8.0,
                              gyro_span=gyro_span)["gyro_scale"]

    first, both = gyro_scale(0.0), gyro_scale(30.0)
    assert not first["identified"] and "first_look" not in first
    if not M.any():                     # nothing suspicious: the first look stands, no second one
        assert first["p_value"] > 0.05 and "first_look" not in both and both["pairs"] == first["pairs"]
        np.testing.assert_array_equal(both["matrix"], first["matrix"])
        return
    assert 1e-3 < first["p_value"] < 0.05                   # missed on 8 s, though it points to an error
    assert both["identified"] and both["pairs"] > 3 * first["pairs"]
    assert both["first_look"] == {"p_value": first["p_value"], "span_s": 8.0, "pairs": first["pairs"]}
    np.testing.assert_allclose(both["matrix"], M, atol=4e-4)


def _codes(lever, gyro_scale):
    info = {"warnings": []}
    untested_warnings(info, lever, gyro_scale)
    return [w["code"] for w in info["warnings"]]


def test_estimates_that_could_not_decide_are_warnings():
    tested_lever = {"identified": False, "triplets": 600, "triplets_needed": 200}
    tested = {"identified": False, "p_value": 0.3, "held_out_gain": -1e-4, "held_out_gain_sigma": 1e-4,
              "scale_error": np.zeros(3), "misalignment_rms_rad": 1e-4}
    assert _codes(tested_lever, tested) == []                              # tested, consistent with none
    assert _codes({**tested_lever, "triplets": 150}, tested) == ["lever_arm_unidentified"]
    assert _codes(tested_lever, {"identified": False, "chains": 40, "pairs": 300}) == ["gyro_scale_unidentified"]
    suspect = {**tested, "p_value": 1e-4, "scale_error": np.array([0.01, 0.0, 0.0])}
    assert _codes(tested_lever, suspect) == ["gyro_scale_suspect"]        # significant, held out no better
    assert _codes(tested_lever, {**suspect, "identified": True}) == []    # applied: named by its correction
    assert _codes(None, None) == []                                         # not estimated at all


def test_the_windows_of_a_long_session_give_their_share_of_frame_pairs(motion):
    """A session longer than 1.5 ``max_span`` is estimated on windows of it; the preintegration grid
    takes its longest interval from the IMU rate of the session, not of the windows' samples over the
    windows' span (8x too low here: every frame interval split, no pair and no triplet; on a 10-minute
    session the lever arm and the gyro scale were never tested)."""
    rig, m, t, obs = motion
    gyro, accel = _imu(rig, m, t, np.zeros((3, 3)))

    def pairs(max_span):
        out = estimate_mount(t, gyro, accel, obs, rig.paddle, rig.gravity, np.zeros(3), np.zeros(3),
                             max_span=max_span, window=1.0, gyro_span=0.0)
        return out["gyro_scale"]["pairs"], out["lever_arm"]["triplets"]

    # all 30 s; two 1 s windows 15 s apart (their samples over their span: 50 Hz against 400 Hz)
    (p_all, tr_all), (p_win, tr_win) = pairs(0.0), pairs(2.0)
    assert 0.04 * p_all < p_win < 0.09 * p_all and 0.04 * tr_all < tr_win < 0.09 * tr_all
