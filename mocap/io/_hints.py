"""Warnings about what a valid recording folder probably meant but did not say.

The spec keeps and ignores unknown keys and files, so a misspelt key (``imu.Placement``,
``imu.gyro_range_DPS``) or a stream file left out of ``session.json`` ``files`` passes validation
and silently changes what strokelab does (no wrist model, the default gyro range, an IMU-only
recording). :func:`folder_warnings` names each and says what to write instead.
"""
from __future__ import annotations

import difflib
import json
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..base import OUTPUT_DIGITS
from ._recording import DEFAULT_FILES, OPTICAL_ROLES, STREAM_COLUMNS

READ_BEYOND_SCHEMA = {"imu": {"placement": {}}, "play": {"stroke_type": {}}, "source": {}}
"""session.json keys strokelab reads that the v1 schema does not define (the stroke model's wrist
default, the training label, provenance)."""
_SCHEMA = Path(__file__).resolve().parent / "schemas" / "session.schema.json"


@lru_cache(maxsize=1)
def known_keys() -> dict:
    """Nested dict of the session.json keys strokelab knows (the schema's and
    :data:`READ_BEYOND_SCHEMA`); each value is the dict of its known sub-keys."""
    schema = json.loads(_SCHEMA.read_text(encoding="utf-8"))

    def tree(node):
        if "$ref" in node:
            node = schema["$defs"][node["$ref"].rsplit("/", 1)[-1]]
        items = node.get("items")
        if isinstance(items, dict):
            node = items.get("$ref") and schema["$defs"][items["$ref"].rsplit("/", 1)[-1]] or items
        return {k: tree(v) for k, v in node.get("properties", {}).items()}

    known = tree(schema)
    for key, sub in READ_BEYOND_SCHEMA.items():
        known.setdefault(key, {}).update(sub)
    return known


def _near_misses(value, known: dict, where: str) -> list:
    """(written, meant, path) for every key of ``value`` (dicts, lists of dicts) that strokelab does
    not know but that is a close spelling of a known key at the same place."""
    found = []
    items = value if isinstance(value, list) else [value]
    for i, item in enumerate(items):
        if not isinstance(item, dict):
            continue
        at = f"{where}[{i}]" if isinstance(value, list) else where
        for key, sub in item.items():
            path = f"{at}.{key}" if at else key
            if key in known:
                if known[key]:
                    found += _near_misses(sub, known[key], path)
                continue
            lower = {k.lower(): k for k in known}
            meant = lower.get(str(key).lower()) or next(iter(difflib.get_close_matches(str(key), list(known), 1, 0.8)), None)
            if meant is not None and meant not in item:
                found.append((path, f"{at}.{meant}" if at else meant))
    return found


def folder_warnings(session: dict, folder: Path | None) -> list:
    """One-line warnings for a valid recording: near-miss session.json keys and stream files in the
    folder that ``files`` does not list (both are ignored, as the spec says; the warning says what to
    write to use them).

    Parameters
    ----------
    session : dict
        session.json as read.
    folder : Path or None
        The recording folder (None: an in-memory recording, no file check).
    """
    warnings = [f"session.json key '{written}' is not a key strokelab reads, so it is ignored: did you mean "
                f"'{meant}'?" for written, meant in _near_misses(session, known_keys(), "")]
    files = session.get("files") if isinstance(session.get("files"), dict) else {}
    listed = {str(n) for n in files.values()}
    if folder is None:
        return warnings
    optical = next((files[r] for r in OPTICAL_ROLES if r in files), None)
    for role, name in DEFAULT_FILES.items():
        if role in STREAM_COLUMNS and role not in files and name not in listed and (folder / name).is_file():
            use = (f"the optical stream is {optical} (a recording has one)" if role in OPTICAL_ROLES and optical
                   else f"add \"{role}\": \"{name}\" to files to use it")
            warnings.append(f"{name} is in the folder but session.json files does not list it, so it is ignored: {use}")
    return warnings


def not_a_recording_hint(path: Path) -> str:
    """What ``path``, given as a recording but without a session.json, looks like instead (with a
    leading space; empty when nothing is recognised): a file of a recording, a C3D file, a folder of
    recordings or a folder holding C3D files."""
    if path.is_file():
        if path.suffix.lower() == ".c3d":
            return " (a C3D file: convert it first, strokelab import-c3d FILE --out REC --markers A,B,C)"
        if (path.parent / "session.json").is_file():
            return f" (a file of the recording {path.parent}: give that folder)"
        return ""
    if not path.is_dir():
        return ""
    try:
        entries = sorted(path.iterdir())
    except OSError:
        return ""
    inside = [p.name for p in entries if (p / "session.json").is_file()]
    if inside:
        return (f"; it holds {len(inside)} recording folder{'s' * (len(inside) > 1)} ({inside[0]}"
                f"{', ...' if len(inside) > 1 else ''}): give one of them, or strokelab batch for all")
    c3d = [p.name for p in entries if p.suffix.lower() == ".c3d" and p.is_file()]
    if c3d:
        return f"; it holds {c3d[0]}: convert it first, strokelab import-c3d {c3d[0]} --out REC --markers A,B,C"
    return ""


def clock_warning(summary: dict) -> str | None:
    """A warning when the recording's times are so far from 0 (a Unix-epoch clock, say) that the
    outputs' :data:`OUTPUT_DIGITS` significant digits would round them to more than a tenth of the
    shortest nominal sample period of ``summary`` (:func:`~mocap.io._recording.summarize`)."""
    ends = [abs(v) for v in (summary.get("t_start"), summary.get("t_end")) if v is not None]
    rates = [s.get("nominal_hz") for s in summary["streams"].values() if s.get("nominal_hz")]
    rates += [c.get("nominal_hz") for c in summary.get("cameras", {}).values() if c.get("nominal_hz")]
    if not ends or max(ends) == 0 or not rates:
        return None
    step = 10.0 ** (np.floor(np.log10(max(ends))) - (OUTPUT_DIGITS - 1))
    if step <= 0.1 / max(rates):
        return None
    return (f"times reach t = {max(ends):.6g} s (a clock counting from 1970 or from power-on?): the outputs write "
            f"{OUTPUT_DIGITS} significant digits, so their times would be rounded to {step:g} s; subtract the first "
            "time from every stream's t (the origin is free)")
