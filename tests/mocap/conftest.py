"""Fixtures of the mocap tests: the base recording (data/sample, or a small simulated one) and a fresh
writable copy of it per test."""
from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from tests.helpers.recordings import base_recording


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Path:
    return base_recording(tmp_path_factory.mktemp("rec"))


@pytest.fixture
def rec_dir(base, tmp_path) -> Path:
    """A fresh writable copy of the base recording."""
    return Path(shutil.copytree(base, tmp_path / "rec"))
