"""Rally benchmark: hit / return / placement rates, prediction error at the last re-plan, speed.

Run: ``python benchmarks/rally.py [--balls 40] [--seed 0] [--target X,Y] [--patterns FILE]``; ``--against DIR`` plays the
same rally with this tree's packages and with those of another checkout (e.g. ``/work/main``) in
alternating child processes (``--rounds``, best of each) and prints their real-time factors side by
side (by CPU, as ratios; also with the pitcher's serve aiming, which ``Rally.play`` draws before its
clock starts), the CPU per ball by phase, and whether the rally tables agree. Nominal serves from
:class:`playback.ball.Pitcher` (distribution printed), patterns learned from data/sample, the
simulated stereo tracker at 150 Hz, the drag-aware predictor, replay on the humanoid arm, contact
in pybullet at 2 kHz. Targets (issue 9): hit >= 95 %, returned >= 90 %, within 30 cm of the target
>= 80 %, hitting-point prediction <= 10 mm and <= 10 ms; >= 20x real time by CPU (issue 18). Speed
figures are rough (shared machine): the real-time factor is simulated ball time (serve to the
return's landing) over compute time, measured in the same run, by the wall clock and by this
process's CPU time (fairer when other jobs share the cores); the split by phase is CPU time.
"""
from __future__ import annotations

import sys
from pathlib import Path

# run as a script, this folder is first on sys.path and its benchmarks/<stage>.py files would shadow
# the stage packages of the same name (patterns, playback, ...): drop it
if sys.path and Path(sys.path[0]).resolve() == Path(__file__).resolve().parent:
    sys.path.pop(0)

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import subprocess  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402

import numpy as np

from patterns.patternset import PatternSet
from playback.rally import Rally, RallyConfig
from strokelab.defaults import default_patterns


