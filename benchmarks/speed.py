"""Speed benchmark (issue 18): the project's hot paths and their peers, interleaved in one run.

Run: ``python benchmarks/speed.py [--strokes 10 | --minutes 10] [--rounds 3] [--balls 4] [--compare TREE]``.

Every round runs each measurement once, in turn (so a slow spell of the shared machine hits all of
them alike); each figure is the best of the rounds, CPU time of this process (one thread):

* **fuse** smoothed and causal on a default simulated session (``simulate_session``, ``--strokes``
  strokes, seed 0; the 50-stroke default session lasts 160 s, 10 strokes ≈ 35 s keep a run short;
  ``--minutes 10``: the 10-minute session of the issue's target, which is also a 2-camera 60 Hz /
  400 Hz IMU session, the default rig), × real time, optical observations
  computed once beforehand, with the compiled filter and, on sessions up to 2 minutes, with
  ``compiled=False`` (the numpy filter loop it replaced, same results to rounding) side by side;
  the compile time of a first run (numba's cache) is excluded by a warm-up fuse;
* peers on the same IMU stream: **imufusion**'s C AHRS (orientation only; skipped if not
  installed) and a **plain filterpy** Kalman filter (6 states, position and velocity driven by the
  accelerometer rotated by the truth orientation, optical position updates) — a floor of what one
  filterpy predict/update costs per sample, not an equivalent of the project's 15-state filter;
* **IK** µs per 5 ms control step with the full weighting: the Lagrangian network, the closed-form
  weighted least norm, the network with pybullet ``getClosestPoints`` body queries instead of the
  compiled distances (the code before them; the largest joint difference is printed) and pybullet
  ``calculateInverseKinematics`` (benchmarks/ik.py's set-up) on the first default pattern sampled at
  200 Hz and time-scaled by ``replay``, with the network's accuracy (paddle position error against
  the target, joint-limit violations);
* with ``--compare TREE`` (e.g. ``/work/main``): ``fuse`` smoothed and causal of this tree and of
  TREE, each in a fresh child process on the same saved recording (its observations computed and
  its kernels loaded by a warm-up fuse first, neither timed), interleaved round by round with the
  rest, printed side by side as × real time and TREE / this time;
* the **rally** (``--balls`` balls, default patterns) × real time by CPU;
* **start-up**: ``python -m strokelab --help`` wall time in a fresh interpreter, and its CPU time;
* ``--process`` (alone): ``strokelab process`` end to end on the saved session, × real time by the
  CPU time of the child process (interpreter start-up and imports included), this tree and, with
  ``--compare TREE``, TREE, interleaved round by round after an untimed warm-up run each (numba's
  cache), best of ``--rounds``; target ≥ 60×. Where the environment sets ``PYTHONDONTWRITEBYTECODE``
  every run compiles the project's modules from source (≈ 0.3 s); ``--bytecode`` gives the children
  the bytecode their warm-up run wrote, as a pip-installed strokelab has it. Then the CPU time of each
  stage and of its parts (optical tracking, filter, the files each stage writes, the report's figures),
  best of the rounds per row, from an in-process pipeline run per round and tree; ``--session DIR``:
  that recording instead of a simulated one (e.g. the 60-minute session of benchmarks/memory.py);
* ``--memory --session DIR`` (alone): the peak resident memory of ``strokelab fuse`` on DIR in a fresh
  process (benchmarks/memory.py's measure), this tree and ``--compare``, smallest of ``--rounds``;
  target ≤ 1 GB on a 60-minute session.

``--player NAME`` / ``--rig PATH``: the session of another simulated player (``mocap.sim.PLAYERS``) or
rig (``data/rigs/*.json``) instead of the default one (fuse only; e.g. the short-session target on
a second player and rig).

Ratios are printed against the issue's targets (fuse smoothed ≥ 200×, causal ≥ 300× on the
10-minute session; ≥ 150× on any 2-camera 60 Hz / 400 Hz IMU session, the figure printed for
sessions under 5 minutes; IK ≤ 60 µs and ≥ 4× faster than pybullet IK, rally ≥ 20×, start-up ≤ 1 s).
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

# benchmarks/<stage>.py would shadow the stage packages of the same name when run as a script
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402

from mocap.base import Trajectory  # noqa: E402
from mocap.base import rotations as quat  # noqa: E402
from mocap.fusion import fuse  # noqa: E402
from mocap.optical import optical_observations, optical_trajectory  # noqa: E402
from mocap.sim import player, simulate_session  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def _cpu(fn) -> float:
    c = time.process_time()
    fn()
    return time.process_time() - c


def imufusion_ahrs(imu: np.ndarray):
    """imufusion's AHRS over the IMU rows ``[t, gx, gy, gz, ax, ay, az]`` (rad/s, m/s²); None if
    imufusion is not installed."""
    try:
        import imufusion
    except ImportError:
        return None
    ahrs = imufusion.Ahrs()
    ahrs.set_sample_period(float(np.median(np.diff(imu[:, 0]))))   # imufusion ≥ 1.3 API
    gyro_dps = np.degrees(imu[:, 1:4])
    acc_g = imu[:, 4:7] / 9.80665
    for g, a in zip(gyro_dps, acc_g):
        ahrs.update_no_magnetometer(g, a)
    return ahrs.get_quaternion()


def filterpy_kf(imu: np.ndarray, R_imu: np.ndarray, optical: Trajectory) -> np.ndarray:
    """A plain filterpy KalmanFilter: x = [p, v] (table frame), predicted with the accelerometer
    rotated into the table frame by ``R_imu`` (N, 3, 3), updated with the optical positions at their
    times; returns the positions (N, 3)."""
    from filterpy.kalman import KalmanFilter
    kf = KalmanFilter(dim_x=6, dim_z=3, dim_u=3)
    dt = float(np.median(np.diff(imu[:, 0])))
    kf.F = np.eye(6)
    kf.F[:3, 3:] = dt * np.eye(3)
    kf.B = np.vstack([0.5 * dt * dt * np.eye(3), dt * np.eye(3)])
    kf.H = np.hstack([np.eye(3), np.zeros((3, 3))])
    kf.R *= 1e-6
    kf.Q = np.eye(6) * 1e-6
    kf.x = np.concatenate([optical.p[0], np.zeros(3)])
    gravity = np.array([0.0, 0.0, -9.80665])
    j, out = 0, np.empty((len(imu), 3))
    for i, row in enumerate(imu):
        kf.predict(u=R_imu[i] @ row[4:7] + gravity)
        while j < len(optical) and optical.t[j] <= row[0]:
            kf.update(optical.p[j])
            j += 1
        out[i] = kf.x[:3]
    return out


def ik_runs(pattern):
    """Closures timing the IK on the pattern sampled at 200 Hz (time-scaled by ``replay``): the network
    and the closed form (compiled loop, compiled body distances), the network with pybullet body
    queries (the code before the compiled distances) and pybullet IK; and the accuracy check."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from ik import errors, pybullet_ik
    sys.path.pop(0)
    from playback.robot import Arm, IKController, replay
    arm = Arm()
    # time-scaled so the joint velocity limits hold, as in benchmarks/ik.py
    target = replay(pattern.sample(200.0), arm, weighting="full", controller=IKController(arm, "full")).desired
    q0 = IKController(arm, "full").track(target).q[0]
    us = {}

    def track(solver, distances="compiled"):
        ctl = IKController(arm, "full", solver=solver)
        ctl.weighting.body.distances = distances
        res = ctl.track(target)
        key = solver if distances == "compiled" else f"{solver} {distances}"
        us[key] = res.step_us
        us[f"q {key}"] = res.q
        if key == "network":
            us["accuracy"] = (errors(arm, res.q, target)[0],
                              int(((res.q < arm.lower) | (res.q > arm.upper)).sum()))

    def pyb():
        us["pybullet"] = pybullet_ik(arm, target, q0)[1]

    return us, (lambda: track("network"), lambda: track("closed"), lambda: track("network", "pybullet"), pyb)


