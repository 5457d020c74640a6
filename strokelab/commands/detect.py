"""``strokelab detect REC --out OUT``: IR blob detection on a recording's raw frames → OUT/markers.csv."""
from __future__ import annotations

from pathlib import Path

from ._args import add_force, check_not_recording

NAME = "detect"
HELP = "detect IR marker blobs in a recording's frames/ and write OUT/markers.csv (v1 columns t,camera,u,v)"
DESCRIPTION = (HELP + ". Threshold (fixed or adaptive), connected components, area/radius/roundness "
               "filters, intensity-weighted sub-pixel centroids and a dynamic search window around the "
               "predicted markers (full frame when a marker is lost). The recording is never written to.")
ORDER = 30


def add_arguments(parser) -> None:
    parser.add_argument("rec", metavar="REC", help="recording folder with frames/<camera>/times.csv + PNGs")
    parser.add_argument("--out", required=True, metavar="OUT", help="output folder (created; must not be inside REC)")
    parser.add_argument("--threshold", default="adaptive", metavar="T",
                        help="grey-level threshold 0-254 or 'adaptive' (default)")
    parser.add_argument("--window", type=int, default=56, metavar="PX",
                        help="half-size of the dynamic search window (px, default 56)")
    parser.add_argument("--full-frame", action="store_true", help="no dynamic window: always search the full frame")
    add_force(parser, "OUT/markers.csv")


def run(args) -> int:
    from mocap.base import write_csv
    from mocap.optical import BlobDetector, BlobTracker, detect_recording
    from mocap.base import InputError
    from mocap.io import Recording, roles_except

    from ..outputs import check_output_file
    from ..progress import progress_bar

    rec_path = Path(args.rec).resolve()
    out = Path(args.out).resolve()
    check_not_recording(args.out, rec_path)
    thr = args.threshold
    if thr != "adaptive":
        try:
            thr = int(thr)
        except ValueError:
            raise InputError("must be an integer 0-254 or 'adaptive'", field="--threshold") from None
        if not 0 <= thr <= 254:
            raise InputError("must be an integer 0-254 or 'adaptive'", field="--threshold")
    if args.window < 2:
        raise InputError("must be at least 2 px", field="--window")
    check_output_file(out / "markers.csv", args.force)
    rec = Recording.load(rec_path, skip=roles_except())     # the raw frames alone: no stream is read
    n_markers = max(1, len(rec.rig.paddle.markers))
    with progress_bar("detect", not args.quiet) as bar:
        frame = detect_recording(rec, lambda cam: BlobTracker(BlobDetector(threshold=thr), window=args.window,
                                                              expected=n_markers, dynamic=not args.full_frame),
                                 progress=bar)
    write_csv(out / "markers.csv", frame)
    if not args.quiet:
        print(f"{out / 'markers.csv'}: {len(frame)} rows")
    return 0
