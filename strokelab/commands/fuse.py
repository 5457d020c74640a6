"""``strokelab fuse REC --out OUT``: the paddle trajectory from IMU + optical data."""
from __future__ import annotations

import sys
from pathlib import Path

from ._args import add_force, check_not_recording

NAME = "fuse"
HELP = "fuse IMU and optical data (Kalman filter + RTS smoother): OUT/trajectory.csv + OUT/fusion.json"
DESCRIPTION = (
    "strokelab fuse REC --out OUT estimates the paddle trajectory of recording REC and writes "
    "OUT/trajectory.csv (t,px,py,pz,qw,qx,qy,qz,vx,vy,vz,wx,wy,wz; paddle origin, world frame, at the "
    "IMU sample times) and OUT/fusion.json (estimated biases, noise, innovation and NIS statistics, "
    "gated outliers, optical gaps). --mode fused (default) runs the error-state Kalman filter and the "
    "RTS smoother (--causal: the forward filter only, as a real-time controller would see it); "
    "--mode optical gives the optical-only trajectory at the optical frame times, --mode inertial the "
    "strapdown (IMU-only) trajectory. OUT is created if missing; an existing OUT/trajectory.csv or "
    "OUT/fusion.json is refused unless --force.")
ORDER = 25
OUTPUTS = ("trajectory.csv", "fusion.json")


def add_arguments(parser) -> None:
    parser.add_argument("recording", type=Path, metavar="REC", help="v1 recording folder")
    parser.add_argument("--out", type=Path, required=True, metavar="OUT", help="output folder")
    parser.add_argument("--mode", choices=("fused", "optical", "inertial"), default="fused",
                        help="fused (default), optical only, or inertial only")
    parser.add_argument("--causal", action="store_true", help="forward filter only (no smoothing)")
    add_force(parser, "OUT/trajectory.csv and OUT/fusion.json")


def run(args) -> int:
    from mocap.fusion import fuse
    from mocap.io import OPTICAL_ROLES, Recording, roles_except

    from ..outputs import check_output_folder
    from ..progress import progress_bar

    check_not_recording(args.out, args.recording)
    out = check_output_folder(args.out, args.force, OUTPUTS)
    with progress_bar("load", not args.quiet):
        rec = Recording.load(args.recording, skip=roles_except("imu", *OPTICAL_ROLES))   # the streams fuse uses alone
    with progress_bar("fuse", not args.quiet) as bar:
        result = fuse(rec, mode=args.mode, causal=args.causal, progress=bar)
    result.save(out, overwrite=args.force)
    for w in result.info.get("warnings", []):
        print(f"warning: {w['code']}: {w['message']}", file=sys.stderr)
    if not args.quiet:
        info = result.info
        rt = info.get("timing", {}).get("realtime_factor_cpu")
        print(f"{info.get('used_mode', args.mode)}: {len(result.trajectory)} samples, "
              f"{result.trajectory.duration:.1f} s" + (f", {rt:.0f}x real time" if rt else "")
              + f" -> {out / 'trajectory.csv'}")
        if info.get("compile", {}).get("seconds", 0.0) >= 1.0:      # less: loaded from numba's cache
            print(f"(first run: compiling the filter kernels took {info['compile']['seconds']:.1f} s of that; "
                  "they are cached for later runs)")
    return 0
