"""Benchmark of the patterns stage (issue 6): leave-one-out on simulated 50-stroke sessions.

    python benchmarks/patterns.py [--seeds 0 1] [--folds 25] [--curve-folds 8] [--figures DIR]

Prints
1. held-out stroke from its pattern (knots refit to it): position / orientation RMSE with the PCA
   knot rule at 10 knots, and the RMSE-vs-number-of-knots curve for the rule and uniform knots;
2. generalisation: the stroke synthesised for a held-out stroke's hitting point against the mean
   stroke shifted there (RMSE over the stroke on the hit-aligned phase grid, and at the hit), for
   the hitting point alone and for the full hitting state (hit velocity and orientation, motion
   interval, initial and final poses); the same on a synthetic family whose shape depends on the
   hitting point;
3. retarget accuracy and continuity, 200 Hz export spacing and velocity agreement;
4. bad input handling; speed (rough: the machine is shared).
Strokes come from the simulator's truth trajectory cut at its truth strokes
(``segment.resample.resample_strokes``; hit = peak speed).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

# Single-threaded BLAS: on the shared machine threaded SVDs of these small matrices are 100x slower.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
# This file is named like the package it measures: drop its folder from the import path first.
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]
sys.path.insert(0, str(_HERE.parent))

import numpy as np  # noqa: E402

from mocap.base import rotations as quat  # noqa: E402
from mocap.sim import simulate_session  # noqa: E402
from mocap.base import Trajectory  # noqa: E402
from patterns.compaction import compact_strokes  # noqa: E402
from patterns.generalize import ExtrapolationWarning  # noqa: E402
from patterns.knots import pca_knots, uniform_knots_with_hit  # noqa: E402
from patterns.patternset import PatternSet, grid_times, learn  # noqa: E402
from patterns.pca import StrokePCA, align_strokes  # noqa: E402
from segment.resample import resample_strokes  # noqa: E402
from segment.strokes import StrokeSet  # noqa: E402
from tests.helpers.stroke_family import make_strokes  # noqa: E402

def session_strokes(seed: int, n_strokes: int = 50, style: str = "backhand") -> StrokeSet:
    rec = simulate_session(n_strokes=n_strokes, seed=seed, style=style)
    return resample_strokes(Trajectory.from_frame(rec.truth), rec.strokes, n=100)


def stroke_error(pattern, s: StrokeSet, j: int) -> tuple[float, float]:
    """Position RMSE (m) and orientation RMSE (deg) of a pattern against stroke j's samples."""
    tr = pattern.evaluate(s.times[j] - s.times[j, 0])
    pos = np.sqrt(np.mean(np.sum((tr.p - s.records[j, :, :3]) ** 2, axis=1)))
    ang = np.rad2deg(np.sqrt(np.mean(quat.angle_between(tr.q, s.quaternions[j]) ** 2)))
    return float(pos), float(ang)


def phase_error(pattern, truth: np.ndarray, h: int) -> tuple[float, float]:
    """Position RMSE over the phase grid and error at the hit (m) of a pattern vs aligned truth (n, 3)."""
    n = len(truth)
    t = np.r_[np.linspace(0, pattern.hit_time, h + 1), np.linspace(pattern.hit_time, pattern.duration, n - h)[1:]]
    e = pattern.evaluate(t).p - truth
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1)))), float(np.linalg.norm(e[h]))


def knot_curve(s: StrokeSet, folds, counts) -> dict:
    """Held-out position / orientation RMSE per knot count for the PCA rule and uniform knots."""
    out = {"pca rule": np.zeros((len(counts), 2)), "uniform": np.zeros((len(counts), 2))}
    for j in folds:
        train = s.subset([i for i in range(len(s)) if i != j])
        a = align_strokes(train)
        pca = StrokePCA(0.999).fit(a)
        comp = compact_strokes(a.times, a.features)
        durations = np.column_stack([a.pre_durations, a.post_durations])
        times = grid_times(a.hit_index, a.features.shape[1], *durations.mean(axis=0))
        for c, nk in enumerate(counts):
            rules = {"pca rule": pca_knots(pca, times, a.hit_index, nk, candidates=comp.union),
                     "uniform": uniform_knots_with_hit(a.features.shape[1], nk, a.hit_index)}
            for name, knots in rules.items():
                ps = PatternSet(pca, a.hit_index, a.q_ref, knots, [], train.segment_ids, a.hit_positions, durations,
                                a.rates[:, a.hit_index, :3])
                out[name][c] += stroke_error(ps.fit_stroke(s, j), s, j)
    return {k: v / len(folds) for k, v in out.items()}


