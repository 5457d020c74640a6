"""strokelab export OUT --pattern K --format csv|json --rate 200 [--hit X,Y,Z] [--at T] --out FILE."""
from pathlib import Path

from mocap.errors import InputError

NAME = "export"
HELP = "sample a pattern (retargeted / synthesised for a hitting point) at the servo rate for a robot controller"
ORDER = 50


def _xyz(text: str):
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise InputError(f"--hit must be X,Y,Z in metres, got {text!r}", field="hit") from None
    if len(values) != 3:
        raise InputError(f"--hit must be X,Y,Z in metres, got {text!r}", field="hit")
    return values


def add_arguments(p):
    p.add_argument("folder", type=Path, metavar="OUT", help="output folder holding patterns.json")
    p.add_argument("--pattern", type=int, default=None,
                   help="pattern index (0-based); omit with --hit to synthesise a stroke for the hitting point")
    p.add_argument("--format", choices=["csv", "json"], default="csv", help="file format (default csv)")
    p.add_argument("--rate", type=float, default=200.0, help="servo rate, Hz (default 200 = 5 ms)")
    p.add_argument("--hit", type=str, default=None,
                   help="hitting point X,Y,Z (m, table frame); write --hit=X,Y,Z when X is negative")
    p.add_argument("--at", type=float, default=None, help="hitting time after the stroke start (s)")
    p.add_argument("--out", type=Path, required=True, help="file to write")


def run(args) -> int:
    from patterns.export import export
    from patterns.patternset import PatternSet

    ps = PatternSet.load(args.folder / "patterns.json")
    hit = None if args.hit is None else _xyz(args.hit)
    path = export(ps, args.out, pattern=args.pattern, hit=hit, at=args.at, rate_hz=args.rate, fmt=args.format)
    if not args.quiet:
        print(f"→ {path}")
    return 0