PHASES = ("predict", "plan", "replay", "contact")
"""The per-ball CPU clocks of the rally (``BallResult.detail["timing"]``)."""


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--balls", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--target", type=str, default=None)
    ap.add_argument("--net-height", type=float, default=None,
                    help="ball-centre height over the net aimed at (m; default RallyConfig's)")
    ap.add_argument("--patterns", type=str, default=None,
                    help="patterns.json to play (default: learned from data/sample), e.g. a player's from "
                         "benchmarks/players.py --cache")
    ap.add_argument("--against", type=str, default=None,
                    help="another checkout: play the same rally with its packages too, side by side")
    ap.add_argument("--rounds", type=int, default=3, help="rounds of --against (best of each)")
    ap.add_argument("--child", type=str, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.against:
        return compare(args)
    config = RallyConfig()
    if args.target:
        config = replace(config, target=tuple(float(v) for v in args.target.split(",")))
    if args.net_height is not None:
        config = replace(config, net_height=args.net_height)
    t0 = time.perf_counter()
    patterns = PatternSet.load(args.patterns) if args.patterns else default_patterns()
    game = Rally(patterns, config)
    setup = time.perf_counter() - t0
    print("serve distribution:", game.pitcher.describe())
    print(f"target {config.target} m, net clearance aimed at {config.net_height:.2f} m, hitting plane x = {config.hit_x} m, re-plan every {config.replan_period * 1000:.0f} ms "
          f"until {config.last_replan_lead * 1000:.0f} ms before the hit; paddle model fitted to pybullet: "
          f"e = {game.paddle_model.coefficients[0]:.3f}, mu = {game.paddle_model.coefficients[1]:.2f}; "
          f"setup {setup:.1f} s")
    print(f"true flights: RK4 {config.serve_dt * 1000:g} ms (serve), {config.return_dt * 1000:g} ms (return after the "
          f"contact window); contact in pybullet at {config.physics_hz:.0f} Hz")
    if args.child:                                  # one measurement for compare(): warm, then timed
        game.play(1, seed=args.seed + 1)
    c0 = time.process_time()
    res = game.play(args.balls, seed=args.seed)
    cpu_all = time.process_time() - c0             # with the serve aiming (play() times the balls only)
    game.close()
    if args.child:
        clock = {k: sum(b.detail.get("timing", {}).get(k, 0.0) for b in res.balls) / args.balls
                 for k in PHASES}
        with open(args.child, "w") as f:
            json.dump({"cpu": res.simulated_time / res.cpu_time, "wall": res.simulated_time / res.wall_time,
                       "cpu_serve": res.simulated_time / cpu_all, "ms_ball": 1000 * res.cpu_time / args.balls,
                       "serve_ms_ball": 1000 * (cpu_all - res.cpu_time) / args.balls,
                       "phases": {k: 1000 * v for k, v in clock.items()},
                       "table": res.table.to_json(double_precision=15)}, f)
        return
    s = res.summary()
    t = res.table
    print()
    print(f"{s['balls']} balls")
    print(f"  hit rate           {100 * s['hit_rate']:5.1f} %   (target >= 95 %)")
    print(f"  returned on court  {100 * s['returned_rate']:5.1f} %   (target >= 90 %)")
    print(f"  within 30 cm       {100 * s['within_30cm_rate']:5.1f} %   (target >= 80 %)")
    ret = t["returned"] == 1
    if ret.any():
        d = np.linalg.norm(t.loc[ret, ["land_x", "land_y"]].to_numpy() - np.array(config.target), axis=1)
        mean = t.loc[ret, ["land_x", "land_y"]].mean().to_numpy()
        print(f"  landing error (returned): median {100 * np.median(d):.1f} cm, p90 {100 * np.percentile(d, 90):.1f} cm; "
              f"mean landing ({mean[0]:.3f}, {mean[1]:.3f}) m")
    e, es = t["pred_err_m"].to_numpy() * 1000, np.abs(t["pred_err_s"].to_numpy()) * 1000
    print(f"  prediction at the last re-plan: median {np.nanmedian(e):.1f} mm / {np.nanmedian(es):.2f} ms, "
          f"max {np.nanmax(e):.1f} mm / {np.nanmax(es):.2f} ms (target <= 10 mm, <= 10 ms)")
    hits = [b.detail.get("paddle_at_hit_err") for b in res.balls if b.detail.get("paddle_at_hit_err") is not None]
    rots = [b.detail.get("paddle_at_hit_rot_err") for b in res.balls if b.detail.get("paddle_at_hit_rot_err") is not None]
    if hits:
        print(f"  arm tracking at the hit: median {1000 * np.median(hits):.1f} mm, {np.degrees(np.median(rots)):.2f} deg")
    clock = {k: sum(b.detail.get("timing", {}).get(k, 0.0) for b in res.balls) for k in PHASES}
    print(f"  speed: {res.simulated_time:.1f} s of ball time (serve to landing) in {res.wall_time:.1f} s wall / "
          f"{res.cpu_time:.1f} s CPU = {s['real_time_factor']:.2f}x real time by the wall clock, "
          f"{s['real_time_factor_cpu']:.2f}x by CPU time (target >= 20x by CPU; rough, shared machine)")
    print("  CPU split: " + ", ".join(f"{k} {100 * v / res.cpu_time:.0f} %" for k, v in clock.items())
          + f", other (serve and return flights, tracker) {100 * (1 - sum(clock.values()) / res.cpu_time):.0f} %")
    reasons = [b.detail.get("reason") for b in res.balls if b.detail.get("reason")]
    if reasons:
        print(f"  balls not played: {len(reasons)} ({', '.join(sorted(set(reasons)))})")


def compare(args) -> None:
    """This tree against ``args.against``: the rally in alternating child processes, best of rounds."""
    here = str(Path(__file__).resolve().parents[1])
    trees = {"this tree": here, "against": str(Path(args.against).resolve())}
    best, tables, rows = {k: 0.0 for k in trees}, {}, {}
    extra = [a for flag, value in (("--target", args.target), ("--net-height", args.net_height),
                                   ("--patterns", args.patterns and str(Path(args.patterns).resolve())))
             if value is not None for a in (flag, str(value))]
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for name, root in trees.items():
                out = os.path.join(tmp, "child.json")
                env = dict(os.environ, PYTHONPATH=root)
                subprocess.run([sys.executable, __file__, "--balls", str(args.balls), "--seed", str(args.seed),
                                "--child", out, *extra], env=env, cwd=root, check=True, capture_output=True)
                with open(out) as f:
                    got = json.load(f)
                if got["cpu"] > best[name]:
                    best[name], rows[name] = got["cpu"], got
                tables[name] = got["table"]
                print(f"round {r + 1}: {name:9s} {got['cpu']:6.2f}x real time by CPU ({got['wall']:.2f}x wall)",
                      flush=True)
    print(f"best of {args.rounds}, {args.balls} balls: this tree {best['this tree']:.2f}x, {args.against} "
          f"{best['against']:.2f}x by CPU; ratio {best['this tree'] / best['against']:.2f}")
    a, b = rows["this tree"], rows["against"]         # (both children run this script)
    print(f"  with the serve aiming (outside the balls' clock): {a['cpu_serve']:.2f}x vs {b['cpu_serve']:.2f}x, "
          f"ratio {a['cpu_serve'] / b['cpu_serve']:.2f}")
    print("  CPU ms per ball (best rounds), this tree / against: "
          + ", ".join(f"{k} {a[k2]:.1f} / {b[k2]:.1f}" for k, k2 in (("balls", "ms_ball"), ("serve aiming", "serve_ms_ball")))
          + ", " + ", ".join(f"{k} {a['phases'][k]:.1f} / {b['phases'][k]:.1f}" for k in PHASES))
    print("rally tables (hit, returned, landing, prediction errors, reasons) " + table_difference(*tables.values()))


#: Largest landing / prediction-error difference (m, s) between two trees' rally tables that counts as
#: the same results (issue 18: the same numbers to rounding; hits, returns and reasons must be identical)
TOLERANCE = 1e-6


def table_difference(a: str, b: str) -> str:
    """How two rally tables (``DataFrame.to_json`` strings) differ: "identical", "equal within
    :data:`TOLERANCE`", or the balls whose hit / returned / reason differ and the largest landing and
    prediction-error differences."""
    if a == b:
        return "identical"
    import pandas as pd
    from io import StringIO
    ta, tb = (pd.read_json(StringIO(x)) for x in (a, b))
    if len(ta) != len(tb):
        return f"DIFFER ({len(ta)} vs {len(tb)} balls)"
    flags = [c for c in ("hit", "returned", "reason") if not ta[c].equals(tb[c])]
    balls = sorted(set().union(*(set(ta.index[ta[c] != tb[c]]) for c in flags))) if flags else []
    cols = ("land_x", "land_y", "pred_err_m", "pred_err_s")
    worst = {c: np.nanmax(np.abs(ta[c].to_numpy(float) - tb[c].to_numpy(float))) for c in cols}
    deltas = ", ".join(f"{c} {v:.1e}" for c, v in worst.items())
    if not flags and all(v <= TOLERANCE for v in worst.values()) and all(
            np.array_equal(np.isnan(ta[c].to_numpy(float)), np.isnan(tb[c].to_numpy(float))) for c in cols):
        return f"equal within {TOLERANCE:g} (same hits, returns and reasons; largest differences {deltas})"
    return (f"DIFFER: {', '.join(flags) or 'no hit / returned / reason'} differing"
            + (f" on balls {balls}" if balls else "") + f"; largest differences {deltas}")


if __name__ == "__main__":
    main()
