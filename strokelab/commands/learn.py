"""strokelab learn OUT: OUT/strokes.npz → OUT/patterns.json."""
from pathlib import Path

NAME = "learn"
HELP = "learn stroke patterns (PCA, knots, splines) from OUT/strokes.npz into OUT/patterns.json"
ORDER = 45


def add_arguments(p):
    p.add_argument("out", type=Path, help="output folder holding strokes.npz (from strokelab segment)")
    p.add_argument("--knots", type=int, default=10, help="knots per pattern, start/hit/end included (default 10)")
    p.add_argument("--components", type=float, default=0.999,
                   help="PCA modes (integer) or fraction of variance to keep (default 0.999)")
    p.add_argument("--tolerance", type=float, default=0.002,
                   help="curvature-compaction tolerance, m (default 0.002)")
    p.add_argument("--per-type", action="store_true",
                   help="one pattern set per stroke type (segments.csv stroke_type, from segment --stroke-model) "
                        "→ OUT/patterns_<type>.json")


def run(args) -> int:
    from patterns.patternset import learn
    from segment.strokes import StrokeSet

    strokes = StrokeSet.load(args.out / "strokes.npz")
    comps = int(args.components) if args.components >= 1 else args.components
    if args.per_type:
        return _learn_per_type(args, strokes, comps)
    ps = learn(strokes, n_knots=args.knots, n_components=comps, compaction_tolerance=args.tolerance)
    path = ps.save(args.out / "patterns.json")
    if not args.quiet:
        print(f"{len(ps)} patterns, {len(ps.knot_indices)} knots, {ps.pca.n_components_} PCA modes "
              f"({100 * ps.info['explained_variance_kept']:.2f}% variance) → {path}")
    return 0


def _learn_per_type(args, strokes, comps) -> int:
    """One PatternSet per stroke type of OUT/segments.csv → OUT/patterns_<type>.json."""
    import logging

    import numpy as np
    import pandas as pd

    from mocap.errors import InputError
    from patterns.patternset import learn

    path = args.out / "segments.csv"
    if not path.is_file():
        raise InputError("file not found (run strokelab segment first)", file=path)
    seg = pd.read_csv(path)
    if "stroke_type" not in seg.columns:
        raise InputError("no stroke_type column (run strokelab segment --stroke-model MODEL)", file=path,
                         field="stroke_type")
    types = dict(zip(seg["stroke"].astype(int), seg["stroke_type"].astype(str)))
    labels = np.array([types.get(int(i), "") for i in strokes.segment_ids], dtype=object)
    written = 0
    for name in sorted(set(labels) - {""}):
        subset = strokes.select(labels == name)
        if len(subset) < max(3, args.knots // 2):
            logging.getLogger("strokelab.learn").warning("stroke type %s: %d strokes, too few for patterns: skipped",
                                                         name, len(subset))
            continue
        ps = learn(subset, n_knots=args.knots, n_components=comps, compaction_tolerance=args.tolerance)
        out = ps.save(args.out / f"patterns_{name}.json")
        written += 1
        if not args.quiet:
            print(f"{name}: {len(ps)} patterns from {len(subset)} strokes → {out}")
    if not written:
        raise InputError("no stroke type has enough strokes for patterns", file=path, field="stroke_type")
    return 0
