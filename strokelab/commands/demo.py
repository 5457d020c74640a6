"""strokelab demo: simulate the default 50-stroke session and process it end to end."""
from pathlib import Path

NAME = "demo"
HELP = "simulate the default 50-stroke session and process it end to end"
ORDER = 1


def add_arguments(p):
    p.add_argument("--out", type=Path, default=Path("strokelab-demo"),
                   help="demo folder (default ./strokelab-demo): recording/ and results/ inside")
    p.add_argument("--strokes", type=int, default=50, help="number of strokes (default 50, as in the paper)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--force", action="store_true", help="replace an existing demo folder")


def run(args) -> int:
    import time

    from mocap.base import atomic_dir
    from mocap.sim import simulate

    from ..pipeline import process
    from ..progress import tqdm_factory

    start = time.perf_counter()
    if args.out.exists() and not args.force:
        raise FileExistsError(f"{args.out}: already exists (use --force to overwrite)")
    with atomic_dir(args.out, overwrite=args.force) as work:
        simulate(work / "recording", n_strokes=args.strokes, seed=args.seed)
        outcomes = process(work / "recording", work / "results", progress_factory=tqdm_factory(not args.quiet))
    if not args.quiet:
        print(f"simulated {args.strokes} strokes (seed {args.seed}) → {args.out / 'recording'}")
        for o in outcomes:
            print(f"{o.stage:8s} {o.status:8s} {o.message} ({o.seconds:.1f} s)")
        print(f"done in {time.perf_counter() - start:.0f} s; report: {args.out / 'results' / 'report.html'}")
    return 0