def even_folds(n: int, folds: int) -> range:
    """At most ``folds`` held-out stroke indices evenly spaced over ``n`` strokes."""
    return range(0, n, max(1, n // max(1, folds)))[:folds]


def loo_models(s: StrokeSet, folds) -> dict:
    """Leave-one-out PatternSets (10 knots) and the mean learn time per fold (s)."""
    models, t = {}, 0.0
    for j in folds:
        t0 = time.perf_counter()
        models[j] = learn(s.subset([i for i in range(len(s)) if i != j]), n_knots=10)
        t += time.perf_counter() - t0
    return {"models": models, "seconds": t / max(len(models), 1)}


def generalisation(s: StrokeSet, models: dict, full_state: bool) -> dict:
    """Mean (phase RMSE, hit error) per method over held-out strokes."""
    methods = ("lwr+condition", "lwr", "condition", "ridge")
    res = {m: [] for m in methods + ("mean stroke shifted",)}
    for j, ps in models.items():
        a = align_strokes(s.subset([j]), n_points=ps.n_points, q_ref=ps.q_ref, hit_index=ps.hit_index)
        h = ps.hit_index
        truth, q = a.features[0, :, :3], a.quaternions[0]
        kw = {}
        if full_state:
            kw = dict(hit_velocity=a.rates[0, h, :3], hit_quaternion=q[h], start_pose=(truth[0], q[0]),
                      end_pose=(truth[-1], q[-1]), hit_time=a.pre_durations[0],
                      duration=a.pre_durations[0] + a.post_durations[0])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ExtrapolationWarning)
            for m in methods:
                res[m].append(phase_error(ps.synthesize(truth[h], method=m, **kw), truth, h))
        res["mean stroke shifted"].append(phase_error(ps.mean_pattern(shift_to=truth[h]), truth, h))
    return {m: np.mean(v, axis=0) for m, v in res.items()}


def print_generalisation(title: str, res: dict) -> None:
    base = res["mean stroke shifted"][0]
    print(f"  {title}")
    print(f"    {'method':22s} {'RMSE (mm)':>10s} {'at hit (mm)':>12s} {'vs shifted mean':>16s}")
    for m, (rmse, hit) in res.items():
        print(f"    {m:22s} {1e3 * rmse:10.2f} {1e3 * hit:12.4f} {base / rmse:15.2f}x")


def held_out_from_patterns(seeds, folds: int, curve_folds: int, figures: Path | None) -> dict:
    """Section 1: held-out strokes from their patterns, and the RMSE-vs-knots curve; the sessions."""
    print("== 1. held-out stroke from its pattern (knots refit to it), 10 knots ==")
    counts = [4, 5, 6, 7, 8, 10, 12, 14]
    sessions = {}
    for seed in seeds:
        s = session_strokes(seed)
        k = len(s)
        loo = loo_models(s, even_folds(k, folds))
        sessions[seed] = (s, loo)
        e = np.array([stroke_error(ps.fit_stroke(s, j), s, j) for j, ps in loo["models"].items()])
        ps = next(iter(loo["models"].values()))
        print(f"  session seed {seed}: {k} strokes, LOO over {len(e)}: position RMSE mean {1e3 * e[:, 0].mean():.3f} mm"
              f" (max {1e3 * e[:, 0].max():.3f}; target <= 3), orientation RMSE mean {e[:, 1].mean():.4f} deg "
              f"(max {e[:, 1].max():.4f}; target <= 1.5); learn {loo['seconds']:.2f} s per fold")
        print(f"    PCA {ps.pca.n_components_} modes ({100 * ps.info['explained_variance_kept']:.2f}%), compaction keeps "
              f"{100 * ps.info['compaction_ratio']:.1f}% of the points, knots at grid {ps.knot_indices.tolist()} "
              f"(hit {ps.hit_index})")

        print(f"  RMSE vs number of knots (seed {seed}, {curve_folds} held-out strokes):")
        curve = knot_curve(s, range(0, k, max(1, k // curve_folds))[:curve_folds], counts)
        print(f"    {'knots':>5s} {'rule pos (mm)':>14s} {'uniform pos (mm)':>17s} {'rule ori (deg)':>15s} "
              f"{'uniform ori (deg)':>18s} {'ratio':>6s}")
        for c, nk in enumerate(counts):
            r, u = curve["pca rule"][c], curve["uniform"][c]
            print(f"    {nk:5d} {1e3 * r[0]:14.3f} {1e3 * u[0]:17.3f} {r[1]:15.4f} {u[1]:18.4f} {u[0] / r[0]:5.1f}x")
        if figures and seed == seeds[0]:
            save_figures(figures, s, counts, curve)
    return sessions


def save_figures(folder: Path, s: StrokeSet, counts, curve: dict) -> None:
    """The knot curve, strokes vs patterns and explained variance as PNGs (matplotlib only here)."""
    from patterns.plots import plot_explained_variance, plot_knot_curve, plot_strokes_vs_patterns

    folder.mkdir(parents=True, exist_ok=True)
    plot_knot_curve(np.array(counts), {n: 1e3 * v[:, 0] for n, v in curve.items()}, 3.0).savefig(
        folder / "knot_curve.png", dpi=110)
    full = learn(s, n_knots=10)
    plot_strokes_vs_patterns(s, full).savefig(folder / "strokes_vs_patterns.png", dpi=110)
    plot_explained_variance(full).savefig(folder / "explained_variance.png", dpi=110)


def generalisation_section(seeds, folds: int, sessions: dict) -> None:
    """Section 2: synthesised strokes for held-out hitting points against the shifted mean stroke."""
    print("\n== 2. generalisation to a held-out stroke's hitting point (phase-grid RMSE) ==")
    print("  targets: <= 15 mm, <= 5 mm at the hit, >= 2x better than the shifted mean")
    forehand = session_strokes(seeds[0], style="forehand")
    sessions_g = [(f"backhand session seed {seed}", *sessions[seed]) for seed in seeds]
    sessions_g.append((f"forehand session seed {seeds[0]}", forehand,
                       loo_models(forehand, even_folds(len(forehand), folds))))
    for name, s, loo in sessions_g:
        print(f"  simulated {name} ({len(loo['models'])} held-out strokes)")
        print_generalisation("hitting position only", generalisation(s, loo["models"], full_state=False))
        if s is sessions[seeds[0]][0]:
            print_generalisation("full hitting state (position, orientation, velocity, motion interval, "
                                 "initial/final poses)", generalisation(s, loo["models"], full_state=True))
    fam = make_strokes(50, seed=0, n=100)
    print("  synthetic family whose shape depends on the hitting point (tests/helpers/stroke_family.py):")
    print_generalisation("hitting position only", generalisation(fam, loo_models(fam, range(0, 50, 2))["models"],
                                                                 full_state=False))


def retarget_section(ps: PatternSet) -> None:
    """Section 3: random retargets hit exactly and stay C2; the 200 Hz export."""
    print("\n== 3. retarget, export ==")
    rng = np.random.default_rng(0)
    worst_p = worst_q = worst_jump = 0.0
    for i in range(200):
        pat = ps.patterns[i % len(ps)]
        p_h, q_h = pat.pose("hit")
        tp = p_h + rng.uniform(-0.1, 0.1, 3)
        tq = quat.multiply(quat.exp(rng.uniform(-0.3, 0.3, 3)), q_h)
        ht = pat.hit_time * rng.uniform(0.7, 1.4)
        dur = ht + (pat.duration - pat.hit_time) * rng.uniform(0.7, 1.4)
        new = pat.retarget(hit_pose=(tp, tq), hit_time=ht, duration=dur)
        at = new.evaluate([ht])
        worst_p = max(worst_p, float(np.linalg.norm(at.p[0] - tp)))
        worst_q = max(worst_q, float(np.rad2deg(quat.angle_between(at.q[0], tq))))
        tk = new.knot_times[1:-1]
        for order in (1, 2):
            jump = np.abs(new.derivative(tk + 1e-9, order) - new.derivative(tk - 1e-9, order)).max()
            worst_jump = max(worst_jump, jump / np.abs(new.derivative(np.linspace(0, dur, 400), order)).max())
    print(f"  200 random retargets (±10 cm, ±17°, timing ×0.7–1.4): worst hit error {1e3 * worst_p:.2e} mm, "
          f"{worst_q:.2e} deg (target 0.1 mm / 0.1 deg); largest relative jump of velocity/acceleration at a knot "
          f"{worst_jump:.1e}")
    tr = ps.patterns[0].sample(200.0)
    dt = np.diff(tr.t)
    v_num = np.gradient(tr.p, tr.t, axis=0)
    print(f"  200 Hz export: spacing {dt.min() * 1e3:.9f}–{dt.max() * 1e3:.9f} ms; velocity vs differentiated "
          f"position: max {np.abs(v_num[2:-2] - tr.v[2:-2]).max():.4f} m/s of peak {np.abs(tr.v).max():.2f} m/s "
          "(central differences at 5 ms)")


def bad_input_section(s: StrokeSet, ps: PatternSet) -> None:
    """Section 4: what learn and synthesize refuse or warn about."""
    print("\n== 4. bad input ==")
    cases = {
        "fewer strokes than modes": lambda: learn(s.subset(range(5)), n_components=8),
        "two strokes": lambda: learn(s.subset([0, 1])),
        "unequal lengths (list of StrokeSets)": lambda: align_strokes([s.subset([0]), s.subset([1])]),
        "NaN in a stroke": lambda: learn(_with_nan(s)),
    }
    for name, fn in cases.items():
        try:
            fn()
            print(f"  {name}: NOT REFUSED")
        except Exception as exc:  # noqa: BLE001 - we print what happened
            print(f"  {name}: {type(exc).__name__}: {exc}")
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        ps.synthesize(ps.hit_positions.mean(axis=0) + [0.0, 0.4, 0.0])
    print(f"  far-out hitting point: {w[0].category.__name__}: {w[0].message}" if w else "  far-out: NO WARNING")


def speed_section(s: StrokeSet, ps: PatternSet) -> None:
    """Section 5: learn, sample and synthesise times (rough: the machine is shared)."""
    print("\n== 5. speed (rough: shared machine) ==")
    t0 = time.perf_counter()
    learn(s, n_knots=10, candidates="compacted")
    t1 = time.perf_counter()
    learn(s, n_knots=10, candidates="all")
    t2 = time.perf_counter()
    print(f"  learn 50 strokes: {t1 - t0:.2f} s with compacted knot candidates, {t2 - t1:.2f} s with all grid points "
          f"(ratio {(t2 - t1) / (t1 - t0):.2f}x)")
    t0 = time.perf_counter()
    for _ in range(20):
        ps.patterns[0].sample(200.0)
    t1 = time.perf_counter()
    for _ in range(20):
        ps.synthesize(ps.hit_positions[3])
    t2 = time.perf_counter()
    print(f"  sample one pattern at 200 Hz: {1e3 * (t1 - t0) / 20:.2f} ms; synthesise one stroke: "
          f"{1e3 * (t2 - t1) / 20:.2f} ms")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--folds", type=int, default=25,
                    help="held-out strokes per session, evenly spaced (50 = full leave-one-out; default 25 keeps "
                         "the run near 3 min on the shared machine)")
    ap.add_argument("--curve-folds", type=int, default=8, help="held-out strokes for the knot curve")
    ap.add_argument("--figures", type=Path, default=None, help="write PNG figures here")
    args = ap.parse_args(argv)
    t_all = time.perf_counter()
    sessions = held_out_from_patterns(args.seeds, args.folds, args.curve_folds, args.figures)
    generalisation_section(args.seeds, args.folds, sessions)
    s = sessions[args.seeds[0]][0]
    ps = learn(s, n_knots=10)
    retarget_section(ps)
    bad_input_section(s, ps)
    speed_section(s, ps)
    print(f"\ntotal {time.perf_counter() - t_all:.0f} s")
    return 0


def _with_nan(s: StrokeSet) -> StrokeSet:
    """A copy of s with one NaN position."""
    bad = s.subset(range(len(s)))
    bad.records[7, 20, 2] = np.nan
    return bad


if __name__ == "__main__":
    sys.exit(main())
