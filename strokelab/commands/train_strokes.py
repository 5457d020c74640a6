"""``strokelab train-strokes REC... --out MODEL``: train the stroke / non-stroke decision and the stroke-type classifier."""
from __future__ import annotations

import shlex
import sys
from pathlib import Path

from ._args import add_force

NAME = "train-strokes"
HELP = "train a stroke model (stroke or not, and the stroke type) from labelled recordings → MODEL (JSON)"
DESCRIPTION = (
    "strokelab train-strokes REC... --out MODEL segments every recording, labels its bouts by session.json "
    "play.stroke_type (rest: no stroke) or by a stroke_type column in truth_strokes.csv, and fits the "
    "stroke/non-stroke decision and the stroke-type classifier (standardised logistic regression). MODEL is a "
    "JSON file recording the training sessions and the feature set; strokelab segment --stroke-model MODEL uses it.")
ORDER = 42


def add_arguments(parser) -> None:
    from segment.segmentation import SOURCES

    parser.add_argument("recordings", nargs="+", type=Path, metavar="REC",
                        help="labelled recording folders (a folder holding recording folders is expanded)")
    parser.add_argument("--out", type=Path, required=True, metavar="MODEL", help="model file to write (JSON)")
    parser.add_argument("--source", choices=SOURCES, default=None,
                        help="stream to segment (default: poses, else truth, else imu)")
    parser.add_argument("--C", type=float, default=None,
                        help="inverse regularisation strength of both classifiers (default 1.0 for both)")
    add_force(parser, "MODEL")


def _expand(paths) -> list:
    """Recording folders: each path itself if it holds session.json, else its sub-folders that do."""
    from mocap.base import InputError

    out = []
    for p in paths:
        if (p / "session.json").is_file():
            out.append(p)
        elif p.is_dir() and sorted(q for q in p.iterdir() if (q / "session.json").is_file()):
            out += sorted(q for q in p.iterdir() if (q / "session.json").is_file())
        else:
            raise InputError("not a recording folder (no session.json)", file=p)
    return out


def run(args) -> int:
    from mocap.io import Recording
    from segment.train import train_stroke_model

    from ..outputs import check_output_file

    target = check_output_file(args.out, args.force)
    recordings = [Recording.load(p) for p in _expand(args.recordings)]
    command = "strokelab " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:] else ""
    model = train_stroke_model(recordings, args.source, C=args.C, command=command)
    model.save(target)
    if not args.quiet:
        types = ", ".join(model.types.classes_) if model.types is not None else "none"
        print(f"stroke model from {len(recordings)} recordings ({sum(s['bouts'] for s in model.training_sessions)} "
              f"bouts; {model.placement} {model.signals}; types: {types}) → {args.out}")
    return 0
