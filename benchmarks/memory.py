"""Benchmark: peak memory of ``strokelab fuse`` on a long simulated session (issue 18: ≤ 1 GB at 60 min).

A session of ``--minutes`` (default 60; 1190 normal backhand strokes ≈ 62 min) is simulated once
with ``strokelab simulate`` into ``--session`` (default ``/tmp/strokelab-memory-<minutes>min``) and
reused when present. Each measurement runs in a fresh subprocess, so its peak resident memory
(``ru_maxrss``, imports included) belongs to that one run:

- ``imports`` — the interpreter with numpy, pandas, numba and the stages imported;
- ``read`` — :func:`mocap.io.read_recording` as ``fuse`` reads it (truth and truth strokes skipped);
- ``read + optical`` — the same plus :func:`mocap.optical.optical_observations`;
- ``fuse`` — the whole ``strokelab fuse REC --out OUT`` command, writing trajectory.csv.

``--compare TREE`` runs the same in another source tree (e.g. ``/work/main``) interleaved with this
one, each row best of ``--repeats`` (smallest peak; CPU seconds of that run). The kernels compile
on a tree's first run (numba, cached): warm both trees with a short fuse before measuring.

Usage: ``python benchmarks/memory.py [--minutes 60] [--session DIR] [--compare TREE] [--repeats 1]
[--timeline N]`` (``--timeline``: where this tree's ``fuse`` peaks, sampled in-process).

Measured (issue 18, 62-min session, ``strokelab fuse`` under ``/usr/bin/time -v``, machine loaded ~20):
main (5ed0033) 1719 MB, branch ``memory`` 1112 MB, trajectory.csv and fusion.json byte-identical.
Branch ``memproc18`` (this script, ``--compare`` the previous head bcb81ef, load ~15): imports 176 MB
against 212, ``fuse`` **959 MB against 1115** (target met), outputs byte-identical. What changed: the
RTS gains (200 MB) go to a temporary file chunk by chunk (``mocap.fusion.GainStore``), ``P_pose``
(32 MB) is kept only when asked, the smoothed pass drops ``dx``/``p``/``v``/``R`` and ``e``,
scipy.signal is not imported, the camera check after the filter interpolates per frame and the blob
table is dropped after the filter. The peak (in-process sampler) is now at the end of the IMU-rate
output / ``filter_report`` (≈ 980 MB sampled): the trajectory (167 MB) beside the epoch grid
(≈ 100 MB, a second copy of the IMU stream with the frame times inserted) and the recording's own
IMU block (84 MB), which the caller's ``Recording`` holds.

That 959 MB was measured on the ``memproc18`` worktree alone (its run of 21:59, before that branch
and four others were merged at 22:29; not re-measured here), not on 2ad55fd; the merged tree 2ad55fd
(and main 916c360) measured 1050 / 1043 MB on the same recording. Not the environment: on 916c360
numpy's huge-page advice off (``NUMPY_MADVISE_HUGEPAGE=0``) 1048 against 1046 MB; on d7fe8e4
``MALLOC_ARENA_MAX=1`` 928 against 928, ``MALLOC_MMAP_THRESHOLD_=262144`` 918; ``TMPDIR`` unset and
``/tmp`` on disk (the RTS gains' file is page cache, not resident). A cold numba cache (kernels
compiled in the run) raises 916c360 to 1294 MB: warm both trees first.

Branch ``fmem`` (``--stages fuse --repeats 2 --compare`` 916c360, load ~14): **854 MB against
1046** (target met, 146 MB margin), CPU 35.5 against 34.4 s; trajectory.csv byte-identical,
fusion.json equal but its timings. What changed: imu.csv's arrays are the DataFrame's own blocks and
go to the filter without a copy (``mocap.io.stream_arrays``, 84 MB); the pixel rows are undistorted
in blocks (~200 MB of temporaries at the filter's set-up); the labelling's relabelling costs run a
block of frames at a time (~300 MB of temporaries, the optical stage's peak); the innovation RMS
without nanmean's copies; the final pass drops the innovations' ``hph``, the raw blob table before
the IMU-rate output and the grid's readings after it. The peak is now at the end of the IMU-rate
output (the trajectory, 167 MB, beside the epoch grid and the recording).
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TARGET_MB = 1000.0
SECONDS_PER_STROKE = 3737.2 / 1190
"""Simulated session length per stroke (s; default player, seed 0)."""

_CHILD = r"""
import resource, sys, time
stage, rec, out = sys.argv[1:4]
cpu = time.process_time()
def peak():
    print(f"PEAK {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3:.1f} "
          f"{time.process_time() - cpu:.2f}", file=sys.stderr)
if stage == "fuse":
    from strokelab.cli import main
    sys.argv = ["strokelab", "fuse", rec, "--out", out]
    try:
        main()
    finally:
        peak()
else:
    import mocap.fusion, mocap.optical, mocap.io, numba, pandas   # noqa: F401  (what fuse imports)
    if stage != "imports":
        rec = mocap.io.read_recording(rec, skip=("truth", "strokes"))
        if stage == "optical":
            mocap.optical.optical_observations(rec)
    peak()
