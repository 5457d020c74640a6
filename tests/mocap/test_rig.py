"""The rig model: camera projection against OpenCV, look_at, round trips, validation of bad input."""
from __future__ import annotations

import copy
import json

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mocap.base import InputError
from mocap.io import DEFAULT_RIG, Camera, Paddle, Rig, load_rig, look_at
from tests.helpers.examples import examples, full_in_slow


@pytest.fixture(scope="module")
def rig() -> Rig:
    return load_rig(DEFAULT_RIG)


@pytest.fixture
def session(rig) -> dict:
    return rig.to_session()


def test_projection_matches_opencv(rig):
    rng = np.random.default_rng(1)
    for cam in rig.cameras:
        # points in front of the camera, around the hitting area
        pts = np.array([-0.3, 0.15, 0.25]) + rng.uniform(-0.4, 0.4, (200, 3))
        assert (cam.to_camera(pts)[:, 2] > 0).all()
        rvec, _ = cv2.Rodrigues(cam.R)
        ref, _ = cv2.projectPoints(pts.reshape(-1, 1, 3), rvec, cam.t, cam.K, cam.dist)
        np.testing.assert_allclose(cam.project(pts), ref.reshape(-1, 2), atol=1e-6)


def test_projection_matrix_is_the_undistorted_projection(rig):
    cam = rig.cameras[0]
    ideal = Camera(cam.name, cam.K, np.zeros(5), cam.R, cam.t, cam.width, cam.height)
    pts = np.array([[-0.3, 0.15, 0.25], [0.1, -0.2, 0.6], [-0.5, 0.4, 0.0]])
    h = np.column_stack([pts, np.ones(3)]) @ ideal.projection_matrix.T
    np.testing.assert_allclose(ideal.project(pts), h[:, :2] / h[:, 2:], atol=1e-9)
    # a point behind the camera has no image
    behind = cam.center - 0.5 * cam.R[2]
    assert np.isnan(cam.project(behind)).all()


def test_look_at_centres_the_target():
    eye, target = np.array([-1.5, 0.8, 2.0]), np.array([-0.3, 0.15, 0.25])
    R, t = look_at(eye, target)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    cam = Camera("c", K, np.zeros(5), R, t)
    np.testing.assert_allclose(cam.center, eye, atol=1e-12)
    np.testing.assert_allclose(cam.project(target), [320, 240], atol=1e-9)
    # world "up" appears up in the image (smaller v)
    assert cam.project(target + [0, 0, 0.1])[1] < 240


def test_default_rig_sees_the_hitting_area(rig):
    hit = np.array([-0.30, 0.15, 0.25])
    assert len(rig.cameras) >= 2
    for cam in rig.cameras:
        uv = cam.project(hit)
        assert cam.in_image(uv, margin=50), (cam.name, uv)
        # the cameras look down at it
        assert cam.R[2] @ np.array([0, 0, -1.0]) > 0.3


def test_session_round_trip(rig):
    back = Rig.from_session(json.loads(json.dumps(rig.to_session())))
    np.testing.assert_allclose(back.paddle.markers, rig.paddle.markers)
    np.testing.assert_allclose(back.paddle.imu_quaternion, rig.paddle.imu_quaternion, atol=1e-12)
    np.testing.assert_allclose(back.paddle.led_axis, rig.paddle.led_axis)
    assert back.paddle.led_half_angle == pytest.approx(rig.paddle.led_half_angle)
    for a, b in zip(back.cameras, rig.cameras, strict=True):
        assert (a.name, a.width, a.height, a.rate_hz) == (b.name, b.width, b.height, b.rate_hz)
        for k in ("K", "dist", "R", "t"):
            np.testing.assert_allclose(getattr(a, k), getattr(b, k))
    for k in vars(rig.imu):
        assert getattr(back.imu, k) == pytest.approx(getattr(rig.imu, k)), k
    np.testing.assert_allclose(back.gravity, rig.gravity)


def test_a_rig_without_markers_round_trips(rig):
    """An IMU-only rig (the BROAD session.json as a --rig): its session.json reads back."""
    bare = Rig(Paddle(np.zeros((0, 3))), rig.imu, [], rig.optical_rate_hz, rig.gravity)
    back = Rig.from_session(json.loads(json.dumps(bare.to_session())))
    assert back.paddle.markers.shape == back.paddle.led_axis.shape == (0, 3) and back.cameras == []


def test_imu_quaternion_tolerance_and_normalisation(session):
    q = np.array(session["paddle"]["imu"]["quaternion"]) * (1 + 2e-4)
    session["paddle"]["imu"]["quaternion"] = q.tolist()
    got = Rig.from_session(session).paddle.imu_quaternion
    assert np.linalg.norm(got) == pytest.approx(1.0, abs=1e-12)
    session["paddle"]["imu"]["quaternion"] = (q * 1.01).tolist()
    with pytest.raises(InputError) as info:
        Rig.from_session(session)
    assert info.value.field == "paddle.imu.quaternion"


