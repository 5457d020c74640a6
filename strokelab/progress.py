"""Progress bars for the app layer (tqdm on stderr).

The one progress protocol of the project: a stage API takes ``progress=None`` and calls
``progress(done, total)`` (two numbers, ``0 <= done <= total``; the total may change between calls,
e.g. from simulation steps to rendered frames). Stages never print.

A :class:`StageBar` is such a callback. It is drawn only when stderr is a terminal, shows the time
elapsed from the moment the step starts (refreshed twice a second, so a step that reports nothing
still shows that it is alive) and the fraction done once the step reports it.
"""
from __future__ import annotations

import contextlib
import os
import sys
import threading

from tqdm import tqdm

_WAITING = "{desc}: {elapsed}"
_RUNNING = "{desc}: {percentage:3.0f}%|{bar:24}| {elapsed}<{remaining}"


class StageBar:
    """A ``progress(done, total)`` callback drawing one tqdm bar on stderr.

    Parameters
    ----------
    name : str
        The step's name, shown in front of the bar.
    interval : float
        Seconds between refreshes of the elapsed time.
    """

    def __init__(self, name: str, interval: float = 0.5):
        self._lock = threading.Lock()
        self._bar = tqdm(total=None, desc=name, leave=False, file=sys.stderr, bar_format=_WAITING,
                         **_screen())
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._tick, args=(interval,), daemon=True)
        self._thread.start()

    def __call__(self, done, total) -> None:
        with self._lock:
            if self._bar.disable:
                return
            if total and total > 0:
                if self._bar.total != total:
                    self._bar.total = total
                    self._bar.bar_format = _RUNNING
                self._bar.n = min(max(done, 0), total)
            self._bar.refresh()

    def _tick(self, interval: float) -> None:
        while not self._stop.wait(interval):
            with self._lock:
                if not self._bar.disable:
                    self._bar.refresh()

    def close(self) -> None:
        """Stop the refresh and erase the bar (idempotent)."""
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join()
        with self._lock:
            self._bar.close()


def _screen() -> dict:
    """tqdm's ``ncols``/``nrows``: the terminal's size, 80 x 24 when it reports none (a pty without a
    size, e.g. under ``script``, reports 0 x 0 and tqdm would then draw nothing)."""
    try:
        size = os.get_terminal_size(sys.stderr.fileno())
    except (OSError, ValueError):
        return {"ncols": 80, "nrows": 24}
    return {"ncols": size.columns or 80, "nrows": size.lines or 24}


def terminal() -> bool:
    """True when stderr is a terminal (progress bars are drawn only there)."""
    return sys.stderr.isatty()


@contextlib.contextmanager
def progress_bar(name: str, enabled: bool = True):
    """Yield a ``progress(done, total)`` callback for one step, or None off a terminal / when disabled."""
    if not (enabled and terminal()):
        yield None
        return
    bar = StageBar(name)
    try:
        yield bar
    finally:
        bar.close()


def tqdm_factory(enabled: bool = True):
    """``factory(step_name)`` → a :class:`StageBar` (the caller closes it), or None off a terminal."""

    def factory(name: str):
        return StageBar(name) if enabled and terminal() else None

    return factory
