"""Rig-fault benchmark (issue 19): clock offset and drift, a wrong IMU mount, a miscalibrated camera.

Run: ``python benchmarks/faults.py [--strokes N] [--no-real | --real-only] [--short | --mount-set [--seeds S]]
[--only NAME] [--player NAME] [--rig NAME] [--seed N]``.

``--player`` / ``--rig`` / ``--seed``: the simulated session of another player (``mocap.sim.PLAYERS``), on
another rig (a file of data/rigs, by name or path; cameras turned to face the player as ``strokelab
simulate --place-cameras auto`` does when the rig is built for the other stroke style), or from another
seed (default 0); the BROAD rows are left out then.

``--mount-set``: the mount and lever faults on eleven more 6-stroke sessions (seeds 3-13: fast-forehand
seeds 3-5, every other player, two other rigs; :data:`MOUNT_SESSIONS`; ``--seeds 3,4`` only those), the
nominal session's own mount check (``stated_check``: χ² of session.json's mount against the innovations)
printed with it, and its orientation error split into its paddle-frame mean (``offset``) and the rest;
a mount row with a refined rotation adds the mount's own sigma and the ratio expected at it.

``--short``: the short-session row set instead of the 12-stroke session: three 6-stroke (about 20 s)
sessions, seeds 0-2 with the players ``default``, ``tall`` and ``fast-forehand``, each with the
clock faults (offsets, drifts including +60 ppm: about 1.2 ms by the end), two mount faults (0.2° and
90°) and one lever fault; a short session is where the rotation pins the timing least.

Each fault is injected at three severities into a short simulated session (``simulate_session``,
12 strokes by default) and, where it can be injected, into the real BROAD recording
``../shared/data/broad-14-slow-translation`` (poses.csv: no camera to miscalibrate). For every run
the table prints the fused error (RMSE of position mm / orientation deg; simulated: against
truth.csv; real: against its own full-rate optical poses), the ratio to the
no-fault session, and what fusion.json says: the warning codes, whether the fault was *detected*
(a warning naming it), *corrected* (an estimate applied), or the fusion *stopped* (InputError,
exit 2); mount and lever rows add, in brackets, how far the mount the fusion used is from the
recording's own (simulated: the truth; BROAD: its session.json, whose lever arm is itself ~7 mm off).
The quality targets of the issue are checked per row:

- clock / mount / lever faults: error within 2x nominal and the fault named in fusion.json;
- camera fault: named in a warning and within 2x nominal after the refinement;
- never exit 0 with an error above 10x nominal and no warning.

Faults (how they are injected into the recording in memory; the data are otherwise unchanged):

- ``offset D``: imu.csv stamps ``t + D`` (the IMU clock D late; true time = stamp + offset, so the
  estimate should be ``-D``);
- ``drift P``: imu.csv stamps ``t + P·1e-6·(t − t₀)`` (the IMU clock runs P ppm fast);
- ``mount``: session.json's ``paddle.imu.quaternion`` replaced by ``q_err ⊗ q`` (the stated
  sensor → paddle rotation wrong by ``q_err``);
- ``lever``: ``paddle.imu.position`` moved by the given vector (paddle frame);
- ``gyro``: imu.csv's gyro columns read ``(I + E) ω`` (scale-factor errors 0.5 % on every axis or
  +2/-1.5/+1 %, or the axes misaligned by 4-5 mrad, symmetric);
- ``camera``: camera 1's stated extrinsics moved (centre by 2, 5 or 20 mm, rotation by 0.2, 0.5 or
  1°, both, and 5° — beyond what the wide labelling can bridge: an exit-2 stop naming the camera
  calibration is the expected outcome there).

Each fault group has at least three severities.
"""
from __future__ import annotations

import argparse
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from mocap.base import InputError, Trajectory, trajectory_errors  # noqa: E402
from mocap.base import rotations as quat  # noqa: E402
from mocap.fusion import fuse  # noqa: E402
from mocap.io import DATA_DIR, Recording, load_rig  # noqa: E402
from mocap.optical import optical_observations, optical_trajectory  # noqa: E402
from mocap.sim import make_rig, player, simulate_session  # noqa: E402

SHARED = Path(__file__).resolve().parent.parent.parent / "shared" / "data"
REAL = "broad-14-slow-translation"


