"""Physical consistency of the simulated paddle rig (mocap.sim)."""
from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from mocap.base import rotations as quat
from mocap.base import QuinticSpline
from mocap.sim import generate_motion
from mocap.io import Recording
from mocap.io import Rig, load_rig
from mocap.sim import render_frames, simulate, simulate_session


def _rig(imu_rate=None):
    rig = copy.deepcopy(load_rig())
    if imu_rate is not None:
        rig.imu.rate_hz = float(imu_rate)
    return rig


def _arrays(rec):
    tr = rec.truth
    return (tr["t"].to_numpy(), tr[["px", "py", "pz"]].to_numpy(), tr[["qw", "qx", "qy", "qz"]].to_numpy(),
            tr[["vx", "vy", "vz"]].to_numpy(), tr[["wx", "wy", "wz"]].to_numpy())


def _bias(rec):
    b = rec.session["simulation"]["imu_turn_on_bias"]
    return np.array(b["gyro"]), np.array(b["accel"])


@pytest.fixture(scope="module")
def exact():
    """Noise-free, high-rate (4 kHz) session: IMU = ideal signal + turn-on bias."""
    return simulate_session(_rig(4000), n_strokes=2, seed=3, noise=False)


def test_accelerometer_is_differentiated_truth_at_imu_point(exact):
    rig = exact.rig
    t, p, q, _, _ = _arrays(exact)
    dt = t[1] - t[0]
    p_imu = p + quat.rotate(q, np.broadcast_to(rig.paddle.imu_position, p.shape))
    a = (p_imu[2:] - 2 * p_imu[1:-1] + p_imu[:-2]) / dt ** 2
    f_world = a - rig.gravity
    f_sensor = quat.rotate_inverse(np.broadcast_to(rig.paddle.imu_quaternion, q[1:-1].shape),
                                   quat.rotate_inverse(q[1:-1], f_world))
    accel = exact.imu[["ax", "ay", "az"]].to_numpy()[1:-1] - _bias(exact)[1]
    err = np.abs(accel - f_sensor).max(axis=1)
    sigma = rig.imu.accel_noise_density * np.sqrt(400.0)          # white noise of the real sensor
    assert np.abs(accel).max() > 30.0            # the strokes are real accelerations, not rest only
    assert np.percentile(err, 99.9) < 0.05 * sigma
    # the path is C2, not C3: at a knot the jerk jumps and the 2nd difference errs by ~Δjerk·h/6
    assert err.max() < 4 * sigma
    # at rest (slow sway) the accelerometer reads +|g| along world "up"
    rest = np.ones(len(t), bool)
    for t0, t1 in exact.strokes[["t_start", "t_end"]].to_numpy():
        rest &= (t < t0) | (t > t1)
    rest = rest[1:-1]
    up = quat.rotate(q[1:-1][rest], quat.rotate(rig.paddle.imu_quaternion, accel[rest]))
    assert rest.sum() > 100 and np.allclose(up, [0.0, 0.0, 9.81], atol=0.2)


def test_gyro_is_body_rate_of_truth_orientation(exact):
    rig = exact.rig
    t, _, q, _, w = _arrays(exact)
    dt = t[1] - t[0]
    # five-point central difference: truncation error O(dt^4), far below the gyro noise
    dq = (-q[4:] + 8 * q[3:-1] - 8 * q[1:-3] + q[:-4]) / (12 * dt)
    q, w = q[1:-1], w[1:-1]
    w_body = 2 * quat.multiply(quat.conjugate(q[1:-1]), dq)[:, 1:]
    gyro = exact.imu[["gx", "gy", "gz"]].to_numpy()[2:-2] - _bias(exact)[0]
    expected = quat.rotate_inverse(np.broadcast_to(rig.paddle.imu_quaternion, q[1:-1].shape), w_body)
    err = np.abs(gyro - expected).max(axis=1)
    sigma = rig.imu.gyro_noise_density * np.sqrt(400.0)
    assert np.abs(gyro).max() > 5.0
    assert np.percentile(err, 99.9) < 0.05 * sigma and err.max() < 2 * sigma
    # truth.csv w is the same rate in the world frame
    assert np.abs(quat.rotate(q[1:-1], w_body) - w[1:-1]).max() < 2e-3


