"""Argument helpers shared by the subcommands."""
from __future__ import annotations

import math

from mocap.base import InputError


def parse_vector(text: str, n: int, option: str, unit: str = "m") -> list:
    """``"X,Y,Z"`` → ``[x, y, z]`` (``n`` finite numbers); raises InputError naming ``option``.

    A negative first value must be written ``--option=-0.3,...`` (argparse reads ``-0.3,...`` as
    an option otherwise).
    """
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != n or not all(math.isfinite(v) for v in values):
        names = ",".join("XYZW"[:n]) if n <= 4 else f"{n} numbers"
        raise InputError(f"must be {names} in {unit}, got {text!r}", field=option)
    return values
