"""``strokelab validate REC``: check a recording folder and print its summary."""
from __future__ import annotations

import json

NAME = "validate"
HELP = "check a recording folder (format v1) and print a summary: duration, rates, gaps, blobs per frame"
DESCRIPTION = (HELP + ". A valid recording exits 0; the first problem found is printed as one line "
               "naming file, row and field, with exit code 2 (with --json also as "
               '{"valid": false, "error": {"message", "file", "row", "field"}} on stdout). Nothing is written.')
ORDER = 20


def add_arguments(parser) -> None:
    parser.add_argument("rec", metavar="REC", help="recording folder (with session.json)")
    parser.add_argument("--gap-periods", type=float, default=3.0, metavar="N",
                        help="count intervals longer than N nominal sample periods as gaps (default 3)")
    parser.add_argument("--json", action="store_true",
                        help='print the summary as JSON (with "valid": true), or the error as JSON')


def run(args) -> int:
    from mocap.base import InputError
    from mocap.io import Recording, format_summary

    from ..progress import progress_bar

    if not args.gap_periods > 1.0:          # also NaN: every interval would count as a gap
        raise InputError(f"must be a number of sample periods above 1, got {args.gap_periods:g}", field="--gap-periods")
    try:
        with progress_bar("validate", not args.quiet):
            summary = Recording.load(args.rec).summary(gap_periods=args.gap_periods)
    except InputError as exc:
        if args.json:
            error = {"message": " ".join(str(exc.message).split()), "file": exc.file, "row": exc.row,
                     "field": exc.field}
            print(json.dumps({"valid": False, "error": error}, indent=2))
        raise
    print(json.dumps({"valid": True, **summary}, indent=2) if args.json else format_summary(summary))
    return 0