def test_marker_geometry_checks():
    with pytest.raises(InputError, match="at least 3"):
        Paddle(markers=[[0, 0, 0], [0.1, 0, 0]]).check_geometry()
    with pytest.raises(InputError, match="coincide"):
        Paddle(markers=[[0, 0, 0], [0, 0, 0], [0.1, 0.05, 0]]).check_geometry()
    with pytest.raises(InputError, match="collinear"):
        Paddle(markers=[[0, 0, 0], [0.05, 0, 0], [0.1, 0, 0]]).check_geometry()
    Paddle(markers=[[0, 0.074, 0], [-0.068, -0.032, 0], [0.061, -0.045, 0]]).check_geometry()


BAD = [
    (lambda s: s["cameras"][0].update(dist=["a", 0, 0, 0, 0]), "cameras[0].dist"),
    (lambda s: s["cameras"][0].update(dist=[[0.1, 0], [0, 0]]), "cameras[0].dist"),
    (lambda s: s["cameras"][0].update(width=float("inf")), "cameras[0].width"),
    (lambda s: s["cameras"][0].update(width=True), "cameras[0].width"),
    (lambda s: s["cameras"][0].update(height=480.5), "cameras[0].height"),
    (lambda s: s["cameras"][0].update(rate_hz=float("nan")), "cameras[0].rate_hz"),
    (lambda s: s["cameras"][0].update(rate_hz=True), "cameras[0].rate_hz"),
    (lambda s: s["cameras"][0].update(name="a/b"), "cameras[0].name"),
    (lambda s: s["cameras"][0].update(name=".."), "cameras[0].name"),
    (lambda s: s["cameras"][0].update(R=np.diag([1.0, 1.0, -1.0]).tolist()), "cameras[0].R"),
    (lambda s: s["cameras"][0].update(R=(2 * np.eye(3)).tolist()), "cameras[0].R"),
    (lambda s: s["cameras"][0].update(K=[[500, 0, 320], [0, 500, 240], [0, 0, 2]]), "cameras[0].K"),
    (lambda s: s["cameras"][0].update(t="0,0,2"), "cameras[0].t"),
    (lambda s: s["cameras"][0].pop("K"), "cameras[0].K"),
    (lambda s: s["cameras"][1].update(name=s["cameras"][0]["name"]), "cameras"),
    (lambda s: s.update(cameras={"ir0": {}}), "cameras"),
    (lambda s: s["paddle"].update(markers=3), "paddle.markers"),
    (lambda s: s["paddle"].update(markers=[[0, 0], [1, 1], [2, 2]]), "paddle.markers"),
    (lambda s: s["paddle"].update(led_half_angle_deg="wide"), "paddle.led_half_angle_deg"),
    (lambda s: s["paddle"].update(led_half_angle_deg=0), "paddle.led_half_angle_deg"),
    (lambda s: s["paddle"].update(imu=[0, 0, 0]), "paddle.imu"),
    (lambda s: s["imu"].update(rate_hz=0), "imu.rate_hz"),
    (lambda s: s["imu"].update(rate_hz="400"), "imu.rate_hz"),
    (lambda s: s["imu"].update(gyro_range_dps=0), "imu.gyro_range_dps"),
    (lambda s: s["imu"].update(accel_range_g=-16), "imu.accel_range_g"),
    (lambda s: s["imu"].update(gyro_noise_density=float("inf")), "imu.gyro_noise_density"),
    (lambda s: s["imu"].update(accel_bias_sigma=-1), "imu.accel_bias_sigma"),
    (lambda s: s.update(optical={"rate_hz": -60}), "optical.rate_hz"),
    (lambda s: s.update(gravity=[0, 0]), "gravity"),
    (lambda s: s.update(gravity=None), "gravity"),
]


@pytest.mark.parametrize("edit, field", BAD)
def test_bad_rig_values_raise_input_error(session, edit, field):
    edit(session)
    with pytest.raises(InputError) as info:
        Rig.from_session(session, source="rig.json")
    assert info.value.field == field and info.value.file == "rig.json"


def test_rig_metadata_keys_are_ignored(session):
    session["imu"]["placement"] = "wrist"
    session["cameras"][0]["serial"] = "ABC123"
    session["vendor"] = {"name": "x"}
    assert Rig.from_session(session).cameras[0].name == session["cameras"][0]["name"]


JSON = st.recursive(st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats(allow_nan=True) |
                    st.text(max_size=5),
                    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=4), inner, max_size=3),
                    max_leaves=8)


def _paths(d, list_items: bool = False):
    """(container, key) pairs inside a JSON value: every object entry, and list items on request."""
    if isinstance(d, dict):
        for k, v in d.items():
            yield d, k
            yield from _paths(v, list_items=k == "cameras")
    elif isinstance(d, list) and list_items:
        for i, v in enumerate(d):
            yield d, i
            yield from _paths(v)


@full_in_slow
@settings(max_examples=examples(150, fast=50), deadline=None, derandomize=True)
@given(data=st.data())
def test_any_value_anywhere_gives_a_rig_or_input_error(rig, data):
    session = copy.deepcopy(rig.to_session())
    places = list(_paths(session))
    container, key = places[data.draw(st.integers(0, len(places) - 1))]
    container[key] = data.draw(JSON)
    try:
        Rig.from_session(session, source="rig.json")
    except InputError as exc:
        assert exc.file == "rig.json" and "\n" not in exc.one_line()
