"""``strokelab import-c3d FILE.c3d --out REC --markers NAME,NAME,NAME[,...]``."""
from __future__ import annotations

import argparse

NAME = "import-c3d"
HELP = "import a rigid body's labelled markers from a C3D file as a v1 recording (markers3d.csv)"
DESCRIPTION = (HELP + ". The marker geometry in the body frame is estimated from the first rest period; "
               "positions are converted to metres in the capture system's frame; missing samples "
               "(negative residuals) are left out.")
ORDER = 15


def add_arguments(parser) -> None:
    from ._args import add_force

    parser.add_argument("file", metavar="FILE.c3d", help="C3D file")
    parser.add_argument("--out", required=True, metavar="REC", help="recording folder to create")
    parser.add_argument("--markers", required=True, metavar="NAME,NAME,NAME[,...]",
                        help="labels of the rigid body's markers (≥ 3), in index order")
    parser.add_argument("--rate", type=float, default=None, metavar="HZ",
                        help="point rate (Hz) overriding the file's")
    add_force(parser, "REC")
    # the option's earlier name, kept working but no longer shown
    parser.add_argument("--overwrite", dest="force", action="store_true", help=argparse.SUPPRESS)


def run(args) -> int:
    from mocap.io import import_c3d

    from ..outputs import check_output_folder
    from ..progress import progress_bar

    check_output_folder(args.out, args.force)
    with progress_bar("import", not args.quiet):
        rec = import_c3d(args.file, args.markers.split(","), rate=args.rate)
        rec.save(args.out, overwrite=args.force)
    if not args.quiet:
        n = rec.markers3d["t"].nunique()
        print(f"{args.out}: {n} frames, {len(rec.rig.paddle.markers)} markers at {rec.rig.optical_rate_hz:g} Hz")
    return 0
