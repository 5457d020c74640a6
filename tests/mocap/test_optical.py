"""Labelling, optical observations from markers / markers3d / poses, optical trajectory."""
import numpy as np
import pandas as pd
import pytest

from mocap.base import rotations as quat
from mocap.base import InputError
from mocap.optical import MarkerLabeller
from mocap.optical import OpticalObservations, blob_table, optical_observations, optical_trajectory
from mocap.io import Recording
from mocap.io import Rig, load_rig
from mocap.sim import simulate_session
from mocap.base import Trajectory


@pytest.fixture(scope="module")
def session():
    return simulate_session(n_strokes=3, seed=11, spurious_rate=0.3)


@pytest.fixture(scope="module")
def observations(session):
    return optical_observations(session)


def _truth_markers(rec, t):
    tr = Trajectory.from_frame(rec.truth).interpolate(t)
    return tr, quat.rotate(tr.q[:, None], rec.rig.paddle.markers) + tr.p[:, None]


def test_markers_csv_accuracy_and_no_wrong_labels(session, observations):
    obs = observations
    tr, X = _truth_markers(session, obs.t)
    e = np.linalg.norm(obs.markers3d - X, axis=-1)
    assert np.nanmax(e) < 0.012                                  # no marker mislabelled (spacing ≈ 0.13 m)
    assert np.sqrt(np.nanmean(e ** 2)) < 0.0025                  # ≈ CRLB for 0.25 px on this rig
    ok = obs.pose_ok
    assert ok.mean() > 0.6
    pe = np.linalg.norm(obs.p[ok] - tr.p[ok], axis=1)
    ae = np.rad2deg(quat.angle_between(obs.q[ok], tr.q[ok]))
    assert np.sqrt(np.mean(pe ** 2)) < 0.0015 and np.sqrt(np.mean(ae ** 2)) < 1.3
    # covariance: predicted and actual errors agree within a factor 1.5
    pred = np.sqrt(np.mean(np.trace(obs.pose_cov[ok][:, :3, :3], axis1=1, axis2=2)))
    assert 0.67 < np.sqrt(np.mean(pe ** 2)) / pred < 1.5


def test_pixel_observations_are_labelled_correctly(session, observations):
    obs = observations
    _, X = _truth_markers(session, obs.t)
    proj = np.stack([c.project(X) for c in session.rig.cameras], 1)
    err = np.linalg.norm(obs.pix_uv - proj[obs.pix_frame, obs.pix_camera, obs.pix_marker], axis=1)
    assert len(err) > 0 and err.max() < 3.0
    # frames without a triangulated pose still contribute labelled pixels (for the fusion filter)
    assert obs.info["pixel_observations"] == len(err)
    # at most one pixel per (frame, camera, marker)
    assert len(np.unique(np.column_stack([obs.pix_frame, obs.pix_camera, obs.pix_marker]), axis=0)) == len(err)


def test_noise_free_session_is_exact():
    rec = simulate_session(n_strokes=1, seed=3, noise=False)
    obs = optical_observations(rec)
    tr, X = _truth_markers(rec, obs.t)
    ok = obs.pose_ok
    assert np.abs(obs.p[ok] - tr.p[ok]).max() < 2e-4           # truth interpolated from 400 Hz samples
    assert np.nanmax(np.linalg.norm(obs.markers3d - X, axis=-1)) < 2e-4


def test_near_symmetric_layout_needs_continuity():
    """Sides differing by 2 mm with 1.5 mm noise: per-frame distances mislabel, continuity does not."""
    rng = np.random.default_rng(0)
    model = np.array([[0.0, 0.075, 0.0], [-0.065, -0.0375, 0.0], [0.0655, -0.0385, 0.0]])
    F = 400
    t = np.arange(F) / 60
    rot = quat.exp(np.column_stack([0.3 * np.sin(t), 0.2 * np.cos(2 * t), 2.0 * t]))
    pos = np.column_stack([0.2 * np.sin(3 * t), 0.1 * t, 0.3 + 0.05 * np.cos(t)])
    X = quat.rotate(rot[:, None], model) + pos[:, None] + rng.normal(0, 0.001, (F, 3, 3))
    perm = np.array([rng.permutation(3) for _ in range(F)])
    cand = np.take_along_axis(X, perm[..., None], 1)            # shuffled candidates per frame
    frame = np.repeat(np.arange(F), 3)
    views = np.arange(F * 3)[:, None]                           # distinct blobs
    lab = MarkerLabeller(model, sigma=0.0015).label(frame, cand.reshape(-1, 3), views, F)
    wrong = (np.linalg.norm(lab.markers - X, axis=-1) > 0.01).any(1)
    assert not wrong.any()
    # distances alone (each frame on its own) get a good share wrong
    solo = MarkerLabeller(model, sigma=0.0015, link_fraction=0.0).label(frame, cand.reshape(-1, 3), views, F)
    assert (np.linalg.norm(solo.markers - X, axis=-1) > 0.01).any(1).mean() > 0.1


