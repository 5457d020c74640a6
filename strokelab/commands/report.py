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
    if args.recording:
        _check_same_recording(args.out, args.recording)
    rec = Recording.load(args.recording) if args.recording else None
    with progress_bar("report", not args.quiet):
        path = build_report(args.out, recording=rec)
    if not args.quiet:
        print(f"report: {path}")
    return 0


def _fingerprint(folder: Path) -> tuple | None:
    """session.json's text and the size of every file in the folder (None without session.json)."""
    session = folder / "session.json"
    if not session.is_file():
        return None
    return session.read_bytes(), sorted((p.name, p.stat().st_size) for p in folder.iterdir() if p.is_file())


def _check_same_recording(out: Path, recording: Path) -> None:
    """InputError if OUT/process.json names a recording that still exists and is not ``recording``
    (nor an identical copy of it): the report would put one recording's data beside another's results."""
    import json

    from mocap.base import InputError

    manifest = out / "process.json"
    if not manifest.is_file():
        return
    named = json.loads(manifest.read_text(encoding="utf-8")).get("recording")
    original = _fingerprint(Path(named)) if named else None
    if original is None:
        return                                  # moved or gone: --recording says where it is now
    if Path(named).resolve() != recording.resolve() and original != _fingerprint(recording):
        raise InputError(f"{out} was made from {named} (process.json), not this recording: give that one, "
                         "or leave --recording out", file=recording, field="--recording")
