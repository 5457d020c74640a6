"""Hitting-point prediction benchmark: accuracy by method, camera rate and lead time; speed.

Run: ``python benchmarks/prediction.py [--balls 60] [--seed 0] [--part serves|gap|robust|fitspeed|all]``.

``serves`` (the issue-9 benchmark): Serves come from the nominal
:class:`playback.ball.Pitcher` distribution, or with ``--serves rally`` from the rally-like one
(:meth:`playback.ball.Pitcher.named`; printed); the truth is the simulated flight
(RK4, 1 ms) and the observations come from the simulated stereo tracker (0.5 px centroid noise,
10 ms +- 2 ms latency, 2 % dropouts per camera). Errors are of the hitting point on the plane
``x = -0.30 m`` (Euclidean, mm) and of the hitting time (ms), for predictions made a given lead
time before the true hit, using only observations available then. Target (issue 9): after the
bounce <= 10 mm and <= 10 ms. Speed figures are rough (shared machine). The drag-aware fit uses
the simulator's own flight model; the "model mis-set" row shows it with wrong coefficients, the
"RK4 step 0.01 s" row with the former, finer integration step (same accuracy, slower).

``gap`` (issue 15, the model gap): rally-like incoming flights (:func:`playback.ball.incoming_flights`,
the distribution of ``Pitcher.named("rally")``: 3.5-10 m/s at the bounce, topspin and backspin, hitting planes from over the table to 1 m behind it, 20-455 ms
after the bounce) observed at 179 Hz with 1 mm noise and 5 % outliers of 20 mm, flown by "worlds"
whose drag and Magnus coefficients and table restitution are each 10 % above or below the
predictor's prior (and friction 20 %). Per world: the cold drag-aware predictor, the same after
``partial_fit`` on 20 flights, and an oracle that knows the true parameters, on 160 other flights
(``--test``; with 40, a perfectly calibrated 95 % ellipse still shows 100 % or <= 87.5 % in a cell
one time in six),
200 and 50 ms before the crossing and 40 ms after the bounce: median / 90th percentile error at
the plane, median bias (z, t), coverage of the 95 % ellipse of ``cov`` (y, z) and of ``t ± 1.96 t_sd``;
the count of learned cells (world x prediction time) whose coverage is within 90-98 %.
``--random-worlds SEED``: 4 worlds drawn at random (:func:`random_worlds`) in place of ``GAP_WORLDS``
(held-out checks: run it with several ``--seed`` / ``SEED`` values, not one).

``fitspeed``: ``partial_fit`` on 20 rally-like flights (world 0 of the model gap), CPU and wall time
per flight, in fresh interpreters, this tree and each ``--against`` tree (e.g. ``/work/main``,
on its own ``PYTHONPATH``) taking turns for ``--rounds`` rounds (a slow spell of the shared
machine hits both alike); the first flight (compilation) is not timed.

``robust``: every method on the same flights with and without the outliers: median error, how far the
outliers move the median (issue 15: within ±1 mm) and each prediction (the median of the per-prediction
change: the outliers' own effect; on 30 flights the median also moves when one flight near it changes),
and the number of predictions that are None once the method has answered; the largest per-prediction change
shows an outlier that got through on one flight (the median change does not). The noise floor: the same
flights with the outliers' samples given a fresh draw of the 1 mm noise instead (:func:`fresh_noise`),
how far that moves the median: a method that loses no more than the outlier samples' own information
moves about as much (a noisy estimator, e.g. the EMA's velocity from two frames, moves by the weight of
one frame's noise). ``--robust-seeds 0 1 2 ...``: the part for each seed, then every cell's median over all
the seeds' flights pooled, with and without the outliers and with the fresh noise: the 1 mm criterion above
the noise floor of 30 flights.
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


def run(balls: int = 60, seed: int = 0, rates=(60.0, 100.0, 150.0), serves: str = "nominal"):
    pitcher = Pitcher.named(serves)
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


GAP_WORLDS = ((1.1, 0.9, 1.1, 1.2), (0.9, 1.1, 0.9, 0.8), (1.1, 1.1, 0.9, 1.2), (0.9, 0.9, 1.1, 0.8))
"""Factors of the true (C_D, C_M, e, mu) over the prior's, per world (e capped at 0.98)."""