def test_truth_velocity_is_derivative_of_position(exact):
    t, p, _, v, _ = _arrays(exact)
    dt = t[1] - t[0]
    assert np.abs((p[2:] - p[:-2]) / (2 * dt) - v[1:-1]).max() < 2e-3


def test_noisy_imu_residual_matches_the_noise_model():
    rig = _rig(2000)
    clean = simulate_session(rig, n_strokes=2, seed=5, noise=False, imu_bias=False)
    noisy = simulate_session(rig, n_strokes=2, seed=5)
    spec = rig.imu
    b_g, b_a = _bias(noisy)
    res_a = noisy.imu[["ax", "ay", "az"]].to_numpy() - clean.imu[["ax", "ay", "az"]].to_numpy()
    res_g = noisy.imu[["gx", "gy", "gz"]].to_numpy() - clean.imu[["gx", "gy", "gz"]].to_numpy()
    sigma_a = spec.accel_noise_density * np.sqrt(spec.rate_hz)
    sigma_g = spec.gyro_noise_density * np.sqrt(spec.rate_hz)
    n = len(res_a)
    # mean = turn-on bias (+ a small random walk), spread = white noise
    walk_a = spec.accel_bias_walk * np.sqrt(n / spec.rate_hz)
    walk_g = spec.gyro_bias_walk * np.sqrt(n / spec.rate_hz)
    assert np.allclose(res_a.mean(0), b_a, atol=3 * walk_a + 5 * sigma_a / np.sqrt(n))
    assert np.allclose(res_g.mean(0), b_g, atol=3 * walk_g + 5 * sigma_g / np.sqrt(n))
    assert np.allclose(np.diff(res_a, axis=0).std(0) / np.sqrt(2), sigma_a, rtol=0.05)
    assert np.allclose(np.diff(res_g, axis=0).std(0) / np.sqrt(2), sigma_g, rtol=0.05)
    # reported timestamps jitter around the regular sensor clock
    jitter = noisy.imu["t"].to_numpy() - clean.imu["t"].to_numpy()
    assert 0.5 * spec.timestamp_jitter < jitter[1:].std() < 1.5 * spec.timestamp_jitter


def _match_blobs(rec):
    """Per blob: distance (px) to the nearest projected truth marker visible to that camera."""
    rig = rec.rig
    t, p, q, _, _ = _arrays(rec)
    m = rec.markers.dropna()
    out = {}
    for cam in rig.cameras:
        rows = m[m["camera"] == cam.name]
        k = np.searchsorted(t, rows["t"].to_numpy() - 1e-9)
        assert np.allclose(t[k], rows["t"].to_numpy(), atol=1e-6)   # frame times fall on truth samples
        pos = p[k][:, None] + quat.rotate(q[k][:, None], rig.paddle.markers[None])
        uv = cam.project(pos)                                          # (B, M, 2)
        axis = quat.rotate(q[k][:, None], rig.paddle.led_axis[None])
        to_cam = cam.center - pos
        in_cone = np.sum(axis * to_cam, -1) / np.linalg.norm(to_cam, axis=-1) > np.cos(rig.paddle.led_half_angle)
        d = np.linalg.norm(rows[["u", "v"]].to_numpy()[:, None] - uv, axis=-1)
        j = np.nanargmin(np.where(np.isfinite(d), d, np.inf), axis=1)
        i = np.arange(len(rows))
        out[cam.name] = (d[i, j], in_cone[i, j], rows[["u", "v"]].to_numpy() - uv[i, j])
    return out


def test_blobs_are_projected_truth_markers_within_pixel_noise():
    rig = _rig(1200)                     # 1200 Hz truth: camera frames (60 Hz) fall on truth samples
    exact = simulate_session(rig, n_strokes=2, seed=1, noise=False)
    for name, (d, in_cone, _) in _match_blobs(exact).items():
        assert len(d) > 300
        assert d.max() < 1e-6 or (np.mean(d < 1e-6) > 0.99)   # only merged blobs (mean of two) differ
        assert in_cone.all()                                  # no marker is seen outside its LED cone
    noisy = simulate_session(rig, n_strokes=2, seed=1, spurious_rate=0.0, dropout_rate=0.0)
    for name, (d, _, res) in _match_blobs(noisy).items():
        good = d < 1.5
        assert good.mean() > 0.99
        assert np.allclose(res[good].std(0), 0.25, rtol=0.15)


