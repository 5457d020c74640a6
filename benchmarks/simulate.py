"""Benchmark: how fast the stroke simulator writes a 10-minute session (target < 10 s, one core).

Run: ``python benchmarks/simulate.py [--minutes 10] [--frames-seconds 2]``.

Prints the time of simulating a session of about ten minutes in memory (per step), of writing
it as a recording folder (CSV), the real-time factor, and the frame-rendering rate for a short
excerpt. Times are CPU seconds of this (single-threaded) process — on a machine shared with other
jobs the wall time is longer and is printed alongside. The figures are rough.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")          # one core

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from mocap.sim import render_frames, simulate_session

STEPS = ["strokes (splines)", "IMU + truth", "cameras (blobs)", "metadata"]
"""The steps simulate_session reports through its progress callback."""


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0, help="session length to simulate (default 10)")
    parser.add_argument("--frames-seconds", type=float, default=2.0,
                        help="seconds of IR frames to render for the frame-rate figure (default 2)")
    args = parser.parse_args(argv)

    # ~3.1 s per stroke + rest on average: draw enough strokes, then report the real length.
    n_strokes = max(1, int(round(args.minutes * 60 / 3.1)))
    marks = []
    clock = time.process_time
    w0, t0 = time.perf_counter(), clock()
    rec = simulate_session(n_strokes=n_strokes, seed=0, progress=lambda d, n: marks.append(clock()))
    t_sim = clock() - t0
    duration = float(rec.truth["t"].iloc[-1])
    with tempfile.TemporaryDirectory() as tmp:
        t1 = clock()
        rec.save(Path(tmp) / "rec")
        t_save = clock() - t1
        wall = time.perf_counter() - w0
        size = sum(p.stat().st_size for p in (Path(tmp) / "rec").iterdir())
        t2 = clock()
        s0 = float(rec.strokes["t_start"].iloc[0])
        frames = render_frames(rec, Path(tmp) / "frames", t_range=(s0, s0 + args.frames_seconds))
        t_frames = clock() - t2
        n_frames = sum(len(f) for f in frames.values())
    total = t_sim + t_save
    per10 = total * 600.0 / duration
    print(f"simulated session: {n_strokes} strokes, {duration:.1f} s ({duration / 60:.1f} min), "
          f"{len(rec.imu)} IMU samples, {len(rec.markers)} blob rows, {size / 1e6:.1f} MB on disk")
    steps = np.diff([t0] + marks)                # CPU s per step
    for name, dt in zip(STEPS, steps):
        print(f"  {name:<20s} {dt:7.2f} s")
    print(f"  {'in memory total':<20s} {t_sim:7.2f} s")
    print(f"  {'writing CSV':<20s} {t_save:7.2f} s   (Recording.save, pandas to_csv)")
    print(f"10-minute session without frames: {per10:.2f} s CPU (target < 10 s: {'OK' if per10 < 10 else 'MISSED'}), "
          f"{wall * 600.0 / duration:.2f} s wall; real-time factor {duration / total:.0f}x")
    print(f"IR frames: {n_frames} frames in {t_frames:.2f} s = {n_frames / t_frames:.0f} frames/s "
          f"({t_frames / n_frames * 1e3:.1f} ms per frame, PNG writing included)")
    print("(shared machine: timings are rough)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
