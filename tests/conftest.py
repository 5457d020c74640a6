"""Shared test fixtures: the data folders, and the heavy products built once per test session.

Helpers that are plain functions (the parametric stroke family) live in :mod:`tests.helpers`.
"""
from __future__ import annotations

import os
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
if "NUMBA_OPT" not in os.environ:
    # The suite compiles the numba kernels at LLVM -O1 (about 25 % less compile time than the default
    # -O3; no fastmath, so the same IEEE results) into a cache of its own, so that a user's cache never
    # holds the less optimised code. Set before anything imports numba; test subprocesses inherit it.
    os.environ["NUMBA_OPT"] = "1"
    os.environ["NUMBA_CACHE_DIR"] = str(REPO / ".numba-test-cache")

import matplotlib  # noqa: E402
import pytest  # noqa: E402

from mocap.sim import simulate_session  # noqa: E402
from strokelab.cli import main  # noqa: E402

matplotlib.use("Agg")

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


def pytest_collection_modifyitems(items):
    """Every test that reads the full pipeline run (:func:`processed_sample`) is ``slow``."""
    for item in items:
        if "processed_sample" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.slow)


@pytest.fixture(scope="session")
def processed_sample(tmp_path_factory, sample_path) -> Path:
    """``strokelab process data/sample`` run once for the whole test session: the output folder.

    Tests read it and must not write into it; they are marked ``slow`` (see above).
    """
    out = tmp_path_factory.mktemp("processed") / "out"
    assert main(["-q", "process", str(sample_path), "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="session")
def six_strokes():
    """A simulated 6-stroke backhand session (seed 3), in memory; tests must not modify it."""
    return simulate_session(n_strokes=6, seed=3)


@pytest.fixture(scope="session")
def three_stroke_recording(tmp_path_factory) -> Path:
    """A simulated 3-stroke session (seed 5) saved as a v1 recording folder: the smallest
    recording every pipeline stage runs on (learning needs 3 strokes)."""
    path = tmp_path_factory.mktemp("three") / "three-strokes"
    simulate_session(n_strokes=3, seed=5).save(path)
    return path


@pytest.fixture(scope="session", autouse=True)
def _compiled_kernels(request, tmp_path_factory):
    """Under xdist, worker ``gwN`` first compiles numba kernel group ``N mod len(GROUPS)`` (see
    :mod:`strokelab.warm_up`), so that on a cold cache the groups compile side by side, one per
    worker, and each worker's tests load the other groups from numba's on-disk cache instead of
    compiling every kernel again (about a minute of CPU per group per worker). A worker finished with
    its group goes on to its tests without waiting for the others: it compiles at most what is
    still missing from the cache when its tests need it. Workers beyond the number of groups wait
    for that group's worker (a file lock in the workers' shared temporary root) and then load it.
    In one process (``-n 0``) kernels compile as the tests need them."""
    worker = getattr(request.config, "workerinput", {}).get("workerid")
    if worker is None:
        return
    import fcntl

    from strokelab.warm_up import GROUPS, warm_up

    group = GROUPS[int(worker.removeprefix("gw")) % len(GROUPS)]
    with open(tmp_path_factory.getbasetemp().parent / f"numba-{group}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        warm_up(group)
