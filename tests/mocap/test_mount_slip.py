"""Axis slips of a typed IMU mount (issue 19): resolved only when the refined mount is consistent."""
from __future__ import annotations

import numpy as np
import pytest

from mocap.base import rotations as quat
from mocap.fusion import axis_slip, hidden_turns, symmetry_turn, untested_mount_warning
from mocap.sim import LAYOUTS

R_TYPED = quat.to_matrix(quat.exp(np.array([0.4, -1.1, 2.0])))       # any typed mount, not axis-aligned
SIGMA = np.deg2rad(0.03)
COV = np.diag([SIGMA, 1.2 * SIGMA, 0.5 * SIGMA]) ** 2


def _rot(rotvec_deg):
    return quat.to_matrix(quat.exp(np.deg2rad(np.asarray(rotvec_deg, float))))


@pytest.mark.parametrize("slip_deg, frame", [([0, 0, 90], "paddle"), ([180, 0, 0], "sensor"),
                                             ([0, -90, 0], "sensor"), ([120 / np.sqrt(3)] * 3, "paddle")])
def test_a_slip_within_the_refinement_uncertainty_is_used_exactly(slip_deg, frame):
    S = _rot(slip_deg)
    R_true = S @ R_TYPED if frame == "paddle" else R_TYPED @ S
    refined = R_true @ _rot([0.03, -0.04, 0.01])          # 1-2 sigma off, as a short session leaves it
    out = axis_slip(refined, COV, R_TYPED)
    assert out is not None and out["frame"] == frame and not out["identity"]
    np.testing.assert_allclose(out["R"], R_true, atol=1e-12)
    assert out["chi2"] < 11.34


@pytest.mark.parametrize("refined", [_rot([0, 0, 90]) @ R_TYPED @ _rot([0.5, 0, 0]),   # a slip, but 0.5 deg off
                                     R_TYPED @ _rot([0.2, 0.0, 0.0]),                  # the typed mount, 0.2 deg off
                                     _rot([20.0, -70.0, 40.0]) @ R_TYPED])              # an arbitrary rotation
def test_no_slip_is_used_where_the_data_do_not_support_one(refined):
    assert axis_slip(refined, COV, R_TYPED) is None


def test_a_refined_mount_consistent_with_the_typed_one_resolves_to_it():
    out = axis_slip(R_TYPED @ _rot([0.03, 0.0, -0.01]), COV, R_TYPED)
    assert out["identity"] and out["frame"] == "none"
    np.testing.assert_allclose(out["R"], R_TYPED, atol=1e-12)


@pytest.mark.parametrize("layout, turn_deg", [("square", 90.0), ("square", 180.0), ("equilateral", 120.0)])
def test_a_lever_correction_that_is_the_layouts_symmetry_turning_the_imu_is_found(layout, turn_deg):
    m = LAYOUTS[layout]
    p = np.array([0.012, -0.025, -0.006])
    S = _rot([0.0, 0.0, turn_deg])
    c = m.mean(0) - S @ m.mean(0)
    out = symmetry_turn(m, p, S @ p + c + 1e-4)
    assert out is not None and out["angle_deg"] == pytest.approx(turn_deg, abs=1e-6)
    # a mount typed S off (R_typed = S R_true) is turned back exactly by the turn found
    np.testing.assert_allclose(out["S"].T @ (S @ R_TYPED), R_TYPED, atol=1e-9)


@pytest.mark.parametrize("layout", ["square", "asymmetric5"])
def test_an_ordinary_lever_correction_is_not_taken_for_a_symmetry(layout):
    p = np.array([0.012, -0.025, -0.006])
    assert symmetry_turn(LAYOUTS[layout], p, p + [0.03, 0.03, -0.03]) is None
    assert symmetry_turn(LAYOUTS[layout], p, p + [0.001, 0.0, 0.0]) is None


def test_the_turns_of_a_symmetric_layout_that_leave_the_imu_in_place_are_named():
    m = LAYOUTS["square"]
    centre = np.array([0.0, 0.0, -0.006])              # on the face normal through the layout's centre
    assert sorted(round(float(np.linalg.norm(r))) for r in hidden_turns(m, centre)) == [90, 90, 180]
    assert hidden_turns(m, np.array([0.012, -0.025, -0.006])) == []
    assert hidden_turns(LAYOUTS["asymmetric5"], centre) == []


def test_a_mount_check_that_could_not_test_the_typed_mount_is_a_warning_not_silence():
    tested = {"identified": True, "chi2": 2.0, "angle_deg": 0.01, "consistent": True, "differs": False}
    for check, warned in ((tested, False), ({"identified": False, "consistent": False, "differs": False}, True),
                          ({**tested, "identified": False, "angle_deg": 7.5}, True)):
        info = {"warnings": []}
        untested_mount_warning(info, check)
        assert [w["code"] for w in info["warnings"]] == (["imu_mount_rotation_unchecked"] if warned else [])
    assert "7.5 deg" in info["warnings"][0]["message"]