def test_led_cone_hides_markers_seen_edge_on():
    rig = _rig()
    wide = simulate_session(rig, n_strokes=2, seed=2, noise=False)
    narrow_rig = _rig()
    narrow_rig.paddle.led_half_angle = np.deg2rad(30.0)
    with pytest.warns(UserWarning, match="only 0 of"):         # and the session says it is unusable
        narrow = simulate_session(narrow_rig, n_strokes=2, seed=2, noise=False)
    assert narrow.markers["u"].notna().sum() < 0.8 * wide.markers["u"].notna().sum()


def test_markers_stream_layout():
    rec = simulate_session(n_strokes=2, seed=4, spurious_rate=0.2, occlusion=0.3)
    m = rec.markers
    names = rec.rig.camera_names
    assert list(m.columns) == ["t", "camera", "u", "v"]
    assert set(m["camera"]) == set(names)
    for cam in rec.rig.cameras:
        t = np.unique(m.loc[m["camera"] == cam.name, "t"])
        assert np.allclose(np.diff(t), 1 / cam.rate_hz)       # every frame has at least one row
    t_rows = m["t"].to_numpy()
    assert np.all(np.diff(t_rows) >= 0)
    # blackouts: inside strokes, and frames there have exactly one empty row per camera
    blackouts = rec.session["simulation"]["blackouts"]
    assert len(blackouts) == 2
    for (b0, b1), (s0, s1) in zip(blackouts, rec.strokes[["t_start", "t_end"]].to_numpy()):
        assert s0 <= b0 < b1 <= s1 and b1 - b0 == pytest.approx(0.3)
        inside = m[(m["t"] >= b0) & (m["t"] < b1)]
        assert len(inside) > 0 and inside["u"].isna().all()
        assert inside.groupby("t").size().max() == len(names)
    # spurious blobs: more than 3 blobs per frame happens
    assert m.dropna().groupby(["t", "camera"]).size().max() > 3


@settings(max_examples=25, deadline=None)
@given(st.integers(2, 8), st.integers(1, 3), st.integers(0, 2**31 - 1))
def test_quintic_spline_is_c2_and_interpolates_knots(n, dim, seed):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.05, 1.0, n))
    x, v, a = (rng.normal(0, s, (n, dim)) for s in (1.0, 3.0, 20.0))
    spline = QuinticSpline(t, x, v, a)
    at = spline.evaluate(t, 2)
    for got, want in zip(at, (x, v, a)):
        assert np.allclose(got, want, atol=1e-9 * (1 + np.abs(want).max()))
    # each segment's end equals the next segment's start, up to the second derivative
    c, h = spline.coef, spline.h[:, None]
    ends = [c.sum(1), (c * np.arange(6)[None, :, None]).sum(1) / h,
            (c * (np.arange(6) * np.arange(-1, 5))[None, :, None]).sum(1) / h ** 2]
    starts = [c[:, 0], c[:, 1] / h, 2 * c[:, 2] / h ** 2]
    for d in range(3):
        assert np.allclose(ends[d][:-1], starts[d][1:], atol=1e-8 * (1 + np.abs(starts[d]).max()))


