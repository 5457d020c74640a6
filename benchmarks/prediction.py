"""Hitting-point prediction benchmark: accuracy by method, camera rate and lead time; speed.

Run: ``python benchmarks/prediction.py [--balls 60] [--seed 0]``. Serves come from the nominal
:class:`playback.ball.Pitcher` distribution (printed); the truth is the simulated flight
(RK4, 1 ms) and the observations come from the simulated stereo tracker (0.5 px centroid noise,
10 ms +- 2 ms latency, 2 % dropouts per camera). Errors are of the hitting point on the plane
``x = -0.30 m`` (Euclidean, mm) and of the hitting time (ms), for predictions made a given lead
time before the true hit, using only observations available then. Target (issue 9): after the
bounce <= 10 mm and <= 10 ms. Speed figures are rough (shared machine). The drag-aware fit uses
the simulator's own flight model; the "model mis-set" row shows it with wrong coefficients, the
"RK4 step 0.01 s" row with the former, finer integration step (same accuracy, slower).
"""
from __future__ import annotations

import sys
from pathlib import Path

# run as a script, this folder is first on sys.path and its benchmarks/<stage>.py files would shadow
# the stage packages of the same name (patterns, playback, ...): drop it
if sys.path and Path(sys.path[0]).resolve() == Path(__file__).resolve().parent:
    sys.path.pop(0)

import argparse  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402

import numpy as np  # noqa: E402

from playback import ball as B  # noqa: E402
from playback.ball import DEFAULT_BALL, Pitcher  # noqa: E402

LEADS = (0.15, 0.10, 0.06, 0.03)


def run(balls: int = 60, seed: int = 0, rates=(60.0, 100.0, 150.0)):
    pitcher = Pitcher()
    print("serve distribution:", pitcher.describe())
    serves = pitcher.serve(balls, seed=seed)
    fl = serves.fly(1.2, dt=1e-3)
    tb, _ = fl.first_bounce()
    th, ph, vh = fl.crossing(B.HIT_X, after=tb)
    ok = np.isfinite(th)
    print(f"{balls} serves, {ok.sum()} reach the hitting plane x = {B.HIT_X} m after their bounce; "
          f"hit height {np.nanmin(ph[:, 2]):.3f}-{np.nanmax(ph[:, 2]):.3f} m, hit speed "
          f"{np.nanmin(np.linalg.norm(vh, axis=1)):.2f}-{np.nanmax(np.linalg.norm(vh, axis=1)):.2f} m/s, "
          f"time bounce→hit {np.nanmin(th - tb) * 1000:.0f}-{np.nanmax(th - tb) * 1000:.0f} ms")
    # bounce ratios for the two-phase method learned on a separate calibration set
    calib = pitcher.serve(30, seed=seed + 1000).fly(1.0, dt=2e-3)
    methods = {
        "two-phase (Li et al. 2012)": B.TwoPhasePredictor().fit(calib.bounces["v_in"], calib.bounces["v_out"]),
        "Alg. 1 + EMA (SpikePingpong)": B.PlanePredictor(),
        "drag-aware fit": B.DragAwarePredictor(),
        # the same fit with the former 0.01 s RK4 step: the step's effect on accuracy and speed
        "drag-aware, RK4 step 0.01 s": B.DragAwarePredictor(dt=0.01),
        # the same fit with a mis-calibrated model: C_D +10 %, C_M -10 %, table mu +20 %, e -0.02
        "drag-aware, model mis-set": B.DragAwarePredictor(params=replace(
            DEFAULT_BALL, drag_coefficient=DEFAULT_BALL.drag_coefficient * 1.1,
            magnus_coefficient=DEFAULT_BALL.magnus_coefficient * 0.9,
            table_friction=DEFAULT_BALL.table_friction * 1.2,
            table_restitution=DEFAULT_BALL.table_restitution - 0.02)),
    }
    print(f"two-phase bounce ratios learned: K = {np.round(methods['two-phase (Li et al. 2012)'].k_, 3)}")
    rows = []
    timing = {}
    for rate in rates:
        ob = B.StereoTracker(rate_hz=rate).observe(fl, th, seed=seed + int(rate))
        for name, pred in methods.items():
            errs = {lead: [] for lead in LEADS}
            phase1 = []
            n_calls, t_spent = 0, 0.0
            for i in np.flatnonzero(ok):
                m = ob.valid()[i]
                times = [th[i] - lead for lead in LEADS] + [tb[i] - 0.02]
                t0 = time.perf_counter()
                hist = B.prediction_history(pred, ob.t[m], ob.p[i, m], ob.available[i, m], times)
                t_spent += time.perf_counter() - t0
                n_calls += len(times)
                for lead, hp in zip(LEADS, hist[:-1]):
                    errs[lead].append((np.nan, np.nan) if hp is None or hp.phase != 2 else
                                      (np.linalg.norm(hp.p_hit - ph[i]), abs(hp.t_hit - th[i])))
                hp = hist[-1]
                phase1.append((np.nan, np.nan) if hp is None else
                              (np.linalg.norm(hp.p_hit - ph[i]), abs(hp.t_hit - th[i])))
            timing[(rate, name)] = t_spent / n_calls
            for lead in LEADS:
                e = np.array(errs[lead])
                rows.append((rate, name, f"{lead * 1000:.0f} ms before hit", e))
            rows.append((rate, name, "20 ms before bounce (phase I)", np.array(phase1)))
    print()
    print(f"{'rate':>5} {'method':<30} {'prediction made':<31} {'valid':>5} {'pos median':>10} {'pos p95':>8} "
          f"{'time median':>11} {'time p95':>8}  {'≤10mm&≤10ms':>11}")
    for rate, name, when, e in rows:
        good = np.isfinite(e[:, 0])
        pos, tim = e[good, 0] * 1000, e[good, 1] * 1000
        within = np.mean((e[:, 0] <= 0.010) & (e[:, 1] <= 0.010)) * 100
        print(f"{rate:5.0f} {name:<30} {when:<31} {good.mean() * 100:4.0f}% {np.median(pos):8.1f}mm "
              f"{np.percentile(pos, 95):6.1f}mm {np.median(tim):9.1f}ms {np.percentile(tim, 95):6.1f}ms  "
              f"{within:10.0f}%")
    print()
    print("speed (one prediction from scratch on all observations so far; rough, shared machine):")
    for (rate, name), sec in timing.items():
        if rate == rates[-1]:
            print(f"  {name:<30} {sec * 1000:7.2f} ms / prediction; re-predicting at every {rate:.0f} Hz frame "
                  f"runs at {1 / (sec * rate):6.1f}x real time, re-predicting every 20 ms at {0.02 / sec:6.1f}x")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--balls", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    run(args.balls, args.seed)


if __name__ == "__main__":
    main()
