"""``strokelab segment``: cut a trajectory into strokes (stopping detector) and resample them."""
from __future__ import annotations

import contextlib
import logging
from pathlib import Path

from ._args import add_force, check_not_recording, naming

NAME = "segment"
HELP = "segment a trajectory into strokes with the stopping detector: segments.csv + strokes.npz"
DESCRIPTION = (
    "strokelab segment OUT reads OUT/trajectory.csv and writes OUT/segments.csv "
    "(stroke,t_start,t_end,duration,peak_speed,hit_time) and OUT/strokes.npz (k x n x 6 records). "
    "strokelab segment REC --source truth|poses|imu --out OUT segments a recording's own stream "
    "(poses: velocities by smoothed differentiation; imu: the IMU-only features, segments.csv only "
    "since there is no pose to resample). Both files are written atomically. Bouts are made consistent with the "
    "session's own rhythm (merge / split / recover, segment.rhythm); with a stroke model (--stroke-model, or the "
    "shipped wrist model for recordings whose session.json imu.placement mentions the wrist) bouts that are no "
    "stroke go to OUT/rejected.csv with the reason, and segments.csv gets stroke_type and stroke_type_p "
    "(smoothed along the session's strokes when the model says so; then stroke_type_raw and stroke_type_raw_p "
    "keep the classifier's own call). "
    "Existing outputs are refused unless --force.")
ORDER = 40
OUTPUTS = ("segments.csv", "strokes.npz", "rejected.csv")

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
    parser.add_argument("--stroke-model", default=None, metavar="FILE|none",
                        help="stroke model (strokelab train-strokes): rejects non-strokes into rejected.csv and adds "
                             "stroke_type, stroke_type_p to segments.csv (default: the shipped wrist model for "
                             "recordings whose session.json imu.placement says wrist; 'none': no model)")
    add_force(parser, "OUT/segments.csv, OUT/strokes.npz and OUT/rejected.csv")


def run(args) -> int:
    from mocap.base import InputError
    from mocap.io import Recording, roles_except
    from mocap.base import Trajectory
    from segment.stroke_model import choose_model, recording_placement
    from segment.train import segment_trajectory_with_model, segment_with_model

    from ..outputs import check_output_folder
    from ..progress import progress_bar

    path = Path(args.path)
    _check_options(args)
    options = dict(n=args.points, min_rest=args.min_rest, min_stroke=args.min_stroke)
    rejected = None
    if args.source is None:
        if args.out is not None and Path(args.out).resolve() != path.resolve():
            raise InputError("--out is only used with --source (OUT is the folder with trajectory.csv)")
        if (path / "session.json").is_file():
            raise InputError("is a recording folder (session.json), never written into: segment its own stream with "
                             "--source imu|poses|truth --out OUT, or the output of strokelab fuse REC --out OUT",
                             file=path)
        out = check_output_folder(path, args.force, OUTPUTS)
        traj = Trajectory.read_csv(path / "trajectory.csv")
        model = choose_model(args.stroke_model, "pose", "paddle")
        with progress_bar("segment", not args.quiet), naming(path / "trajectory.csv"):
            segments, rejected, strokes = segment_trajectory_with_model(traj, model, **options)
    else:
        if args.out is None:
            raise InputError("--out OUT is required with --source (a recording folder is never written)")
        out = Path(args.out)
        check_not_recording(out, path)
        check_output_folder(out, args.force, OUTPUTS)
        rec = Recording.load(path, skip=roles_except(args.source))     # only the stream it segments
        model = choose_model(args.stroke_model, "imu" if args.source == "imu" else "pose",
                             recording_placement(rec.session))
        stream = (rec.session.get("files") or {}).get(args.source)
        with progress_bar("segment", not args.quiet), naming(path / stream if stream else path):
            segments, rejected, strokes = segment_with_model(rec, args.source, model, **options)
    if model is None:
        rejected = None                  # no decision: nothing rejected, no rejected.csv
    _write(out, segments, strokes, rejected)
    repaired = segments.attrs.get("repaired") or {}
    if repaired:
        log.info("rhythm repair: %s", ", ".join(f"{v} {k}" for k, v in repaired.items()))
    if len(segments) == 0:
        log.warning("no stroke found: segments.csv has no rows")
    if args.quiet:
        return 0
    if rejected is not None:
        types = segments["stroke_type"].value_counts().to_dict() if "stroke_type" in segments.columns else {}
        print(f"stroke model: {len(rejected)} bouts rejected → {out / 'rejected.csv'}"
              + (f"; stroke types {types}" if types else ""))
    if strokes is None:
        if (out / "strokes.npz").exists():
            log.warning("%s is from an earlier run (IMU-only segmentation writes no strokes.npz)",
                        out / "strokes.npz")
        print(f"{len(segments)} strokes (IMU features; no poses, so no strokes.npz) → {out / 'segments.csv'}")
    else:
        print(f"{len(segments)} strokes → {out / 'segments.csv'}, {out / 'strokes.npz'} "
              f"({len(strokes)} × {strokes.n_points} × 6)")
    return 0


def _check_options(args) -> None:
    """InputError naming the option: --points below 2, a negative --min-rest, a --min-stroke not above 0."""
    from mocap.base import InputError

    if args.points < 2:
        raise InputError(f"must be at least 2 points per stroke, got {args.points}", field="--points")
    if not args.min_rest >= 0:                      # also NaN
        raise InputError(f"must be a duration of 0 s or more, got {args.min_rest:g}", field="--min-rest")
    if not args.min_stroke > 0:
        raise InputError(f"must be a duration above 0 s, got {args.min_stroke:g}", field="--min-stroke")


def _write(out: Path, segments, strokes, rejected) -> None:
    """segments.csv (+ strokes.npz, + rejected.csv), all renamed only once all are complete."""
    from mocap.base import atomic_path

    out.mkdir(parents=True, exist_ok=True)
    with contextlib.ExitStack() as stack:
        seg_tmp = stack.enter_context(atomic_path(out / "segments.csv"))
        segments.to_csv(seg_tmp, index=False, float_format="%.9g", lineterminator="\n")
        if strokes is not None:
            strokes.save(stack.enter_context(atomic_path(out / "strokes.npz")))
        if rejected is not None:
            rejected.to_csv(stack.enter_context(atomic_path(out / "rejected.csv")), index=False,
                            float_format="%.9g", lineterminator="\n")
