"""``strokelab segment``: cut a trajectory into strokes (stopping detector) and resample them."""
from __future__ import annotations

import contextlib
import logging
from pathlib import Path

from ._args import add_force

NAME = "segment"
HELP = "segment a trajectory into strokes with the stopping detector: segments.csv + strokes.npz"
DESCRIPTION = (
    "strokelab segment OUT reads OUT/trajectory.csv and writes OUT/segments.csv "
    "(stroke,t_start,t_end,duration,peak_speed,hit_time) and OUT/strokes.npz (k x n x 6 records). "
    "strokelab segment REC --source truth|poses|imu --out OUT segments a recording's own stream "
    "(poses: velocities by smoothed differentiation; imu: the IMU-only features, segments.csv only "
    "since there is no pose to resample). Both files are written atomically; existing ones are refused "
    "unless --force.")
ORDER = 40
OUTPUTS = ("segments.csv", "strokes.npz")

log = logging.getLogger("strokelab.segment")


def add_arguments(parser) -> None:
    from segment.segmentation import MIN_REST, MIN_STROKE, SOURCES

    parser.add_argument("path", metavar="OUT|REC",
                        help="output folder with trajectory.csv, or a recording folder with --source")
    parser.add_argument("--source", choices=SOURCES, default=None,
                        help="segment the recording REC's own stream instead of OUT/trajectory.csv")
    parser.add_argument("--out", metavar="OUT", default=None, help="output folder (required with --source)")
    parser.add_argument("--points", type=int, default=100, metavar="N", help="points per stroke (default 100)")
    parser.add_argument("--min-rest", type=float, default=MIN_REST, metavar="S",
                        help=f"shorter rests inside motion are bridged (s, default {MIN_REST})")
    parser.add_argument("--min-stroke", type=float, default=MIN_STROKE, metavar="S",
                        help=f"shorter motions are not strokes (s, default {MIN_STROKE})")
    add_force(parser, "OUT/segments.csv and OUT/strokes.npz")


def run(args) -> int:
    from mocap.base import atomic_path
    from mocap.base import InputError
    from mocap.io import Recording
    from mocap.base import Trajectory
    from segment.segmentation import segment_recording, segment_trajectory

    from ..outputs import check_output_folder
    from ..progress import progress_bar

    path = Path(args.path)
    options = dict(n=args.points, min_rest=args.min_rest, min_stroke=args.min_stroke)
    if args.source is None:
        if args.out is not None and Path(args.out).resolve() != path.resolve():
            raise InputError("--out is only used with --source (OUT is the folder with trajectory.csv)")
        out = check_output_folder(path, args.force, OUTPUTS)
        with progress_bar("segment", not args.quiet):
            found = segment_trajectory(Trajectory.read_csv(path / "trajectory.csv"), **options)
    else:
        if args.out is None:
            raise InputError("--out OUT is required with --source (a recording folder is never written)")
        out = Path(args.out)
        if out.resolve() == path.resolve():
            raise InputError("--out must not be the recording folder (recordings are never modified)", file=out)
        check_output_folder(out, args.force, OUTPUTS)
        with progress_bar("segment", not args.quiet):
            found = segment_recording(Recording.load(path), args.source, **options)
    segments, strokes = found.segments, found.strokes
    out.mkdir(parents=True, exist_ok=True)
    with contextlib.ExitStack() as stack:      # both files renamed only once both are complete
        seg_tmp = stack.enter_context(atomic_path(out / "segments.csv"))
        segments.to_csv(seg_tmp, index=False, float_format="%.9g", lineterminator="\n")
        if strokes is not None:
            strokes.save(stack.enter_context(atomic_path(out / "strokes.npz")))
    if len(segments) == 0:
        log.warning("no stroke found: segments.csv has no rows")
    if args.quiet:
        return 0
    if strokes is None:
        if (out / "strokes.npz").exists():
            log.warning("%s is from an earlier run (IMU-only segmentation writes no strokes.npz)",
                        out / "strokes.npz")
        print(f"{len(segments)} strokes (IMU features; no poses, so no strokes.npz) → {out / 'segments.csv'}")
    else:
        print(f"{len(segments)} strokes → {out / 'segments.csv'}, {out / 'strokes.npz'} "
              f"({len(strokes)} × {strokes.n_points} × 6)")
    return 0
