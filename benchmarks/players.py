"""Players benchmark: any player's strokes on the robot, one run.

For each simulated player (:data:`mocap.sim.PLAYERS`): simulate a session of that player
(``--strokes``), fuse it (IMU + cameras), segment the fused trajectory and learn the patterns — the
player's own patterns — then

* map every pattern onto the arm (:class:`playback.robot.EmbodimentMap`: mirror for a left hand,
  re-anchor, scale into the workspace, retime under the joint limits) and replay it
  (:func:`playback.robot.replay_embodied`): shape deviation (mm / deg, median over the patterns), hit
  speed kept (retimed / demonstrated paddle speed at the hit, median), time scale (median), tracking
  RMSE (worst pattern, mm / deg), body-contact samples, joint-limit violations and clipped samples
  (sums), feasible patterns, mapping time per pattern (CPU time of :meth:`EmbodimentMap.map`, all
  steps with the retiming and its retries; median and worst, the first stroke's full start-posture
  search included);
* play a rally of ``--balls`` nominal serves with the patterns (:func:`playback.rally.rally`): hit,
  return and within-30-cm rates, and the rally's real-time factor (CPU time).

A last row plays the data/sample patterns (``strokelab.defaults.default_patterns``) for the
no-regression check (97.5 / 97.5 / 82.5 % at 40 balls before the embodiment mapping).

Run: ``python benchmarks/players.py [--players left,tall] [--strokes 12] [--balls 100] [--sample-balls 40]
[--rally-seed N] [--cache DIR]``.
The machine may be shared: times are rough.
"""
from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

# benchmarks/patterns.py would shadow the patterns package when run as a script from here
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402

from mocap.fusion import fuse  # noqa: E402
from mocap.sim import PLAYERS, simulate_session  # noqa: E402
from patterns.patternset import PatternSet, learn  # noqa: E402
from playback.rally import rally  # noqa: E402
from playback.robot import Arm, EmbodimentMap, replay_embodied  # noqa: E402
from segment.segmentation import segment_trajectory  # noqa: E402

DEFAULT_PLAYERS = ("default", "left", "tall", "short", "fast-forehand", "wide", "left-forehand", "slow-close")
HEADER = ("player", "hand", "style", "pat", "shape mm", "shape °", "hit kept", "t-scale", "RMSE mm", "RMSE °",
          "contacts", "viol", "clipped", "feasible", "map ms", "map max ms", "hit %", "ret %", "30cm %", "RT×")


def own_patterns(name: str, strokes: int, seed: int, cache: Path | None = None):
    """The player's patterns: simulate → fuse → segment → learn (saved in / loaded from ``cache``,
    a directory, when given: ``NAME-STROKES-SEED.json``)."""
    path = cache / f"{name}-{strokes}-{seed}.json" if cache is not None else None
    if path is not None and path.exists():
        return PatternSet.load(path)
    rec = simulate_session(n_strokes=strokes, seed=seed, player=PLAYERS[name])
    traj = fuse(rec).trajectory
    ps = learn(segment_trajectory(traj).strokes)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        ps.save(path)
    return ps


def replay_all(ps, arm: Arm) -> dict:
    """Map and replay every pattern; the table's mapping and tracking columns."""
    EmbodimentMap.for_patterns(ps, arm).map(ps.patterns[0])      # warm-up: the compiled kernels
    emb = EmbodimentMap.for_patterns(ps, arm)
    rows = []
    cpu = []
    for pat in ps.patterns:
        c0 = time.process_time()
        mapped = emb.map(pat)
        cpu.append(1000 * (time.process_time() - c0))
        rep = replay_embodied(mapped, arm)
        rows.append((mapped.report, rep.metrics, rep.feasible))
    rep_, met, ok = zip(*rows)
    med = lambda key: float(np.median([r[key] for r in rep_]))
    return {"hand": emb.hand, "style": emb.style, "pat": len(rows),
            "shape mm": 1000 * med("shape_deviation_m"), "shape °": med("shape_deviation_deg"),
            "hit kept": med("hit_speed_kept"), "t-scale": med("time_scale"),
            "RMSE mm": 1000 * max(m["pos_rmse_m"] for m in met), "RMSE °": max(m["rot_rmse_deg"] for m in met),
            "contacts": sum(m["body_contacts"] for m in met), "viol": sum(m["joint_limit_violations"] for m in met),
            "clipped": sum(m["clipped_samples"] for m in met), "feasible": f"{sum(ok)}/{len(ok)}",
            "map ms": float(np.median(cpu)), "map max ms": float(np.max(cpu))}


def rally_rates(ps, balls: int, seed: int) -> dict:
    """Hit, return and within-30-cm rates (%) and the real-time factor of a rally."""
    if balls <= 0:
        return {}
    s = rally(balls, seed, patterns=ps).summary()
    return {"hit %": 100 * s["hit_rate"], "ret %": 100 * s["returned_rate"], "30cm %": 100 * s["within_30cm_rate"],
            "RT×": s["real_time_factor_cpu"]}


def _cell(v) -> str:
    if isinstance(v, float):
        return f"{v:.3g}" if abs(v) < 100 else f"{v:.0f}"
    return str(v)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--players", default=",".join(DEFAULT_PLAYERS))
    ap.add_argument("--strokes", type=int, default=12)
    ap.add_argument("--balls", type=int, default=100)
    ap.add_argument("--sample-balls", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0, help="session seed (and the rally's, unless --rally-seed)")
    ap.add_argument("--rally-seed", type=int, default=None)
    ap.add_argument("--cache", type=Path, default=None, help="directory for the learned patterns")
    args = ap.parse_args(argv)
    rally_seed = args.seed if args.rally_seed is None else args.rally_seed
    warnings.simplefilter("ignore")
    arm = Arm()
    print("| " + " | ".join(HEADER) + " |")
    print("|" + "---|" * len(HEADER))
    todo = [(n, None) for n in args.players.split(",") if n]
    if args.sample_balls:
        from strokelab.defaults import default_patterns
        todo.append(("data/sample", default_patterns()))
    for name, ps in todo:
        t0 = time.perf_counter()
        ps = ps if ps is not None else own_patterns(name, args.strokes, args.seed, args.cache)
        row = {"player": name, **replay_all(ps, arm),
               **rally_rates(ps, args.sample_balls if name == "data/sample" else args.balls, rally_seed)}
        print("| " + " | ".join(_cell(row.get(h, "")) for h in HEADER) + " |", flush=True)
        print(f"<!-- {name}: {time.perf_counter() - t0:.0f} s -->", file=sys.stderr, flush=True)
    arm.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
