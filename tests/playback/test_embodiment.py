"""The embodiment mapping: mirror, re-anchoring, fitting into the workspace and retiming under the
joint limits, with what was kept."""
import numpy as np
import pytest

from mocap.base import InputError
from mocap.base import rotations as quat
from playback.robot import (EmbodimentMap, embodied_stroke, flip_blade, mirror_pattern, stroke_side, transform_pattern,
                            translate_pattern)
from strokelab.defaults import default_patterns

IDENT = np.array([1.0, 0.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def patterns():
    return default_patterns()


@pytest.fixture(scope="module")
def emb(arm, patterns):
    return EmbodimentMap.for_patterns(patterns, arm)


def test_mirror_is_an_exact_reflection_and_flips_the_estimated_hand(patterns):
    pat = patterns.patterns[0]
    mir = mirror_pattern(pat)
    t = np.linspace(0, pat.duration, 300)
    a, b = pat.evaluate(t), mir.evaluate(t)
    M = np.array([1.0, -1.0, 1.0])
    np.testing.assert_allclose(b.p, a.p * M, atol=1e-12)
    np.testing.assert_allclose(b.v, a.v * M, atol=1e-12)
    Ra, Rb = quat.to_matrix(a.q), quat.to_matrix(b.q)
    np.testing.assert_allclose(Rb[:, :, 1:], (Ra * M[:, None])[:, :, 1:], atol=1e-9)
    np.testing.assert_allclose(mirror_pattern(mir).knot_positions, pat.knot_positions, atol=1e-15)
    assert stroke_side(patterns.patterns) == ("backhand", "right")
    assert stroke_side([mirror_pattern(p) for p in patterns.patterns]) == ("backhand", "left")


def test_feasible_stroke_is_kept_exactly(emb, patterns):
    assert np.all(emb.shift == 0)                      # data/sample hits inside the robot's area
    for pat in patterns.patterns:
        m = emb.map_geometry(pat)
        assert m.report["amplitude"] == 1.0 and m.report["shape_deviation_m"] == 0.0
        assert m.pattern is pat
        assert m.report["map_ms"] < 200                # ≤ 50 ms on an idle core; shared machine


def test_left_handed_stroke_elsewhere_is_mirrored_and_reanchored(arm, patterns):
    shift = np.array([-0.3, 0.25, 0.1])
    human = [translate_pattern(mirror_pattern(p), shift * [1, -1, 1]) for p in patterns.patterns]
    emb = EmbodimentMap.for_patterns(human, arm)
    assert emb.hand == "left"
    mapped = [emb.map_geometry(p).pattern for p in human]
    # a rigid move of the right-hander's stroke, whose hitting area lands on the robot's (radius 5 cm)
    moved = mapped[0].knot_positions - patterns.patterns[0].knot_positions
    assert np.ptp(moved, axis=0).max() < 1e-9
    centre = np.mean([p.knot_positions[p.hit_knot] for p in mapped], axis=0)
    assert np.linalg.norm(centre - emb.robot_area) == pytest.approx(0.05, abs=1e-9)


def test_oversized_stroke_is_scaled_into_the_workspace_not_clipped(emb, patterns):
    pat = patterns.patterns[0]
    big = transform_pattern(pat, IDENT, 2.2)
    t = np.arange(0, big.duration, 0.01)
    assert emb.violation(big.evaluate(t)).max() > 0.01
    m = emb.map_geometry(big)
    assert 0.4 < m.report["amplitude"] < 1.0
    assert emb.violation(m.pattern.evaluate(t)).max() == 0.0
    assert m.report["shape_deviation_m"] > 0.01 and not m.report["reasons"]
    # the hit itself does not move
    np.testing.assert_allclose(m.pattern.knot_positions[m.pattern.hit_knot], big.knot_positions[big.hit_knot])


def test_retimed_stroke_respects_the_joint_limits_and_reports_the_hit(emb, patterns):
    m = emb.map(patterns.patterns[0])
    r = m.report
    dt = m.trajectory.t[1] - m.trajectory.t[0]
    qd = np.diff(m.joints, axis=0) / dt
    assert (np.abs(qd) <= emb.v_max * 1.05).all()
    assert r["time_scale"] >= 1.0 and 0 < r["hit_speed_kept"] <= 1.0
    assert r["hit_speed"] == pytest.approx(r["hit_speed_kept"] * r["hit_speed_demonstrated"])
    # the retimed trajectory passes the hit at the reported time with the reported speed
    k = int(round(r["hit_time"] / dt))
    assert np.linalg.norm(m.trajectory.v[k]) == pytest.approx(r["hit_speed"], rel=0.1)
    assert r["hit_time"] >= r["demonstrated_hit_time"] - 1e-9


def test_impossible_requests_are_refused_unless_extrapolated(arm, patterns, emb):
    with pytest.raises(InputError, match="outside the demonstrated range"):
        embodied_stroke(patterns, 0, hit=[-0.3, 0.15, 0.9], arm=arm, embodiment=emb)
    with pytest.raises(InputError, match="the arm needs"):
        embodied_stroke(patterns, 0, at=0.05, arm=arm, embodiment=emb)
    m = embodied_stroke(patterns, 0, at=0.05, arm=arm, embodiment=emb, extrapolate=True)
    assert any(r.startswith("time:") for r in m.report["reasons"])


def test_blade_flip_turns_the_face_over_and_keeps_the_path(patterns):
    pat = patterns.patterns[0]
    flipped = flip_blade(pat)
    t = np.linspace(0, pat.duration, 200)
    a, b = pat.evaluate(t), flipped.evaluate(t)
    np.testing.assert_allclose(b.p, a.p, atol=1e-12)
    Ra, Rb = quat.to_matrix(a.q), quat.to_matrix(b.q)
    np.testing.assert_allclose(Rb[:, :, 1], Ra[:, :, 1], atol=1e-12)       # handle → tip kept
    np.testing.assert_allclose(Rb[:, :, 2], -Ra[:, :, 2], atol=1e-12)      # the other face
    np.testing.assert_allclose(flipped.knot_angular_velocities, pat.knot_angular_velocities)


def test_forehand_is_played_on_the_arms_backhand_side(arm, patterns):
    # a right-hander's forehand built from the backhands: the mirror image with the blade turned over
    forehands = [flip_blade(mirror_pattern(p)) for p in patterns.patterns]
    assert stroke_side(forehands) == ("forehand", "right")
    emb = EmbodimentMap.for_patterns(forehands, arm)
    assert emb.mirrored and emb.flipped and np.all(emb.shift == 0)
    m = emb.map_geometry(forehands[0])
    assert m.report["mirrored"] and m.report["blade_flipped"] and m.report["amplitude"] == 1.0
    # mirrored and flipped back: exactly the backhand the arm plays body-free
    np.testing.assert_allclose(m.pattern.knot_positions, patterns.patterns[0].knot_positions, atol=1e-12)
    dq = quat.angle_between(m.pattern.knot_quaternions, patterns.patterns[0].knot_quaternions)
    assert dq.max() < 1e-7
    assert stroke_side([m.pattern]) == ("backhand", "right")
    # a left-hander's forehand is on the arm's backhand side already: flipped, not mirrored
    left = EmbodimentMap.for_patterns([flip_blade(p) for p in patterns.patterns], arm)
    assert (left.hand, left.style, left.mirrored, left.flipped) == ("left", "forehand", False, True)