# --- fault injection (a modified copy of the recording; the original is not touched) -------------

def with_imu_times(rec, fn):
    """A copy of ``rec`` whose imu.csv stamps are ``fn(t)``."""
    imu = rec.imu.copy()
    imu["t"] = fn(imu["t"].to_numpy(float))
    return replace(rec, streams={**rec.streams, "imu": imu})


def offset(d):
    return lambda rec: with_imu_times(rec, lambda t: t + d)


def drift(ppm):
    return lambda rec: with_imu_times(rec, lambda t: t + ppm * 1e-6 * (t - t[0]))


def with_paddle(rec, **changes):
    rig = replace(rec.rig, paddle=replace(rec.rig.paddle, **changes))
    return replace(rec, rig=rig)


def mount(rotvec_deg):
    q_err = quat.exp(np.deg2rad(np.asarray(rotvec_deg, float)))
    return lambda rec: with_paddle(rec, imu_quaternion=quat.multiply(q_err, rec.rig.paddle.imu_quaternion))


def lever(dp_m):
    return lambda rec: with_paddle(rec, imu_position=np.asarray(rec.rig.paddle.imu_position, float) + dp_m)


def camera(index, shift_m, angle_deg):
    """Camera ``index``'s centre moved by ``shift_m`` (m, world x) and its rotation by ``angle_deg``
    about an oblique axis (world frame)."""
    def inject(rec):
        cams = list(rec.rig.cameras)
        c = cams[index]
        dR = Rotation.from_rotvec(np.deg2rad(angle_deg) * np.array([1.0, 2.0, 2.0]) / 3.0).as_matrix()
        R = c.R @ dR.T                                   # the stated world → camera rotation
        centre = c.center + np.array([shift_m, 0.0, 0.0])
        cams[index] = replace(c, R=R, t=-R @ centre)
        return replace(rec, rig=replace(rec.rig, cameras=cams))
    return inject


def gyro_scale(matrix):
    """The gyro reading ``(I + E) ω``: scale-factor errors on the diagonal of ``E``, axis misalignment off it."""
    E = np.asarray(matrix, float)

    def inject(rec):
        imu = rec.imu.copy()
        imu[["gx", "gy", "gz"]] = imu[["gx", "gy", "gz"]].to_numpy(float) @ (np.eye(3) + E).T
        return replace(rec, streams={**rec.streams, "imu": imu})
    return inject


ARBITRARY = np.rad2deg(Rotation.from_euler("zyx", [130.0, -40.0, 75.0], degrees=True).as_rotvec())

FAULTS = [  # (group, label, injector, simulated only)
    ("offset", "IMU clock 30 ms late", offset(0.030), False),
    ("offset", "IMU clock 50 ms early", offset(-0.050), False),
    ("offset", "IMU clock 0.5 s late", offset(0.5), False),
    ("offset", "IMU clock 0.5 s early", offset(-0.5), False),
    ("drift", "IMU clock +50 ppm", drift(50.0), False),
    ("drift", "IMU clock +60 ppm", drift(60.0), False),
    ("drift", "IMU clock +200 ppm", drift(200.0), False),
    ("drift", "IMU clock -200 ppm", drift(-200.0), False),
    ("mount", "mount 0.2 deg about y", mount([0.0, 0.2, 0.0]), False),
    ("mount", "mount 5 deg about x", mount([5.0, 0.0, 0.0]), False),
    ("mount", "mount 90 deg about z", mount([0.0, 0.0, 90.0]), False),
    ("mount", "mount arbitrary 150 deg", mount(ARBITRARY), False),
    ("lever", "lever arm +20 mm x", lever(np.array([0.02, 0.0, 0.0])), False),
    ("lever", "lever arm -50 mm y", lever(np.array([0.0, -0.05, 0.0])), False),
    ("lever", "lever arm 50 mm xyz", lever(np.array([0.03, 0.03, -0.03])), False),
    ("gyro", "gyro scale +0.5 % all axes", gyro_scale(np.diag([0.005, 0.005, 0.005])), False),
    ("gyro", "gyro scale +2/-1.5/+1 %", gyro_scale(np.diag([0.02, -0.015, 0.01])), False),
    ("gyro", "gyro axes misaligned 5 mrad", gyro_scale([[0, 0.005, 0], [0.005, 0, -0.004], [0, -0.004, 0]]), False),
    ("camera", "camera 1 off 2 mm", camera(1, 0.002, 0.0), True),
    ("camera", "camera 1 off 5 mm", camera(1, 0.005, 0.0), True),
    ("camera", "camera 1 off 20 mm", camera(1, 0.020, 0.0), True),
    ("camera", "camera 1 off 0.2 deg", camera(1, 0.0, 0.2), True),
    ("camera", "camera 1 off 0.5 deg", camera(1, 0.0, 0.5), True),
    ("camera", "camera 1 off 1 deg", camera(1, 0.0, 1.0), True),
    ("camera", "camera 1 off 5 mm + 0.5 deg", camera(1, 0.005, 0.5), True),
    ("camera", "camera 1 off 20 mm + 1 deg", camera(1, 0.020, 1.0), True),
    ("camera", "camera 1 off 5 deg", camera(1, 0.0, 5.0), True),
]

