"""strokelab batch REC... --out DIR: many recordings in parallel."""
from pathlib import Path

from ._args import add_force

NAME = "batch"
HELP = "process many recordings in parallel (local processes or a Dask cluster)"
ORDER = 70


def add_arguments(p):
    p.add_argument("recordings", type=Path, nargs="+", metavar="REC", help="v1 recording folders")
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="folder for DIR/<recording>/ and DIR/summary.csv")
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: CPU count)")
    p.add_argument("--scheduler", default=None, help="Dask distributed scheduler address, e.g. tcp://host:8786")
    add_force(p, "DIR/summary.csv and the recordings' output folders in DIR")


def run(args) -> int:
    from ..batch import run_batch
    from ..outputs import check_output_folder
    from ..progress import progress_bar

    check_output_folder(args.out, args.force, ["summary.csv"])
    with progress_bar("batch", not args.quiet) as bar:
        summary = run_batch(args.recordings, args.out, workers=args.workers, scheduler=args.scheduler,
                            progress=bar, force=args.force)
    if not args.quiet:
        print(summary[["recording", "status", "strokes", "patterns", "seconds", "message"]].to_string(index=False))
        print(f"summary: {args.out / 'summary.csv'}")
    return 0 if (summary["status"] == "ok").all() else 2