def test_spurious_candidate_is_not_labelled():
    model = load_rig().paddle.markers
    X = model + [0.1, 0.2, 0.3]
    extra = X.mean(0) + [0.0, 0.0, 0.06]
    cand = np.vstack([extra, X[2], X[0], X[1]])
    lab = MarkerLabeller(model).label(np.zeros(4, int), cand, np.arange(4)[:, None], 1)
    assert lab.candidate[0].tolist() == [2, 3, 1]


def test_markers3d_and_poses_streams(session):
    tr = Trajectory.from_frame(session.truth)
    t = np.arange(0, 2.0, 1 / 60)
    st = tr.interpolate(t)
    X = quat.rotate(st.q[:, None], session.rig.paddle.markers) + st.p[:, None]
    rows = pd.DataFrame({"t": np.repeat(t, 3), "marker": np.tile([0, 1, 2], len(t)),
                         "x": X[..., 0].ravel(), "y": X[..., 1].ravel(), "z": X[..., 2].ravel()})
    rows = rows.drop(index=[5, 7])                                 # frame 1 misses a marker, frame 2 too
    s = dict(session.session)
    rec = Recording(s, session.rig, {"markers3d": rows})
    obs = optical_observations(rec)
    assert obs.source == "markers3d" and obs.pose_ok.sum() == len(t) - 2
    assert np.abs(obs.p[obs.pose_ok] - st.p[obs.pose_ok]).max() < 1e-9
    poses = pd.DataFrame(np.column_stack([t, st.p, st.q]), columns=["t", "px", "py", "pz", "qw", "qx", "qy", "qz"])
    obs2 = optical_observations(Recording(s, session.rig, {"poses": poses}))
    assert obs2.source == "poses" and obs2.pose_ok.all()
    traj = optical_trajectory(obs2)
    # velocities by differentiation match the truth during slow motion
    assert np.median(np.linalg.norm(traj.v - st.v, axis=1)) < 0.05


def test_optical_trajectory_handles_gaps():
    t = np.concatenate([np.arange(0, 1, 1 / 60), np.arange(2, 3, 1 / 60)])
    p = np.column_stack([t, 2 * t, np.zeros_like(t)])             # 1 m/s, 2 m/s
    w = np.array([0.0, 0.0, 1.5])
    q = quat.exp(t[:, None] * w)
    obs = OpticalObservations(t, p, q, np.ones(len(t), bool), np.full((len(t), 3, 3), np.nan))
    traj = optical_trajectory(obs)
    assert np.abs(traj.v - [1.0, 2.0, 0.0]).max() < 1e-9          # no velocity across the gap
    assert np.abs(traj.w - w).max() < 1e-6
    raw = optical_trajectory(obs, orientation_window=1)
    assert np.abs(raw.w - w).max() < 1e-6
    obs.pose_ok[:] = False
    with pytest.raises(InputError):
        optical_trajectory(obs)


def test_bad_input(session):
    m = session.markers.copy()
    m["camera"] = m["camera"].astype(str)
    m.loc[m.index[4], "camera"] = "nope"
    with pytest.raises(InputError, match="unknown camera"):
        blob_table(Recording(session.session, session.rig, {"markers": m}))
    rig = load_rig()
    rig.paddle.markers = np.array([[0, 0, 0], [0.05, 0, 0], [0.1, 0, 0]], float)
    with pytest.raises(InputError, match="collinear"):
        optical_observations(Recording(session.session, rig, {"markers": session.markers}))
    one = Rig(rig.paddle, rig.imu, rig.cameras[:1])
    with pytest.raises(InputError, match="two cameras"):
        optical_observations(Recording(session.session, one, {"markers": session.markers}))
    with pytest.raises(InputError):
        optical_observations(Recording(session.session, session.rig, {"imu": session.imu}))