SHORT_PLAYERS = [(0, "default"), (1, "tall"), (2, "fast-forehand")]
SHORT_FAULTS = ("IMU clock 30 ms late", "IMU clock 0.5 s late", "IMU clock 0.5 s early", "IMU clock +60 ppm",
                "IMU clock +200 ppm", "IMU clock -200 ppm", "mount 0.2 deg about y", "mount 90 deg about z",
                "lever arm 50 mm xyz")

MOUNT_SESSIONS = [  # (seed, player, rig layout or None, cameras or None): the --mount-set sessions, 6 strokes
    (3, "fast-forehand", None, None), (4, "fast-forehand", None, None), (5, "fast-forehand", None, None),
    (6, "default", None, None), (7, "left", None, None), (8, "short", None, None), (9, "wide", None, None),
    (10, "left-forehand", None, None), (11, "slow-close", None, None), (12, "tall", "square", 3),
    (13, "default", "asymmetric5", 4),
]
"""Seed 12's square layout is symmetric under 90° about the face normal: the optical stage tells its
labellings apart by the IMU's "up" seen through the mount (mocap.optical._gravity), so a mount typed
90° off about that normal turns the tracked paddle frame with it; only the lever arm shows it (session.json's
IMU position turned by the symmetry), and the fusion runs again with the mount turned back (fusion.json
``layout_turn``). The arbitrary 150° mount's up fits none of the square's labellings: the labeller takes the
least misfit one, the mount estimate finds the mount in that (turned) frame, and the lever arm shows the turn.

On fast-forehand seeds 3-5 every mount fault that is not an axis slip ends at the mount the nominal session's
own check points to (its ``stated_check`` angle, 0.04-0.07°, chi2 2-7 for 3 dof): the innovations' own
optimum. It is pixel noise, not a bias: with the IMU and pixels noise-free the check is 0.002° off, with a
fifth of the pixel noise 0.013°; so those rows are at 2.0-2.4x nominal, which uses the exact mount.
Why that costs the whole offset (measured; ``benchmarks/mount_limit.py``): the filter's sensor orientation
does not depend on the mount (the accelerometer against the optical positions pins it), the paddle's is it
turned by the mount, so the fused orientation error minus the fault-free one is a constant in the paddle
frame (RMS about its mean 0.0015-0.003° of 0.036-0.056°), about the mount's error; position is unchanged.
Once the mount is unknown only the optical orientations pin that offset: the refinement's sigma is their
standard error (seed 3: 0.031/0.034/0.014° against 0.037/0.032/0.015° per axis) and holds: over 20
fast-forehand seeds (3-22, 5° fault) the mount errors' RMS is 0.049° against a sigma of 0.049°, mean chi2
3.2 (3 dof). The mount rows print the ratio expected at that sigma (:func:`expected_ratio`): 1.8-2.9x on
seeds 3-5, median 2.14x over the 20, where 10 are above 2x (12 expected): an efficient estimate of a
mount the session must find itself cannot meet 2x on such a session.
Tried, measured on seeds 3-4, and not kept: extra gyro noise proportional to |ω| for the mount's uncertainty
(or a larger ``scale_sigma``) lets the optical weigh more but raises the faulty rows (seed 3: 0.058 → 0.058-0.064°,
seed 4: 0.063 → 0.063-0.067°, a scale_sigma of 1-2 % up to 0.085°);
the mount from the fused trajectory (sensor orientation against the optical poses, plain or covariance-
weighted means) is no closer to the truth over 20 seeds (RMS 0.043°, 0.063° against the refinement's 0.042°).
Other players on the same seeds 3-5 (``benchmarks/mount_limit.py --player P --seeds 3-5``, 5° fault): the
backhand players on their rig pin the mount better, default 1.06/1.60/1.26x (sigma 0.021-0.022°), wide
1.20/1.08/1.08x (0.022-0.035°); the left-forehand player on the forehand rig is like the fast forehand,
4.33/2.64/1.23x (sigma 0.046-0.050°), and over seeds 3-13 3 of 11 above 2x with mean chi2 3.1 for 3 dof:
its sigma holds, so it is the same limit (forehands on the forehand rig), not a defect of the estimate."""
MOUNT_FAULTS = ("mount 0.2 deg about y", "mount 5 deg about x", "mount 90 deg about z", "mount arbitrary 150 deg",
                "lever arm 50 mm xyz")

