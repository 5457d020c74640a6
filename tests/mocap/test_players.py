"""Simulated players: the default is the old simulator, a left-hander is an exact mirror image, the
traits do what they say."""
import numpy as np
import pytest

from mocap.base import rotations as quat
from mocap.sim import PLAYERS, Player, generate_motion, mirror_quaternion, player


def _motion(who, seed=3, n=6):
    return who.motion(np.random.default_rng(seed), n)


def test_default_player_draws_the_default_motion():
    a = _motion(PLAYERS["default"])
    b = generate_motion(np.random.default_rng(3), 6)
    t = np.linspace(0, a.duration, 500)
    assert np.array_equal(a.state(t)["p"], b.state(t)["p"]) and np.array_equal(a.state(t)["q"], b.state(t)["q"])


def test_left_hander_is_the_exact_mirror_of_the_right_hander():
    right, left = _motion(Player()), _motion(Player(handed="left"))
    t = np.linspace(0, right.duration, 2000)
    r, l = right.state(t), left.state(t)
    M = np.array([1.0, -1.0, 1.0])
    assert np.allclose(l["p"], r["p"] * M, atol=1e-12)
    assert np.allclose(l["v"], r["v"] * M, atol=1e-12)
    Rr, Rl = quat.to_matrix(r["q"]), quat.to_matrix(l["q"])
    # the handle → tip axis (y) and the face normal (z) are mirror images; x keeps the frame right-handed
    assert np.allclose(Rl[:, :, 1:], (Rr * M[:, None])[:, :, 1:], atol=1e-9)
    assert np.allclose(np.linalg.det(Rl), 1.0)
    assert np.allclose(l["w"], -r["w"] * M, atol=1e-9)            # ω of M R N is −M ω
    assert np.allclose(mirror_quaternion(mirror_quaternion(r["q"])) * np.sign(r["q"][:, :1]),
                       r["q"] * np.sign(r["q"][:, :1]), atol=1e-12)


def test_stance_height_size_and_speed_traits():
    base = _motion(Player(), n=12)
    tall = _motion(Player(height=1.95, stance_back=0.8, stance_side=0.3), n=12)
    shift = tall.hit_points.mean(axis=0) - base.hit_points.mean(axis=0)
    assert shift == pytest.approx([-0.3, 0.3, 0.55 * 0.2], abs=0.002)   # the same draws, moved
    big = _motion(Player(stroke_scale=1.5), n=12)
    span = lambda m: np.ptp(m.position.evaluate(np.linspace(*m.strokes[0], 400), 0)[0], axis=0).max()
    assert span(big) > 1.3 * span(base)
    for v in (2.0, 8.0):
        m = _motion(Player(hit_speed=v), n=12)
        speed = np.linalg.norm(m.state(m.hit_times)["v"], axis=1)
        assert (speed >= 0.9 * v - 1e-9).all() and (speed <= 1.1 * v + 1e-9).all()


def test_presets_and_settings_are_checked():
    assert len(PLAYERS) >= 6 and any(p.handed == "left" for p in PLAYERS.values())
    assert player("tall", hit_speed=5.0).hit_speed == 5.0 and player("tall").height == 1.95
    for bad in ({"height": 2.2}, {"stance_back": 0.1}, {"stance_side": 0.5}, {"stroke_scale": 2.0},
                {"hit_speed": 9.0}, {"handed": "both"}):
        with pytest.raises(ValueError):
            Player(**bad)
    with pytest.raises(ValueError):
        player("nobody")
