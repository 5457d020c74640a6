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
# numba formats an error message for every overload it tries and rejects while it compiles; without
# the terminal colours that is about 4 % less compile time (the messages' text is the same)
os.environ.setdefault("NUMBA_DISABLE_ERROR_MESSAGE_HIGHLIGHTING", "1")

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


def pytest_configure(config):
    """A run that selects the ``slow`` tests (``pytest -m slow``) runs the property tests marked
    ``full_examples`` too, with their full example count (:mod:`tests.helpers.examples`)."""
    from tests.helpers import examples

    examples.FULL = config.getoption("markexpr", "").strip() == "slow"


def pytest_collection_modifyitems(items):
    """Every test that reads the full pipeline run (:func:`processed_sample`) is ``slow``; in the slow
    run, so is every ``full_examples`` property test (see :func:`pytest_configure`)."""
    from tests.helpers import examples

    for item in items:
        if "processed_sample" in getattr(item, "fixturenames", ()) or \
                (examples.FULL and item.get_closest_marker("full_examples")):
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
    """Under xdist, the workers compile the numba kernels of :mod:`strokelab.warm_up` side by side
    before their first test, each part once (:func:`share_warm_up`): on a cold cache each worker
    compiles about half (worker ``gwN`` starts with group ``N mod len(GROUPS)``). A worker with no
    part left to take goes on to its tests while the other still compiles; the first time one of
    its tests would compile a kernel (one not in numba's cache yet) it waits for the parts still
    compiling, and takes a part that has become free (:func:`join_before_compiling`), so that no
    test compiles a kernel of a part a second time (a compile takes about a minute of CPU per
    group) and no core idles while the other compiles kernels the tests do not need yet. The tests
    then load them from numba's on-disk cache. In one process (``-n 0``) kernels compile as the
    tests need them."""
    worker = getattr(request.config, "workerinput", {}).get("workerid")
    if worker is None:
        return
    from strokelab.warm_up import GROUPS, PARTS, warm_up_part

    first = int(worker.removeprefix("gw")) % len(GROUPS)
    order = [part for group in GROUPS[first:] + GROUPS[:first] for part in PARTS[group]]
    after = {part: next(iter(parts)) for parts in PARTS.values() for part in list(parts)[1:]}
    folder = tmp_path_factory.getbasetemp().parent
    if not share_warm_up(order, after, folder, warm_up_part, wait=False):
        join_before_compiling(lambda: share_warm_up(order, after, folder, warm_up_part))


def share_warm_up(order: list, after: dict, folder: Path, run, wait: bool = True) -> bool:
    """Run every part of ``order`` once among the processes sharing ``folder``: this one takes the first
    part in ``order`` that no process has taken, whose part ``after[part]`` (if any) is done, runs
    it (``run(part)``) and marks it done; when none is free it waits for a part another process is
    running, or with ``wait=False`` returns False. Returns True when all are done. A part's file
    lock is held while it runs (released if its process dies, and then the part is free again)."""
    import fcntl

    done = lambda part: (folder / f"numba-{part}.done").exists()      # noqa: E731
    while not all(map(done, order)):
        free = [p for p in order if not done(p) and (p not in after or done(after[p]))]
        for part in free:
            with open(folder / f"numba-{part}.lock", "w") as lock:
                try:
                    fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    continue                                     # another process is running it
                if not done(part):
                    run(part)
                    (folder / f"numba-{part}.done").touch()
                break
        else:                                   # all taken: wait for the first one to be done
            if not wait:
                return False
            with open(folder / f"numba-{free[0]}.lock", "w") as lock:
                fcntl.flock(lock, fcntl.LOCK_EX)
    return True


def join_before_compiling(finish) -> None:
    """Call ``finish()`` (which returns once every warm-up part is done) before this process first
    compiles a numba kernel, rather than loads it from numba's cache; until then, and afterwards,
    the kernels load and run as usual."""
    from numba.core.dispatcher import Dispatcher

    compile_ = Dispatcher.compile

    def compile(self, sig):
        if Dispatcher.compile is compile and _would_compile(self, sig):
            Dispatcher.compile = compile_                # once, and not while the parts compile
            finish()
        return compile_(self, sig)

    Dispatcher.compile = compile


def _would_compile(dispatcher, sig) -> bool:
    """Whether ``dispatcher.compile(sig)`` would compile: the signature is neither loaded in this
    process nor in numba's on-disk cache."""
    from numba.core import sigutils

    args, _ = sigutils.normalize_signature(sig)
    if tuple(args) in dispatcher.overloads:
        return False
    return dispatcher._cache.load_overload(sig, dispatcher.targetctx) is None
