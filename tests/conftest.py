"""Shared test fixtures."""
from __future__ import annotations

from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")

REPO = Path(__file__).resolve().parent.parent
SAMPLE = REPO / "data" / "sample"
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def sample_path() -> Path:
    """The committed sample recording (data/sample)."""
    if not (SAMPLE / "session.json").is_file():
        pytest.skip("data/sample not built yet")
    return SAMPLE


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The real recordings in ../shared/data (skipped where they are not laid out)."""
    if not SHARED_DATA.is_dir():
        pytest.skip("../shared/data not present")
    return SHARED_DATA