def random_worlds(seed: int, n: int = 4):
    """``n`` worlds like :data:`GAP_WORLDS` with factors drawn uniformly (``numpy.random.default_rng(seed)``):
    C_D, C_M and e within ±12 %, mu within ±22 % (held-out worlds: nothing was tuned on them)."""
    rng = np.random.default_rng(seed)
    return [tuple(np.r_[rng.uniform(0.88, 1.12, 3), rng.uniform(0.78, 1.22)]) for _ in range(n)]


def _true_ball(factors):
    cd, cm, e, mu = factors
    return replace(DEFAULT_BALL, drag_coefficient=DEFAULT_BALL.drag_coefficient * cd,
                   magnus_coefficient=DEFAULT_BALL.magnus_coefficient * cm,
                   table_restitution=min(DEFAULT_BALL.table_restitution * e, 0.98),
                   table_friction=DEFAULT_BALL.table_friction * mu)


def _when(fs, i):
    """Decision times (s) of flight i: 200 and 50 ms before the crossing, 40 ms after the bounce."""
    return {"200 ms before": fs.t_cross[i] - 0.2, "50 ms before": fs.t_cross[i] - 0.05,
            "40 ms after bounce": min(fs.t_bounce[i] + 0.04, fs.t_cross[i] - 0.005)}


def _score(pred, fs):
    """Per decision time: rows (err_y, err_z, err_t, d2, t/t_sd) of predictor ``pred`` on flights ``fs``."""
    out, t_spent, calls = {}, 0.0, 0
    for i in range(len(fs)):
        pred.hit_x = fs.hit_x[i]
        for name, tn in _when(fs, i).items():
            m = fs.t[i] <= tn
            t0 = time.perf_counter()
            hp = pred.predict(fs.t[i][m], fs.p[i][m], tn) if m.sum() >= 3 else None
            t_spent, calls = t_spent + time.perf_counter() - t0, calls + 1
            if hp is None:
                out.setdefault(name, []).append([np.nan] * 5)
                continue
            e = hp.p_hit[1:] - fs.p_cross[i, 1:]
            cov = hp.cov[1:, 1:]
            d2 = float(e @ np.linalg.solve(cov, e)) if np.isfinite(cov).all() and np.linalg.det(cov) > 0 else np.nan
            out.setdefault(name, []).append([e[0], e[1], hp.t_hit - fs.t_cross[i], d2,
                                             (hp.t_hit - fs.t_cross[i]) / hp.t_sd])
    return {k: np.array(v) for k, v in out.items()}, t_spent / max(calls, 1)


def _gap_row(world, name, when, e):
    good = np.isfinite(e[:, 0])
    g = e[good]
    err = np.hypot(g[:, 0], g[:, 1]) * 1000
    cover = np.mean(g[np.isfinite(g[:, 3]), 3] <= 5.991) * 100
    t_cover = np.mean(np.abs(g[np.isfinite(g[:, 4]), 4]) <= 1.96) * 100
    print(f"{world:>5} {name:<22} {when:<19} {good.mean() * 100:4.0f}% {np.median(err):8.1f}mm "
          f"{np.percentile(err, 90):6.1f}mm {np.median(g[:, 1]) * 1000:+7.1f}mm {np.median(g[:, 2]) * 1000:+7.1f}ms "
          f"{np.median(np.abs(g[:, 2])) * 1000:7.1f}ms {cover:6.0f}% {t_cover:6.0f}%")
    return np.median(err), cover


