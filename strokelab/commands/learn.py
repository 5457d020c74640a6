"""strokelab learn OUT: OUT/strokes.npz → OUT/patterns.json."""
import logging
from pathlib import Path

from ._args import add_force, check_not_recording, naming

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
    p.add_argument("--per-type", action="store_true",
                   help="one pattern set per stroke type (segments.csv stroke_type, from segment --stroke-model) "
                        "→ OUT/patterns_<type>.json")
    add_force(p, "OUT/patterns.json")


def run(args) -> int:
    from patterns.patternset import learn
    from segment.strokes import StrokeSet

    from ..outputs import check_output_file
    from ..pipeline import long_strokes_warning
    from ..progress import progress_bar

    check_not_recording(args.out)
    strokes = _load_strokes(args.out / "strokes.npz", StrokeSet)
    comps = int(args.components) if args.components >= 1 else args.components
    if args.per_type:
        return _learn_per_type(args, strokes, comps)
    target = check_output_file(args.out / "patterns.json", args.force)
    with progress_bar("learn", not args.quiet) as bar, naming(args.out / "strokes.npz"):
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


def _load_strokes(path, stroke_set):
    """OUT/strokes.npz; when it is missing, why (no segment run, or strokes cut from IMU features)."""
    from mocap.base import InputError

    if not path.is_file() and (path.parent / "segments.csv").is_file():
        raise InputError("file not found: the folder has segments.csv but no strokes.npz, as when the strokes were cut "
                         "from IMU features (no paddle poses to learn patterns from; fuse a recording with an optical "
                         "stream first)", file=path)
    if not path.is_file():
        raise InputError("file not found (run strokelab segment first)", file=path)
    return stroke_set.load(path)


def _learn_per_type(args, strokes, comps) -> int:
    """One PatternSet per stroke type of OUT/segments.csv → OUT/patterns_<type>.json."""
    import logging

    import numpy as np
    import pandas as pd

    from mocap.base import InputError
    from patterns.patternset import learn

    from ..outputs import check_output_file

    path = args.out / "segments.csv"
    if not path.is_file():
        raise InputError("file not found (run strokelab segment first)", file=path)
    seg = pd.read_csv(path)
    if "stroke_type" not in seg.columns:
        raise InputError("no stroke_type column (run strokelab segment --stroke-model MODEL)", file=path,
                         field="stroke_type")
    types = dict(zip(seg["stroke"].astype(int), seg["stroke_type"].astype(str)))
    labels = np.array([types.get(int(i), "") for i in strokes.segment_ids], dtype=object)
    names = sorted(set(labels) - {""})
    targets = {name: check_output_file(args.out / f"patterns_{name}.json", args.force) for name in names}
    written = 0
    for name in names:
        subset = strokes.subset(labels == name)
        if len(subset) < max(3, args.knots // 2):
            logging.getLogger("strokelab.learn").warning("stroke type %s: %d strokes, too few for patterns: skipped",
                                                         name, len(subset))
            continue
        with naming(args.out / "strokes.npz"):
            ps = learn(subset, n_knots=args.knots, n_components=comps, compaction_tolerance=args.tolerance)
        out = ps.save(targets[name])
        written += 1
        if not args.quiet:
            print(f"{name}: {len(ps)} patterns from {len(subset)} strokes → {out}")
    if not written:
        raise InputError("no stroke type has enough strokes for patterns", file=path, field="stroke_type")
    return 0
