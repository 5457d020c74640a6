"""Many recordings in parallel: a local process pool, or a Dask distributed cluster.

A recording that fails is reported in the summary and does not stop the others.
"""
from __future__ import annotations

import json
import multiprocessing
import os
import signal
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import pandas as pd

from mocap.base import write_csv
from mocap.base import InputError

SUMMARY_COLUMNS = ["recording", "status", "strokes", "patterns", "seconds", "output", "message"]


STOP_TIMEOUT_S = 10.0
"""How long a stopped batch waits for a worker to clean up before killing it (s)."""


class _Stopped(BaseException):
    """SIGTERM or SIGINT in a worker, raised in its running job (a BaseException: no stage catches it)."""


_busy = False
"""Whether this worker is running a job (module state of the worker process)."""


def _stop_worker(signum, frame):
    """A worker's SIGTERM / SIGINT: unwind the running job, so that its atomic writers remove their
    temporary output, then exit (:func:`_one`); an idle worker exits at once. Further signals are
    ignored: the batch's own SIGTERM after a Ctrl-C must not cut the clean-up short."""
    if not _busy:
        os._exit(128 + signum)
    signal.signal(signal.SIGTERM, _ignore)     # not SIG_IGN: a signal already caught would then raise
    signal.signal(signal.SIGINT, _ignore)      # OSError "ignored due to race condition" in the clean-up
    raise _Stopped(signum)


def _ignore(signum, frame):
    """A stopping worker's handler of further signals: nothing."""


def _worker_init() -> None:
    """Each local worker's signal handlers. The pool's worker loop catches every exception of a job,
    SystemExit included, and would go on with the next recording, so a signal ends the process."""
    signal.signal(signal.SIGTERM, _stop_worker)
    if signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:       # ignored by the batch (nohup, &): here too
        signal.signal(signal.SIGINT, _stop_worker)


def _stop_workers(timeout: float = STOP_TIMEOUT_S) -> None:
    """End this process's workers (SIGTERM: each cleans up its output and exits), waiting up to
    ``timeout`` seconds in all before killing those still running."""
    children = multiprocessing.active_children()
    for child in children:
        child.terminate()
    deadline = time.monotonic() + timeout
    for child in children:
        child.join(max(0.0, deadline - time.monotonic()))
        if child.is_alive():
            child.kill()
            child.join()


def _one(recording: str, out: str, force: bool = False) -> dict:
    """Process one recording (runs in a worker); never raises. A stop signal ends the worker
    (exit 128 + signal) once the job has unwound."""
    from .pipeline import process

    global _busy
    start = time.perf_counter()
    row = {"recording": recording, "output": out, "strokes": None, "patterns": None}
    _busy = True
    try:
        outcomes = process(recording, out, force=force)
        row["status"] = "ok"
        row["message"] = "; ".join(f"{o.stage} {o.status}" for o in outcomes)
        seg, pat = Path(out) / "segments.csv", Path(out) / "patterns.json"
        if seg.is_file():
            row["strokes"] = len(pd.read_csv(seg))
        if pat.is_file():
            row["patterns"] = len(json.loads(pat.read_text()).get("patterns", []))
    except (InputError, FileExistsError) as exc:
        row["status"], row["message"] = "bad input", str(exc)
    except Exception as exc:  # noqa: BLE001 - one failed recording must not stop the batch
        row["status"], row["message"] = "internal error", f"{type(exc).__name__}: {exc}"
    except _Stopped as stop:
        os._exit(128 + stop.args[0])
    finally:
        _busy = False
    row["seconds"] = round(time.perf_counter() - start, 2)
    return row


def output_names(recordings: list) -> list:
    """Output sub-folder names, unique even when two recordings share a folder name."""
    names, seen = [], {}
    for rec in recordings:
        base = Path(rec).resolve().name or "recording"
        seen[base] = seen.get(base, 0) + 1
        names.append(base if seen[base] == 1 else f"{base}-{seen[base]}")
    return names


def run_batch(recordings: list, out: str | Path, workers: int | None = None,
              scheduler: str | None = None, progress=None, force: bool = False) -> pd.DataFrame:
    """Process ``recordings`` into ``out/<name>/`` and write ``out/summary.csv``.

    Parameters
    ----------
    recordings : list of path
        v1 recording folders.
    out : path
        Folder for the per-recording outputs and the summary (created if missing; a
        recording whose output folder already exists is reported as bad input unless ``force``).
    workers : int, optional
        Local worker processes (default: CPU count).
    scheduler : str, optional
        Address of a Dask distributed scheduler (``tcp://host:8786``); needs the
        ``distributed`` extra.
    progress : callable, optional
        ``progress(done, total)`` in recordings.
    force : bool
        Replace existing per-recording output folders.

    Returns
    -------
    DataFrame
        One row per recording, columns :data:`SUMMARY_COLUMNS`.
    """
    out = Path(out)
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(str(r), str(out / name)) for r, name in zip(recordings, output_names(recordings))]
    try:
        rows = _run_jobs(jobs, workers, scheduler, progress, force)
    except BaseException:                       # refused, Ctrl-C, SIGTERM: no empty folder left behind
        if created and not any(out.iterdir()):
            out.rmdir()
        raise
    order = {r: i for i, (r, _) in enumerate(jobs)}
    rows.sort(key=lambda row: order[row["recording"]])
    summary = pd.DataFrame(rows, columns=SUMMARY_COLUMNS)
    summary[["strokes", "patterns"]] = summary[["strokes", "patterns"]].astype("Int64")   # counts, blank when absent
    write_csv(out / "summary.csv", summary)
    return summary


def _run_jobs(jobs: list, workers, scheduler, progress, force: bool) -> list:
    """Run :func:`_one` on each ``(recording, output)`` of ``jobs`` in a local process pool or on a Dask
    cluster (arguments as :func:`run_batch`); the summary rows, in the order they finished."""
    rows = []
    if scheduler:
        try:
            from distributed import Client, as_completed as dask_completed
        except ImportError:
            raise InputError("a Dask scheduler needs the 'distributed' extra: pip install 'strokelab[distributed]'",
                             field="--scheduler") from None
        with Client(scheduler) as client:
            futures = [client.submit(_one, r, o, force, pure=False) for r, o in jobs]
            for fut in dask_completed(futures):
                rows.append(fut.result())
                if progress:
                    progress(len(rows), len(jobs))
    else:
        with ProcessPoolExecutor(max_workers=workers, initializer=_worker_init) as pool:
            try:
                futures = [pool.submit(_one, r, o, force) for r, o in jobs]
                for fut in as_completed(futures):
                    rows.append(fut.result())
                    if progress:
                        progress(len(rows), len(jobs))
            except BaseException:               # Ctrl-C, SIGTERM (SystemExit): the workers stop too
                pool.shutdown(wait=False, cancel_futures=True)
                _stop_workers()
                raise
    return rows
