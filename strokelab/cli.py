"""The ``strokelab`` command line: a thin layer that parses arguments and calls one API function.

Each subcommand is a module in :mod:`strokelab.commands` that defines ``NAME``, ``HELP``,
``add_arguments(parser)`` and ``run(args) -> int``.

Exit codes, one rule for every command: 0 success; 2 for anything about the user's input or
output paths (``InputError``, a refused overwrite, an OS error on a path such as "permission
denied"), printed as one line; 1 an internal error (one line, the traceback with ``-vv``). A closed
pipe (``strokelab validate REC | head -1``) ends the command silently.
"""
from __future__ import annotations

import argparse
import contextlib
import gc
import importlib
import logging
import os
import pkgutil
import signal
import sys
import traceback
import warnings

# The stages' linear algebra is on small matrices (3×3 … 15×15 and tall 3-column stacks), where a
# multi-threaded BLAS only spins: a (150 000, 3) @ (3, 3) product costs 40× the CPU on two threads
# that it costs on one. One thread unless the user's environment says otherwise (read when numpy loads).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from mocap.base import InputError  # noqa: E402

from . import __version__, commands, quiet_import  # noqa: E402
from .commands._args import Parser  # noqa: E402

log = logging.getLogger("strokelab")


def _command_modules():
    mods = []
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda i: i.name):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"{commands.__name__}.{info.name}")
        if hasattr(mod, "NAME") and hasattr(mod, "run"):
            mods.append(mod)
    return sorted(mods, key=lambda m: getattr(m, "ORDER", 100))


def build_parser(only: str | None = None) -> Parser:
    """The CLI's parser; with ``only`` just that subcommand gets its arguments (``""``: none).

    A command's ``add_arguments`` may import its stage for choices and defaults, so ``main`` asks only
    for the command it runs: ``strokelab --help`` then imports no stage at all.
    """
    parser = Parser(
        prog="strokelab",
        description="Turn table-tennis strokes captured with a paddle IMU and IR markers into robot motion.")
    parser.add_argument("--version", action="version", version=f"strokelab {__version__}")
    _add_common(parser, default=True)
    # -v / -q also after the command (``strokelab fuse REC --out OUT -q``)
    common = argparse.ArgumentParser(add_help=False)
    _add_common(common, default=False)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for mod in _command_modules():
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=getattr(mod, "DESCRIPTION", mod.HELP),
                           parents=[common])
        if only is None or only == mod.NAME:
            mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def _add_common(parser, default: bool) -> None:
    """``-v`` and ``-q``; with ``default`` False a subcommand's copies (``verbose_after``,
    ``quiet_after``, added to the top-level values by :func:`parse_args`)."""
    suffix = "" if default else "_after"
    parser.add_argument("-v", "--verbose", action="count", default=0, dest="verbose" + suffix,
                        help="more log output (-vv: debug, with the traceback of an internal error)")
    parser.add_argument("-q", "--quiet", action="store_true", dest="quiet" + suffix,
                        help="only errors (no progress bars)")


def parse_args(parser, argv=None):
    """``parser.parse_args`` with ``-v`` / ``-q`` counted wherever they stand."""
    args = parser.parse_args(argv)
    args.verbose += vars(args).pop("verbose_after", 0)
    args.quiet = args.quiet or vars(args).pop("quiet_after", False)
    return args


def _path_error(exc: OSError) -> str:
    """``[Errno 13] Permission denied: 'x'`` → ``x: permission denied``."""
    where = exc.filename if exc.filename is not None else ""
    text = (exc.strerror or str(exc)).lower()
    return f"{where}: {text}" if where else text


def _silence_stdout() -> None:
    """After a closed pipe: point stdout at /dev/null so the interpreter's final flush is quiet."""
    with contextlib.suppress(OSError, ValueError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())


def _run(args) -> int:
    redirect = contextlib.nullcontext()
    if sys.stderr.isatty():                 # bars are drawn only on a terminal (tqdm.contrib imports asyncio)
        from tqdm.contrib.logging import logging_redirect_tqdm
        redirect = logging_redirect_tqdm()
    with redirect:
        code = int(args._run(args) or 0)
    sys.stdout.flush()
    return code


def _command_named(argv) -> str:
    """The subcommand in ``argv`` (the first argument that is not an option; "" if none): no
    top-level option takes a value."""
    return next((a for a in argv if not a.startswith("-")), "")


def main(argv=None) -> int:
    quiet_import.install()
    parser = build_parser(_command_named(sys.argv[1:] if argv is None else argv))
    args = parse_args(parser, argv)
    debug = args.verbose > 1
    level = logging.ERROR if args.quiet else (logging.DEBUG if debug else
                                              logging.INFO if args.verbose else logging.WARNING)
    logging.basicConfig(level=level, format="%(levelname)s: %(message)s")
    logging.getLogger().setLevel(level)        # also when main() runs again in one process
    # Library warnings (extrapolation, regularised fits, clipped targets) print as one log line.
    warnings.showwarning = lambda message, category, *rest, **kw: log.warning("%s", message)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    prefix = f"strokelab {args.command}"
    try:
        return _run(args)
    except BrokenPipeError:
        _silence_stdout()
        return 141          # what a shell reports for a command ended by SIGPIPE (128 + 13)
    except KeyboardInterrupt:
        return 130
    except InputError as exc:
        log.debug("bad input", exc_info=True)
        print(f"{prefix}: error: {exc.one_line()}", file=sys.stderr)
        return 2
    except FileExistsError as exc:
        log.debug("refused", exc_info=True)
        print(f"{prefix}: error: {exc if exc.filename is None else _path_error(exc)}", file=sys.stderr)
        return 2
    except OSError as exc:
        if exc.filename is None:
            return _internal(prefix, exc, debug)
        log.debug("path error", exc_info=True)
        print(f"{prefix}: error: {_path_error(exc)}", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - the CLI's last line of defence
        return _internal(prefix, exc, debug)


def _internal(prefix: str, exc: BaseException, debug: bool) -> int:
    if debug:
        traceback.print_exception(exc, file=sys.stderr)
    hint = "" if debug else " (run with -vv for a traceback)"
    print(f"{prefix}: internal error: {type(exc).__name__}: {exc}{hint}", file=sys.stderr)
    return 1


def exit_on_sigterm() -> None:
    """Let SIGTERM (``kill``, a scheduler's time limit) end the command as Ctrl-C does: the atomic
    writers' clean-up runs, so no temporary output folder is left behind; exit code 143 (128 + 15).
    ``batch`` stops its workers on the way out (:mod:`strokelab.batch`). A process pool's worker
    keeps the default (ended at once) until the pool installs its own handlers: the pool would
    catch the SystemExit and go on with the next job."""
    def terminate(signum, frame):
        import multiprocessing

        if multiprocessing.parent_process() is not None:
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
            return
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, terminate)


def entry() -> None:
    """The ``strokelab`` console script and ``python -m strokelab``: :func:`main`, then exit.

    What is alive when the command ends lives until the process exits, so it is frozen out of the
    cyclic collector first (``gc.freeze``): the interpreter's finalisation then does not scan the
    stage libraries' objects again (≈ 0.5 s of CPU after ``process``)."""
    exit_on_sigterm()
    try:
        code = main()
    except KeyboardInterrupt:       # Ctrl-C while the parser imports the commands: no traceback
        code = 130
    gc.freeze()
    sys.exit(code)


if __name__ == "__main__":
    entry()
