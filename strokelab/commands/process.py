"""strokelab process REC --out OUT: fuse → segment → learn → replay → report."""
from pathlib import Path

from ._args import add_force

NAME = "process"
HELP = "process a recording end to end (fuse, segment, learn, replay, report)"
ORDER = 10


def add_arguments(p):
    p.add_argument("recording", type=Path, metavar="REC", help="v1 recording folder (read only)")
    p.add_argument("--out", type=Path, required=True, metavar="OUT", help="output folder")
    p.add_argument("--stages", default=None,
                   help="comma-separated subset of fuse,segment,learn,replay,report (default: all)")
    p.add_argument("--stroke-model", default=None, metavar="FILE|none",
                   help="stroke model for the segment stage, as in strokelab segment (default: the shipped wrist model "
                        "for recordings whose session.json imu.placement says wrist; 'none': no model)")
    add_force(p, "the output folder (the stages not re-run keep their earlier outputs as inputs)")


GC_THRESHOLD = (50_000, 20, 20)
"""The cyclic collector's thresholds while the pipeline runs (Python's: 700, 10, 10). Importing the
stage libraries and running the stages allocates millions of objects that live on or die by
reference count; at the default the collector scanned them ~840 times (0.3-0.4 s of a 10-minute
session), at this one ~10 times (0.1 s). Cyclic garbage (a figure and its canvas) waits a little longer."""


def run(args) -> int:
    import gc

    before = gc.get_threshold()
    gc.set_threshold(*GC_THRESHOLD)         # first: the pipeline's imports are most of the allocations
    try:
        return _run(args)
    finally:
        gc.set_threshold(*before)


def _run(args) -> int:
    from ..pipeline import parse_stages, process
    from ..progress import tqdm_factory

    _warn_about_the_folder(args.recording)
    outcomes = process(args.recording, args.out, stages=parse_stages(args.stages), force=args.force,
                       progress_factory=tqdm_factory(not args.quiet), stroke_model=args.stroke_model)
    if not args.quiet:
        for o in outcomes:
            print(f"{o.stage:8s} {o.status:8s} {o.message} ({o.seconds:.1f} s)")
        if (args.out / "report.html").is_file():
            print(f"report: {args.out / 'report.html'}")
    return 0


def _warn_about_the_folder(recording: Path) -> None:
    """Log what ``strokelab validate`` warns about the folder itself (a misspelt session.json key such as
    imu.Placement, which turns the wrist model off; a stream file that files does not list); a
    session.json that cannot be read is left to the pipeline's error."""
    import logging

    from mocap.base import InputError
    from mocap.io import folder_warnings, read_json_object

    try:
        session = read_json_object(recording / "session.json")
    except (InputError, OSError):
        return
    for warning in folder_warnings(session, recording):
        logging.getLogger("strokelab.process").warning("%s: %s", recording, warning)
