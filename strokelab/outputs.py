"""The one overwrite rule of every command, and output-path checks that fail with one clear line.

Rule: a command refuses to write over an output that exists (exit 2, "use --force"); with
``--force`` it replaces it, atomically (the new output is complete before the old one goes).
"""
from __future__ import annotations

from pathlib import Path

from mocap.base import InputError


class OutputExists(FileExistsError):
    """An output exists and ``--force`` was not given (the CLI exits 2)."""

    def __init__(self, path):
        super().__init__(f"{path}: already exists (use --force to replace it)")
        self.path = Path(path)


def _check_parents(path: Path) -> None:
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise InputError("is a file, not a folder, so nothing can be written inside it", file=parent)
            return


def check_output_file(path, force: bool) -> Path:
    """An output file: not a folder, not in a recording folder (one holding session.json: recordings
    are never modified), its folder writable in principle, refused if it exists unless ``force``."""
    path = Path(path)
    if path.is_dir():
        raise InputError("is a folder; give the name of the file to write", file=path)
    if (path.parent / "session.json").is_file():
        raise InputError("is in a recording folder (it holds session.json), and recordings are never written "
                         "into, not even with --force: give another folder", file=path)
    _check_parents(path)
    if path.exists() and not force:
        raise OutputExists(path)
    return path


def check_output_folder(path, force: bool, files=()) -> Path:
    """An output folder: not a file; refused unless ``force`` if it exists (``files`` given: if any
    of ``path/<file>`` exists)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise InputError("is a file, not a folder", file=path)
    _check_parents(path)
    if not force:
        existing = [path / f for f in files if (path / f).exists()] if files else [path] if path.exists() else []
        if existing:
            raise OutputExists(existing[0])
    return path
