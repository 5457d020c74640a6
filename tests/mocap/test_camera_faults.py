"""A miscalibrated camera (issue 19): found by the session bundle adjustment, named, refined — or an exit 2."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mocap.base import InputError, Trajectory, trajectory_errors
from mocap.base import rotations as quat
from mocap.fusion import fuse
from mocap.optical import optical_observations, refine_extrinsics, with_extrinsics
from mocap.sim import simulate_session
from strokelab.cli import main


def _camera_off(rec, shift_m, angle_deg, index=1):
    """``rec`` with camera ``index``'s stated centre moved by ``shift_m`` (world x) and its rotation by
    ``angle_deg`` about an oblique axis: the session.json calibration is wrong, the data are not."""
    cams = list(rec.rig.cameras)
    c = cams[index]
    R = c.R @ Rotation.from_rotvec(np.deg2rad(angle_deg) * np.array([1.0, 2.0, 2.0]) / 3.0).as_matrix().T
    cams[index] = replace(c, R=R, t=-R @ (c.center + np.array([shift_m, 0.0, 0.0])))
    return replace(rec, rig=replace(rec.rig, cameras=cams))


def _camera_error(cam, true):
    return (np.linalg.norm(cam.center - true.center),
            np.rad2deg(np.linalg.norm(quat.log_matrix(cam.R @ true.R.T))))


@pytest.fixture(scope="module")
def session():
    rec = simulate_session(n_strokes=6, seed=2)
    return rec, Trajectory.from_frame(rec.truth), fuse(rec)


def test_bundle_adjustment_recovers_the_camera_exactly_from_noise_free_labels():
    rec = simulate_session(n_strokes=2, seed=1, noise=False)
    obs = optical_observations(rec)                       # labels and poses with the true calibration
    bad = _camera_off(rec, 0.008, 0.4)
    out = refine_extrinsics(bad.rig, obs, [1])
    shift, angle = _camera_error(with_extrinsics(bad.rig, out["cameras"]).cameras[1], rec.rig.cameras[1])
    assert shift < 1e-6 and angle < 1e-5
    assert out["shift_m"][1] == pytest.approx(0.008, abs=1e-5) and out["angle_deg"][1] == pytest.approx(0.4, abs=1e-3)
    assert out["rms_px_refined"] < 1e-4 < out["rms_px_stated"]


def test_the_one_step_check_of_noise_free_pixels_assumes_the_noise_floor():
    rec = simulate_session(n_strokes=2, seed=1, pixel_noise=0.0)      # IMU noise, exact pixels
    obs = optical_observations(rec)
    for score_test in (None, 25.0):                                     # both were: singular matrix
        out = refine_extrinsics(rec.rig, obs, [1], score_test=score_test)
        assert out["sigma_px"] == pytest.approx(1e-3)
        assert np.isfinite(out["significance"][1]) and np.isfinite(out["chi2_gain"])


def test_bundle_adjustment_finds_nothing_significant_in_a_correct_rig(session):
    rec, _, _ = session
    out = refine_extrinsics(rec.rig, optical_observations(rec), [1])
    assert out["significance"][1] < 100                   # the camera check's threshold
    assert out["rms_px_refined"] > 0.99 * out["rms_px_stated"]


def test_the_checks_one_step_matches_the_converged_adjustment_or_falls_back_to_it(session):
    rec, _, _ = session
    obs = optical_observations(rec)
    full = refine_extrinsics(rec.rig, obs, [1], max_frames=300)
    step = refine_extrinsics(rec.rig, obs, [1], max_frames=300, score_test=25.0)
    assert full["method"] == "adjusted" and step["method"] == "one step"
    assert step["significance"][1] == pytest.approx(full["significance"][1], rel=0.05)
    assert abs(step["shift_m"][1] - full["shift_m"][1]) < 0.05 * full["sigma_centre_m"][1].max()
    bad = _camera_off(rec, 0.005, 0.5)                     # far beyond the test: adjusted as without it
    a = refine_extrinsics(bad.rig, obs, [1], max_frames=300)
    b = refine_extrinsics(bad.rig, obs, [1], max_frames=300, score_test=25.0)
    assert b["method"] == "adjusted" and b["significance"] == a["significance"]


@pytest.mark.parametrize("shift, angle", [(0.005, 0.0), (0.0, 0.5), (0.005, 0.5)])
def test_a_camera_off_is_named_refined_and_the_fusion_stays_within_twice_nominal(session, shift, angle):
    rec, truth, clean = session
    res = fuse(_camera_off(rec, shift, angle))
    bias = [w for w in res.info["warnings"] if w["code"] == "camera_bias"]
    assert len(bias) == 1 and bias[0]["value"][0] == "ir1"
    assert bias[0]["value"][1] == pytest.approx(shift, abs=0.003)      # the estimated offset (m, deg)
    assert bias[0]["value"][2] == pytest.approx(angle, abs=0.1)
    codes = {w["code"] for w in res.info["warnings"]}
    assert codes == {"camera_bias", "camera_refined"}                  # no spurious mount / lever fix
    e, e0 = trajectory_errors(res.trajectory, truth), trajectory_errors(clean.trajectory, truth)
    assert e["position_mm"] < 2 * e0["position_mm"] and e["orientation_deg"] < 2 * e0["orientation_deg"]


def test_a_camera_beyond_repair_stops_with_exit_2_naming_the_calibration(tmp_path, capsys):
    rec = _camera_off(simulate_session(n_strokes=2, seed=3), 0.0, 5.0)
    with pytest.raises(InputError, match="no optical frame gave a paddle pose.*camera calibration"):
        fuse(rec)
    replace(rec, session={**rec.session, "cameras": rec.rig.to_session()["cameras"]}).save(tmp_path / "rec")
    assert main(["--quiet", "fuse", str(tmp_path / "rec"), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "likely cause" in err[0] and "camera calibration" in err[0]
    assert not (tmp_path / "out" / "trajectory.csv").exists()


def test_without_the_camera_check_an_unusable_optical_stream_is_still_an_error(session):
    rec, _, _ = session
    with pytest.raises(InputError, match="likely cause: the cameras' blobs never meet|likely cause: the triang"):
        fuse(_camera_off(rec, 0.0, 0.5), check_cameras=False)


@pytest.mark.slow            # ~11 s warm: the longest test of the fast suite, so in the slow one (CI runs both)
def test_with_four_cameras_the_one_that_disagrees_is_named_even_the_reference():
    from mocap.sim import make_rig
    rec = simulate_session(rig=make_rig(n_cameras=4), n_strokes=3, seed=5)
    truth = Trajectory.from_frame(rec.truth)
    e0 = trajectory_errors(fuse(rec, estimate_lever=False, estimate_gyro_scale=False).trajectory, truth)
    for index in (2, 0):        # the tracker outvotes the bad camera: its blobs are re-associated for the check
        res = fuse(_camera_off(rec, 0.005, 0.5, index=index), estimate_lever=False, estimate_gyro_scale=False)
        bias = [w["value"] for w in res.info["warnings"] if w["code"] == "camera_bias"]
        assert [b[0] for b in bias] == [rec.rig.cameras[index].name]
        assert bias[0][2] == pytest.approx(0.5, abs=0.1)
        e = trajectory_errors(res.trajectory, truth)
        assert e["position_mm"] < 2 * e0["position_mm"] and e["orientation_deg"] < 2 * e0["orientation_deg"]


def test_markers_out_of_view_are_named_as_the_likely_cause():
    """A rig whose cameras hardly see the paddle (here: every blob but one camera's first ten gone)."""
    rec = simulate_session(n_strokes=2, seed=3)
    m = rec.markers.copy()
    gone = np.ones(len(m), bool)
    gone[np.flatnonzero((m["camera"] == "ir0").to_numpy())[:10]] = False
    m.loc[gone, ["u", "v"]] = np.nan
    with pytest.raises(InputError, match="likely cause: the markers were hardly in view: 10 blobs"):
        fuse(replace(rec, streams={**rec.streams, "markers": m}))
