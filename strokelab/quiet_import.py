"""Import hooks of the command line: silence noisy C extensions, skip library docstring building.

pybullet's extension prints ``pybullet build time: ...`` to file descriptor 2 (below Python's
``sys.stderr``) from its module initialisation, in every process that imports it. The app layer
installs :func:`install` once (the CLI's ``main``); from then on that import runs with fd 2 pointed
at /dev/null, wherever it happens (playback's arm, the rally, a batch worker forked later).

The same hook keeps a few libraries from building help texts at import time that a command-line
run never shows (:data:`PLAIN_DOCS`): matplotlib writes the property table of every artist class
into its ``set()`` docstring (≈ 0.1 s CPU of ``import matplotlib.figure``), and scipy parses and
re-renders the numpydoc docstring of every function its decorators touch (≈ 0.3 s of the
``scipy.stats`` that scikit-learn always imports). Only docstrings change; the functions, their
signatures and results are the libraries' own. A module whose helper is not where this expects it
is left alone.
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


class UnparsedDoc:
    """Stands in for scipy's numpydoc parser (``FunctionDoc``) where scipy's decorators only edit
    docstrings: every section reads as an empty list, edits are dropped, and the text is the
    function's own docstring (after the signature line the decorators cut off)."""

    def __init__(self, func, *args, **kwargs):
        self._doc = getattr(func, "__doc__", None) or ""

    def __getitem__(self, section):
        return []

    def __setitem__(self, section, value):
        pass

    def __str__(self):
        return "\n" + self._doc


def _no_artist_kwdoc(module) -> None:
    """matplotlib.artist: the property tables of artist docstrings left out (``kwdoc``)."""
    if callable(getattr(module, "kwdoc", None)):
        module.kwdoc = lambda artist: "Properties: see matplotlib.artist.ArtistInspector(artist).pprint_setters()."


def _no_docscrape(module) -> None:
    """A scipy module whose decorators rewrite docstrings through ``FunctionDoc``: the docstrings kept."""
    if isinstance(getattr(module, "FunctionDoc", None), type):
        module.FunctionDoc = UnparsedDoc


PLAIN_DOCS = {"matplotlib.artist": _no_artist_kwdoc, "scipy._lib._util": _no_docscrape,
              "scipy._lib._array_api": _no_docscrape, "scipy.stats._axis_nan_policy": _no_docscrape}
"""Modules whose import-time docstring building is switched off, each with the function that does it
(called on the module right after it has executed)."""


class _QuietLoader(importlib.abc.Loader):
    def __init__(self, loader):
        self._loader = loader

    def create_module(self, spec):
        with fd2_silenced():
            return self._loader.create_module(spec)

    def exec_module(self, module):
        with fd2_silenced():
            self._loader.exec_module(module)


class _PlainDocLoader(importlib.abc.Loader):
    def __init__(self, loader, plain):
        self._loader, self._plain = loader, plain

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module):
        self._loader.exec_module(module)
        self._plain(module)


class _QuietFinder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path=None, target=None):
        if fullname not in NOISY and fullname not in PLAIN_DOCS:
            return None
        spec = importlib.machinery.PathFinder.find_spec(fullname, path)
        if spec is None or spec.loader is None:
            return spec
        if fullname in NOISY:
            spec.loader = _QuietLoader(spec.loader)
        else:
            spec.loader = _PlainDocLoader(spec.loader, PLAIN_DOCS[fullname])
        return spec


def install() -> None:
    """Silence the imports of :data:`NOISY` and plain the docstrings of :data:`PLAIN_DOCS` in this
    process (idempotent; modules imported before are not changed)."""
    if not any(isinstance(f, _QuietFinder) for f in sys.meta_path):
        sys.meta_path.insert(0, _QuietFinder())
