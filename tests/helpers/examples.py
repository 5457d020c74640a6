"""Hypothesis example counts: a property test's full count in the slow suite, fewer in the fast one.

A test decorated with :data:`full_in_slow` and ``@settings(max_examples=examples(full, fast))`` runs
``fast`` examples in the fast suite (``pytest``) and ``full`` in the slow one (``pytest -m slow``,
where conftest selects it as well): the property is checked in both, the slow suite searches longer.
"""
from __future__ import annotations

import pytest

FULL = False
"""True when the run selects the slow tests (set by conftest's ``pytest_configure`` before the test
modules are imported)."""

full_in_slow = pytest.mark.full_examples
"""Marks a property test whose example count comes from :func:`examples` (run in both suites)."""


def examples(full: int, fast: int) -> int:
    """The ``max_examples`` of a :data:`full_in_slow` property test in this run."""
    return full if FULL else fast