def model_gap(train: int = 20, test: int = 160, seed: int = 0, worlds=GAP_WORLDS):
    print(f"model gap: {len(worlds)} worlds, partial_fit on {train} flights, scored on {test} others")
    print(f"{'world':>5} {'predictor':<22} {'prediction made':<19} {'valid':>5} {'median':>10} {'p90':>8} "
          f"{'bias z':>9} {'bias t':>9} {'|t| med':>9} {'cov95':>7} {'t cov':>7}")
    ratios, fits_ms, pred_ms, pooled, covered = [], [], [], {}, []
    for w, factors in enumerate(worlds):
        true = _true_ball(factors)
        fs_train = B.incoming_flights(train, true, seed=seed + 100 * w)
        fs_test = B.incoming_flights(test, true, seed=seed + 100 * w + 1)
        learned = B.DragAwarePredictor()
        for i in range(train):
            learned.hit_x = fs_train.hit_x[i]
            t0 = time.perf_counter()
            learned.partial_fit(fs_train.t[i], fs_train.p[i])
            fits_ms.append((time.perf_counter() - t0) * 1000)
        oracle = B.DragAwarePredictor(params=true)
        oracle.param_sd = {k: 0.0 for k in oracle.param_sd}
        medians = {}
        for name, pred in (("cold (prior)", B.DragAwarePredictor()), (f"after {train} flights", learned),
                           ("oracle (true params)", oracle)):
            scores, sec = _score(pred, fs_test)
            pred_ms.append(sec * 1000)
            for when, e in scores.items():
                medians[(name, when)], cover = _gap_row(w, name, when, e)
                if name.startswith("after"):
                    covered.append(cover)
                pooled.setdefault((name.split(" (")[0], when), []).append(e)
            if name.startswith("after"):
                planes = _by_plane(fs_test, [np.hypot(e[:, 0], e[:, 1]) * 1000 for e in scores.values()])
        for when in scores:
            ratios.append(medians[(f"after {train} flights", when)] / medians[("oracle (true params)", when)])
        f, sd = learned.fit_, learned.fit_.sd
        print(f"      true C_D {true.drag_coefficient:.3f} C_M {true.magnus_coefficient:.3f} "
              f"e {true.table_restitution:.3f} mu {true.table_friction:.3f}; fitted "
              f"{f.params.drag_coefficient:.3f}±{sd['drag_coefficient']:.3f} "
              f"{f.params.magnus_coefficient:.3f}±{sd['magnus_coefficient']:.3f} "
              f"{f.params.table_restitution:.3f}±{sd['table_restitution']:.3f} "
              f"{f.params.table_friction:.3f}±{sd['table_friction']:.3f}; tangential ratio "
              f"{f.tangential_ratio:.3f}")
        print("      calibration (y, z, time factor) per phase and (phase, lead or since-bounce bin):",
              learned.calibration.summary())
        print("      learned, by hitting plane, median error (mm; 200 / 50 ms before, 40 ms after the bounce):", planes)
    print(f"learned / oracle median error: {np.round(ratios, 2)} (max {max(ratios):.2f}; target ≤ 1.2)")
    covered = np.array(covered)
    print(f"learned coverage of the 95 % ellipse per cell (world x prediction time): {np.round(covered, 1)}; "
          f"{np.sum((covered >= 90) & (covered <= 98))} of {len(covered)} within 90-98 %")
    print("pooled over the worlds:")
    for (name, when), es in pooled.items():
        _gap_row("all", name, when, np.vstack(es))
    print(f"speed (rough, shared machine): prediction {np.median(pred_ms):.1f} ms median over predictors, "
          f"partial_fit {np.median(fits_ms):.1f} ms median, {max(fits_ms):.1f} ms max")


def robust(flights: int = 30, seed: int = 0, world=None):
    """Every method with and without 5 % of 20 mm outliers on the same rally-like flights (flown by the prior
    ball, or by ``world``'s factors of :data:`GAP_WORLDS` form); the drag-aware errors by where the plane
    lies; bounce detection on flights that also bounce on the server's half (:func:`own_half_bounces`)."""
    true = DEFAULT_BALL if world is None else _true_ball(world)
    print("robustness: the same flights with / without 5 % of 20 mm outliers ("
          + ("prior ball, truth = prior)" if world is None else f"physics factors (C_D, C_M, e, mu) {np.round(world, 3)})"))
    sets = {"outliers": B.incoming_flights(flights, true, seed=seed + 7),
            "clean": B.incoming_flights(flights, true, seed=seed + 7, outlier_rate=0.0)}
    sets["fresh noise"] = fresh_noise(sets["clean"], sets["outliers"].outlier, true, flights, seed + 7)
    calib = Pitcher().serve(30, seed=seed + 1000).fly(1.0, dt=2e-3)
    makers = {"two-phase": lambda: B.TwoPhasePredictor().fit(calib.bounces["v_in"], calib.bounces["v_out"]),
              "Alg. 1 + EMA": B.PlanePredictor, "drag-aware": B.DragAwarePredictor}
    over, floor_over, out = 0, 0, {}
    for name, make in makers.items():
        line, errs = f"  {name:<14}", {}
        out[name] = errs
        for label, fs in sets.items():
            scores, _ = _score(make(), fs)
            errs[label] = [np.hypot(e[:, 0], e[:, 1]) * 1000 for e in scores.values()]
            if name == "drag-aware" and label == "outliers":
                planes = _by_plane(fs, errs[label])
            if label != "fresh noise":
                line += f" {label}: " + " / ".join(f"{np.nanmedian(m):5.1f}" for m in errs[label]) + " mm"
        moved = [np.nanmedian(np.abs(a - b)) for a, b in zip(errs["outliers"], errs["clean"])]
        worst, worst_floor = ([np.nanmax(np.abs(a - b), initial=0.0) for a, b in zip(errs[label], errs["clean"])]
                              for label in ("outliers", "fresh noise"))
        shift, floor = ([np.nanmedian(a) - np.nanmedian(b) for a, b in zip(errs[label], errs["clean"])]
                        for label in ("outliers", "fresh noise"))
        over += sum(abs(m) > 1.0 for m in shift)
        floor_over += sum(abs(m) > 1.0 for m in floor)
        blind = _blind_count(make(), sets["outliers"])
        print(line + "   median moved " + " / ".join(f"{m:+4.1f}" for m in shift)
              + " mm (target within ±1; fresh noise instead: " + " / ".join(f"{m:+4.1f}" for m in floor)
              + ")   per-prediction |change| median " + " / ".join(f"{m:4.1f}" for m in moved)
              + " max " + " / ".join(f"{m:5.1f}" for m in worst) + " (fresh noise " + " / ".join(f"{m:5.1f}" for m in worst_floor)
              + f") mm   None after answering (10 flights, every sample): {blind}")
    print(f"  cells (method x time) whose median the outliers move by more than 1 mm: {over} of {3 * len(makers)} "
          f"(fresh noise at the outliers' samples instead: {floor_over})")
    print("  (median error 200 ms before / 50 ms before / 40 ms after the bounce; the change of the median on\n"
          f"  {flights} flights also moves with the errors' spread, the per-prediction change is the outliers' own effect)")
    print("  drag-aware (cold) with outliers by hitting plane, median error (mm; same three times) and None: " + planes)
    own_half_bounces(true, seed=seed)
    return out


