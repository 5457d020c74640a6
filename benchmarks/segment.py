"""Benchmark: stopping detector and stroke segmentation (issue 5).

Printed:

1. Simulated 50-stroke sessions (default backhand, forehand, vigorous, with blackouts), on the
   fused trajectory (``mocap.fusion.fuse``; if fusion is not available the truth trajectory with
   added noise stands in, and the output says so): strokes found / split / merged / invented /
   missed, F1, boundary error (mean, max, share within ±60 ms of truth_strokes.csv), for the
   stopping detector and, side by side, a fixed speed threshold with hysteresis and the SHOE
   zero-velocity GLRT on the raw IMU (same hysteresis for all three).
2. Real data (``../shared/data``): BROAD per-sample static/dynamic agreement with the dataset's
   movement phases (sources poses, imu, and fused when available); Apple Watch IMU-only: stroke
   count and median interval between strokes against the ball robot's period, and against the
   recording's own rhythm (autocorrelation of the gyro magnitude, independent of the segmentation).
3. Speed: features + predict + segmentation samples/s on one core (≥ 2 M/s asked), fit time;
   the machine is shared, so absolute times are rough.

One configuration for every file (the module defaults); nothing is tuned per file.

Usage: ``python benchmarks/segment.py [--strokes 50] [--seeds 1] [--quick] [--figures DIR]``
"""
from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")                       # one core, before numpy is imported

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

from mocap.io import Recording  # noqa: E402
from mocap.sim import simulate_session  # noqa: E402
from mocap.base import Trajectory  # noqa: E402
from segment.baselines import ShoeDetector, ThresholdDetector  # noqa: E402
from segment.detector import StoppingDetector  # noqa: E402
from segment.features import speed_features, trajectory_from_poses  # noqa: E402
from segment.rhythm import signal_period  # noqa: E402
from segment.segmentation import (apply_hysteresis, inside_segments, score_segments, segment_features,  # noqa: E402
                                  segment_recording, segments_from_mask, MIN_REST, MIN_STROKE)

DATA = REPO.parent / "shared" / "data"
CONDITIONS = {
    "default": dict(),
    "forehand": dict(style="forehand"),
    "vigorous": dict(level="vigorous"),
    "blackouts": dict(occlusion=0.3),
}
NOISE = dict(v=0.02, w=0.02, w_bias=0.02, blackout_factor=3.0)
"""Stand-in for fusion errors (m/s, rad/s per axis) when mocap.fusion is unavailable."""


def noisy_truth(rec, seed: int = 0) -> Trajectory:
    """Truth trajectory with white velocity / angular-velocity noise and a gyro-like bias.

    Inside the recording's optical blackouts the noise is ``blackout_factor`` times larger.
    """
    truth = Trajectory.from_frame(rec.truth)
    rng = np.random.default_rng(seed)
    n = len(truth)
    scale = np.ones(n)
    for a, b in rec.session.get("simulation", {}).get("blackouts", []) or []:
        scale[(truth.t >= a) & (truth.t <= b)] = NOISE["blackout_factor"]
    v = truth.v + NOISE["v"] * scale[:, None] * rng.standard_normal((n, 3))
    w = truth.w + NOISE["w"] * scale[:, None] * rng.standard_normal((n, 3)) + NOISE["w_bias"] * rng.standard_normal(3)
    return Trajectory(truth.t, truth.p, truth.q, v, w)


def estimated_trajectories(rec) -> list:
    """[(trajectory, label)]: the fused trajectory, plus truth + noise if fusion is unavailable,
    fails or returns an implausible trajectory (99th-percentile speed above 30 m/s)."""
    try:
        from mocap.fusion import fuse
    except ImportError:
        return [(noisy_truth(rec), "truth+noise (mocap.fusion not available)")]
    try:
        traj = fuse(rec).trajectory
    except Exception as exc:  # noqa: BLE001 - report and fall back, do not hide
        return [(noisy_truth(rec), f"truth+noise (fuse failed: {type(exc).__name__}: {exc})")]
    p99 = float(np.percentile(traj.speed, 99))
    if p99 > 30.0:
        return [(traj, f"fused — IMPLAUSIBLE (99th-percentile speed {p99:.0f} m/s: fusion diverged)"),
                (noisy_truth(rec), "truth+noise (fused trajectory implausible)")]
    return [(traj, "fused")]