@pytest.mark.parametrize("style", ["backhand", "forehand"])
def test_strokes_are_human_like(style):
    rng = np.random.default_rng(7)
    motion = generate_motion(rng, 12, style, "normal")
    vigorous = generate_motion(rng, 12, style, "vigorous")
    for m in (motion, vigorous):                                  # 1-2 s per stroke (paper Fig. 8)
        assert np.all(np.diff(m.strokes, axis=1) >= 1.0) and np.all(np.diff(m.strokes, axis=1) <= 2.0)
    t = np.arange(0, motion.duration, 1 / 1000)
    s = motion.state(t)
    speed = np.linalg.norm(s["v"], axis=1)
    rests = motion.strokes[1:, 0] - motion.strokes[:-1, 1]
    assert np.all((rests >= 0.5) & (rests <= 3.0))
    in_stroke = np.zeros(len(t), bool)
    for (t0, t1) in motion.strokes:
        k = (t >= t0) & (t <= t1)
        in_stroke |= k
        assert 2.5 < speed[k].max() < 8.0
        mid = (t >= t0 + 0.1) & (t <= t1 - 0.1)
        assert speed[mid].min() > 0.02                   # no rest inside a stroke
    assert speed[~in_stroke].max() < 0.06               # sway only
    dev, ang = [], []
    for t0, t1 in zip(motion.strokes[:-1, 1], motion.strokes[1:, 0]):
        k = (t > t0) & (t < t1)
        dev.append(s["p"][k] - s["p"][k][0])
        ang.append(quat.angle_between(s["q"][k], s["q"][k][:1]))
    rms = np.sqrt(np.mean(np.concatenate(dev) ** 2))
    assert 0.3e-3 < rms < 4e-3                          # sway: a few mm ...
    assert 0.05 < np.degrees(np.sqrt(np.mean(np.concatenate(ang) ** 2))) < 1.0   # ... a few 0.1°
    assert np.all(speed[np.searchsorted(t, motion.strokes.ravel())] < 0.01)
    spread = motion.hit_points.max(0) - motion.hit_points.min(0)
    assert np.all(spread > 0.03) and np.all(spread < 0.16)
    # the face turns: the paddle normal rotates by tens of degrees within a stroke
    normal = quat.rotate(s["q"], np.broadcast_to([0.0, 0.0, 1.0], s["p"].shape))
    k = (t >= motion.strokes[0, 0]) & (t <= motion.strokes[0, 1])
    turn = np.degrees(np.arccos(np.clip(normal[k] @ normal[k][0], -1, 1))).max()
    assert 20 < turn < 170


def test_vigorous_strokes_saturate_the_imu_now_and_then():
    vig = simulate_session(n_strokes=10, seed=0, level="vigorous")
    rng = vig.rig.imu
    acc = vig.imu[["ax", "ay", "az"]].to_numpy()
    gyro = vig.imu[["gx", "gy", "gz"]].to_numpy()
    clipped = (np.abs(acc) >= rng.accel_range - 1e-9).any(1) | (np.abs(gyro) >= rng.gyro_range - 1e-9).any(1)
    assert clipped.any() and clipped.mean() < 0.05
    peak = np.linalg.norm(vig.truth[["vx", "vy", "vz"]].to_numpy(), axis=1).max()
    assert 11.0 < peak < 16.0
    normal = simulate_session(n_strokes=10, seed=0)
    acc = normal.imu[["ax", "ay", "az"]].to_numpy()
    assert np.abs(acc).max() < rng.accel_range and np.abs(normal.imu[["gx", "gy", "gz"]].to_numpy()).max() < rng.gyro_range


def test_same_seed_gives_byte_identical_recordings(tmp_path):
    a = simulate(tmp_path / "a", n_strokes=2, seed=11)
    simulate(tmp_path / "b", n_strokes=2, seed=11)
    simulate(tmp_path / "c", n_strokes=2, seed=12)
    names = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert names == ["imu.csv", "markers.csv", "session.json", "truth.csv", "truth_strokes.csv"]
    for n in names:
        assert (tmp_path / "a" / n).read_bytes() == (tmp_path / "b" / n).read_bytes()
    assert (tmp_path / "a" / "imu.csv").read_bytes() != (tmp_path / "c" / "imu.csv").read_bytes()
    with pytest.raises(FileExistsError):
        simulate(tmp_path / "a", n_strokes=1)
    loaded = Recording.load(tmp_path / "a")
    assert len(loaded.strokes) == 2 and loaded.session["simulation"]["seed"] == 11
    assert np.allclose(loaded.imu.to_numpy(), a.imu.to_numpy(), rtol=1e-8, atol=1e-8)