def robust_pooled(flights: int = 30, seeds=(0, 1, 2), world=None):
    """:func:`robust` for each of ``seeds`` and then the cells' medians over all of their flights together
    (``flights`` per seed): on 30 flights a cell's median moves by about 1 mm with a fresh draw of the noise at
    the outliers' samples alone, on the pooled flights the outliers' own effect shows above that floor."""
    runs = [robust(flights, seed=seed, world=world) for seed in seeds]
    print(f"pooled over seeds {', '.join(map(str, seeds))} ({flights * len(seeds)} flights; 200 ms before / 50 ms "
          "before / 40 ms after the bounce):")
    over = floor_over = 0
    for name in runs[0]:
        errs = {label: [np.concatenate([r[name][label][j] for r in runs]) for j in range(3)]
                for label in runs[0][name]}
        shift, floor = ([np.nanmedian(a) - np.nanmedian(b) for a, b in zip(errs[label], errs["clean"])]
                        for label in ("outliers", "fresh noise"))
        over += sum(abs(m) > 1.0 for m in shift)
        floor_over += sum(abs(m) > 1.0 for m in floor)
        change = [np.abs(a - b) for a, b in zip(errs["outliers"], errs["clean"])]
        print(f"  {name:<14} clean " + " / ".join(f"{np.nanmedian(m):5.1f}" for m in errs["clean"])
              + " mm   median moved " + " / ".join(f"{m:+4.2f}" for m in shift)
              + " mm (fresh noise instead: " + " / ".join(f"{m:+4.2f}" for m in floor)
              + ")   per-prediction |change| mean " + " / ".join(f"{np.nanmean(m):4.2f}" for m in change)
              + ", 99th percentile " + " / ".join(f"{np.nanpercentile(m, 99):5.1f}" for m in change)
              + ", max " + " / ".join(f"{np.nanmax(m, initial=0.0):5.1f}" for m in change) + " mm")
    print(f"  pooled cells whose median the outliers move by more than 1 mm: {over} of {3 * len(runs[0])} "
          f"(fresh noise instead: {floor_over})")


def fresh_noise(clean, mask, params, flights: int, seed: int, noise: float = 0.001):
    """``clean`` (:class:`playback.ball.IncomingFlights` without outliers, drawn with ``seed``) with the samples of
    ``mask`` (per flight, (K_i,) bool: the outliers' samples) given a fresh draw of the ``noise`` (m) about the
    truth (the same flights drawn without noise) instead of their own: the outlier samples' information lost
    and replaced by noise of the same size, the noise floor of the robust part."""
    truth = B.incoming_flights(flights, params, seed=seed, outlier_rate=0.0, noise=0.0)
    rng = np.random.default_rng(seed + 1)
    p = [np.where(m[:, None], q + rng.normal(0.0, noise, q.shape), c) for c, q, m in zip(clean.p, truth.p, mask)]
    return replace(clean, p=p)