def baseline_segments(t, labels, signal):
    mask = apply_hysteresis(labels, t, MIN_REST, MIN_STROKE)
    return segments_from_mask(t, mask, signal)


def save_figures(folder: Path, name: str, det, X, traj, seg, truth) -> None:
    from segment.plots import plot_class_marginals, plot_speed_segments

    folder.mkdir(parents=True, exist_ok=True)
    plot_class_marginals(det, X).savefig(folder / f"marginals_{name}.png", dpi=90)
    t0 = float(truth["t_start"].iloc[0]) - 1.0
    plot_speed_segments(traj, seg, truth, window=(t0, t0 + 15.0)).savefig(folder / f"segments_{name}.png", dpi=90)


def fmt_row(name, s):
    return (f"  {name:<18} found {s['matched']:>3}/{s['n_true']:<3} split {s['split']:>2} merged {s['merged']:>2} "
            f"invented {s['invented']:>2} missed {s['missed']:>2}  F1 {s['f1']:.3f}  boundary err mean "
            f"{s['boundary_error_mean_ms']:6.1f} ms  max {s['boundary_error_max_ms']:6.1f} ms  "
            f"within ±60 ms {100 * s['boundaries_within_tol']:5.1f} %")


def simulated(n_strokes: int, seeds, figures: Path | None = None) -> list:
    rows = []
    print(f"== simulated {n_strokes}-stroke sessions (min_rest {MIN_REST} s, min_stroke {MIN_STROKE} s)")
    for name, kwargs in CONDITIONS.items():
        for seed in seeds:
            rec = simulate_session(n_strokes=n_strokes, seed=seed, **kwargs)
            imu_t = rec.imu["t"].to_numpy(dtype=float)
            shoe_lab = ShoeDetector().predict(rec.imu, rec.rig.gravity)
            gyro = np.linalg.norm(rec.imu[["gx", "gy", "gz"]].to_numpy(dtype=float), axis=1)
            shoe = score_segments(baseline_segments(imu_t, shoe_lab, gyro), rec.strokes)
            for traj, label in estimated_trajectories(rec):
                with warnings.catch_warnings(record=True) as caught:
                    warnings.simplefilter("always")
                    X = speed_features(traj, angular=True)
                    found = segment_features(traj.t, X)
                    seg, det = found.segments, found.detector
                ours = score_segments(seg, rec.strokes)
                thr = score_segments(baseline_segments(traj.t, ThresholdDetector().predict(X), X[:, 0]),
                                     rec.strokes)
                print(f"-- {name}, seed {seed}, trajectory: {label}"
                      + (f"; warnings: {'; '.join(str(w.message) for w in caught)}" if caught else ""))
                print(fmt_row("stopping detector", ours))
                print(fmt_row("speed threshold", thr))
                print(fmt_row("SHOE (IMU)", shoe))
                if "IMPLAUSIBLE" not in label:
                    rows.append((name, seed, ours, thr, shoe, label))
                    if figures is not None and seed == seeds[0]:
                        save_figures(figures, name, det, X, traj, seg, rec.strokes)
    fallback = sorted({f"{r[0]} seed {r[1]}" for r in rows if not r[5].startswith("fused")})
    if fallback:
        print(f"NOTE: truth+noise stood in for the fused trajectory in: {', '.join(fallback)}")
    print("summary over all simulated sessions (mean F1 / mean boundary error / worst boundary error / "
          "share within ±60 ms):")
    for k, method in ((2, "stopping detector"), (3, "speed threshold"), (4, "SHOE (IMU)")):
        f1 = np.mean([r[k]["f1"] for r in rows])
        mean = np.nanmean([r[k]["boundary_error_mean_ms"] for r in rows])
        worst = np.nanmax([r[k]["boundary_error_max_ms"] for r in rows])
        within = np.nanmean([r[k]["boundaries_within_tol"] for r in rows])
        print(f"  {method:<18} F1 {f1:.3f}  mean {mean:5.1f} ms  worst {worst:6.1f} ms  within {100 * within:5.1f} %")
    ok = all(r[2]["matched"] == r[2]["n_true"] == r[2]["n_detected"] and r[2]["boundaries_within_tol"] == 1.0
             for r in rows)
    print(f"target (every stroke, none split/merged/invented, all boundaries within ±60 ms): "
          f"{'MET' if ok else 'NOT MET'} for the stopping detector")
    return rows




