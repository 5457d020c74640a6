"""Capture on any rig: symmetric marker layouts, 4-marker paddles, staggered triggers, the layout warning."""
import dataclasses

import numpy as np
import pandas as pd
import pytest

from mocap.base import InputError, Trajectory, trajectory_errors
from mocap.fusion import camera_clock_offsets, fuse, with_camera_clocks
from mocap.base import rotations as quat
from mocap.io import layout_ambiguity, layout_warning, load_rig
from mocap.optical import OpticalTracker, blob_table, group_camera_rows, optical_observations
from mocap.sim import (LAYOUTS, hide_marker, make_rig, offset_camera_clocks, project_markers, simulate_session,
                       stagger_offset)


def _orientation_errors(rec, obs):
    """Orientation error (deg) of every posed frame."""
    truth = Trajectory.from_frame(rec.truth).interpolate(obs.t)
    ok = obs.pose_ok
    return np.rad2deg(quat.angle_between(obs.q[ok], truth.q[ok]))


@pytest.fixture(scope="module")
def equilateral():
    rig = make_rig("equilateral", n_cameras=3, camera_rate_hz=100, imu_rate_hz=1000)
    return simulate_session(rig, n_strokes=3, seed=21, dropout_rate=0.05)


def test_make_rig_layouts_cameras_and_rates():
    rig = make_rig("hexagon", n_cameras=5, camera_rate_hz=240, imu_rate_hz=200)
    assert rig.paddle.markers.shape == (6, 3) and rig.paddle.led_axis.shape == (6, 3)
    assert np.allclose(np.linalg.norm(rig.paddle.led_axis, axis=1), 1.0)
    assert len(rig.cameras) == 5 and {c.rate_hz for c in rig.cameras} == {240.0}
    assert rig.optical_rate_hz == 240.0 and rig.imu.rate_hz == 200.0
    assert len({c.name for c in rig.cameras}) == 5
    # every camera looks at the hitting area and stands behind the player (x < target's)
    for c in rig.cameras:
        assert c.center[0] < -1.0 and np.isfinite(c.project(np.array([[-0.3, 0.15, 0.25]]))).all()
    assert load_rig().paddle.markers.tolist() == make_rig().paddle.markers.tolist()
    d = np.linalg.norm(LAYOUTS["equilateral"][:, None] - LAYOUTS["equilateral"][None], axis=-1)
    assert np.ptp(d[np.triu_indices(3, 1)]) < 1e-12                     # exactly equilateral
    assert stagger_offset(rig) == pytest.approx(1 / (5 * 240))


def test_equilateral_session_no_frame_more_than_5_degrees_off(equilateral):
    obs = optical_observations(equilateral)
    ae = _orientation_errors(equilateral, obs)
    assert obs.pose_ok.mean() > 0.8                  # the accelerometer at rests resolves the symmetry
    assert ae.max() < 5.0
    assert np.sqrt(np.mean(ae ** 2)) < 1.0


def test_ambiguous_frames_are_dropped_not_guessed(equilateral):
    """Without the accelerometer an exactly equilateral layout cannot be labelled: no pose, counted."""
    t, uv, _ = blob_table(equilateral)
    obs = OpticalTracker().track(equilateral.rig, t, uv)
    ae = _orientation_errors(equilateral, obs)
    assert ae.size == 0 or ae.max() < 5.0
    assert obs.info["ambiguous_frames"] > 0.5 * len(t)
    # the labeller of before (each run takes its best anchor) guesses, and is wrong by ~120° on many frames
    old = OpticalTracker(link_runs=False).track(equilateral.rig, t, uv)
    assert (_orientation_errors(equilateral, old) > 60).sum() > 0.1 * len(t)