def test_rendered_frames_have_blobs_where_markers_csv_says(tmp_path):
    rec = simulate_session(n_strokes=1, seed=0, spurious_rate=0.0)
    t0 = float(rec.strokes["t_start"].iloc[0])
    frames = render_frames(rec, tmp_path, t_range=(t0 - 0.3, t0 + 0.2), distractor_rate=0.0)
    import cv2
    cam = rec.rig.cameras[0].name
    times = frames[cam]
    assert 29 <= len(times) <= 31 and (tmp_path / "frames" / cam / "times.csv").is_file()
    m = rec.markers
    for index, t in times.to_numpy()[::6]:
        img = cv2.imread(str(tmp_path / "frames" / cam / f"{int(index):06d}.png"), cv2.IMREAD_UNCHANGED)
        assert img.dtype == np.uint8 and img.shape == (480, 640)
        blobs = m[(m["camera"] == cam) & (m["t"] == t)][["u", "v"]].dropna().to_numpy()
        assert len(blobs) >= 2
        for u, v in blobs:
            iu, iv = int(round(u)), int(round(v))
            patch = img[iv - 4:iv + 5, iu - 4:iu + 5].astype(float) - 8.0
            patch = np.clip(patch, 0, None) * (patch > 10)
            yy, xx = np.mgrid[iv - 4:iv + 5, iu - 4:iu + 5]
            centroid = np.array([(patch * xx).sum(), (patch * yy).sum()]) / patch.sum()
            assert np.linalg.norm(centroid - [u, v]) < 0.6    # the paddle is (nearly) at rest here
        dark = img.copy()
        assert np.median(dark) < 20 and img.max() > 100


def test_cli_simulate_refuses_to_overwrite(tmp_path, capsys):
    from strokelab.cli import main
    out = tmp_path / "rec"
    assert main(["simulate", str(out), "--strokes", "1", "--seed", "2", "--level", "vigorous"]) == 0
    assert Recording.load(out).session["simulation"]["level"] == "vigorous"
    assert main(["simulate", str(out), "--strokes", "1"]) == 2
    assert "already exists" in capsys.readouterr().err


def test_frames_are_deterministic(tmp_path):
    rec = simulate_session(n_strokes=1, seed=6)
    t0 = float(rec.strokes["t_start"].iloc[0]) + 0.3
    a = render_frames(rec, tmp_path / "a", seed=6, t_range=(t0, t0 + 0.05), cameras=["ir1"])
    render_frames(rec, tmp_path / "b", seed=6, t_range=(t0, t0 + 0.05), cameras=["ir1"])
    files = sorted(p.name for p in (tmp_path / "a" / "frames" / "ir1").iterdir())
    assert len(files) == len(a["ir1"]) + 1 >= 3
    for name in files:
        assert (tmp_path / "a" / "frames" / "ir1" / name).read_bytes() == \
            (tmp_path / "b" / "frames" / "ir1" / name).read_bytes()


def test_camera_offset_staggers_triggers():
    rec = simulate_session(n_strokes=1, seed=0, camera_offset=0.004)
    m = rec.markers
    t0 = m[m["camera"] == "ir0"]["t"].unique()
    t1 = m[m["camera"] == "ir1"]["t"].unique()
    assert np.allclose(t1[:len(t0) - 1] - t0[:len(t1)][:len(t0) - 1], 0.004)
    assert np.all(np.diff(m["t"].to_numpy()) >= 0)
    with pytest.raises(ValueError):
        simulate_session(n_strokes=1, camera_offset=0.02)     # more than a frame period


def test_committed_sample_is_what_its_readme_command_makes(tmp_path, sample_path):
    """data/sample must be regenerated when the simulator or the default rig changes."""
    simulate(tmp_path / "s", n_strokes=8, seed=0)
    for name in ("session.json", "imu.csv", "markers.csv", "truth.csv", "truth_strokes.csv"):
        assert (tmp_path / "s" / name).read_bytes() == (sample_path / name).read_bytes(), name


@pytest.mark.parametrize("rate", [0.01, 0.2])
def test_dropouts_come_in_short_runs_at_the_given_rate(rate):
    from mocap.sim import DROPOUT_RUN, burst_mask
    lost = burst_mask(np.random.default_rng(1), 200_000, rate)
    edges = np.diff(np.concatenate([[0], lost.astype(int), [0]]))
    runs = np.nonzero(edges == -1)[0] - np.nonzero(edges == 1)[0]
    assert lost.mean() == pytest.approx(rate, rel=0.1)
    assert runs.mean() == pytest.approx(DROPOUT_RUN, rel=0.1)


