"""Atomic writers: every output file or folder is written under a temporary name, then renamed.

A reader never sees a half-written output, and a failed command leaves nothing behind.
"""
from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path
from typing import Iterator


def _chmod_as_umask(path: Path, mode: int) -> None:
    """Give a mkstemp/mkdtemp result (created 0600/0700) the permissions a plain create would."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, mode & ~umask)


def _parent(path: Path) -> Path:
    """``path``'s folder, created if missing (an OSError names the folder that could not be made)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    return path.parent


def _named(exc: OSError, path: Path) -> OSError:
    """``exc`` from creating the temporary name beside ``path``, naming ``path`` (the user's output)
    instead of a temporary name the user never asked for."""
    return type(exc)(exc.errno, exc.strerror, str(path))


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary file path next to ``path``; rename it to ``path`` on success.

    On an exception the temporary file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    folder = _parent(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise _named(exc, path) from None
    os.close(fd)
    tmp = Path(tmp)
    _chmod_as_umask(tmp, 0o666)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (UTF-8)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_csv(path: str | Path, frame, float_format: str = "%.9g") -> Path:
    """Write a pandas DataFrame to CSV atomically, without the index."""
    with atomic_path(path) as tmp:
        frame.to_csv(tmp, index=False, float_format=float_format, lineterminator="\n")
    return Path(path)


@contextlib.contextmanager
def atomic_dir(path: str | Path, overwrite: bool = False) -> Iterator[Path]:
    """Yield a temporary folder next to ``path``; rename it to ``path`` on success.

    Parameters
    ----------
    path : str or Path
        The final folder. If it exists and ``overwrite`` is False, FileExistsError is raised
        before anything is written.
    overwrite : bool
        Replace an existing folder (the old one is removed only after the new one is complete).
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path}: already exists (will not overwrite)")
    folder = _parent(path)
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder))
    except OSError as exc:
        raise _named(exc, path) from None
    _chmod_as_umask(tmp, 0o777)
    try:
        yield tmp
        if path.exists():
            old = path.with_name(f".{path.name}.old.{os.getpid()}")
            os.replace(path, old)
            os.replace(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