def real_data() -> None:
    print("== real data (one configuration for all files)")
    if not DATA.is_dir():
        print("  ../shared/data not present: skipped")
        return
    for folder in sorted(DATA.glob("broad-*")):
        rec = Recording.load(folder)
        t = rec.imu["t"].to_numpy(dtype=float)
        truth = inside_segments(t, rec.strokes)
        for source in ("poses", "imu"):
            seg = segment_recording(rec, source).segments
            agree = float((inside_segments(t, seg) == truth).mean())
            print(f"  {folder.name:<28} source {source:<6} {len(seg):>3} segments for {len(rec.strokes)} phases; "
                  f"per-sample agreement {100 * agree:6.2f} % (target ≥ 97 %) {'ok' if agree >= 0.97 else 'BELOW'}")
        poses = trajectory_from_poses(rec.poses)
        thr = baseline_segments(poses.t, ThresholdDetector().predict(poses.speed), poses.speed)
        shoe_lab = ShoeDetector().predict(rec.imu, rec.rig.gravity)
        shoe = baseline_segments(t, shoe_lab, shoe_lab.astype(float))
        print(f"  {'':<28} baselines: speed threshold (poses) {len(thr):>3} segments, agreement "
              f"{100 * float((inside_segments(t, thr) == truth).mean()):6.2f} %; SHOE (imu) {len(shoe):>3} segments, "
              f"agreement {100 * float((inside_segments(t, shoe) == truth).mean()):6.2f} %")
        try:
            from mocap.fusion import fuse
            traj = fuse(rec).trajectory
            X = speed_features(traj, angular=True)
            seg = segment_features(traj.t, X).segments
            agree = float((inside_segments(t, seg) == truth).mean())
            print(f"  {folder.name:<28} source fused  {len(seg):>3} segments; agreement {100 * agree:6.2f} %")
        except ImportError:
            print(f"  {folder.name:<28} source fused: mocap.fusion not available")
        except Exception as exc:  # noqa: BLE001
            print(f"  {folder.name:<28} source fused: fuse failed ({type(exc).__name__}: {exc})")
    for folder in sorted(DATA.glob("applewatch-*")):
        if not (folder / "session.json").is_file():       # applewatch-sessions/ holds many recordings
            continue
        rec = Recording.load(folder)
        seg = segment_recording(rec, "imu").segments
        period = float(rec.session["play"]["ball_robot_period_s"])
        hits = seg["hit_time"].to_numpy(dtype=float)
        iv = np.diff(hits)
        med = float(np.median(iv)) if len(iv) else float("nan")
        span = float(hits[-1] - hits[0]) if len(hits) > 1 else 0.0
        err = med / period - 1.0
        print(f"  {folder.name:<34} {len(seg):>3} strokes in {rec.imu['t'].iloc[-1]:.1f} s "
              f"(active span {span:.1f} s → {span / period + 1:.0f} balls at the robot's period); median interval "
              f"{med:.3f} s vs period {period:.3f} s ({100 * err:+.1f} %, target ±5 %) "
              f"{'ok' if abs(err) <= 0.05 else 'OUTSIDE'}; interval IQR "
              f"{np.percentile(iv, 25):.3f}–{np.percentile(iv, 75):.3f} s")
        t = rec.imu["t"].to_numpy(dtype=float)
        lab = ShoeDetector().predict(rec.imu, rec.rig.gravity)
        gyro = np.linalg.norm(rec.imu[["gx", "gy", "gz"]].to_numpy(dtype=float), axis=1)
        shoe = baseline_segments(t, lab, gyro)
        siv = np.diff(shoe["hit_time"].to_numpy(dtype=float))
        print(f"  {'':<34} baseline SHOE: {len(shoe)} strokes, median interval "
              f"{np.median(siv) if len(siv) else float('nan'):.3f} s")
        own = signal_period(t, gyro)
        print(f"  {'':<34} the recording's own rhythm (autocorrelation of |gyro|, no segmentation): "
              f"{own:.3f} s; detector's median interval {100 * (med / own - 1):+.1f} % from it, the robot's "
              f"period {100 * (period / own - 1):+.1f} %")


