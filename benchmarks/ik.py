"""IK benchmark: Lagrangian network vs closed-form weighted least norm vs pybullet IK, one run.

Desired trajectories: the demo's patterns (a simulated 20-stroke backhand session → truth
segmentation → patterns.learn), sampled at 200 Hz and time-scaled by :func:`playback.robot.replay`
so joint velocity limits hold.  For each pattern:

* the full replay with the weighting ("full": joint-limit + body terms; "limits": joint-limit term
  only) and with W = I ("identity": plain least-norm IK, its start posture plain damped least
  squares): tracking RMSE of pybullet's paddle link against the time-scaled pattern, joint-limit
  violations, min and mean joint-limit margin, min and mean arm–body distance, contacts, and the
  start posture's solver iterations;
* the task bound of the closest approach: at the step where the weighted replay comes closest to
  the body, the largest arm–body distance of any posture reaching that paddle pose (IK from 40
  perturbed seeds) — what no weighting can exceed;
* the kinematic IK alone on the same time-scaled targets, three solvers side by side:
  the Lagrangian network (warm-started, step doubling), the closed-form weighted least-norm step
  (same W and feedback), and pybullet ``calculateInverseKinematics`` with null-space limits
  (lower/upper limits, ranges, rest pose = start posture, tuned damping), warm-started from the
  previous solution; accuracy = FK of the joint solution against the target, speed = µs per 5 ms
  control step (CPU time, one core); and the network with pybullet ``getClosestPoints`` body
  queries instead of the compiled distances (the code before them), its speed and joint difference.

The machine may be shared: absolute µs are rough, the ratios measured in this one run are the figure.
Run: ``python benchmarks/ik.py [--patterns 3] [--figures DIR]`` (``--patterns 20``: all demo patterns,
about 2 min).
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

from mocap.base import rotations as quat  # noqa: E402
from mocap.base import atomic_path  # noqa: E402
from mocap.sim import simulate_session  # noqa: E402
from patterns.patternset import learn  # noqa: E402
from playback.plots import plot_stills, plot_tracking  # noqa: E402
from playback.robot import Arm, IKController, replay  # noqa: E402
from segment.segmentation import segment_recording  # noqa: E402


def demo_patterns(n_strokes: int = 20, seed: int = 0):
    rec = simulate_session(n_strokes=n_strokes, seed=seed)
    strokes = segment_recording(rec, "truth", n=100).strokes
    return learn(strokes)


def errors(arm, Q, target):
    P = np.empty((len(Q), 3))
    quats = np.empty((len(Q), 4))
    for i, q in enumerate(Q):
        P[i], quats[i] = arm.fk(q)
    pe = np.linalg.norm(P - target.p, axis=1)
    re = quat.angle_between(quats, target.q)
    return float(np.sqrt(np.mean(pe**2))), float(np.degrees(np.sqrt(np.mean(re**2))))


def pybullet_ik(arm, target, q0, damping=0.05, iterations=20):
    """pybullet calculateInverseKinematics along ``target`` (null-space form), warm-started.

    Traps handled: with ``currentPositions`` the target is read in the base's inertial frame (our
    base inertial frame is the base link frame, so the target is transformed into it); IK_SDLS is
    avoided (DLS solver); the solver stops on position error only, so a fixed iteration budget is
    used; limits are not enforced, so the result is clipped and violations are counted before.
    """
    pb = arm.pybullet
    Rb = quat.to_matrix(arm.base_orientation)
    lower, upper = arm.lower.tolist(), arm.upper.tolist()
    ranges = (arm.upper - arm.lower).tolist()
    rest = list(map(float, q0))
    damp = [damping] * 7
    q = np.array(q0, dtype=float)
    out = np.empty((len(target), 7))
    violations = 0
    t0 = time.process_time()
    for i in range(len(target)):
        p_base = Rb.T @ (target.p[i] - arm.base_position)
        q_base = quat.multiply(quat.conjugate(arm.base_orientation), target.q[i])
        sol = pb.calculateInverseKinematics(
            arm.body, arm.paddle_index, p_base.tolist(), q_base[[1, 2, 3, 0]].tolist(),
            lowerLimits=lower, upperLimits=upper, jointRanges=ranges, restPoses=rest, jointDamping=damp,
            solver=pb.IK_DLS, currentPositions=q.tolist(), maxNumIterations=iterations,
            residualThreshold=1e-9, physicsClientId=arm.client)
        sol = np.array(sol[:7])
        violations += int(np.sum((sol < arm.lower) | (sol > arm.upper)))
        q = np.clip(sol, arm.lower, arm.upper)
        out[i] = q
    us = (time.process_time() - t0) / len(target) * 1e6
    return out, us, violations


def _violations(arm, Q) -> int:
    """Joint-limit violations (joint samples outside the limits) of Q (N, 7)."""
    return int(((Q < arm.lower) | (Q > arm.upper)).sum())


def closest_approach_bound(arm, rep, seeds: int = 40, spread: float = 0.6, seed: int = 0):
    """At the tick where replay ``rep`` is nearest to the body: (t, the largest arm–body distance of
    any joint solution of that tick's desired paddle pose found by IK from ``seeds`` seeds around the
    commanded posture, the number of solutions found)."""
    i = int(np.argmin(rep.body_dist))
    p_des, R_des = rep.desired.p[i], quat.to_matrix(rep.desired.q[i:i + 1])[0]
    rng = np.random.default_rng(seed)
    ik = IKController(arm, "identity")
    best, found = -np.inf, 0
    for _ in range(seeds):
        q = ik.solve_pose(p_des, R_des, np.clip(rep.q_cmd[i] + rng.normal(0, spread, 7), arm.lower, arm.upper))
        p, R = arm.fk_matrix(q)
        if np.linalg.norm(p - p_des) < 1e-6:
            found += 1
            best = max(best, arm.body_distance(q, max_distance=0.5))
    return float(rep.t[i]), best, found


def body_sweep(arm, target, grid=((0.05, 0.15), (0.5, 0.15), (5.0, 0.15), (0.05, 0.25), (0.5, 0.25))):
    """Kinematic IK along ``target`` with W = I, the joint-limit term alone and the full weighting at
    the body-term (gain, influence d0 in m) of ``grid``: min / mean arm–body distance of the
    commanded joints (pybullet, every 2nd step), min joint-limit margin, peak velocity ratio."""
    print("  body-term sweep (kinematic IK)   body dist min / mean    margin min  peak |q̇|/limit")
    runs = [("identity", {}), ("limits", {})] + [("full", {"body_gain": g, "body_influence": d}) for g, d in grid]
    for mode, kw in runs:
        ik = IKController(arm, mode, **kw).track(target)
        d = np.array([arm.body_distance(q, max_distance=0.5) for q in ik.q[::2]])
        label = mode + (f" gain {kw['body_gain']:g}, d0 {kw['body_influence']:g} m" if kw else "")
        print(f"    {label:<30} {d.min() * 100:6.2f} / {d.mean() * 100:5.2f} cm  {arm.limit_margin(ik.q).min():8.3f} rad"
              f"  {ik.peak_velocity_ratio:8.2f}")


def benchmark_pattern(arm, ps, k: int, modes, body_sweep_too: bool, rows: list, speed: dict) -> dict:
    """Replays of pattern ``k`` in every weighting mode and the kinematic IK of the three solvers on its
    time-scaled targets (printed; metrics appended to ``rows``, µs/step to ``speed``). Returns the replays."""
    desired = ps.patterns[k].sample(200.0)
    reps, iters = {}, {}
    for w in modes:
        ctl = IKController(arm, weighting=w)
        reps[w] = replay(desired, arm, weighting=w, controller=ctl)
        iters[w] = ctl.pose_iterations_
    full = reps["full"]
    target = full.desired
    print(f"\npattern {k}: {desired.duration:.2f} s, peak paddle speed {desired.speed.max():.2f} m/s, "
          f"time scale {full.time_scale:.2f} → {target.duration:.2f} s, "
          f"{len(target)} control steps, clipped {full.metrics['clipped_samples']}")
    print("  replay (pybullet dynamics)   pos RMSE   rot RMSE  limit viol.  margin min / mean   mean min norm."
          "  body dist min / mean  contacts  max |q̇|/limit  start-posture it.")
    for w, r in reps.items():
        m = r.metrics
        print(f"  {w:<28} {m['pos_rmse_m'] * 1e3:6.3f} mm {m['rot_rmse_deg']:7.3f}°  {m['joint_limit_violations']:8d}"
              f"  {m['min_limit_margin_rad']:7.3f} / {m['mean_limit_margin_rad']:.3f} rad  {m['mean_min_normalised_margin']:8.3f}"
              f"  {m['min_body_distance_m'] * 100:7.2f} / {m['mean_body_distance_m'] * 100:5.2f} cm"
              f"  {m['body_contacts']:6d}  {m['max_velocity_ratio']:9.2f}  {iters[w]:12d}")
        rows.append((k, w, m))
    bound = closest_approach_bound(arm, full)
    print(f"  closest approach of the weighted replay: {full.metrics['min_body_distance_m'] * 100:.2f} cm at "
          f"t = {bound[0]:.2f} s; any posture reaching that paddle pose: at most {bound[1] * 100:.2f} cm "
          f"({bound[2]} IK solutions from perturbed seeds)")
    full.metrics["task_bound_m"] = bound[1]
    if body_sweep_too:
        body_sweep(arm, target)
    # kinematic IK, three solvers on the same targets
    net = IKController(arm, "full", solver="network")
    ikn = net.track(target)
    closed = IKController(arm, "full", solver="closed")
    ikc = closed.track(target)
    before = IKController(arm, "full", solver="network")
    before.weighting.body.distances = "pybullet"
    ikb = before.track(target)
    body = net.weighting.body
    exact = np.array([arm.body_distance(q, max_distance=body.influence + body.lookahead, distances="pybullet")
                      for q in ikn.q])
    inside = exact < body.influence
    dev = np.abs(ikn.body_distance - exact)[inside]
    print(f"  body-distance queries: {body.queries_} of {body.calls_} weighting calls, compiled (pybullet only where "
          f"a penetration is not unique; contacts carried with the links in between); |carried − pybullet exact| inside d0: "
          f"max {1000 * dev.max() if dev.size else 0.0:.2f} mm over {int(inside.sum())} steps")
    print(f"  network with pybullet body queries (the code before): {ikb.step_us:.1f} µs/step, joints differ by "
          f"{np.abs(ikb.q - ikn.q).max():.1e} rad")
    q0 = ikn.q[0]
    qp, us_p, viol_p = pybullet_ik(arm, target, q0)
    print("  kinematic IK                 pos RMSE   rot RMSE   µs/step  limit viol.  notes")
    for name, Q, us, viol, note in (
            ("Lagrangian network", ikn.q, ikn.step_us, _violations(arm, ikn.q),
             f"{ikn.network_iterations:.1f} implicit steps/step; wall {ikn.step_us_wall:.0f} µs"),
            ("closed-form weighted LN", ikc.q, ikc.step_us, _violations(arm, ikc.q), "same W, same feedback"),
            ("pybullet IK (null space)", qp, us_p, viol_p, "DLS, 20 it., clipped to limits")):
        pe, re = errors(arm, Q, target)
        speed[{"Lagrangian network": "network", "closed-form weighted LN": "closed"}.get(name, "pybullet")].append(us)
        print(f"  {name:<28} {pe * 1e3:6.3f} mm {re:7.3f}°  {us:8.1f}  {viol:8d}     {note}")
    return reps


def print_summary(chosen, modes, rows: list, speed: dict) -> None:
    """The speed of the three solvers and the weighting against W = I over the benchmarked patterns."""
    mean = {k: float(np.mean(v)) for k, v in speed.items()}
    print("\nspeed (mean over patterns, CPU µs of one core, shared machine — rough):")
    print(f"  Lagrangian network {mean['network']:.1f} µs/step  ({5000 / mean['network']:.0f}× real time at 5 ms)")
    print(f"  closed-form WLN    {mean['closed']:.1f} µs/step  (network / closed = {mean['network'] / mean['closed']:.2f})")
    print(f"  pybullet IK        {mean['pybullet']:.1f} µs/step  (pybullet / network = {mean['pybullet'] / mean['network']:.1f})")
    by = {w: [m for _, mode, m in rows if mode == w] for w in modes}
    col = lambda w, key: np.array([m[key] for m in by[w]])  # noqa: E731
    print(f"\nweighting vs W = I over {len(chosen)} patterns (same time-scaled patterns, one run):")
    print("  mode       pos RMSE max  rot RMSE max  violations  contacts  margin min  mean  "
          "body dist min  mean of mean")
    for w in modes:
        print(f"  {w:<10} {col(w, 'pos_rmse_m').max() * 1e3:8.3f} mm  {col(w, 'rot_rmse_deg').max():8.3f}°  "
              f"{col(w, 'joint_limit_violations').sum():8d}  {col(w, 'body_contacts').sum():8d}  "
              f"{col(w, 'min_limit_margin_rad').min():8.3f} {col(w, 'mean_limit_margin_rad').mean():7.3f} rad "
              f"{col(w, 'min_body_distance_m').min() * 100:8.2f} cm {col(w, 'mean_body_distance_m').mean() * 100:8.2f} cm")
    for w in ("full", "limits"):
        print(f"  {w} − identity, per pattern (mean [min, max]; patterns where {w} is larger):")
        for key, unit, scale in (("min_limit_margin_rad", "rad", 1.0), ("mean_limit_margin_rad", "rad", 1.0),
                                 ("min_body_distance_m", "mm", 1e3), ("mean_body_distance_m", "mm", 1e3)):
            d = (col(w, key) - col("identity", key)) * scale
            print(f"    {key:<24} {d.mean():+8.3f} [{d.min():+.3f}, {d.max():+.3f}] {unit}  {int((d > 0).sum())}/{len(d)}")
    gap = (col("full", "task_bound_m") - col("full", "min_body_distance_m")) * 1e3
    print(f"  closest approach of 'full' below the task bound by {gap.mean():.2f} mm on average (max {gap.max():.2f} mm)"
          + (": the minimum body distance is set by the pattern's paddle pose; no weighting can raise it further"
             if gap.max() < 1.0 else ""))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--patterns", type=int, default=3,
                        help="number of patterns, the representative and those nearest to it (default 3)")
    parser.add_argument("--extreme", action="store_true",
                        help="also the pattern farthest from the mean (may leave the workspace; slow)")
    parser.add_argument("--figures", type=Path, default=None, help="write tracking and stills figures here")
    parser.add_argument("--body-sweep", action="store_true",
                        help="also the kinematic IK with other gains / influence distances of the body term")
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore")

    t0 = time.time()
    ps = demo_patterns()
    dist = np.linalg.norm(ps.pca.scores_, axis=1)
    chosen = [int(i) for i in np.argsort(dist)[: args.patterns]]
    if args.extreme:
        chosen.append(int(np.argmax(dist)))
    print(f"demo patterns: {len(ps)} learned from a 20-stroke simulated backhand session "
          f"({time.time() - t0:.1f} s); benchmarking patterns {chosen} (first = representative, by PCA-score norm)")
    arm = Arm()
    print(f"arm: {arm.urdf.name}, base {np.round(arm.base_position, 3).tolist()} "
          f"q_base {np.round(arm.base_orientation, 4).tolist()}, shoulder {np.round(arm.shoulder, 3).tolist()}")

    modes = ("full", "limits", "identity")
    rows, speed = [], {"network": [], "closed": [], "pybullet": []}
    first = None
    for k in chosen:
        reps = benchmark_pattern(arm, ps, k, modes, args.body_sweep, rows, speed)
        first = first or reps
    print_summary(chosen, modes, rows, speed)
    if args.figures is not None:
        args.figures.mkdir(parents=True, exist_ok=True)
        for name, fig in (("ik_tracking.png", plot_tracking(first["full"], first["identity"], arm=arm)),
                          ("ik_stills.png", plot_stills(first["full"]))):
            with atomic_path(args.figures / name) as tmp:
                fig.savefig(tmp, format="png", dpi=110)
        print(f"\nfigures → {args.figures}/ik_tracking.png, ik_stills.png")
    print(f"total {time.time() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