EXPECTED = {  # warning codes that name each fault group (and the words that name it in an error)
    "offset": ("time_offset", "clock offset"), "drift": ("clock_drift", "drift"),
    "mount": ("imu_mount_rotation", "mount rotation"), "lever": ("lever_arm", "lever arm"),
    "camera": ("camera_bias", "camera"), "gyro": ("gyro_scale", "gyro scale"),
}


# --- running and scoring --------------------------------------------------------------------------

def run(rec, reference):
    """Fuse ``rec``; returns (errors or None, fusion.json info ({} when stopped), error message or None, cpu s)."""
    c = time.process_time()
    try:
        res = fuse(rec)
    except InputError as exc:
        return None, {}, str(exc), time.process_time() - c
    est = res.trajectory.between(reference.t[0], reference.t[-1])
    e = {**trajectory_errors(est, reference), **orientation_split(est, reference)}
    return e, res.info, None, time.process_time() - c


def orientation_split(est, reference) -> dict:
    """The orientation error (paddle frame) split into its mean over the session, a constant offset
    (``orientation_offset_deg``, the norm of the mean rotation vector), and the RMS about it
    (``orientation_varying_deg``): a wrong mount is an offset."""
    ref = reference.interpolate(est.t)
    e = quat.log(quat.multiply(quat.conjugate(ref.q), est.q))          # est = ref exp(e), paddle frame
    mean = e.mean(axis=0)
    return {"orientation_offset_deg": float(np.rad2deg(np.linalg.norm(mean))),
            "orientation_varying_deg": float(np.rad2deg(np.sqrt(np.mean(np.sum((e - mean) ** 2, axis=1)))))}


def expected_ratio(info, nominal) -> float | None:
    """With a mount rotation found from the session (fusion.json ``mount_refinement.orientation_sigma_deg``
    ``σ``, the mount's own uncertainty): the orientation ratio to nominal expected at that uncertainty,
    ``sqrt(v² + σ²) / e₀`` (``nominal``: :func:`run`'s errors, ``v`` its orientation error about its
    paddle-frame mean, ``e₀`` its RMS). A mount error is a constant offset of the fused orientation in the
    paddle frame, which only the session's optical orientations pin once the mount is unknown (with it
    known, the accelerometer against the optical positions pins it too). None when the mount used is
    exact or was not refined."""
    sigma = info.get("mount_refinement", {}).get("orientation_sigma_deg")
    if sigma is None:
        return None
    return float(np.hypot(nominal["orientation_varying_deg"], sigma) / nominal["orientation_deg"])


def data_limit(info, nominal) -> str:
    """The mount sigma and :func:`expected_ratio` for a table row (empty without them)."""
    expected = expected_ratio(info, nominal)
    if expected is None:
        return ""
    return f"; mount sigma {info['mount_refinement']['orientation_sigma_deg']:.3f} deg: expected {expected:.2f}x"


