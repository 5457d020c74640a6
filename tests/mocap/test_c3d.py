"""C3D import: the pyomeca box (rest, moved, rest) and odd synthetic files."""
import numpy as np
import pytest

from mocap.io import import_c3d, read_c3d
from mocap.base import InputError
from mocap.optical import optical_observations, optical_trajectory
from mocap.io import Recording

BOX = ["boite:gauche_ext", "boite:gauche_int", "boite:droite_int", "boite:droite_ext",
       "boite:avant_gauche", "boite:avant_droit", "boite:arriere_droit", "boite:arriere_gauche"]


def write_c3d(path, labels, frames, rate=50.0, units="mm  ", missing=()):
    import warnings

    import c3d

    w = c3d.Writer(point_rate=rate, point_units=units)
    w.set_point_labels(labels)
    data = []
    for i, X in enumerate(frames):
        p = np.zeros((len(labels), 5))
        p[:, :3] = X
        for fi, j in missing:
            if fi == i:
                p[j, 3] = -1
        data.append((p, np.zeros((0, 0))))
    w.add_frames(data)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with open(path, "wb") as h:
            w.write(h)
    return path


def rigid_frames(n=60):
    base = np.array([[0, 0, 0], [100, 0, 0], [0, 80, 0], [20, 30, 50]], float)   # mm
    return [base + [10.0 * max(0, i - 30), 0, 0] for i in range(n)]               # rest, then moving


def test_box_rest_moved_rest(shared_data, tmp_path):
    path = shared_data / "c3d" / "pyomeca_markers_analogs.c3d"
    if not path.is_file():
        pytest.skip("C3D test file not present")
    rec = import_c3d(path, BOX)
    out = rec.save(tmp_path / "box")
    back = Recording.load(out)
    assert back.optical_kind == "markers3d" and back.rig.optical_rate_hz == 100
    obs = optical_observations(back)
    assert obs.pose_ok.mean() > 0.95
    assert obs.info["marker_fit_rms_m"] < 0.002                  # rigid within a few tenths of a mm
    traj = optical_trajectory(obs)
    speed = traj.speed
    rest1 = (traj.t > 0.2) & (traj.t < 1.3)
    rest2 = (traj.t > 4.2) & (traj.t < 5.6)
    moving = (traj.t > 1.7) & (traj.t < 3.8)
    assert np.median(speed[rest1]) < 0.02 and np.median(speed[rest2]) < 0.02
    assert np.percentile(speed[moving], 90) > 0.2
    assert np.linalg.norm(traj.p[rest2].mean(0) - traj.p[rest1].mean(0)) > 0.05   # it was moved
    # geometry in metres, centred
    m = back.rig.paddle.markers
    assert np.abs(m.mean(0)).max() < 1e-9 and 0.05 < np.linalg.norm(m, axis=1).max() < 1.0


def test_missing_points_units_and_rate(tmp_path):
    f = write_c3d(tmp_path / "a.c3d", ["p0", "p1", "p2", "p3"], rigid_frames(), missing=[(3, 1), (40, 2)])
    data = read_c3d(f)
    assert data.rate_hz == 50 and data.info["units"] == "mm"
    assert np.isnan(data.points[3, 1]).all() and np.isfinite(data.points[3, 0]).all()
    assert np.allclose(data.points[0, 1], [0.1, 0, 0])              # mm → m
    rec = import_c3d(f, ["p0", "p1", "p2", "p3"])
    df = rec.markers3d
    assert len(df) == 60 * 4 - 2
    assert np.allclose(np.diff(np.sort(df["t"].unique())), 0.02)
    obs = optical_observations(rec)
    assert obs.pose_ok.all() and obs.info["marker_fit_rms_m"] < 1e-6
    m = write_c3d(tmp_path / "m.c3d", ["p0", "p1", "p2", "p3"], rigid_frames(), units="m   ")
    assert np.allclose(read_c3d(m).points[0, 1], [100, 0, 0])


def test_bad_c3d_files(tmp_path):
    labels = ["S:a", "S:b", "S:c", "S:a"]
    f = write_c3d(tmp_path / "dup.c3d", labels, rigid_frames())
    with pytest.raises(InputError, match="ambiguous"):
        import_c3d(f, ["S:a", "S:b", "S:c"])
    # a bare name matches a unique SUBJECT:name label; the duplicated one stays ambiguous
    f2 = write_c3d(tmp_path / "dup2.c3d", ["S:a", "S:b", "S:c", "S:d", "S:a"], [np.vstack([X, X[:1]]) for X in rigid_frames()])
    assert len(import_c3d(f2, ["b", "c", "d"]).rig.paddle.markers) == 3
    with pytest.raises(InputError, match="ambiguous"):
        import_c3d(f2, ["a", "b", "c"])
    with pytest.raises(InputError, match="no marker labelled"):
        import_c3d(f, ["S:b", "S:c", "S:zz"])
    with pytest.raises(InputError, match="at least 3"):
        import_c3d(f, ["S:b", "S:c"])
    col = write_c3d(tmp_path / "col.c3d", ["a", "b", "c"], [np.array([[0, 0, 0], [50, 0, 0], [100, 0, 0]], float)] * 40)
    with pytest.raises(InputError, match="collinear"):
        import_c3d(col, ["a", "b", "c"])
    moving = write_c3d(tmp_path / "mv.c3d", ["a", "b", "c"], [np.array([[0, 0, 0], [50, 0, 0], [0, 40, 0]], float) + [100.0 * i, 0, 0]
                                                               for i in range(40)])
    with pytest.raises(InputError, match="rest"):
        import_c3d(moving, ["a", "b", "c"])
    junk = tmp_path / "junk.c3d"
    junk.write_bytes(b"this is not a c3d file" * 40)
    with pytest.raises(InputError, match="C3D"):
        read_c3d(junk)
    with pytest.raises(InputError, match="not found"):
        read_c3d(tmp_path / "nope.c3d")
    # no usable rate: patch every stored 50.0 Hz (header + POINT:RATE) to 0
    import struct
    good = write_c3d(tmp_path / "r.c3d", ["a", "b", "c", "d"], rigid_frames(), rate=50.0)
    zero = tmp_path / "zero.c3d"
    zero.write_bytes(good.read_bytes().replace(struct.pack("<f", 50.0), struct.pack("<f", 0.0)))
    with pytest.raises(InputError, match="rate"):
        read_c3d(zero)
    assert read_c3d(good, rate=25.0).rate_hz == 25.0          # explicit override


def test_import_command(tmp_path):
    from strokelab.cli import main

    f = write_c3d(tmp_path / "a.c3d", ["p0", "p1", "p2", "p3"], rigid_frames())
    out = tmp_path / "rec"
    assert main(["import-c3d", str(f), "--out", str(out), "--markers", "p0,p1,p2,p3"]) == 0
    assert Recording.load(out).markers3d is not None
    assert main(["import-c3d", str(f), "--out", str(tmp_path / "r2"), "--markers", "p0,p1,zz"]) == 2
    assert not (tmp_path / "r2").exists()
