"""Reading JSON input files (session.json, rig files, patterns.json) with one-line errors."""
from __future__ import annotations

import json
from pathlib import Path

from ..base import InputError


def short_message(exc: Exception, limit: int = 200) -> str:
    """An exception's text on one line, at most ``limit`` characters (for InputError messages)."""
    return " ".join(str(exc).split())[:limit]


def read_json_object(path: str | Path, missing: str = "file not found") -> dict:
    """Parse a JSON file that must hold an object.

    Parameters
    ----------
    path : str or Path
    missing : str
        The message when the file does not exist.

    Raises
    ------
    InputError
        Missing or unreadable file, not UTF-8 (a leading byte order mark is skipped, as RFC 8259
        allows), not JSON (NaN/Infinity are refused too: they are
        not JSON), nested too deeply, or not an object — naming the file, line and column.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(missing, file=path)
    try:
        text = path.read_bytes().decode("utf-8-sig")     # a byte order mark (Windows editors) is skipped
    except UnicodeDecodeError:
        raise InputError("not valid JSON (not UTF-8 text)", file=path) from None
    except OSError as exc:
        raise InputError(f"cannot be read ({exc.strerror or exc})", file=path) from None

    def no_constants(name):
        raise ValueError(f"{name} is not allowed in JSON")

    try:
        value = json.loads(text, parse_constant=no_constants)
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})", file=path) from None
    except ValueError as exc:
        raise InputError(f"not valid JSON ({short_message(exc)})", file=path) from None
    except RecursionError:
        raise InputError("not valid JSON (nested too deeply)", file=path) from None
    if not isinstance(value, dict):
        raise InputError("must be a JSON object", file=path)
    return value