def mount_used(info, paddle):
    """The IMU mount the fusion used (sensor → paddle quaternion, lever arm in the paddle frame, m),
    ``paddle`` the session.json values it was given."""
    q, p = np.asarray(paddle.imu_quaternion, float), np.asarray(paddle.imu_position, float)
    rot, lev, ref = info.get("imu_mount_rotation", {}), info.get("lever_arm", {}), info.get("mount_refinement", {})
    if "layout_turn" in info:           # fused again with the rotation turned back by the layout's symmetry
        q = np.asarray(info["layout_turn"]["quaternion_used"], float)
    if rot.get("applied"):
        q = np.asarray(rot["quaternion_estimated"], float)
    if lev.get("applied"):
        p = np.asarray(lev["imu_position_used_m"], float)
    if ref.get("applied"):
        q = np.asarray(ref.get("quaternion_used", q), float)
        p = np.asarray(ref.get("imu_position_used_m", p), float)
    return q, p


def mount_error(info, faulty, right) -> str:
    """How far the mount the fusion used is from the right one (``right``: the recording's paddle
    before the fault): rotation deg, lever arm mm."""
    q, p = mount_used(info, faulty)
    dq = quat.multiply(quat.conjugate(np.asarray(right.imu_quaternion, float)), q)
    return (f"mount off {np.rad2deg(np.linalg.norm(quat.log(dq))):.3f} deg, "
            f"lever off {1e3 * np.linalg.norm(p - np.asarray(right.imu_position, float)):.2f} mm")


def verdict(group, e, warnings, stopped, nominal):
    codes = [w["code"] for w in warnings]
    named = any(c.startswith(EXPECTED[group][0]) and not c.endswith(("_unidentified", "_unchecked"))
                for c in codes)
    named = named or bool(stopped and EXPECTED[group][1] in stopped)
    corrected = any(c.endswith("_corrected") or c.endswith("_applied") or c.endswith("_refined") for c in codes)
    if stopped:
        return named, corrected, "stopped (exit 2)", True
    ratio = max(e["position_mm"] / nominal["position_mm"], e["orientation_deg"] / nominal["orientation_deg"])
    silent_bad = ratio > 10 and not codes
    ok = ratio <= 2.0 and named and not silent_bad
    return named, corrected, f"{ratio:6.2f}x", ok


def table(title, rec, reference, faults):
    print(f"\n== {title} ==")
    nominal, info0, err0, cpu0 = run(rec, reference)
    warn0 = info0.get("warnings", [])
    if err0:
        print(f"  nominal session failed: {err0}")
        return []
    check = info0.get("imu_mount_rotation", {}).get("stated_check", {})
    own = (f"; own mount check: chi2 {check['chi2']:.1f}, {check['angle_deg']:.3f} deg, "
           f"{'consistent' if check['consistent'] else 'DIFFERS'}") if "chi2" in check else ""
    print(f"  nominal: {nominal['position_mm']:.3f} mm / {nominal['orientation_deg']:.3f} deg (offset "
          f"{nominal['orientation_offset_deg']:.3f}, about it {nominal['orientation_varying_deg']:.3f}), "
          f"warnings {[w['code'] for w in warn0] or 'none'} ({cpu0:.1f} s CPU){own}")
    print(f"  {'fault':<28} {'pos mm':>9} {'ori deg':>8} {'ratio':>8}  {'named':>5} {'fixed':>5} {'target':>6}  "
          f"warnings / error")
    rows = []
    for group, label, inject, _ in faults:
        faulty = inject(rec)
        e, info, err, cpu = run(faulty, reference)
        warnings = info.get("warnings", [])
        named, corrected, ratio, ok = verdict(group, e, warnings, err, nominal)
        pos = f"{e['position_mm']:9.3f} {e['orientation_deg']:8.3f}" if e else f"{'-':>9} {'-':>8}"
        what = err if err else ", ".join(f"{w['code']}={_short(w.get('value'))}" for w in warnings) or "-"
        if group in ("mount", "lever") and not err:     # against the recording's own mount (sim: the truth)
            what += f"  [{mount_error(info, faulty.rig.paddle, rec.rig.paddle)}{data_limit(info, nominal)}]"
        print(f"  {label:<28} {pos} {ratio:>8}  {_yn(named):>5} {_yn(corrected):>5} {_ok(ok):>6}  {what}")
        rows.append((f"{label} ({title.split(';')[0].split('(')[-1]})", ok, _why(named, ratio, ok)))
    return rows


def _why(named, ratio, ok) -> str:
    """Why a row missed its target (empty when it met it): over 2x nominal and / or the fault not named."""
    if ok:
        return ""
    why = [f"{ratio.strip()} nominal"] if ratio.strip().endswith("x") and float(ratio.strip()[:-1]) > 2.0 else []
    return ", ".join(why + ([] if named else ["not named"])) or "silent and over 10x"