_CHILD = """
import json, sys, time, warnings
warnings.simplefilter("ignore")
from mocap.io import load_recording
from mocap.fusion import fuse
from mocap.optical import optical_observations
rec = load_recording(sys.argv[1])
obs = optical_observations(rec)
fuse(rec, observations=obs)
out = {}
for causal in (False, True):
    c = time.process_time()
    r = fuse(rec, observations=obs, causal=causal)
    out["causal" if causal else "smoothed"] = time.process_time() - c
out["duration"] = r.trajectory.duration
print(json.dumps(out))
"""


def fuse_in(tree: Path, rec_dir: Path) -> dict:
    """CPU seconds of ``fuse`` smoothed and causal on the recording ``rec_dir`` with the code of
    ``tree``, in a fresh child process (one thread), after an untimed warm-up fuse."""
    env = dict(os.environ, PYTHONPATH=str(tree), OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-c", _CHILD, str(rec_dir)], env=env, check=True, capture_output=True,
                         text=True, cwd=str(tree))
    import json
    return json.loads(out.stdout.strip().splitlines()[-1])


def startup() -> tuple:
    """``(wall s, CPU s)`` of ``python -m strokelab --help`` in a fresh interpreter (CPU: user + system
    of the child, from ``getrusage``)."""
    import resource
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "strokelab", "--help"], env=env, check=True, capture_output=True)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def process_in(tree: Path, rec_dir: Path, out: Path, pycache: Path | None = None) -> float:
    """CPU seconds (user + system) of ``python -m strokelab process rec_dir --out out`` with the code
    of ``tree``, in a child process (one thread), interpreter start-up included; with ``pycache``
    the child reads and writes bytecode there (``PYTHONPYCACHEPREFIX``, even where the environment
    says ``PYTHONDONTWRITEBYTECODE``), as a pip-installed strokelab has it."""
    env = dict(os.environ, PYTHONPATH=str(tree), OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    if pycache is not None:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        env["PYTHONPYCACHEPREFIX"] = str(pycache)
    import resource
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run([sys.executable, "-m", "strokelab", "process", str(rec_dir), "--out", str(out), "--force"],
                   env=env, check=True, capture_output=True, cwd=str(tree))
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


_STAGES_CHILD = """
import gc, importlib, json, sys, time
start = time.process_time()
import strokelab.pipeline as pipeline
from strokelab.commands.process import GC_THRESHOLD
cpu = {"imports": time.process_time() - start}
def timed(key, fn):
    def run(*a, **k):
        c = time.process_time()
        try:
            return fn(*a, **k)
        finally:
            cpu[key] = cpu.get(key, 0.0) + time.process_time() - c
    return run
for name, fn in list(pipeline._RUNNERS.items()):
    pipeline._RUNNERS[name] = timed(name, fn)
for module, owner, attr, key in WRAPPED:
    holder = importlib.import_module(module)
    holder = getattr(holder, owner) if owner else holder
    setattr(holder, attr, timed(key, getattr(holder, attr)))
gc.set_threshold(*GC_THRESHOLD)
pipeline.process(sys.argv[1], sys.argv[2], force=True)
cpu["total"] = time.process_time() - start
print(json.dumps(cpu))
"""
"""One in-process ``strokelab process`` (as the command runs it) with the CPU time of each stage and
of the parts below wrapped, printed as JSON; ``imports``: the pipeline module and what it imports."""

_WRAPPED = (("mocap.io", "Recording", "load", "load"),
            ("mocap.optical", "", "optical_observations", "fuse: optical tracking"),
            ("mocap.fusion", "", "fuse", "fuse: filter"),
            ("mocap.fusion", "FusionResult", "save", "fuse: writing trajectory.csv, fusion.json"),
            ("mocap.base", "", "write_csv", "segment: writing segments.csv, rejected.csv"),
            ("segment.strokes", "StrokeSet", "save", "segment: writing strokes.npz"),
            ("patterns.patternset", "PatternSet", "save", "learn: writing patterns.json"),
            ("playback.robot", "Replay", "save", "replay: writing replay.csv, replay.json"),
            ("strokelab.report", "", "_png", "report: figures drawn"),
            ("strokelab.report", "", "write_text", "report: writing report.html"))
"""(module, class or "", attribute, "stage: part") of the parts ``--process`` times inside the stages."""


def stages_in(tree: Path, rec_dir: Path, out: Path) -> dict:
    """CPU seconds per stage and part (:data:`_WRAPPED`) of one in-process pipeline run with the code
    of ``tree`` (a child process, one thread)."""
    import json
    env = dict(os.environ, PYTHONPATH=str(tree), OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    code = f"WRAPPED = {_WRAPPED!r}\n" + _STAGES_CHILD
    run = subprocess.run([sys.executable, "-c", code, str(rec_dir), str(out)], env=env, check=True,
                         capture_output=True, text=True, cwd=str(tree))
    return json.loads(run.stdout.strip().splitlines()[-1])


def _print_stages(best: dict, trees: list) -> None:
    """The per-stage CPU table of ``--process`` (best of the rounds per row), trees side by side."""
    from strokelab.pipeline import STAGES
    names = list(best[trees[0][0]])
    keys = ["imports", "load"] + [k for stage in STAGES for k in [stage] + [n for n in names
                                                                             if n.startswith(stage + ":")]]
    print("\nCPU by stage and part, in-process pipeline (s, best of the rounds per row; a part is inside its "
          "stage):")
    print(f"  {'':44s}" + "".join(f"{name:>10s}" for name, _ in trees))
    for key in keys + ["total"]:
        label = "  " + key.split(": ", 1)[1] if ": " in key else key
        print(f"  {label:44s}" + "".join(f"{best[name].get(key, float('nan')):10.2f}" for name, _ in trees))
    print(f"  {'writing, all the files above':44s}" + "".join(
        f"{sum(v for k, v in best[name].items() if ': writing' in k):10.2f}" for name, _ in trees))


def _process_session(args, tmp: Path) -> tuple:
    """``(folder, duration s)`` of the recording ``--process`` runs on: ``--session`` as it is, or a
    default session of ``--strokes`` simulated into ``tmp``."""
    if args.session is not None:
        from mocap.io import read_recording
        imu = read_recording(args.session, skip=("truth", "strokes", "markers", "markers3d", "poses")).imu
        return args.session, float(imu["t"].iloc[-1] - imu["t"].iloc[0])
    rec = simulate_session(n_strokes=args.strokes, seed=0)
    rec.save(tmp / "rec")
    return tmp / "rec", float(rec.imu["t"].iloc[-1] - rec.imu["t"].iloc[0])


def memory_main(args) -> int:
    """``--memory``: peak resident memory of ``strokelab fuse`` on ``--session`` (benchmarks/memory.py's
    fresh-process measurement), this tree and ``--compare`` interleaved, smallest of ``--rounds``."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from memory import TARGET_MB, measure
    sys.path.pop(0)
    trees = [("this", ROOT)] + ([("compare", args.compare.resolve())] if args.compare is not None else [])
    best: dict[str, tuple] = {}
    for _ in range(args.rounds):
        for name, tree in trees:
            mb, cpu = measure(tree, "fuse", args.session)
            if name not in best or mb < best[name][0]:
                best[name] = (mb, cpu)
    print(f"session {args.session}: strokelab fuse peak RSS of the child, smallest of {args.rounds}")
    for name, tree in trees:
        mb, cpu = best[name]
        print(f"  {name:8s} {tree}: {mb:7.0f} MB ({cpu:.1f} s CPU)    ≤ {TARGET_MB:.0f} MB "
              f"({'met' if mb <= TARGET_MB else 'NOT met'})")
    return 0


def process_main(args) -> int:
    """``--process``: strokelab process end to end, this tree and ``--compare`` interleaved, best of the rounds."""
    import tempfile
    if args.minutes > 0:
        args.strokes = max(1, round(args.minutes * 60.0 / 3.05))
    trees = [("this", ROOT)] + ([("compare", args.compare)] if args.compare is not None else [])
    with tempfile.TemporaryDirectory(prefix="strokelab-process-") as tmp:
        rec_dir, duration = _process_session(args, Path(tmp))
        print(f"session: {rec_dir}, {duration:.0f} s; strokelab process, CPU of the child process, "
              f"best of {args.rounds}; " + ("with bytecode (written by the warm-up run)" if args.bytecode else
                                            "bytecode as the environment has it"
                                            + (" (PYTHONDONTWRITEBYTECODE: the project compiled from source every run)"
                                               if os.environ.get("PYTHONDONTWRITEBYTECODE") else "")), flush=True)
        caches = {name: Path(tmp) / f"pycache-{name}" if args.bytecode else None for name, _ in trees}
        for name, tree in trees:                      # warm-up: numba's cache loaded (or compiled), not timed
            process_in(tree, rec_dir, Path(tmp) / f"out-{name}", caches[name])
        best: dict[str, float] = {}
        parts: dict[str, dict] = {name: {} for name, _ in trees}
        for r in range(args.rounds):
            for name, tree in trees:
                cpu = process_in(tree, rec_dir, Path(tmp) / f"out-{name}", caches[name])
                best[name] = min(best.get(name, cpu), cpu)
                for key, value in stages_in(tree, rec_dir, Path(tmp) / f"out-{name}").items():
                    parts[name][key] = min(parts[name].get(key, value), value)
            print(f"  round {r + 1}: " + ", ".join(f"{n} {best[n]:.2f} s" for n, _ in trees), flush=True)
    _print_stages(parts, trees)
    this = duration / best["this"]
    print(f"\nstrokelab process end to end, this tree ({ROOT}): {this:6.1f}× real time ({best['this']:.2f} s CPU)"
          f"    ≥ 60× ({'met' if this >= 60 else 'NOT met'})")
    if args.compare is not None:
        print(f"  {args.compare}: {duration / best['compare']:6.1f}× ({best['compare']:.2f} s CPU); compare / this "
              f"time {best['compare'] / best['this']:.2f}")
    return 0


def rally_run(patterns, balls: int):
    from playback.rally import Rally, RallyConfig
    game = Rally(patterns, RallyConfig())
    out = {}

    def play():
        res = game.play(balls, seed=0)
        out["factor"] = res.simulated_time / res.cpu_time
    return out, play, game


def _parser() -> argparse.ArgumentParser:
    """The command line of this benchmark."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--strokes", type=int, default=10, help="strokes of the simulated session (50 = 160 s)")
    ap.add_argument("--minutes", type=float, default=0.0, help="a session of about this many minutes instead "
                    "(3.05 s per stroke: 10 = 197 strokes)")
    ap.add_argument("--compare", type=Path, help="another source tree whose fuse is timed side by side")
    ap.add_argument("--rounds", type=int, default=3, help="rounds; each figure is the best")
    ap.add_argument("--balls", type=int, default=4, help="rally balls per round")
    ap.add_argument("--fuse-only", action="store_true", help="only fuse, its peers and the start-up (no IK, rally)")
    ap.add_argument("--process", action="store_true", help="only strokelab process end to end (with --compare: "
                    "side by side)")
    ap.add_argument("--bytecode", action="store_true", help="--process: the children read the bytecode their "
                    "warm-up run wrote (PYTHONPYCACHEPREFIX in a temporary folder), as after a pip install, even "
                    "where PYTHONDONTWRITEBYTECODE is set")
    ap.add_argument("--session", type=Path, help="--process, --memory: this recording folder instead of a simulated "
                    "session (e.g. the 60-minute one benchmarks/memory.py simulates once into /tmp)")
    ap.add_argument("--memory", action="store_true", help="only the peak memory of strokelab fuse on --session "
                    "(with --compare: side by side)")
    ap.add_argument("--player", default="default", help="simulated player (mocap.sim.PLAYERS) of the fuse session")
    ap.add_argument("--rig", type=Path, help="rig JSON (data/rigs/*.json) of the fuse session (default rig)")
    return ap


def main(argv=None) -> int:
    ap = _parser()
    args = ap.parse_args(argv)
    if args.memory:
        if args.session is None:
            ap.error("--memory needs --session (a long recording, e.g. python benchmarks/memory.py's)")
        return memory_main(args)
    if args.process:
        return process_main(args)
    warnings.simplefilter("ignore")
    from strokelab.defaults import default_patterns

    if args.minutes > 0:
        args.strokes = max(1, round(args.minutes * 60.0 / 3.05))
    rec = simulate_session(n_strokes=args.strokes, seed=0, **_session_kwargs(args))
    if args.compare is not None:
        import tempfile
        tmp = tempfile.TemporaryDirectory(prefix="strokelab-speed-")
        rec_dir = Path(tmp.name) / "rec"
        rec.save(rec_dir)
    imu = rec.imu[["t", "gx", "gy", "gz", "ax", "ay", "az"]].to_numpy()
    duration = float(imu[-1, 0] - imu[0, 0])
    obs = optical_observations(rec)
    truth = Trajectory.from_frame(rec.truth).interpolate(imu[:, 0])
    R_imu = quat.to_matrix(truth.q)
    optical = optical_trajectory(obs)
    if not args.fuse_only:
        patterns = default_patterns()
        ik_us, ik_fns = ik_runs(patterns.patterns[0])
        rally, play, game = rally_run(patterns, args.balls)
    numpy_loop = duration <= 120.0         # the numpy loop runs at a few × real time: short sessions only
    print(f"session: {args.strokes} strokes, {duration:.0f} s, IMU {len(imu)} samples, player {args.player}, rig "
          f"{args.rig or 'default'} ({len(rec.rig.cameras)} cameras); {args.rounds} rounds, best of each (CPU time, "
          f"one thread)")
    best: dict[str, float] = {}

    def keep(name, value, low=True):
        if name not in best or (value < best[name] if low else value > best[name]):
            best[name] = value

    warm = fuse(rec, observations=obs)             # numba: compiled once, or loaded from its cache
    if "compile" in warm.info:
        print(f"first fuse compiled the filter kernels: {warm.info['compile']['seconds']:.1f} s (excluded)")
    for r in range(args.rounds):
        keep("fuse smoothed s", _cpu(lambda: fuse(rec, observations=obs)))
        keep("fuse causal s", _cpu(lambda: fuse(rec, observations=obs, causal=True)))
        if numpy_loop:
            keep("fuse smoothed numpy s", _cpu(lambda: fuse(rec, observations=obs, compiled=False)))
            keep("fuse causal numpy s", _cpu(lambda: fuse(rec, observations=obs, causal=True, compiled=False)))
        cpu = _cpu(lambda: imufusion_ahrs(imu))
        if imufusion_ahrs(imu[:2]) is not None:
            keep("imufusion s", cpu)
        keep("filterpy s", _cpu(lambda: filterpy_kf(imu, R_imu, optical)))
        if not args.fuse_only:
            for fn in ik_fns:
                fn()
            for k in ("network", "closed", "network pybullet", "pybullet"):
                keep(f"ik {k} us", ik_us[k])
            play()
            keep("rally x", rally["factor"], low=False)
        wall, cpu = startup()
        keep("startup s", wall)
        keep("startup cpu s", cpu)
        if args.compare is not None:
            for name, tree in (("this", ROOT), ("compare", args.compare)):
                child = fuse_in(tree, rec_dir)
                keep(f"{name} smoothed s", child["smoothed"])
                keep(f"{name} causal s", child["causal"])
        print(f"  round {r + 1} done", flush=True)
    if not args.fuse_only:
        game.close()
    stages = fuse(rec, observations=obs).info["timing_stages"]
    print("fuse smoothed CPU by stage (s): " + ", ".join(f"{k.removesuffix('_s')} {v:.2f}" for k, v in stages.items()))

    ok = lambda flag: "met" if flag else "NOT met"  # noqa: E731
    _print_fuse(best, duration, numpy_loop, ok)
    if not args.fuse_only:
        _print_ik_and_rally(best, ik_us, ok)
    print(f"strokelab --help start-up             {best['startup s']:7.2f} s    ≤ 1 s ({ok(best['startup s'] <= 1)}); "
          f"CPU {best['startup cpu s']:.2f} s")
    if args.compare is not None:
        _print_compare(best, duration, args.compare)
        tmp.cleanup()
    return 0


def _session_kwargs(args) -> dict:
    """``simulate_session`` keywords of ``--player`` / ``--rig``."""
    from mocap.io import load_rig
    out = {} if args.player == "default" else {"player": player(args.player)}
    if args.rig is not None:
        out["rig"] = load_rig(args.rig)
    return out


def _print_fuse(best, duration, numpy_loop, ok) -> None:
    sm, ca = duration / best["fuse smoothed s"], duration / best["fuse causal s"]
    print("\nfigure                                  value      target")
    if duration < 300.0:        # the short-session target: any 2-camera 60 Hz / 400 Hz session
        print(f"fuse smoothed                         {sm:7.1f}×    ≥ 150× on any session ({ok(sm >= 150)}); "
              f"≥ 200× on the 10-minute one")
        print(f"fuse causal                           {ca:7.1f}×    ≥ 150× on any session ({ok(ca >= 150)}); causal / "
              f"smoothed time {best['fuse causal s'] / best['fuse smoothed s']:.2f}")
    else:
        print(f"fuse smoothed                         {sm:7.1f}×    ≥ 200× ({ok(sm >= 200)})")
        print(f"fuse causal                           {ca:7.1f}×    ≥ 300× ({ok(ca >= 300)}); causal / smoothed time "
              f"{best['fuse causal s'] / best['fuse smoothed s']:.2f}")
    if numpy_loop:
        print(f"  numpy filter loop (compiled=False)  {duration / best['fuse smoothed numpy s']:7.1f}× smoothed, "
              f"{duration / best['fuse causal numpy s']:.1f}× causal; compiled / numpy speed "
              f"{best['fuse smoothed numpy s'] / best['fuse smoothed s']:.2f} smoothed, "
              f"{best['fuse causal numpy s'] / best['fuse causal s']:.2f} causal")
    if "imufusion s" in best:
        print(f"imufusion AHRS (orientation only)     {duration / best['imufusion s']:7.1f}×    "
              f"fuse smoothed / imufusion time {best['fuse smoothed s'] / best['imufusion s']:.1f}")
    else:
        print("imufusion                             not installed (pip install imufusion)")
    print(f"plain filterpy KF (6 states)          {duration / best['filterpy s']:7.1f}×    "
          f"fuse smoothed / filterpy time {best['fuse smoothed s'] / best['filterpy s']:.2f}")


def _print_compare(best, duration, tree) -> None:
    print(f"\nfuse in child processes, this tree ({ROOT}) vs {tree}:")
    for mode in ("smoothed", "causal"):
        this, other = best[f"this {mode} s"], best[f"compare {mode} s"]
        print(f"  {mode:9s} this {duration / this:7.1f}× ({this:.2f} s)   compare {duration / other:7.1f}× "
              f"({other:.2f} s)   compare / this time {other / this:.2f}")


def _print_ik_and_rally(best, ik_us, ok) -> None:
    net, closed, pyb = best["ik network us"], best["ik closed us"], best["ik pybullet us"]
    before = best["ik network pybullet us"]
    pe, viol = ik_us["accuracy"]
    dq = float(np.abs(ik_us["q network"] - ik_us["q network pybullet"]).max())
    print(f"IK network (full weighting)           {net:7.1f} µs  ≤ 60 µs ({ok(net <= 60)}); "
          f"pybullet / network {pyb / net:.2f} (≥ 4: {ok(pyb / net >= 4)}); pos RMSE {pe * 1e3:.4f} mm, "
          f"{viol} limit violations")
    print(f"IK closed form                        {closed:7.1f} µs  network / closed {net / closed:.2f}")
    print(f"IK network, pybullet body queries     {before:7.1f} µs  (the body distances before; / network "
          f"{before / net:.1f}); joints differ by {dq:.1e} rad")
    print(f"IK pybullet calculateInverseKinematics{pyb:7.1f} µs")
    print(f"rally by CPU                          {best['rally x']:7.2f}×    ≥ 20× ({ok(best['rally x'] >= 20)})")


if __name__ == "__main__":
    raise SystemExit(main())
