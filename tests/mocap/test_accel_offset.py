"""The accelerometer path of the IMU time offset (a paddle that translates but barely rotates)."""
from __future__ import annotations

import numpy as np
import pytest

from mocap.base import rotations as quat
from mocap.fusion import accel_timing, estimate_accel_offset, estimate_time_offset
from mocap.io import load_rig

from .synth import SinusoidMotion, observe

G = np.array([0.0, 0.0, -9.81])
MOUNT = quat.exp(np.array([0.0, 0.0, np.pi / 2]))          # sensor → paddle, unknown to the estimate


def _slow(duration, seed=0):
    """A slowly translating paddle rotating by at most ~0.3° (gyro timing unusable): truth IMU
    times (N,), noisy accelerometer (N, 3), the gyro and optical poses at 100 Hz (0.3 mm noise)."""
    m = SinusoidMotion(amp=np.array([[0.20, 0.15, 0.10], [0.03, 0.02, 0.02]]),
                       freq=np.array([[1.3, 1.7, 2.1], [3.1, 2.6, 3.7]]),
                       ang_amp=np.full((2, 3), 0.002))
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration, 1 / 400)
    gyro, accel = m.imu(t, G, imu_quaternion=MOUNT)
    accel = accel + rng.normal(0.0, 0.05, accel.shape)
    obs = observe(m, np.arange(0.005, duration, 1 / 100), load_rig(), pos_sigma=3e-4, seed=seed + 1)
    return t, gyro, accel, obs


@pytest.mark.parametrize("lag", [0.3, -0.04, -0.45])
def test_offset_the_gyro_cannot_see_is_found_by_the_accelerometer(lag):
    t, gyro, accel, obs = _slow(60.0)
    stamps = t - lag                                        # true time = stamp + lag
    assert not estimate_time_offset(stamps, gyro, obs)["identified"]
    est = estimate_accel_offset(stamps, accel, obs, G)
    assert est["identified"]
    assert est["offset_s"] == pytest.approx(lag, abs=2e-3)
    assert 0 < est["offset_sigma_s"] < 5e-3
    timing = accel_timing(stamps, accel, obs, G, estimate_time_offset(stamps, gyro, obs))
    assert timing["applied"] and timing["method"] == "accelerometer"


def test_drift_is_fitted_from_block_offsets_on_a_long_session():
    t, _, accel, obs = _slow(150.0, seed=4)
    stamps = t + 150e-6 * (t - t[0]) + 0.02                 # 20 ms late, running 150 ppm fast
    est = estimate_accel_offset(stamps, accel, obs, G)
    assert est["identified"] and est["drift_identified"]
    assert est["drift_ppm"] == pytest.approx(-150.0, abs=30.0)
    true_at_ref = -0.02 - 150e-6 * (est["t_ref_s"] - t[0])
    assert est["offset_at_ref_s"] == pytest.approx(true_at_ref, abs=2e-3)


def test_a_resting_paddle_identifies_nothing():
    t, _, accel, obs = _slow(60.0)
    obs.p[:] = obs.p[0]
    est = estimate_accel_offset(t, accel * 0 + accel[0], obs, G)
    assert not est["identified"] and est["offset_s"] == 0.0


def test_staggered_triggers_leave_too_little_motion_to_time_the_accelerometer():
    """Staggered triggers: tracking leaves the moving frames without a pose, so the positions around
    the gaps hold almost no acceleration. Interpolated gaps inside the smoothing kernel's support
    used to bias the estimate by ~15 ms with a jackknife sigma of ~2 ms, and it was applied
    (16 mm fused error on 90 strokes); the true offset is zero, so nothing of that size may be applied."""
    from mocap.optical import optical_observations
    from mocap.sim import make_rig, simulate_session, stagger_offset

    rig = make_rig("default", n_cameras=3, camera_rate_hz=60, imu_rate_hz=1000)
    rec = simulate_session(rig, n_strokes=30, seed=15, camera_offset=stagger_offset(rig))
    obs = optical_observations(rec)
    t = rec.imu["t"].to_numpy(float)
    accel, gyro = rec.imu[["ax", "ay", "az"]].to_numpy(float), rec.imu[["gx", "gy", "gz"]].to_numpy(float)
    timing = accel_timing(t, accel, obs, rig.gravity, estimate_time_offset(t, gyro, obs))
    assert timing.get("accelerometer", timing)["seconds"] > 20.0         # enough data to be tempted
    assert not timing["applied"] or abs(timing["offset_s"]) < 2e-3