def speed(n_target: int = 2_000_000) -> None:
    with threadpool_limits(limits=1):
        _speed(n_target)


def _speed(n_target: int) -> None:
    print("== speed (one thread / one core; the machine is shared, so times are rough)")
    rec = simulate_session(n_strokes=20, seed=1)
    base = Trajectory.from_frame(rec.truth)
    reps = int(np.ceil(n_target / len(base)))
    span = base.t[-1] - base.t[0] + (base.t[1] - base.t[0])
    t = np.concatenate([base.t + k * span for k in range(reps)])
    tile = lambda a: np.tile(a, (reps, 1))
    traj = Trajectory(t, tile(base.p), tile(base.q), tile(base.v), tile(base.w))
    n = len(traj)
    c0 = time.process_time()
    det = StoppingDetector().fit(speed_features(base, angular=True))
    t_fit = time.process_time() - c0
    best_cpu = best_wall = np.inf
    for _ in range(5):
        c0, w0 = time.process_time(), time.perf_counter()
        X = speed_features(traj, angular=True)
        seg = segment_features(traj.t, X, detector=det).segments
        best_cpu = min(best_cpu, time.process_time() - c0)
        best_wall = min(best_wall, time.perf_counter() - w0)
    c0 = time.process_time()
    StoppingDetector().fit(X)
    t_fit_all = time.process_time() - c0
    c0 = time.process_time()
    ThresholdDetector().predict(X)
    t_thr = time.process_time() - c0
    rate = n / best_cpu
    print(f"  features + predict + segmentation: {n} samples, best of 5: CPU {best_cpu:.3f} s = {rate / 1e6:.2f} M "
          f"samples/s (target ≥ 2 M/s) {'ok' if rate >= 2e6 else 'BELOW'}; wall {best_wall:.3f} s = "
          f"{n / best_wall / 1e6:.2f} M samples/s; {len(seg)} strokes")
    print(f"  unsupervised fit (EM), CPU: {len(base)} samples {t_fit:.3f} s; {n} samples {t_fit_all:.2f} s; "
          f"threshold-baseline predict {n / max(t_thr, 1e-9) / 1e6:.1f} M samples/s")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--strokes", type=int, default=50)
    parser.add_argument("--seeds", type=int, default=1, help="sessions per condition")
    parser.add_argument("--quick", action="store_true", help="10 strokes, no speed run")
    parser.add_argument("--figures", type=Path, default=None, metavar="DIR",
                        help="save the Fig. 7 / Fig. 8 plots of each condition as PNGs into DIR")
    args = parser.parse_args(argv)
    simulated(10 if args.quick else args.strokes, list(range(args.seeds)), args.figures)
    real_data()
    if not args.quick:
        speed()
    return 0


if __name__ == "__main__":
    sys.exit(main())
