"""Benchmark: loading (and validating) a 1-hour recording — time and peak memory.

A synthetic 1-hour session (400 Hz IMU + two 60 Hz cameras with ~3 blobs per frame; no
simulator involved) is written to a temporary folder. Each measurement runs in a fresh
subprocess so that its peak resident memory (``VmHWM``) belongs to that one load:

- ``Recording.load`` — the validating reader (parse once with explicit dtypes, check in place);
- bare ``pandas.read_csv`` of the same files with explicit dtypes and no checks (the parse floor);
- bare ``pandas.read_csv`` with default type inference (what a naive reader would do).

Printed per run: wall time, peak memory above the post-import baseline, and that peak divided by
the size of the loaded DataFrames ("x data"): a reader that holds everything twice would show
≥ 2. The machine is shared, so times are rough; compare the ratios measured side by side.

Usage: ``python benchmarks/recording.py [--minutes 60] [--repeats 2] [--keep DIR | --recording DIR]``
"""
from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

IMU_RATE = 400.0
CAMERA_RATE = 60.0
BLOBS = 3


def write_session(folder: Path, minutes: float, seed: int = 0) -> dict:
    """Write a synthetic v1 recording of ``minutes`` to ``folder``; returns row counts.

    The IMU turns about a fixed sensor axis, ``θ(t) = A sin(2π f t)``, so the gyro is
    ``θ'(t) n`` (rad/s, sensor frame) and the accelerometer reads gravity rotated into the sensor
    frame (m/s²) plus noise: plausible enough to pass the unit checks. Blobs are uniform pixels.
    """
    from mocap.base import rotations as quat
    from mocap.io import DEFAULT_RIG, load_rig
    from mocap.io import Recording

    rng = np.random.default_rng(seed)
    rig = load_rig(DEFAULT_RIG)
    duration = minutes * 60.0
    t = np.arange(int(duration * IMU_RATE)) / IMU_RATE
    axis = np.array([0.3, -0.5, 0.81])
    axis /= np.linalg.norm(axis)
    amp, freq = 1.2, 0.5
    theta = amp * np.sin(2 * np.pi * freq * t)
    rate = amp * 2 * np.pi * freq * np.cos(2 * np.pi * freq * t)
    q = np.column_stack([np.cos(theta / 2), np.sin(theta / 2)[:, None] * axis])
    gyro = rate[:, None] * axis + 1e-3 * rng.standard_normal((len(t), 3))
    accel = quat.rotate_inverse(q, np.array([0.0, 0.0, 9.81])) + 0.02 * rng.standard_normal((len(t), 3))
    imu = pd.DataFrame(np.column_stack([t, gyro, accel]), columns=["t", "gx", "gy", "gz", "ax", "ay", "az"])
    del gyro, accel, q, theta, rate

    frames = np.arange(int(duration * CAMERA_RATE)) / CAMERA_RATE
    names = rig.camera_names[:2]
    n = len(frames) * len(names) * BLOBS
    markers = pd.DataFrame({
        "t": np.repeat(frames, len(names) * BLOBS),
        "camera": pd.Categorical(np.tile(np.repeat(names, BLOBS), len(frames)), categories=names),
        "u": rng.uniform(0, 639, n), "v": rng.uniform(0, 479, n)})
    Recording(rig.to_session(), rig, {"imu": imu, "markers": markers}).save(folder)
    return {"imu": len(imu), "markers": len(markers)}


def _status(key: str) -> int:
    """A memory figure of this process from /proc/self/status (bytes): VmRSS now, VmHWM peak.

    VmHWM belongs to this process image (ru_maxrss would inherit the parent's peak at fork).
    """
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def child(mode: str, folder: str) -> None:
    """Run one load in this process and print its figures as JSON."""
    import mocap.io  # noqa: F401  (imports are part of the baseline)
    from mocap.io import read_recording

    folder = Path(folder)
    base = _status("VmRSS")
    start = time.perf_counter()
    if mode == "reader":
        frames = read_recording(folder).streams
    elif mode == "pandas-dtypes":
        frames = {"imu": pd.read_csv(folder / "imu.csv", dtype="float64"),
                  "markers": pd.read_csv(folder / "markers.csv",
                                         dtype={"t": "float64", "camera": "category", "u": "float64",
                                                "v": "float64"})}
    else:
        frames = {"imu": pd.read_csv(folder / "imu.csv"), "markers": pd.read_csv(folder / "markers.csv")}
    elapsed = time.perf_counter() - start
    peak = _status("VmHWM")
    data = sum(int(f.memory_usage(deep=True).sum()) for f in frames.values())
    print(json.dumps({"time_s": elapsed, "peak_extra_bytes": max(peak - base, 0), "data_bytes": data}))


def measure(mode: str, folder: Path) -> dict:
    out = subprocess.run([sys.executable, __file__, "--child", mode, str(folder)], capture_output=True,
                         text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=60.0)
    parser.add_argument("--keep", type=Path, help="write the session here (kept) instead of a temp dir")
    parser.add_argument("--recording", type=Path, help="measure this existing imu + markers recording instead")
    parser.add_argument("--repeats", type=int, default=2, help="runs per mode (fastest time, largest peak)")
    parser.add_argument("--child", nargs=2, metavar=("MODE", "FOLDER"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(*args.child)
        return
    with tempfile.TemporaryDirectory(prefix="strokelab-bench-") as tmp:
        if args.recording:
            folder = args.recording
            print(f"recording {folder}")
        else:
            folder = args.keep or Path(tmp) / "session"
            start = time.perf_counter()
            rows = write_session(folder, args.minutes)
            write_s = time.perf_counter() - start
            disk = sum(p.stat().st_size for p in folder.iterdir())
            print(f"synthetic session: {args.minutes:g} min, imu {rows['imu']} rows @ {IMU_RATE:g} Hz, "
                  f"markers {rows['markers']} rows (2 cameras @ {CAMERA_RATE:g} Hz, {BLOBS} blobs/frame), "
                  f"{disk / 1e6:.0f} MB on disk, written in {write_s:.1f} s")
        mb = 1e6
        results = {}
        for mode in ("reader", "pandas-dtypes", "pandas-infer"):
            runs = [measure(mode, folder) for _ in range(args.repeats)]
            r = min(runs, key=lambda x: x["time_s"])  # the least disturbed run (shared machine)
            r["peak_extra_bytes"] = max(x["peak_extra_bytes"] for x in runs)
            results[mode] = r
            print(f"  {mode:<14} load {r['time_s']:6.2f} s   peak +{r['peak_extra_bytes'] / mb:7.0f} MB   "
                  f"data {r['data_bytes'] / mb:6.0f} MB   peak = {r['peak_extra_bytes'] / r['data_bytes']:.2f} x data")
        floor = results["pandas-dtypes"]
        reader = results["reader"]
        print(f"validating reader vs bare typed read_csv: time x{reader['time_s'] / floor['time_s']:.2f}, "
              f"peak memory x{reader['peak_extra_bytes'] / max(floor['peak_extra_bytes'], 1):.2f}")
        ratio = reader["peak_extra_bytes"] / reader["data_bytes"]
        print(f"target: no second full copy (peak < 2 x data): {'met' if ratio < 2 else 'NOT met'} "
              f"({ratio:.2f} x); times are rough (shared machine)")


if __name__ == "__main__":
    main()
