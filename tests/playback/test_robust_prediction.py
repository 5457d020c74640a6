"""Outliers by the bounce and at the newest sample, and planes near the bounce (issue 15, robust predictors)."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from playback import ball as B


D = B.DEFAULT_BALL
WORLD = replace(D, drag_coefficient=D.drag_coefficient * 0.9, magnus_coefficient=D.magnus_coefficient * 0.9,
                table_restitution=min(D.table_restitution * 1.1, 0.98), table_friction=D.table_friction * 0.8)
"""World 3 of the model-gap benchmark (``benchmarks/prediction.py`` GAP_WORLDS[3])."""


def test_outliers_by_the_bounce_and_at_the_newest_sample_leave_the_drag_aware_prediction():
    """Three flights of the robust benchmark (seed 1, GAP world 3) 40 ms after the bounce, where the outliers
    moved the cold drag-aware prediction by 38-49 mm on the parent: flight 3's first post-bounce sample
    (the raw bounce rule then took the next one for the lowest: a post-bounce sample in the pre-bounce fit,
    phase 1), flights 6 and 8's newest of a 6-7 sample post-bounce fit (its leverage hid most of its
    residual). Now the split is at the bounce the pre-bounce fit flies to and residuals are judged
    studentized: within 5 mm of the clean flights' predictions."""
    dirty, clean = (B.incoming_flights(30, WORLD, seed=8, outlier_rate=r) for r in (0.05, 0.0))
    pred = B.DragAwarePredictor()
    for i in (3, 6, 8):
        pred.hit_x = dirty.hit_x[i]
        tn = dirty.t_bounce[i] + 0.04
        m = dirty.t[i] <= tn
        assert dirty.outlier[i][m][-8:].any()
        a, b = (pred.predict(fs.t[i][m], fs.p[i][m], tn) for fs in (clean, dirty))
        assert a.phase == b.phase == 2, i
        assert np.linalg.norm(a.p_hit - b.p_hit) < 0.005, (i, a.p_hit, b.p_hit)


def test_answers_move_on_continuously_as_the_predicted_bounce_passes_the_plane():
    """Planes either side of the predicted bounce: the answers meet at the bounce instead of one side
    being None (Algorithm 1 and two-phase phase I)."""
    pred = B.PlanePredictor()
    p0, v0 = np.array([1.0, 0.0, 0.3]), np.array([-4.0, 0.2, -1.0])
    g, r = -B.DEFAULT_BALL.gravity[2], B.DEFAULT_BALL.radius
    s_rb = (v0[2] + np.sqrt(v0[2] ** 2 + 2 * g * (p0[2] - r))) / g
    x_rb = p0[0] + v0[0] * s_rb
    out = []
    for dx in (0.002, -0.002):
        pred.hit_x = x_rb + dx
        out.append(pred.hittable(p0, v0, 0.0))
    assert out[0] is not None and out[1] is not None
    assert np.linalg.norm(out[0][0] - out[1][0]) < 0.01 and abs(out[0][2] - out[1][2]) < 0.002
    # two-phase: phase I's post-bounce polynomials from a bounce 1 cm past the plane answer at the bounce
    hit = B.TwoPhasePredictor()
    t = np.arange(0.0, s_rb - 0.01, 1 / 179)
    p = p0 + v0 * t[:, None] + 0.5 * B.DEFAULT_BALL.gravity * t[:, None] ** 2
    answers = []
    for dx in (0.01, -0.01):
        hit.hit_x = x_rb + dx
        answers.append(hit.predict(t, p, t[-1]))
    assert all(a is not None and a.phase == 1 for a in answers)
    assert abs(answers[0].t_hit - answers[1].t_hit) < 0.01


def test_an_outlier_first_of_three_post_bounce_samples_leaves_the_polynomial_and_ema_predictions():
    """Robust benchmark seed 7 (prior ball), flight 13, 200 ms before the crossing, 17 ms after the bounce: the
    first of its 3 post-bounce samples is 20 mm out (-17 mm x, +10 mm z), too few for the local fits to judge;
    two-phase phase II moved 315 mm and Alg. 1 + EMA (its restart from 3 frames) 172 mm on the parent. Judged by
    the bounce's local model (repair_spikes) it is repaired (2.8 mm off the truth, -2.2 mm along z) and each
    prediction is within 50 mm of its clean one (two-phase 33 mm: a free line through 3 samples extrapolated
    200 ms; its error to the truth 53 mm, clean 54)."""
    dirty, clean = (B.incoming_flights(30, D, seed=14, outlier_rate=r) for r in (0.05, 0.0))
    i = 13
    tn = dirty.t_cross[i] - 0.2
    m = dirty.t[i] <= tn
    assert dirty.outlier[i][m][-3] and np.sum(dirty.t[i][m] > dirty.t_bounce[i]) == 3
    calib = B.Pitcher().serve(30, seed=1007).fly(1.0, dt=2e-3)
    for make in (lambda: B.TwoPhasePredictor().fit(calib.bounces["v_in"], calib.bounces["v_out"]), B.PlanePredictor):
        a, b = (make(), make())
        a.hit_x = b.hit_x = dirty.hit_x[i]
        pa, pb = a.predict(clean.t[i][m], clean.p[i][m], tn), b.predict(dirty.t[i][m], dirty.p[i][m], tn)
        assert pa.phase == pb.phase == 2
        assert np.linalg.norm(pa.p_hit - pb.p_hit) < 0.05, (make, pa.p_hit, pb.p_hit)