def _by_plane(fs, errs):
    """Median errors (mm) and None counts of ``errs`` (per decision time, (N,)) for planes over the table
    (x >= 0) and behind it, with the planes' x range and the bounce-to-crossing times (one line)."""
    out = []
    for label, m in (("over the table", fs.hit_x >= 0), ("behind the end line", fs.hit_x < 0)):
        if not m.any():
            continue
        dt = (fs.t_cross - fs.t_bounce)[m] * 1000
        out.append(f"{label} ({m.sum()} flights, x {fs.hit_x[m].min():+.2f}..{fs.hit_x[m].max():+.2f} m, "
                   f"{dt.min():.0f}-{dt.max():.0f} ms after the bounce): "
                   + " / ".join(f"{np.nanmedian(e[m]):.1f}" for e in errs)
                   + f", None {sum(int(np.isnan(e[m]).sum()) for e in errs)}")
    return "; ".join(out)


def own_half_bounces(params=DEFAULT_BALL, n: int = 1000, seed: int = 0):
    """Bounce detection (:func:`playback.ball.detect_bounce`) on serves that bounce on the server's half and
    then on the receiver's (launched 0.2-0.35 m above the server's end, 2.6-4.2 m/s, 8-20 degrees down,
    topspin or backspin), observed at 179 Hz with 1 mm noise and 5 % outliers of 20 mm: how often the
    detected bounce (the one nearest the observation before the index, the lowest) is the receiver's, the
    server's, another, or none."""
    rng = np.random.default_rng(seed + 11)
    x0 = np.stack([rng.uniform(2.9, 3.1, n), rng.uniform(-0.5, 0.5, n), rng.uniform(0.2, 0.35, n)], axis=1)
    speed, down = rng.uniform(2.6, 4.2, n), np.radians(rng.uniform(8, 20, n))
    v0 = np.stack([-speed * np.cos(down), rng.normal(0, 0.2, n), -speed * np.sin(down)], axis=1)
    w0 = B.topspin_vector(v0, rng.normal(0, 150, n), rng.normal(0, 30, n))
    fl = B.fly(x0, v0, w0, 1.2, dt=2e-3, params=params)
    ball, tb, xb = fl.bounces["ball"], fl.bounces["t"], fl.bounces["p"][:, 0]
    counts, late = {"receiver's": 0, "server's": 0, "other": 0, "none": 0}, 0.0
    for i in range(n):
        mine = np.argsort(tb[ball == i])
        t_i, x_i = tb[ball == i][mine], xb[ball == i][mine]
        if len(t_i) < 2 or x_i[0] <= B.NET_X or x_i[1] >= B.NET_X:
            continue                        # not a serve: server's half, then receiver's
        t_obs = np.arange(rng.uniform(0, 1 / 179), t_i[1] + 0.1, 1 / 179)
        p = fl.state_at(t_obs)[0][i] + rng.normal(0, 1e-3, (len(t_obs), 3))
        out = rng.random(len(t_obs)) < 0.05
        d = rng.normal(size=(len(t_obs), 3))
        p[out] += 0.02 * d[out] / np.linalg.norm(d[out], axis=1, keepdims=True)
        k = B.detect_bounce(t_obs, p)
        if k is None:
            key = "none"
        else:                               # the bounce nearest the lowest observation (k - 1)
            j = int(np.argmin(np.abs(t_i - t_obs[k - 1])))
            key = {0: "server's", 1: "receiver's"}.get(j, "other")
            late = max(late, abs(t_i[j] - t_obs[k - 1]) * 179)
        counts[key] += 1
    print(f"  bounce detection on {sum(counts.values())} serves that bounce on the server's half first: "
          + ", ".join(f"{k} {v}" for k, v in counts.items())
          + f" (the bounce nearest the lowest observation; at most {late:.1f} samples from it)")


def _blind_count(pred, fs, flights: int = 10):
    """Predictions that are None at a sample after the method first answered (per flight, every sample
    to the crossing; the first ``flights`` flights)."""
    count = 0
    for i in range(min(flights, len(fs))):
        pred.hit_x = fs.hit_x[i]
        answered = False
        for k in range(3, int(np.sum(fs.t[i] < fs.t_cross[i]))):
            hp = pred.predict(fs.t[i][:k + 1], fs.p[i][:k + 1], fs.t[i][k])
            answered |= hp is not None
            count += answered and hp is None
    return count


