"""Lazy re-exports for package ``__init__`` modules (PEP 562), so that importing a package is cheap.

A package lists where each public name lives; the module holding it is imported the first time the
name is looked up (``pkg.name`` or ``from pkg import name``). ``strokelab --help`` then imports
argparse and the command modules only, not scipy.signal, sklearn, numba or pybullet.
"""
from __future__ import annotations

import importlib


def lazy_exports(package: str, where: dict) -> tuple:
    """``__getattr__`` and ``__dir__`` for package ``package`` re-exporting ``where``.

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    where : dict
        ``{public name: (module, attribute)}``; ``module`` relative to the package (``"._x"``) or
        absolute; ``attribute`` None for the module itself.

    Returns
    -------
    (callable, callable)
        Assign them to the package's ``__getattr__`` and ``__dir__``.
    """
    def __getattr__(name):
        try:
            module, attr = where[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        mod = importlib.import_module(module, package)
        value = mod if attr is None else getattr(mod, attr)
        setattr(importlib.import_module(package), name, value)    # looked up once
        return value

    def __dir__():
        return sorted(set(where) | set(vars(importlib.import_module(package))))

    return __getattr__, __dir__


def exports(spec: dict) -> dict:
    """``{module: "name name other=attr ..."}`` → the ``where`` of :func:`lazy_exports`
    (``other=attr``: re-exported under another name)."""
    where = {}
    for module, names in spec.items():
        for item in names.split():
            public, _, attr = item.partition("=")
            where[public] = (module, attr or public)
    return where
