"""IK benchmark: Lagrangian network vs closed-form weighted least norm vs pybullet IK, one run.

Desired trajectories: the demo's patterns (a simulated 20-stroke backhand session → truth
segmentation → patterns.learn), sampled at 200 Hz and time-scaled by :func:`playback.replay.replay`
so joint velocity limits hold.  For each pattern:

* the full replay (weighting "full" and "identity"): tracking RMSE of pybullet's paddle link against
  the time-scaled pattern, joint-limit violations and margins, arm–body distance and contacts;
* the kinematic IK alone on the same time-scaled targets, three solvers side by side:
  the Lagrangian network (warm-started, step doubling), the closed-form weighted least-norm step
  (same W and feedback), and pybullet ``calculateInverseKinematics`` with null-space limits
  (lower/upper limits, ranges, rest pose = start posture, tuned damping), warm-started from the
  previous solution; accuracy = FK of the joint solution against the target, speed = µs per 5 ms
  control step (wall time, one core).

The machine may be shared: absolute µs are rough, the ratios measured in this one run are the figure.
Run: ``python benchmarks/ik.py [--patterns 3] [--figures DIR]``.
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

from mocap import quaternion as quat  # noqa: E402
from mocap.simulate import simulate_session  # noqa: E402
from patterns.patternset import learn  # noqa: E402
from playback.arm import Arm  # noqa: E402
from playback.replay import IKController, replay  # noqa: E402
from segment.segmentation import segment_recording  # noqa: E402


def demo_patterns(n_strokes: int = 20, seed: int = 0):
    rec = simulate_session(n_strokes=n_strokes, seed=seed)
    _, strokes, _ = segment_recording(rec, "truth", n=100)
    return learn(strokes)


def errors(arm, Q, target):
    P = np.empty((len(Q), 3))
    Qq = np.empty((len(Q), 4))
    for i, q in enumerate(Q):
        P[i], Qq[i] = arm.fk(q)
    pe = np.linalg.norm(P - target.p, axis=1)
    re = quat.angle_between(Qq, target.q)
    return float(np.sqrt(np.mean(pe**2))), float(np.degrees(np.sqrt(np.mean(re**2))))


def pybullet_ik(arm, target, q0, damping=0.05, iterations=20):
    """pybullet calculateInverseKinematics along ``target`` (null-space form), warm-started.

    Traps handled: with ``currentPositions`` the target is read in the base's inertial frame (our
    base inertial frame is the base link frame, so the target is transformed into it); IK_SDLS is
    avoided (DLS solver); the solver stops on position error only, so a fixed iteration budget is
    used; limits are not enforced, so the result is clipped and violations are counted before.
    """
    pb = arm._pb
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


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--patterns", type=int, default=3,
                        help="number of patterns, the representative and those nearest to it (default 3)")
    parser.add_argument("--extreme", action="store_true",
                        help="also the pattern farthest from the mean (may leave the workspace; slow)")
    parser.add_argument("--figures", type=Path, default=None, help="write tracking and stills figures here")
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

    rows, speed = [], {"network": [], "closed": [], "pybullet": []}
    first = None
    for k in chosen:
        desired = ps.patterns[k].sample(200.0)
        reps = {w: replay(desired, arm, weighting=w) for w in ("full", "identity")}
        if first is None:
            first = reps
        full = reps["full"]
        target = full.desired
        print(f"\npattern {k}: {desired.duration:.2f} s, peak paddle speed {desired.speed.max():.2f} m/s, "
              f"time scale {full.time_scale:.2f} → {target.duration:.2f} s, "
              f"{len(target)} control steps, clipped {full.metrics['clipped_samples']}")
        print("  replay (pybullet dynamics)   pos RMSE   rot RMSE  limit viol.  min margin  mean min norm. margin"
              "  min body dist  mean body dist  contacts  max |q̇|/limit")
        for w, r in reps.items():
            m = r.metrics
            print(f"  {w:<28} {m['pos_rmse_m'] * 1e3:6.3f} mm {m['rot_rmse_deg']:7.3f}°  {m['joint_limit_violations']:8d}"
                  f"  {m['min_limit_margin_rad']:8.3f} rad  {m['mean_min_normalised_margin']:12.3f}"
                  f"  {m['min_body_distance_m'] * 100:9.2f} cm  {m['mean_body_distance_m'] * 100:10.2f} cm"
                  f"  {m['body_contacts']:6d}  {m['max_velocity_ratio']:9.2f}")
            rows.append((k, w, m))
        # kinematic IK, three solvers on the same targets
        net = IKController(arm, "full", solver="network")
        ikn = net.track(target)
        closed = IKController(arm, "full", solver="closed")
        ikc = closed.track(target)
        body = net.weighting.body
        exact = np.array([arm.body_distance(q, max_distance=body.influence + body.lookahead) for q in ikn.q])
        inside = exact < body.influence
        dev = np.abs(ikn.body_distance - exact)[inside]
        print(f"  body-distance queries: pybullet at {body.queries_} of {body.calls_} weighting calls "
              f"(contacts carried with the links in between); |carried − exact| inside d0: "
              f"max {1000 * dev.max() if dev.size else 0.0:.2f} mm over {int(inside.sum())} steps")
        q0 = ikn.q[0]
        qp, us_p, viol_p = pybullet_ik(arm, target, q0)
        print("  kinematic IK                 pos RMSE   rot RMSE   µs/step  limit viol.  notes")
        for name, Q, us, viol, note in (
                ("Lagrangian network", ikn.q, ikn.step_us, 0,
                 f"{ikn.network_iterations:.1f} implicit steps/step; wall {ikn.step_us_wall:.0f} µs"),
                ("closed-form weighted LN", ikc.q, ikc.step_us, 0, "same W, same feedback"),
                ("pybullet IK (null space)", qp, us_p, viol_p, "DLS, 20 it., clipped to limits")):
            pe, re = errors(arm, Q, target)
            speed[{"Lagrangian network": "network", "closed-form weighted LN": "closed"}.get(name, "pybullet")].append(us)
            print(f"  {name:<28} {pe * 1e3:6.3f} mm {re:7.3f}°  {us:8.1f}  {viol:8d}     {note}")

    mean = {k: float(np.mean(v)) for k, v in speed.items()}
    print("\nspeed (mean over patterns, CPU µs of one core, shared machine — rough):")
    print(f"  Lagrangian network {mean['network']:.1f} µs/step  ({5000 / mean['network']:.0f}× real time at 5 ms)")
    print(f"  closed-form WLN    {mean['closed']:.1f} µs/step  (network / closed = {mean['network'] / mean['closed']:.2f})")
    print(f"  pybullet IK        {mean['pybullet']:.1f} µs/step  (network / pybullet = {mean['network'] / mean['pybullet']:.2f})")
    full_m = [m for _, w, m in rows if w == "full"]
    id_m = [m for _, w, m in rows if w == "identity"]
    print("\nweighting vs W = I over all patterns:")
    for key, label in (("min_limit_margin_rad", "min joint-limit margin (rad)"),
                       ("mean_min_normalised_margin", "mean min normalised margin"),
                       ("min_body_distance_m", "min arm–body distance (m)"),
                       ("mean_body_distance_m", "mean arm–body distance (m)")):
        a = np.array([m[key] for m in full_m])
        b = np.array([m[key] for m in id_m])
        print(f"  {label:<32} full {np.round(a, 4).tolist()}  identity {np.round(b, 4).tolist()}")
    if args.figures is not None:
        from mocap.atomic import atomic_path
        from playback.plots import plot_stills, plot_tracking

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
