"""Argument helpers shared by the subcommands."""
from __future__ import annotations

import argparse
import contextlib
import math
import re
import sys
from pathlib import Path

from mocap.base import InputError

_NEGATIVE = re.compile(r"^-\.?\d")
"""An argument that starts like a negative number (``-0.27,0.17,0.28``, ``-.5``, ``-1e-3``)."""


class Parser(argparse.ArgumentParser):
    """argparse, except that an option's value may be written as it reads: ``--hit -0.27,0.17,0.28``.

    Plain argparse takes ``-0.27,0.17,0.28`` (and ``-1e-3``) for an option and stops with "expected
    one argument"; here a value that starts with ``-`` and a digit right after an option that takes
    one value is joined to it (``--hit=-0.27,0.17,0.28``) before parsing. No strokelab option is
    named like a number, so the joined form is the only reading.
    """

    def parse_known_args(self, args=None, namespace=None):
        args = list(sys.argv[1:] if args is None else args)
        valued = {s for a in self._actions if a.option_strings and a.nargs in (None, 1) for s in a.option_strings}
        joined, i = [], 0
        while i < len(args):
            arg = args[i]
            if arg == "--":
                joined += args[i:]
                break
            if arg in valued and i + 1 < len(args) and _NEGATIVE.match(args[i + 1]):
                joined.append(f"{arg}={args[i + 1]}")
                i += 2
                continue
            joined.append(arg)
            i += 1
        return super().parse_known_args(joined, namespace)


def parse_vector(text: str, n: int, option: str, unit: str = "m") -> list:
    """``"X,Y,Z"`` → ``[x, y, z]`` (``n`` finite numbers); raises InputError naming ``option``."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != n or not all(math.isfinite(v) for v in values):
        names = ",".join("XYZW"[:n]) if n <= 4 else f"{n} numbers"
        raise InputError(f"must be {names} in {unit}, got {text!r}", field=option)
    return values


def add_force(parser, what: str) -> None:
    """``--force``: the one overwrite rule (refuse an existing output; replace it with --force)."""
    parser.add_argument("--force", action="store_true",
                        help=f"replace {what} if it exists (default: refuse, exit 2)")


def check_not_recording(out, recording=None) -> None:
    """InputError if the output folder ``out`` is a recording (it holds a session.json) or is, or
    lies inside, the ``recording`` folder read: a recording is never written into."""
    out = Path(out)
    if recording is not None:
        rec, target = Path(recording).resolve(), out.resolve()
        if target == rec or rec in target.parents:
            raise InputError("the output folder must not be the recording or inside it (recordings are never "
                             "modified)", file=out)
    if (out / "session.json").is_file():
        raise InputError("is a recording folder (it holds session.json), and recordings are never written into: "
                         "give an output folder", file=out)


def unsafe_joint_trajectory(metrics: dict) -> str | None:
    """Why a replay's joint trajectory must not go to a robot controller (None: it may): samples past
    the URDF's joint limits, or the arm touching its own body (``ReplayResult.metrics``)."""
    why = []
    if metrics.get("joint_limit_violations", 0):
        why.append(f"would break the URDF's joint limits ({metrics['joint_limit_violations']} samples)")
    if metrics.get("body_contacts", 0):
        why.append(f"would drive the arm into its own body ({metrics['body_contacts']} samples)")
    return " and ".join(why) or None


def warn_long_patterns(patterns) -> None:
    """Log one warning when a PatternSet's longest pattern lasts longer than a table-tennis stroke
    (``strokelab.pipeline.MAX_STROKE_DURATION``): patterns learned from motion bouts (the BROAD
    trials' 20–30 s) replay and rally as nonsense, which the pipeline's replay stage refuses."""
    import logging

    from ..pipeline import MAX_STROKE_DURATION

    longest = max((p.duration for p in patterns.patterns), default=0.0)
    if longest > MAX_STROKE_DURATION:
        logging.getLogger("strokelab").warning(
            "patterns last up to %.1f s: not table-tennis strokes (1-2 s; learned from motion bouts? check "
            "segments.csv); strokelab process does not replay patterns over %.0f s", longest, MAX_STROKE_DURATION)


@contextlib.contextmanager
def naming(path):
    """An InputError raised inside that names no file names ``path`` (the file the command was working
    on: ``need at least 3 strokes`` in strokes.npz, ``too short to fit the stopping detector`` in imu.csv)."""
    try:
        yield
    except InputError as exc:
        if exc.file is not None:
            raise
        raise InputError(exc.message, file=path, row=exc.row, field=exc.field) from None


@contextlib.contextmanager
def option_fields(options: dict):
    """An InputError raised inside whose field is a library argument the command passes from an option
    names the option (``export``'s ``at`` → ``--at``): the user typed the option, not the keyword. An
    error about a file (``patterns.json`` field ``format``) keeps its field."""
    try:
        yield
    except InputError as exc:
        if exc.file is not None or exc.field not in options:
            raise
        raise InputError(exc.message, file=exc.file, row=exc.row, field=options[exc.field]) from None