_FITSPEED = """
import json, time, sys
import numpy as np
from playback import ball as B
from dataclasses import replace
d = B.DEFAULT_BALL
true = replace(d, drag_coefficient=d.drag_coefficient * 1.1, magnus_coefficient=d.magnus_coefficient * 0.9,
               table_restitution=min(d.table_restitution * 1.1, 0.98), table_friction=d.table_friction * 1.2)
fs = B.incoming_flights(21, true, seed=int(sys.argv[1]))
pred = B.DragAwarePredictor()
cpu, wall = [], []
for i in range(21):
    pred.hit_x = fs.hit_x[i]
    c, w = time.process_time(), time.perf_counter()
    pred.partial_fit(fs.t[i], fs.p[i])
    cpu.append(time.process_time() - c)
    wall.append(time.perf_counter() - w)
print(json.dumps({"cpu": cpu[1:], "wall": wall[1:]}))
"""


def fit_speed(against=(), rounds: int = 3, seed: int = 0):
    """``partial_fit`` time per flight, this tree against ``against`` trees (module docstring)."""
    import json
    import os
    import subprocess
    here = str(Path(__file__).resolve().parent.parent)
    trees = {"this tree": here, **{str(a): str(Path(a).resolve()) for a in against}}
    got = {name: {"cpu": [], "wall": []} for name in trees}
    for r in range(rounds):
        for name, root in trees.items():
            env = dict(os.environ, PYTHONPATH=root, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
            out = subprocess.run([sys.executable, "-c", _FITSPEED, str(seed)], env=env, cwd=root,
                                 capture_output=True, text=True, check=True)
            res = json.loads(out.stdout.strip().splitlines()[-1])
            for k in ("cpu", "wall"):
                got[name][k] += res[k]
    print(f"partial_fit per flight ({rounds} rounds x 20 flights; median, 90th percentile, ms):")
    base = np.median(got["this tree"]["cpu"])
    for name, g in got.items():
        cpu, wall = np.array(g["cpu"]) * 1000, np.array(g["wall"]) * 1000
        print(f"  {name:<20} CPU {np.median(cpu):6.1f} / {np.percentile(cpu, 90):6.1f}   wall "
              f"{np.median(wall):6.1f} / {np.percentile(wall, 90):6.1f}   CPU ratio to this tree "
              f"{np.median(cpu) / 1000 / base:5.2f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--balls", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--part", choices=("serves", "gap", "robust", "fitspeed", "all"), default="all")
    ap.add_argument("--worlds", type=int, default=len(GAP_WORLDS))
    ap.add_argument("--random-worlds", type=int, default=None, metavar="SEED",
                    help="gap: 4 worlds drawn from this seed (random_worlds) instead of GAP_WORLDS")
    ap.add_argument("--serves", choices=tuple(B.SERVE_DISTRIBUTIONS), default="nominal",
                    help="serve distribution of the serves part (rally: an amateur opponent's hits)")
    ap.add_argument("--train", type=int, default=20, help="flights partial_fit learns from, per world (gap)")
    ap.add_argument("--test", type=int, default=160, help="flights scored per world (gap)")
    ap.add_argument("--against", nargs="*", default=(), help="other source trees to time partial_fit against (fitspeed)")
    ap.add_argument("--rounds", type=int, default=3, help="turns of each tree (fitspeed)")
    ap.add_argument("--robust-world", type=int, default=None, metavar="K",
                    help="robust: fly the flights with GAP_WORLDS[K]'s physics (default: the prior's)")
    ap.add_argument("--robust-flights", type=int, default=30, help="flights of the robust part")
    ap.add_argument("--robust-seeds", type=int, nargs="+", default=None, metavar="SEED",
                    help="robust: run it for each of these seeds (in place of --seed) and pool their flights")
    args = ap.parse_args()
    if args.part in ("serves", "all"):
        run(args.balls, args.seed, serves=args.serves)
    if args.part in ("gap", "all"):
        worlds = GAP_WORLDS if args.random_worlds is None else random_worlds(args.random_worlds)
        model_gap(args.train, args.test, seed=args.seed, worlds=worlds[:args.worlds])
    if args.part in ("robust", "all"):
        world = None if args.robust_world is None else GAP_WORLDS[args.robust_world]
        if args.robust_seeds:
            robust_pooled(args.robust_flights, args.robust_seeds, world)
        else:
            robust(args.robust_flights, seed=args.seed, world=world)
    if args.part == "fitspeed":
        fit_speed(args.against, args.rounds, args.seed)


if __name__ == "__main__":
    main()
