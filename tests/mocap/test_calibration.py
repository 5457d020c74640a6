"""Calibration end to end on rendered chessboards; pattern parsing and bad input.

The two tests on the rendered calibration set (about 10 s of CPU: rendering and finding the corners of
14 views) are marked ``slow``: CI runs them, the fast suite keeps the one-view corner check."""
import json
import shutil

import numpy as np
import pytest

from mocap.optical import calibrate_rig, find_corners
from mocap.optical import Chessboard, board_on_table, render_calibration_set, render_view
from mocap.base import InputError
from mocap.io import load_rig

BOARD = Chessboard(9, 6, 0.05)
ORIGIN = (0.05, 0.25, 0.0)


@pytest.fixture(scope="module")
def image_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("calib")
    truth = render_calibration_set(load_rig(), BOARD, d, n_views=4, n_single=3, table_origin=ORIGIN, seed=1)
    return d, truth


@pytest.fixture(scope="module")
def calibrated(image_dir):
    """`strokelab calibrate` on the rendered folder → (rig, report)."""
    from strokelab.cli import main

    d, _ = image_dir
    out = d.parent / "rig.json"
    assert main(["calibrate", "--images", str(d), "--pattern", "chessboard:9x6:0.05",
                 "--board-origin", "0.05,0.25,0", "--out", str(out)]) == 0
    return load_rig(out), json.loads(out.read_text())["calibration"]


def test_pattern_parsing():
    assert Chessboard.parse("chessboard:9x6:0.025") == Chessboard(9, 6, 0.025)
    for bad in ("chessboard:9x6", "circles:9x6:0.02", "chessboard:6x6:0.02", "chessboard:9x6:-1", "chessboard:axb:0.1"):
        with pytest.raises(InputError):
            Chessboard.parse(bad)


def test_rendered_corners_are_where_the_camera_projects_them():
    cam = load_rig().cameras[0]
    R, t = board_on_table(BOARD, ORIGIN)
    c = find_corners(render_view(cam, BOARD, R, t), BOARD)
    uv = cam.project(BOARD.object_points().astype(float) @ R.T + t)
    err = min(np.abs(c - uv).max(), np.abs(c[::-1] - uv).max())
    assert err < 0.5


@pytest.mark.slow
def test_calibration_recovers_the_rig(calibrated):
    rig = load_rig()
    cal, report = calibrated
    for c0, c1 in zip(rig.cameras, cal.cameras):
        assert c1.name == c0.name
        assert abs(c1.K[0, 0] / c0.K[0, 0] - 1) < 0.005 and abs(c1.K[1, 1] / c0.K[1, 1] - 1) < 0.005
        assert report["cameras"][c1.name]["rms_px"] < 0.3
        assert np.linalg.norm(c1.center - c0.center) < 0.03                   # table frame recovered
        assert np.arccos(np.clip((np.trace(c1.R @ c0.R.T) - 1) / 2, -1, 1)) < np.deg2rad(1.0)
    # triangulating with the calibrated rig works as with the true one
    X = np.array([[-0.3, 0.15, 0.3]])
    from mocap.optical import triangulate, undistort
    uv = [c.project(X) for c in rig.cameras]
    xy = np.stack([undistort(c, u) for c, u in zip(cal.cameras, uv)], 1)
    Xt, _ = triangulate(cal.cameras, xy, np.ones((1, 2), bool))
    assert np.linalg.norm(Xt - X) < 0.01


@pytest.mark.slow
def test_too_few_views(image_dir, tmp_path):
    from strokelab.cli import main

    d, _ = image_dir
    few = tmp_path / "few"
    for cam in ("ir0", "ir1"):
        (few / cam).mkdir(parents=True)
        for p in sorted((d / cam).glob(f"{cam}_*.png"))[:2] + [d / cam / "table.png"]:
            shutil.copy(p, few / cam / p.name)
    out2 = tmp_path / "rig2.json"
    assert main(["calibrate", "--images", str(few), "--pattern", "chessboard:9x6:0.05", "--out", str(out2)]) == 2
    assert not out2.exists()
    with pytest.raises(InputError, match="usable chessboard view"):
        calibrate_rig(few, BOARD)
    (few / "ir0" / "table.png").unlink()
    with pytest.raises(InputError):
        calibrate_rig(few, BOARD)
