"""strokelab learn OUT: OUT/strokes.npz → OUT/patterns.json."""
import logging
from pathlib import Path

from ._args import add_force

NAME = "learn"
HELP = "learn stroke patterns (PCA, knots, splines) from OUT/strokes.npz into OUT/patterns.json"
ORDER = 45


def add_arguments(p):
    p.add_argument("out", type=Path, metavar="OUT", help="output folder holding strokes.npz (from strokelab segment)")
    p.add_argument("--knots", type=int, default=10, help="knots per pattern, start/hit/end included (default 10)")
    p.add_argument("--components", type=float, default=0.999,
                   help="PCA modes (integer) or fraction of variance to keep (default 0.999)")
    p.add_argument("--tolerance", type=float, default=0.002,
                   help="curvature-compaction tolerance, m (default 0.002)")
    add_force(p, "OUT/patterns.json")


def run(args) -> int:
    from patterns.patternset import learn
    from segment.strokes import StrokeSet

    from ..outputs import check_output_file
    from ..pipeline import long_strokes_warning
    from ..progress import progress_bar

    target = check_output_file(args.out / "patterns.json", args.force)
    strokes = StrokeSet.load(args.out / "strokes.npz")
    comps = int(args.components) if args.components >= 1 else args.components
    with progress_bar("learn", not args.quiet) as bar:
        ps = learn(strokes, n_knots=args.knots, n_components=comps, compaction_tolerance=args.tolerance,
                   progress=bar)
    path = ps.save(target)
    warning = long_strokes_warning(strokes)
    if warning:
        logging.getLogger("strokelab.learn").warning("%s", warning)
    if not args.quiet:
        print(f"{len(ps)} patterns, {len(ps.knot_indices)} knots, {ps.pca.n_components_} PCA modes "
              f"({100 * ps.info['explained_variance_kept']:.2f}% variance) → {path}")
    return 0