def _short(v):
    if isinstance(v, (float, int)):
        return f"{v:.4g}"
    if isinstance(v, (list, tuple)) and len(v) <= 4:
        return "[" + ",".join(f"{x:.3g}" if isinstance(x, (float, int)) else str(x) for x in v) + "]"
    return str(v)


def _yn(flag):
    return "yes" if flag else "no"


def _ok(flag):
    return "OK" if flag else "MISSED"


def _rig(name):
    """The rig of ``--rig`` (a data/rigs name or a path), None for the player's own."""
    if name is None:
        return None
    path = Path(name) if name.endswith(".json") else DATA_DIR / "rigs" / f"{name}.json"
    return load_rig(path)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--strokes", type=int, default=12)
    ap.add_argument("--no-real", action="store_true", help="skip the BROAD recording")
    ap.add_argument("--real-only", action="store_true", help="skip the simulated session (only the BROAD rows)")
    ap.add_argument("--short", action="store_true", help="the short-session rows (6 strokes, 3 seeds/players)")
    ap.add_argument("--mount-set", action="store_true", help="the mount and lever rows on 11 more 6-stroke sessions")
    ap.add_argument("--only", default=None, help="run only the fault groups given (comma list: offset,mount,...)")
    ap.add_argument("--seeds", default=None, help="--mount-set: only these sessions' seeds (comma list: 3,4,5)")
    ap.add_argument("--player", default=None, help="the simulated session's player (mocap.sim.PLAYERS)")
    ap.add_argument("--rig", default=None, help="the simulated session's rig: a data/rigs name or a rig JSON path")
    ap.add_argument("--seed", type=int, default=0, help="the simulated session's seed (default 0)")
    args = ap.parse_args(argv)
    faults = [f for f in FAULTS if args.only is None or f[0] in args.only.split(",")]
    rows = []
    if args.short:
        for seed, name in SHORT_PLAYERS:
            rec = simulate_session(n_strokes=6, seed=seed, player=player(name))
            rows += table(f"short simulated session (6 strokes, seed {seed}, player {name}; error against truth)",
                          rec, Trajectory.from_frame(rec.truth), [f for f in faults if f[1] in SHORT_FAULTS])
    elif args.mount_set:
        seeds = None if args.seeds is None else {int(k) for k in args.seeds.split(",")}
        for seed, name, layout, cams in MOUNT_SESSIONS:
            if seeds is not None and seed not in seeds:
                continue
            rig = make_rig(layout, n_cameras=cams) if layout else None
            rec = simulate_session(rig=rig, n_strokes=6, seed=seed, player=player(name))
            where = f", rig {layout} with {cams} cameras" if layout else ""
            rows += table(f"mount set (6 strokes, seed {seed}, player {name}{where}; error against truth)",
                          rec, Trajectory.from_frame(rec.truth), [f for f in faults if f[1] in MOUNT_FAULTS])
    elif not args.real_only:
        rec = simulate_session(rig=_rig(args.rig), n_strokes=args.strokes, seed=args.seed,
                               player=player(args.player) if args.player else None)
        truth = Trajectory.from_frame(rec.truth)
        who = "".join(f", {k} {v}" for k, v in (("player", args.player), ("rig", args.rig)) if v)
        rows = table(f"simulated session ({args.strokes} strokes, seed {args.seed}{who}; error against truth)",
                     rec, truth, faults)
    real = SHARED / REAL
    own = args.player or args.rig or args.seed
    if not (args.no_real or args.short or args.mount_set or own) and (real / "session.json").is_file():
        rec = Recording.load(real)
        reference = optical_trajectory(optical_observations(rec))
        rows += table(f"real: {REAL} (BROAD, Laidig et al. 2021, CC BY 4.0; error against its optical "
                      f"poses)", rec, reference, [f for f in faults if not f[3]])
    missed = [(label, why) for label, ok, why in rows if not ok]
    print(f"\n  targets met {len(rows) - len(missed)} of {len(rows)}" + ("; missed:" if missed else ""))
    for label, why in missed:
        print(f"    {label}: {why}")


if __name__ == "__main__":
    main()