def test_generated_session_is_c2_at_every_knot():
    motion = generate_motion(np.random.default_rng(9), 4, "backhand", "vigorous")
    knots = motion.position.t[1:-1]
    eps = 1e-7
    before, after = motion.state(knots - eps), motion.state(knots + eps)
    # across a knot the values change only by (rate of change) × 2 eps: no jump in p, v, a, q, ω, α
    for key, scale in (("p", 20.0), ("v", 1e3), ("a", 1e5), ("w", 1e3), ("alpha", 1e5)):
        assert np.abs(after[key] - before[key]).max() < scale * 2 * eps, key
    assert np.abs(quat.angle_between(after["q"], before["q"])).max() < 100 * 2 * eps


def test_a_rig_built_for_the_other_style_is_turned_to_face_the_player():
    """The default rig's cameras stand behind a backhand player: a forehand's LED face turns away from
    them. Kept as given, the session warns that no frame is in view; by default the camera set is
    turned to face the player, and session.json holds the moved cameras."""
    from mocap.sim import PLAYERS
    rig, who = load_rig(), PLAYERS["fast-forehand"]
    with pytest.warns(UserWarning, match=r"only 0 of \d+ frames \(0\.0 %\) have two cameras"):
        kept = simulate_session(rig, n_strokes=1, seed=1, player=who, place_cameras="rig")
    info = kept.session["simulation"]["frames_in_view"]
    assert info["in_view"] == 0 and not info["cameras_moved"]
    with pytest.warns(UserWarning, match="camera set is turned") as caught:
        rec = simulate_session(rig, n_strokes=1, seed=1, player=who)
    assert len(caught) == 1
    info = rec.session["simulation"]["frames_in_view"]
    assert info["cameras_moved"] and info["in_view_as_given"] == 0 and info["in_view"] > 0.7 * info["frames"]
    assert rec.imu.equals(kept.imu) and rec.truth.equals(kept.truth)           # the same strokes
    saved = Rig.from_session(rec.session).cameras                            # session.json's cameras
    assert [c.name for c in saved] == rig.camera_names
    for a, b, c in zip(rec.rig.cameras, rig.cameras, saved):
        np.testing.assert_allclose(c.center, a.center, atol=1e-9)
        assert np.array_equal(a.K, b.K) and (a.width, a.height, a.rate_hz) == (b.width, b.height, b.rate_hz)
        assert np.linalg.norm(a.center - b.center) > 1.0
    with pytest.raises(ValueError, match="place_cameras"):
        simulate_session(rig, n_strokes=1, place_cameras="moved")


def test_turned_cameras_see_the_players_face_as_they_saw_the_other_styles():
    """In the reference hitting frame of each style the turned cameras sit where the rig's sat."""
    from mocap.sim import aim_point, facing_rig, hit_frame
    rig, centre = load_rig(), np.array([-0.2, -0.5, 0.3])
    for handed in ("right", "left"):
        turned = facing_rig(rig, "forehand", handed, centre)
        F, B = hit_frame("forehand", handed), hit_frame("backhand", handed)
        assert np.allclose(aim_point(turned), centre, atol=1e-9)
        for a, b in zip(turned.cameras, rig.cameras):
            np.testing.assert_allclose(F.T @ (a.center - centre), B.T @ (b.center - aim_point(rig)), atol=1e-12)
            np.testing.assert_allclose(a.R @ F, b.R @ B, atol=1e-12)          # camera axes in the paddle frame


def test_a_usable_session_warns_nothing_and_records_nothing_new():
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rec = simulate_session(n_strokes=1, seed=4)
    assert "frames_in_view" not in rec.session["simulation"]


def test_cli_simulate_warns_on_one_line_when_the_cameras_hardly_see_the_markers(tmp_path, caplog):
    from strokelab.cli import main
    from mocap.io import DATA_DIR
    with caplog.at_level("WARNING"):
        assert main(["simulate", str(tmp_path / "rec"), "--strokes", "1", "--style", "forehand",
                     "--rig", str(DATA_DIR / "rigs" / "paddle4.json"), "--place-cameras", "rig"]) == 0
    lines = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert len(lines) == 1 and "\n" not in lines[0]
    assert "only 0 of" in lines[0] and "forehand.json" in lines[0] and "move the cameras" in lines[0]
