"""How well a session pins an IMU mount it does not know, and what that costs the fused orientation (issue 19).

Run: ``python benchmarks/mount_limit.py [--seeds 3-22] [--player fast-forehand] [--fault-deg 5]``.

For each 6-stroke simulated session (seeds given, one player) the session is fused twice: as recorded
(session.json's mount is the truth) and with the mount typed ``--fault-deg`` off about x, which the fusion
finds and refines from its innovations (:mod:`mocap.fusion._mount_refinement`). Per session it prints
the orientation RMSE of both (against truth.csv) and their ratio, how far the mount used is from the truth
(deg) with the refinement's own ``orientation_sigma_deg`` and the χ² of that error against the refinement's
covariance (3 dof), and the ratio expected at that sigma, ``sqrt(v² + σ²) / e₀`` (``v`` the fault-free
orientation error about its paddle-frame mean, ``e₀`` its RMS: :func:`faults.data_limit`).

The summary says whether the refinement is as good as its sigma claims (RMS of the mount errors against
the RMS sigma, mean χ² against 3) and how many sessions are above 2× nominal, measured and expected.
It also prints the faulty run's orientation error minus the fault-free one, split into its paddle-frame
mean (``offset``) and the RMS about it (``rest``): a mount error is a constant offset of the fused
orientation in the paddle frame, about as large as the mount's error.
"""
from __future__ import annotations

import argparse
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from faults import expected_ratio, mount, mount_used, orientation_split  # noqa: E402
from mocap.base import InputError, Trajectory, trajectory_errors  # noqa: E402
from mocap.base import rotations as quat  # noqa: E402
from mocap.fusion import fuse  # noqa: E402
from mocap.sim import player, simulate_session  # noqa: E402


def _seeds(text) -> list:
    """``"3-5,14"`` → ``[3, 4, 5, 14]``."""
    out = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b or a) + 1))
    return out


def _fused(rec, truth):
    """The fused trajectory over the truth's span, fusion.json info, its errors (:func:`faults.run`'s keys)."""
    res = fuse(rec)
    est = res.trajectory.between(truth.t[0], truth.t[-1])
    return est, res.info, {**trajectory_errors(est, truth), **orientation_split(est, truth)}


def _paddle_errors(est, truth) -> np.ndarray:
    """Orientation error rotation vectors (N, 3), paddle frame (rad): ``est = truth exp(e)``."""
    return quat.log(quat.multiply(quat.conjugate(truth.interpolate(est.t).q), est.q))


def session_row(seed, name, fault_deg) -> dict | None:
    """One session's figures (deg): nominal and faulty orientation RMSE, the mount error (truth → used mount),
    the refinement's sigma and the χ² of the error against its covariance, the expected ratio, and the faulty
    minus nominal orientation error: its paddle-frame mean (``offset``) and RMS about it (``rest``).
    None when the fusion stopped or refined no mount rotation."""
    rec = simulate_session(n_strokes=6, seed=seed, player=player(name))
    truth = Trajectory.from_frame(rec.truth)
    faulty = mount([fault_deg, 0.0, 0.0])(rec)
    try:
        est0, _, nominal = _fused(rec, truth)
        est, info, e = _fused(faulty, truth)
    except InputError:
        return None
    expected = expected_ratio(info, nominal)
    if expected is None or len(est.t) != len(est0.t):
        return None
    q, _ = mount_used(info, faulty.rig.paddle)
    d = quat.log(quat.multiply(quat.conjugate(np.asarray(rec.rig.paddle.imu_quaternion, float)), q))
    cov = np.asarray(info["mount_refinement"]["covariance"], float)[:3, :3]
    diff = _paddle_errors(est, truth) - _paddle_errors(est0, truth)
    mean = diff.mean(axis=0)
    return {"seed": seed, "e0": nominal["orientation_deg"], "e": e["orientation_deg"],
            "off": float(np.rad2deg(np.linalg.norm(d))), "sigma": info["mount_refinement"]["orientation_sigma_deg"],
            "chi2": float(d @ np.linalg.solve(cov, d)), "expected": expected,
            "offset": float(np.rad2deg(np.linalg.norm(mean))),
            "rest": float(np.rad2deg(np.sqrt(np.mean(np.sum((diff - mean) ** 2, axis=1)))))}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="3-22", help="simulation seeds (comma list of values or ranges)")
    ap.add_argument("--player", default="fast-forehand")
    ap.add_argument("--fault-deg", type=float, default=5.0, help="the typed mount's error about x (deg)")
    args = ap.parse_args(argv)
    print(f"  orientation RMSE (deg) without and with the fault; the mount used against the truth (deg); the faulty "
          f"minus the fault-free orientation error (deg): its paddle-frame mean and the RMS about it")
    print(f"  {'seed':>4} {'nominal':>8} {'fault':>8} {'ratio':>6} {'expected':>8}  {'mount off':>9} {'sigma':>7} "
          f"{'chi2':>6}  {'offset':>7} {'rest':>7}")
    rows = []
    for seed in _seeds(args.seeds):
        r = session_row(seed, args.player, args.fault_deg)
        if r is None:
            print(f"  {seed:>4}  (no refined mount rotation, or a fusion stopped)")
            continue
        rows.append(r)
        print(f"  {seed:>4} {r['e0']:8.4f} {r['e']:8.4f} {r['e'] / r['e0']:5.2f}x {r['expected']:7.2f}x  "
              f"{r['off']:9.4f} {r['sigma']:7.4f} {r['chi2']:6.1f}  {r['offset']:7.4f} {r['rest']:7.4f}", flush=True)
    if not rows:
        return
    off, sig = np.array([r["off"] for r in rows]), np.array([r["sigma"] for r in rows])
    ratio, expected = np.array([r["e"] / r["e0"] for r in rows]), np.array([r["expected"] for r in rows])
    print(f"\n  {len(rows)} sessions: mount error RMS {np.sqrt(np.mean(off ** 2)):.4f} deg against the refinement's "
          f"sigma RMS {np.sqrt(np.mean(sig ** 2)):.4f} deg; mean chi2 {np.mean([r['chi2'] for r in rows]):.2f} "
          f"(3 if the sigma is right)")
    print(f"  above 2x nominal: {int(np.sum(ratio > 2))} of {len(rows)} measured, {int(np.sum(expected > 2))} expected "
          f"at the mount's own sigma (median expected {np.median(expected):.2f}x)")


if __name__ == "__main__":
    main()