def test_default_rig_labels_and_poses_unchanged():
    rec = simulate_session(n_strokes=3, seed=11, spurious_rate=0.3)
    t, uv, _ = blob_table(rec)
    new = OpticalTracker().track(rec.rig, t, uv)
    old = OpticalTracker(link_runs=False).track(rec.rig, t, uv)
    assert np.array_equal(new.pose_ok, old.pose_ok)
    assert np.array_equal(new.q, old.q, equal_nan=True) and np.array_equal(new.p, old.p, equal_nan=True)
    assert np.array_equal(new.markers3d, old.markers3d, equal_nan=True)
    assert np.array_equal(new.pix_uv, old.pix_uv) and np.array_equal(new.pix_marker, old.pix_marker)
    assert new.info["ambiguous_frames"] == 0


def test_four_marker_paddle_any_three_give_a_pose():
    rig = make_rig("kite", n_cameras=3, camera_rate_hz=100, imu_rate_hz=400)
    rec = simulate_session(rig, n_strokes=2, seed=4, spurious_rate=0.0, dropout_rate=0.0)
    rec = hide_marker(rec, 2, lambda t: (t // 0.5) % 2 == 0)           # hidden half of the time
    obs = optical_observations(rec)
    ae = _orientation_errors(rec, obs)
    assert ae.max() < 5.0
    # every frame in which 3 markers are seen by 2 cameras (truth visibility) has a pose
    truth = Trajectory.from_frame(rec.truth)
    state = {"p": truth.interpolate(obs.t).p, "q": truth.interpolate(obs.t).q}
    vis = np.stack([project_markers(state, rig.paddle, cam)[1] for cam in rig.cameras], 1)   # (F,C,M)
    hidden = (obs.t // 0.5) % 2 == 0
    vis[hidden, :, 2] = False
    seen3 = (vis.sum(1) >= 2).sum(1) >= 3
    assert seen3[hidden].sum() > 100 and seen3[~hidden].sum() > 100
    assert obs.pose_ok[seen3].all()


def test_three_of_four_markers_pose_a_frame_with_one_of_them_seen_by_one_camera():
    """Marker 2 hidden, marker 3 seen by ir0 alone for 0.3 s: 2 triangulated markers and one ray give a pose."""
    rig = make_rig("kite", n_cameras=3, camera_rate_hz=100, imu_rate_hz=400)
    rec = simulate_session(rig, n_strokes=1, seed=5, spurious_rate=0.0, dropout_rate=0.0)
    rec = hide_marker(rec, 2, lambda t: np.ones(len(t), bool))
    t0 = float(rec.strokes["t_start"].iloc[0])
    window = (lambda t: (t > t0) & (t < t0 + 0.3))
    rec = hide_marker(rec, 3, window, cameras=["ir1", "ir2"])
    t, uv, _ = blob_table(rec)
    obs = OpticalTracker().track(rec.rig, t, uv, symmetric=False)
    inside = window(obs.t)
    assert inside.sum() > 20 and obs.pose_ok[inside].mean() > 0.9
    assert _orientation_errors(rec, obs).max() < 5.0


def test_symmetric_layout_weak_frames_posed_with_the_neighbours_prior(monkeypatch):
    """Kite, marker 2 hidden, marker 3 seen by ir0 alone 40 ms of every 300 ms: two triangulated markers
    and one ray fix the rotation about their axis poorly. The neighbours' orientation prior rules out the
    other labelling (a half turn), so every such frame gets a pose, none more than 5° off, the weak ones
    with a covariance that says so; where neither the prior nor continuity can rule another labelling out
    the frame is left out, counted ambiguous; from their pixels alone fewer frames get a pose."""
    rig = make_rig("kite", n_cameras=3, camera_rate_hz=100, imu_rate_hz=400)
    rec = simulate_session(rig, n_strokes=2, seed=5, spurious_rate=0.0, dropout_rate=0.0)
    rec = hide_marker(rec, 2, lambda t: np.ones(len(t), bool))
    window = (lambda t: (t % 0.3) < 0.04)
    rec = hide_marker(rec, 3, window, cameras=["ir1", "ir2"])
    obs = optical_observations(rec)                                  # the kite is symmetric: partial poses checked
    part = window(obs.t) & (np.isfinite(obs.markers3d).all(-1).sum(1) < 3)
    seen = np.zeros((len(obs.t), 4), bool)
    seen[obs.pix_frame, obs.pix_marker] = True
    three = part & (seen.sum(1) >= 3)                                # 2 triangulated markers and one ray
    assert _orientation_errors(rec, obs).max() < 5.0
    assert three.sum() > 50 and obs.pose_ok[three].all()
    sd = np.sqrt(np.trace(obs.pose_cov[three][:, 3:, 3:], axis1=1, axis2=2))
    assert (sd > OpticalTracker().max_partial_sigma).sum() >= 3       # weak poses kept, their covariance says so
    prior_module = OpticalTracker.track.__globals__["repose_weak"].__globals__
    monkeypatch.setitem(OpticalTracker.track.__globals__, "repose_weak", lambda t, *a: np.zeros(len(t), bool))
    alone = optical_observations(rec)                                # no prior: weak poses dropped
    assert obs.pose_ok[part].sum() >= alone.pose_ok[part].sum() + 10
    assert alone.info["ambiguous_frames"] == alone.info["weak_partial_poses_dropped"] > 0
    monkeypatch.undo()
    # another labelling implying the same orientation can be ruled out neither by the prior nor by continuity
    monkeypatch.setitem(prior_module, "alternative_orientations", lambda q, *a: q[:, None].copy())
    undecided = optical_observations(rec)
    assert not undecided.pose_ok[three & ~alone.pose_ok].any()
    assert undecided.info["ambiguous_frames"] == alone.info["ambiguous_frames"]


def test_validate_warns_on_a_layout_ambiguous_by_distance(equilateral):
    warnings = equilateral.summary()["warnings"]
    assert len(warnings) == 1
    assert "ambiguous by distance alone" in warnings[0]
    assert "smallest difference between inter-marker distances is 0.00 mm" in warnings[0]
    assert "1.5 mm triangulation noise" in warnings[0]
    assert layout_warning(load_rig().paddle.markers) is None           # the default layout is not
    a = layout_ambiguity(load_rig().paddle.markers)
    assert a["min_distance_difference_m"] == pytest.approx(0.00372, abs=1e-5)
    assert layout_warning(LAYOUTS["square"]) is not None and layout_warning(LAYOUTS["asymmetric5"]) is None


def test_staggered_triggers_are_grouped_by_cycle_and_keep_camera_times():
    period = 1 / 60
    t = np.concatenate([np.arange(20) * period + i * period / 3 for i in range(3)])
    cam = np.repeat(np.arange(3), 20)
    frame, frame_t, offsets = group_camera_rows(t, cam, 3, 60.0)
    assert len(frame_t) in (20, 21)
    assert np.allclose(np.sort(np.abs(offsets)), [0, period / 3, period / 3])
    counts = np.bincount(frame)
    assert counts.max() == 3 and (counts == 3).sum() >= 19
    # synchronous cameras: the quarter-period grouping as before
    frame, frame_t, offsets = group_camera_rows(np.tile(np.arange(20) * period, 2), np.repeat([0, 1], 20), 2, 60.0)
    assert len(frame_t) == 20 and np.allclose(offsets, 0)


def test_staggered_session_split_per_camera():
    rig = make_rig("default", n_cameras=3, camera_rate_hz=60, imu_rate_hz=400)
    rec = simulate_session(rig, n_strokes=1, seed=2, camera_offset=stagger_offset(rig))
    obs = optical_observations(rec)
    offs = obs.info["camera_time_offsets_s"]
    assert offs["ir0"] == 0.0 and sorted(abs(v) for v in offs.values())[1:] == pytest.approx([1 / 180] * 2)
    assert obs.staggered and np.isfinite(obs.camera_t).sum(1).mean() > 2.9
    ae = _orientation_errors(rec, obs)
    assert ae.max() < 5.0                           # frames that moved over the camera spread are left out
    split, _ = obs.per_camera()
    assert np.all(np.diff(split.t) > 0) and split.pose_ok.sum() == obs.pose_ok.sum()
    # every labelled pixel sits on a row of its own camera, at that camera's time
    assert np.array_equal(np.isfinite(split.camera_t[split.pix_frame, split.pix_camera]),
                          np.ones(len(split.pix_frame), bool))
    assert np.allclose(split.t[split.pix_frame], obs.camera_t[obs.pix_frame, obs.pix_camera])


def test_fusion_reports_ambiguous_frames(equilateral):
    t, uv, _ = blob_table(equilateral)
    obs = OpticalTracker().track(equilateral.rig, t, uv)          # no accelerometer: many ambiguous frames
    assert obs.info["ambiguous_frames"] > 0 and not obs.pose_ok.any()
    # no pose at all: an error naming the ambiguity, not an inertial trajectory that drifts (issue 19)
    with pytest.raises(InputError, match=f"labelling stayed ambiguous \\({obs.info['ambiguous_frames']} frames"):
        fuse(equilateral, observations=obs)
    # with an up direction at rests that fits no labelling (a wrong mount rotation), the error names the mount
    obs.info["rest_up_frames"] = 120
    with pytest.raises(InputError, match="120 resting frames it fits none of them, so the IMU mount rotation"):
        fuse(equilateral, observations=obs, check_cameras=False)


def test_staggered_fused_as_good_as_synchronised():
    rig = make_rig("default", n_cameras=3, camera_rate_hz=60, imu_rate_hz=400)
    err = {}
    for name, offset in (("sync", 0.0), ("staggered", stagger_offset(rig))):
        rec = simulate_session(rig, n_strokes=2, seed=8, camera_offset=offset)
        res = fuse(rec, calibration_window=0.0)
        err[name] = trajectory_errors(res.trajectory, Trajectory.from_frame(rec.truth))
        assert (res.info.get("optical_update_times") == "per camera") == (offset > 0)
        cams = res.info["camera_imu_time_offsets"]["cameras"]           # triggers staggered, clocks shared
        assert set(cams) == {"ir0", "ir1", "ir2"} and not res.info["camera_imu_time_offsets"]["differ"]
    assert err["staggered"]["position_mm"] < 1.3 * err["sync"]["position_mm"]
    assert err["staggered"]["orientation_deg"] < 1.3 * err["sync"]["orientation_deg"]


def test_each_camera_clock_offset_is_found_with_its_uncertainty():
    """Cameras stamping on clocks of their own (ir1 1 ms ahead, ir2 1.5 ms behind): each offset against
    the others within 3 sigma and 0.2 ms; with one common clock, no difference is claimed."""
    rig = make_rig("default", n_cameras=3, camera_rate_hz=100, imu_rate_hz=1000)
    rec = simulate_session(rig, n_strokes=6, seed=31)
    assert not camera_clock_offsets(optical_observations(rec), rig)["differ"]
    offsets = {"ir0": 0.0, "ir1": 0.001, "ir2": -0.0015}
    own = offset_camera_clocks(rec, offsets)
    res = camera_clock_offsets(optical_observations(own), rig)
    mean = np.mean(list(offsets.values()))
    for name, e in offsets.items():
        cam = res["cameras"][name]
        assert cam["relative_sigma_s"] is not None and cam["relative_sigma_s"] < 2e-4
        assert abs(cam["relative_s"] - (e - mean)) < max(3 * cam["relative_sigma_s"], 2e-4)
    assert res["differ"] and res["spread_s"] == pytest.approx(0.0025, abs=3e-4)
    assert own.session["simulation"]["camera_clock_offsets_s"] == offsets
    # on the common clock the moving frames are posed again (not taken for staggered triggers), as on one clock
    obs_own = optical_observations(own)
    stamps = own.markers["t"].to_numpy().copy()
    own2, obs2 = with_camera_clocks(own, obs_own, res)
    assert np.array_equal(own.markers["t"].to_numpy(), stamps) and own2 is not own        # recording untouched
    n_shared = optical_observations(rec).pose_ok.sum()
    assert obs_own.pose_ok.sum() < 0.9 * n_shared and obs2.pose_ok.sum() > 0.99 * n_shared
    assert obs2.info["stagger_dropped_frames"] == 0
    # fused: the offsets against the IMU are reported and each camera's pixels used at its corrected time
    fused = fuse(own, calibration_window=0.0)
    est = fused.info["camera_imu_time_offsets"]
    assert est["differ"] and "camera_clocks_applied" in {w["code"] for w in fused.info["warnings"]}
    assert fused.info["optical_update_times"] == "per camera"
    assert set(est["cameras"]) == set(offsets) and "offset_s" in est["cameras"]["ir1"]
    # the common offset against the IMU is the cameras' mean clock's (the IMU stamps the true time)
    assert abs(est["common_offset_s"] - mean) < max(3 * est["common_sigma_s"], 1e-4)
    assert est["trajectory_clock"] == "imu"                     # the result on the IMU's clock, the truth's here
    err = trajectory_errors(fused.trajectory, Trajectory.from_frame(rec.truth))
    assert err["position_mm"] < 0.3


def test_an_up_direction_that_fits_no_labelling_still_picks_the_least_misfit_one():
    # a mount typed wrong turns the measured up away from every labelling of a symmetric layout: the
    # labeller then takes the one that misfits least (one consistent frame the fusion can find the mount in)
    from mocap.optical import MarkerLabeller, kabsch, relabelling_rotations
    m = LAYOUTS["square"]
    R0 = quat.to_matrix(quat.exp(np.array([0.9, 0.3, 0.2])))
    F = 30
    X = np.tile(m @ R0.T + [0.1, 0.2, 1.0], (F, 1))
    frame, views = np.repeat(np.arange(F), len(m)), np.arange(F * len(m))[:, None]
    S = np.concatenate([np.eye(3)[None], relabelling_rotations(m, np.ones(len(m), bool), 1e-3)])
    up_true = R0.T @ [0.0, 0.0, 1.0]
    up = quat.to_matrix(quat.exp(np.deg2rad([60.0, 0.0, 0.0]))) @ up_true
    misfit = np.rad2deg(np.arccos(np.clip((S @ up_true) @ up, -1, 1)))        # each labelling's up vs the measured
    assert misfit.min() > 30.0                                                 # none fits within the cap
    labels = MarkerLabeller(m).label(frame, X, views, F, t=np.arange(F) / 100.0, up_body=np.tile(up, (F, 1)))
    assert not labels.ambiguous.any() and np.isfinite(labels.markers).all()
    R = kabsch(m, labels.markers[0])[0]
    chosen = np.rad2deg(np.arccos(np.clip((R.T @ [0.0, 0.0, 1.0]) @ up, -1, 1)))
    assert chosen == pytest.approx(misfit.min(), abs=0.1)


def test_labelled_markers3d_get_no_layout_warning(equilateral):
    """markers3d.csv names its markers (a C3D import of a symmetric box): distances label nothing."""
    frame = pd.DataFrame({"t": [0.0, 0.0, 0.0], "marker": [0, 1, 2], "x": [0.0, 0.1, 0.0],
                          "y": [0.0, 0.0, 0.1], "z": [0.0, 0.0, 0.0]})
    labelled = dataclasses.replace(equilateral, streams={"markers3d": frame}, frames={})
    assert labelled.summary()["warnings"] == []
    assert len(equilateral.summary()["warnings"]) == 1                  # its blobs still warn
