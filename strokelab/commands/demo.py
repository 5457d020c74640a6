"""strokelab demo: simulate the default 50-stroke session and process it end to end."""
import os
from pathlib import Path

from ._args import add_force

NAME = "demo"
HELP = "simulate the default 50-stroke session and process it end to end"
DESCRIPTION = (HELP + ". Without --out the demo goes to the user's cache folder ($XDG_CACHE_HOME/strokelab/demo, "
               "by default ~/.cache/strokelab/demo) and replaces the previous demo there, so it can be run again "
               "from any folder without leaving files behind; an --out folder follows the rule of every command "
               "(refused if it exists, replaced with --force).")
ORDER = 1


def default_out() -> Path:
    """The demo folder when --out is not given: ``$XDG_CACHE_HOME/strokelab/demo`` (``~/.cache/...``)."""
    cache = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(cache) / "strokelab" / "demo"


def add_arguments(p):
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="demo folder: DIR/recording/ and DIR/results/ (default: the cache folder above, replaced "
                        "on every run)")
    p.add_argument("--strokes", type=int, default=50, help="number of strokes (default 50, as in the paper)")
    p.add_argument("--seed", type=int, default=0,
                   help="random seed of the simulated session (default 0; the same seed gives the same files)")
    add_force(p, "the --out folder")


def _is_previous_demo(path: Path) -> bool:
    return not path.exists() or (path / "recording" / "session.json").is_file() or not any(path.iterdir())


def run(args) -> int:
    import time

    from mocap.base import atomic_dir
    from mocap.base import InputError
    from mocap.sim import simulate

    from ..outputs import check_output_folder
    from ..pipeline import process
    from ..progress import progress_bar, tqdm_factory

    if args.strokes < 1:
        raise InputError("must be at least 1", field="--strokes")
    start = time.perf_counter()
    out, force = (args.out, args.force) if args.out is not None else (default_out(), True)
    if args.out is None and not _is_previous_demo(out):
        raise InputError("exists and is not an earlier demo: remove it or give --out", file=out)
    check_output_folder(out, force)
    with atomic_dir(out, overwrite=force) as work:
        with progress_bar("simulate", not args.quiet) as bar:
            simulate(work / "recording", n_strokes=args.strokes, seed=args.seed, progress=bar)
        outcomes = process(work / "recording", work / "results", progress_factory=tqdm_factory(not args.quiet),
                           recorded_as=out / "recording")
    if not args.quiet:
        print(f"simulated {args.strokes} strokes (seed {args.seed}) → {out / 'recording'}")
        for o in outcomes:
            print(f"{o.stage:8s} {o.status:8s} {o.message} ({o.seconds:.1f} s)")
        print(f"done in {time.perf_counter() - start:.0f} s; report: {out / 'results' / 'report.html'}")
    return 0
