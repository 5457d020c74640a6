"""strokelab report OUT: write OUT/report.html from an output folder."""
from pathlib import Path

from ._args import add_force, check_not_recording

NAME = "report"
HELP = "write OUT/report.html (figures embedded) and OUT/figures/*.png"
ORDER = 60


def add_arguments(p):
    p.add_argument("out", type=Path, metavar="OUT", help="output folder of strokelab process")
    p.add_argument("--recording", type=Path, default=None, metavar="REC",
                   help="the recording (default: the one named in OUT/process.json)")
    add_force(p, "OUT/report.html")


def run(args) -> int:
    from mocap.base import InputError
    from mocap.io import Recording

    from ..outputs import check_output_file
    from ..progress import progress_bar
    from ..report import build_report

    if not args.out.is_dir():
        raise InputError("output folder not found", file=args.out)
    check_not_recording(args.out)
    check_output_file(args.out / "report.html", args.force)
    rec = Recording.load(args.recording) if args.recording else None
    with progress_bar("report", not args.quiet):
        path = build_report(args.out, recording=rec)
    if not args.quiet:
        print(f"report: {path}")
    return 0
