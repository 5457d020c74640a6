"""strokelab report OUT: write OUT/report.html from an output folder."""
from pathlib import Path

NAME = "report"
HELP = "write OUT/report.html (figures embedded) and OUT/figures/*.png"
ORDER = 60


def add_arguments(p):
    p.add_argument("out", type=Path, help="output folder of strokelab process")
    p.add_argument("--recording", type=Path, default=None,
                   help="the recording (default: the one named in OUT/process.json)")


def run(args) -> int:
    from mocap.base import InputError
    from mocap.io import Recording

    from ..report import build_report

    if not args.out.is_dir():
        raise InputError("output folder not found", file=args.out)
    rec = Recording.load(args.recording) if args.recording else None
    path = build_report(args.out, recording=rec)
    if not args.quiet:
        print(f"report: {path}")
    return 0
