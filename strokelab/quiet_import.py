"""Silence C extensions that print a banner on stderr when they are imported.

pybullet's extension prints ``pybullet build time: ...`` to file descriptor 2 (below Python's
``sys.stderr``) from its module initialisation, in every process that imports it. The app layer
installs :func:`install` once (the CLI's ``main``); from then on that import runs with fd 2 pointed
at /dev/null, wherever it happens (playback's arm, the rally, a batch worker forked later).
"""
from __future__ import annotations

import contextlib
import importlib.abc
import importlib.machinery
import os
import sys

NOISY = frozenset({"pybullet"})
"""Top-level modules whose import is silenced."""


@contextlib.contextmanager
def fd2_silenced():
    """Point file descriptor 2 at /dev/null for the duration of the block."""
    try:
        sys.stderr.flush()
    except (OSError, ValueError):
        pass
    saved = os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(devnull)
        os.close(saved)


class _QuietLoader(importlib.abc.Loader):
    def __init__(self, loader):
        self._loader = loader

    def create_module(self, spec):
        with fd2_silenced():
            return self._loader.create_module(spec)

    def exec_module(self, module):
        with fd2_silenced():
            self._loader.exec_module(module)


class _QuietFinder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path=None, target=None):
        if fullname not in NOISY:
            return None
        spec = importlib.machinery.PathFinder.find_spec(fullname, path)
        if spec is not None and spec.loader is not None:
            spec.loader = _QuietLoader(spec.loader)
        return spec


def install() -> None:
    """Silence the imports of :data:`NOISY` in this process (idempotent)."""
    if not any(isinstance(f, _QuietFinder) for f in sys.meta_path):
        sys.meta_path.insert(0, _QuietFinder())
