"""The rally loop: pybullet contact, pattern transforms, continuous re-planning, one short rally."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from mocap.base import rotations as quat
from mocap.base import smoothstep
from playback import rally as RL
from playback.ball import DEFAULT_BALL, HIT_X, PaddleModel, Pitcher, fly, on_court
from strokelab.cli import main
from strokelab.defaults import default_patterns


@pytest.fixture(scope="module")
def contact():
    sim = RL.ContactSimulator(physics_hz=2000.0)
    yield sim
    sim.close()


def _static_paddle(normal=(0.0, 0.0, 1.0), velocity=(0.0, 0.0, 0.0)):
    q = quat.from_matrix(RL.frame_with_z(np.asarray(normal, float)))
    v = np.asarray(velocity, float)
    t = np.array([-1.0, 1.0])
    return t, np.stack([-v, v]), np.stack([q, q]), np.stack([v, v]), np.zeros((2, 3))


def test_contact_matches_the_calibrated_impact_model(contact):
    model = RL.calibrate_paddle(contact, n=20, seed=1)
    assert 0.75 < model.restitution < 0.95
    t, p, q, v, w = _static_paddle(velocity=(0.0, 0.0, 1.0))
    ball_p = np.array([0.0, 0.0, 0.05])
    res = contact.run(t, p, q, v, w, ball_p, np.array([0.5, 0.0, -3.0]), np.array([0.0, 40.0, 0.0]), 0.0, 0.03)
    assert res["contact"]
    vo, _ = model.outgoing(res["v_before"][None], res["w_before"][None], np.array([[0.0, 0.0, 1.0]]),
                           np.array([[0.0, 0.0, 1.0]]))
    np.testing.assert_allclose(res["v_after"], vo[0], atol=0.06)


def test_no_tunnelling_at_high_speed(contact):
    """Continuous collision detection: a 25 m/s ball cannot pass through the 12 mm blade."""
    t, p, q, v, w = _static_paddle(normal=(1.0, 0.0, 0.0))
    res = contact.run(t, p, q, v, w, np.array([-0.2, 0.0, 0.0]), np.array([25.0, 0.0, 0.0]), np.zeros(3), 0.0, 0.03)
    assert res["contact"] and res["p"][0] < 0.0 and res["v"][0] < 0


def test_air_is_ours_in_pybullet(contact):
    """With no contact, the pybullet ball follows our flight model (damping off, forces applied)."""

    t, p, q, v, w = _static_paddle()
    p[:, 2] = -5.0                                             # blade far away
    p0, v0, w0 = np.array([0.0, 0.0, 0.5]), np.array([3.0, 0.2, 1.0]), np.array([0.0, -80.0, 10.0])
    res = contact.run(t, p, q, v, w, p0, v0, w0, 0.0, 0.1)
    ref = fly(p0, v0, w0, res["t"], dt=1e-4, table=False, net=False)
    assert not res["contact"]
    np.testing.assert_allclose(res["v"], ref.v[0, -1], atol=2e-3)
    # bullet's semi-implicit Euler at 2 kHz lags RK4 by ~ g h t / 2 = 0.25 mm over 0.1 s
    np.testing.assert_allclose(res["p"], ref.p[0, -1], atol=5e-4)


@pytest.fixture(scope="module")
def patterns():
    return default_patterns()


def test_transform_pattern_rotates_and_scales_about_the_hit(patterns):
    pat = patterns.patterns[0]
    same = RL.transform_pattern(pat, np.array([1.0, 0, 0, 0]), 1.0)
    np.testing.assert_allclose(same.knot_positions, pat.knot_positions, atol=1e-12)
    rot = quat.exp(np.array([0.0, 0.0, 0.4]))
    moved = RL.transform_pattern(pat, rot, 0.5)
    h = pat.hit_knot
    np.testing.assert_allclose(moved.knot_positions[h], pat.knot_positions[h], atol=1e-12)
    np.testing.assert_allclose(moved.knot_velocities[h], 0.5 * quat.rotate(rot, pat.knot_velocities[h]), atol=1e-12)
    np.testing.assert_allclose(quat.rotate(moved.knot_quaternions[h], [0, 0, 1.0]),
                               quat.rotate(rot, quat.rotate(pat.knot_quaternions[h], [0, 0, 1.0])), atol=1e-12)


def test_short_rally_replans_without_discontinuities(patterns):
    game = RL.Rally(patterns, paddle_model=PaddleModel(restitution=0.86, friction=0.29))
    try:
        result = game.play(2, seed=3)
    finally:
        game.close()
    t = result.table
    assert list(t.columns) == RL.RALLY_COLUMNS
    assert (t["pred_err_m"] < 0.010).all() and (t["pred_err_s"].abs() < 0.010).all()
    for b in result.balls:
        assert len(b.plans) >= 3                               # predictions updated, stroke re-planned
        d = b.replay.desired
        dt = d.t[1] - d.t[0]
        acc = np.diff(d.p, 2, axis=0) / dt ** 2
        jerk = np.abs(np.diff(acc, axis=0)).max() / dt
        assert np.abs(acc).max() < 200.0 and jerk < 2e4        # no jumps at the re-plan instants
        assert np.isnan(b.replay.body_dist).all()               # the rally reads no body distances
    assert t["hit"].sum() >= 1
    s = result.summary()
    returned = t["returned"] == 1                              # returned = landed on their court
    assert on_court(t.loc[returned, ["land_x", "land_y"]].to_numpy()).all()
    assert s["balls"] == 2 and s["returned_rate"] == returned.mean() and s["real_time_factor"] > 0


def test_rally_command_writes_csv_summary_and_figure(tmp_path, capsys):
    assert main(["rally", str(tmp_path / "bad"), "--balls", "1", "--target", "1.0,0"]) == 2   # not their court
    assert main(["rally", str(tmp_path / "bad"), "--target", "x"]) == 2
    out = tmp_path / "out"
    assert main(["rally", str(out), "--balls", "1", "--seed", "2", "--target", "2.0,0.2"]) == 0
    table = pd.read_csv(out / "rally.csv")
    assert list(table.columns) == RL.RALLY_COLUMNS and len(table) == 1
    assert table.loc[0, "target_x"] == 2.0 and table.loc[0, "target_y"] == 0.2
    summary = json.loads((out / "rally.json").read_text())
    assert summary["balls"] == 1 and "U(4, 5) m/s" in summary["serve_distribution"]
    assert (out / "rally.png").read_bytes()[:4] == b"\x89PNG"


def test_serve_flight_truncated_and_at_its_step_agrees_with_the_full_1ms_flight():
    serves = Pitcher().serve(3, seed=4)
    stop_x = HIT_X - RL.SERVE_STOP_PAST_HIT
    cfg = RL.RallyConfig()
    for i in range(3):
        s = serves.subset(slice(i, i + 1))
        full = s.fly(1.4, dt=1e-3)
        # the truncated 1 ms flight: the same numbers up to the stop, the full grid kept
        cut, t1 = RL.serve_flight(s, 1.4, 1e-3, DEFAULT_BALL, stop_x)
        assert cut.t[-1] == full.t[-1] and len(cut.t) == len(full.t) and t1 < 1.0
        m = full.t <= t1
        np.testing.assert_array_equal(cut.p[:, m], full.p[:, m])
        np.testing.assert_array_equal(cut.v[:, cut.t > t1], 0.0)
        # at the rally's step: the grid still ends where the tracker's clock expects it
        fl, t2 = RL.serve_flight(s, 1.4, cfg.serve_dt, DEFAULT_BALL, stop_x)
        assert fl.t[-1] == full.t[-1] and t2 == pytest.approx(t1, abs=cfg.serve_dt)
        th, ph, vh = full.crossing(HIT_X, after=full.first_bounce()[0])
        th2, ph2, vh2 = fl.crossing(HIT_X, after=fl.first_bounce()[0])
        assert abs(th2[0] - th[0]) < 1e-9 and np.abs(ph2 - ph).max() < 1e-8 and np.abs(vh2 - vh).max() < 1e-6
        # the tracker's truth and the contact simulation's start state (state_at) on the flight
        tq = np.linspace(0.0, th[0] + 0.04, 400)
        p1, v1 = full.state_at(tq)
        p2, v2 = fl.state_at(tq)
        assert np.abs(p2 - p1).max() < 1e-8 and np.abs(v2 - v1).max() < 1e-6


def test_return_flight_step_lands_where_the_1ms_flight_does():
    cfg = RL.RallyConfig()
    rng = np.random.default_rng(8)
    p = np.column_stack([rng.uniform(-0.4, -0.1, 20), rng.uniform(-0.3, 0.3, 20), rng.uniform(0.15, 0.45, 20)])
    v = np.column_stack([rng.uniform(3.5, 6, 20), rng.uniform(-1, 1, 20), rng.uniform(0.5, 2.5, 20)])
    w = rng.normal(0, 50, (20, 3))
    ref = fly(p, v, w, 2.0, dt=1e-3, until_bounce=True)
    got = fly(p, v, w, 2.0, dt=cfg.return_dt, until_bounce=True)
    (t1, p1), (t2, p2) = ref.first_bounce(), got.first_bounce()
    assert np.isfinite(t1).sum() >= 10                       # most land (others: net, long)
    np.testing.assert_array_equal(np.isfinite(t1), np.isfinite(t2))
    np.testing.assert_allclose(p2, p1, rtol=0, atol=1e-8)
    np.testing.assert_allclose(t2, t1, rtol=0, atol=1e-9)


def test_stitch_equals_the_running_blend_over_the_whole_grid(patterns):
    """The plans stitched once over the replayed samples equal the re-plan-by-re-plan blend of the
    whole grid (the former running update) there."""
    pat = patterns.patterns[0]
    plans = [(RL.transform_pattern(pat, quat.exp(np.array([0.0, 0.0, a])), s), 0.1, tr, th)
             for a, s, tr, th in ((0.0, 1.0, 0.1, 0.62), (0.05, 1.05, 0.25, 0.61), (-0.03, 0.97, 0.41, 0.615))]
    grid = 0.1 + np.arange(300) / 200.0
    P = Q = None
    for new, t0, t_replan, t_hit in plans:
        tr = new.evaluate(grid - t0)
        if P is None:
            P, Q = tr.p, tr.q
            continue
        b = smoothstep(grid, t_replan, t_hit)[:, None]
        P = P + b * (tr.p - P)
        Q = quat.normalize(quat.multiply(quat.exp(b * quat.log(quat.multiply(tr.q, quat.conjugate(Q)))), Q))
    keep = grid <= 0.7
    P2, Q2 = RL.stitch_plans(plans, grid[keep])
    np.testing.assert_allclose(P2, P[keep], rtol=0, atol=1e-12)
    np.testing.assert_allclose(Q2, Q[keep], rtol=0, atol=1e-12)
    assert np.abs(P[keep] - plans[0][0].evaluate(grid[keep] - 0.1).p).max() > 1e-3    # the blends act


def test_miss_reason_names_where_a_return_went():
    from playback.ball import NET_X, TABLE_LENGTH, TABLE_WIDTH

    assert RL.miss_reason(np.nan, np.nan) == "net" and RL.miss_reason(NET_X - 0.2, 0.0) == "net"
    assert RL.miss_reason(TABLE_LENGTH + 0.1, 0.0) == "long"
    assert RL.miss_reason(2.0, TABLE_WIDTH / 2 + 0.05) == "wide" and RL.miss_reason(2.0, -TABLE_WIDTH) == "wide"
    assert RL.miss_reason(2.0, 0.1) == "net"          # on the court but no return: it touched the net


def test_synthesised_stroke_for_a_predicted_hit_is_a_candidate(patterns, arm):
    from types import SimpleNamespace
    game = RL.Rally(patterns, RL.RallyConfig(synthesize=True), arm=arm,
                    paddle_model=PaddleModel(params=DEFAULT_BALL))
    try:
        hit = patterns.hit_positions.mean(axis=0) + [0.0, 0.02, -0.01]      # data/sample: no shift
        k = game._synthesized(SimpleNamespace(p_hit=hit))
        assert k == len(patterns.patterns) == game._n_stored
        pat = game.patterns[k]
        assert "synthesised" in pat.source
        np.testing.assert_allclose(pat.evaluate(np.array([pat.hit_time])).p[0], hit, atol=1e-9)
        # the next ball's synthesis replaces the slot
        assert game._synthesized(SimpleNamespace(p_hit=hit)) == k and len(game.patterns) == k + 1
    finally:
        game.close()
    off = RL.Rally(patterns, RL.RallyConfig(), arm=arm, paddle_model=PaddleModel(params=DEFAULT_BALL))
    try:
        assert off._synthesized(SimpleNamespace(p_hit=hit)) is None
    finally:
        off.close()


def test_followed_plan_keeps_a_followed_plan_else_takes_the_best():
    error = {"a": 0.001, "b": 0.05, "c": 0.02, "d": 0.004, "e": 0.0}.get
    made = []

    def make(key):
        def f():
            made.append(key)
            if key == "x":
                raise ValueError("no plan")
            return key
        return f

    assert RL.followed_plan(("k", "a"), ((k, make(k)) for k in "cd"), error) == ("k", "a") and made == []
    # the first within the tolerance ends the search; a candidate that cannot be planned is skipped
    assert RL.followed_plan(("k", "b"), ((k, make(k)) for k in "xcde"), error) == ("d", "d")
    assert made == ["x", "c", "d"]
    assert RL.followed_plan(("k", "b"), ((k, make(k)) for k in "c"), error) == ("c", "c")    # the least


def test_stitched_error_sees_a_late_replan_the_arm_cannot_follow(patterns, arm):
    from playback.robot import IKController, translate_pattern

    game = RL.Rally(patterns, arm=arm, paddle_model=PaddleModel(params=DEFAULT_BALL))
    try:
        fast = game.patterns[0]                             # mapped onto the arm, the human's timing
        pat = fast.retarget(hit_time=5 * fast.hit_time, duration=5 * fast.duration)     # one it can follow
        ik = IKController(arm, weighting="full")
        err, _, _ = RL.trackability(pat, arm, ik, 200.0)
        assert err < RL.TRACK_TOLERANCE
        grid = np.arange(int(pat.duration * 200)) / 200.0
        th = pat.hit_time
        alone, q_start = RL.stitched_error([(pat, 0.0, 0.0, th)], grid, th, arm, ik)
        assert alone < RL.TRACK_TOLERANCE
        # the same re-plan early is followed; moved 25 cm sideways 80 ms before the hit it is not
        moved = translate_pattern(pat, [0.0, 0.05, 0.0])
        early, _ = RL.stitched_error([(pat, 0.0, 0.0, th), (moved, 0.0, 0.05, th)], grid, th, arm, ik, q_start)
        late, _ = RL.stitched_error([(pat, 0.0, 0.0, th), (translate_pattern(pat, [0.0, 0.25, 0.0]), 0.0, th - 0.08, th)],
                                    grid, th, arm, ik, q_start)
        assert early < RL.TRACK_TOLERANCE < late
    finally:
        game.close()


def test_stitched_checks_resumed_at_the_replan_equal_the_checks_from_the_start(patterns, arm):
    """StitchedPlan's checks resume the IK at each re-plan (and blend each plan once): the errors of
    every candidate and the stitched poses are those of the from-scratch stitched_error and
    stitch_plans, bit for bit, along a ball's re-plans (candidates followed and not), also when a
    check resumes from the state the previous one kept a re-plan period (16 samples) ahead (0.08 →
    0.16 s) and when that state is past the re-plan (0.16 → 0.17 s)."""
    from playback.robot import IKController, translate_pattern

    game = RL.Rally(patterns, arm=arm, paddle_model=PaddleModel(params=DEFAULT_BALL))
    try:
        fast = game.patterns[0]
        pat = fast.retarget(hit_time=4 * fast.hit_time, duration=4 * fast.duration)
        th, ik = pat.hit_time, IKController(arm, weighting="full")
        grid = np.arange(int(pat.duration * 200)) / 200.0
        plans = RL.StitchedPlan(grid, arm, ik, replan_ticks=16)
        plans.add(pat, 0.0, 0.0, th)
        resumed, scratch = [], []
        for t_replan, shifts in ((0.08, (0.01, 0.2)), (0.16, (0.02,)), (0.17, (0.03, -0.1)), (th - 0.06, (0.0,))):
            for dy in shifts:
                cand = translate_pattern(pat, [0.0, dy, 0.0])
                resumed.append(plans.error(cand, 0.0, t_replan, th))
                scratch.append(RL.stitched_error(plans.plans + [(cand, 0.0, t_replan, th)], grid, th, arm, ik,
                                                 plans.q_start)[0])
            plans.add(cand, 0.0, t_replan, th)
        assert resumed == scratch and max(resumed) > 10 * min(resumed)
        P, Q = RL.stitch_plans(plans.plans, grid)
        assert np.array_equal(P, plans.P) and np.array_equal(Q, plans.Q)
    finally:
        game.close()