"""

_TIMELINE = r"""
import os, sys, threading, time
rec, out, top = sys.argv[1], sys.argv[2], int(sys.argv[3])
main_id, peaks, done = threading.get_ident(), {}, []
def where():                            # frames walked by hand: no source lines read (linecache costs ~30 MB)
    frame, ours = sys._current_frames().get(main_id), []
    while frame is not None:
        if "/mocap/" in frame.f_code.co_filename or "/strokelab/" in frame.f_code.co_filename:
            ours.append(f"{os.path.basename(frame.f_code.co_filename)}:{frame.f_lineno} {frame.f_code.co_name}")
        frame = frame.f_back
    step = [f for f in ours if f.startswith("_fuse.py")] or ours             # the fusion step it is in
    return f"{ours[0]} (in {step[0]})" if ours else "start-up"
def sample():
    while not done:
        with open("/proc/self/statm") as fh:
            mb = int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1.024e6     # ru_maxrss's unit (KiB / 1000)
        at = where()
        peaks[at] = max(peaks.get(at, 0.0), mb)
        time.sleep(0.02)
threading.Thread(target=sample, daemon=True).start()
from strokelab.cli import main
sys.argv = ["strokelab", "fuse", rec, "--out", out]
try:
    main()
finally:
    done.append(1)
    for at, mb in sorted(peaks.items(), key=lambda kv: -kv[1])[:top]:
        print(f"{mb:8.0f} MB  {at}")
"""
"""``--timeline``: one in-process ``fuse`` with its resident memory sampled every 20 ms; the highest
sample at each innermost strokelab line (and the fusion step it is in), highest first."""

STAGES = (("imports", "imports"), ("read", "read"), ("optical", "read + optical"), ("fuse", "fuse"))


def session(folder: Path, minutes: float) -> Path:
    """The simulated session of ``minutes`` in ``folder``, simulated once (reused when present)."""
    if (folder / "session.json").is_file():
        return folder
    strokes = max(1, round(minutes * 60.0 / SECONDS_PER_STROKE))
    print(f"simulating {strokes} strokes into {folder} (once) ...", flush=True)
    subprocess.run([sys.executable, "-m", "strokelab", "simulate", str(folder), "--strokes", str(strokes)],
                   check=True, cwd=ROOT, env=_env(ROOT), stdout=subprocess.DEVNULL)
    return folder


def _env(tree: Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(tree)
    return env


def measure(tree: Path, stage: str, rec: Path) -> tuple:
    """Peak RSS (MB) and CPU time (s) of one stage run in a fresh interpreter on ``tree``'s code."""
    with tempfile.TemporaryDirectory() as out:
        run = subprocess.run([sys.executable, "-c", _CHILD, stage, str(rec), out], cwd=tree, env=_env(tree),
                             capture_output=True, text=True)
    lines = [ln for ln in run.stderr.splitlines() if ln.startswith("PEAK ")]
    if run.returncode != 0 or not lines:
        raise RuntimeError(f"{stage} on {tree} failed (exit {run.returncode}):\n{run.stderr[-2000:]}")
    mb, cpu = lines[-1].split()[1:]
    return float(mb), float(cpu)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--session", type=Path, help="recording folder (simulated there once if missing)")
    ap.add_argument("--compare", type=Path, help="another source tree to measure side by side (e.g. /work/main)")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--stages", default="imports,read,optical,fuse", help="comma-separated subset")
    ap.add_argument("--timeline", type=int, metavar="N", help="instead: where this tree's fuse peaks (the N "
                    "highest lines by sampled resident memory; the sampler thread adds a few MB)")
    args = ap.parse_args()
    rec = session(args.session or Path(tempfile.gettempdir()) / f"strokelab-memory-{args.minutes:g}min", args.minutes)
    if args.timeline:
        with tempfile.TemporaryDirectory() as out:
            subprocess.run([sys.executable, "-c", _TIMELINE, str(rec), out, str(args.timeline)], cwd=ROOT,
                           env=_env(ROOT), check=True)
        return
    trees = [("this tree", ROOT)] + ([("compare", args.compare.resolve())] if args.compare else [])
    wanted = args.stages.split(",")
    print(f"session {rec}; peak RSS per fresh process (MB), best of {args.repeats}; CPU s in brackets")
    print(f"{'stage':<16}" + "".join(f"{name:>22}" for name, _ in trees) + ("   ratio" if args.compare else ""))
    for stage, label in STAGES:
        if stage not in wanted:
            continue
        best = {}
        for _ in range(args.repeats):
            for name, tree in trees:                    # interleaved
                mb, cpu = measure(tree, stage, rec)
                if name not in best or mb < best[name][0]:
                    best[name] = (mb, cpu)
        row = f"{label:<16}" + "".join(f"{best[n][0]:>13.0f} ({best[n][1]:5.1f} s)" for n, _ in trees)
        if args.compare:
            row += f"   {best['this tree'][0] / best['compare'][0]:5.2f}×"
        if stage == "fuse":
            mb = best["this tree"][0]
            row += f"   target ≤ {TARGET_MB:.0f} MB: {'met' if mb <= TARGET_MB else 'NOT met'}"
        print(row, flush=True)


if __name__ == "__main__":
    main()
