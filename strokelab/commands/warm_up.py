"""``strokelab warm-up``: compile the numba kernels once, before the first real run."""
from __future__ import annotations

NAME = "warm-up"
HELP = "compile the fusion and playback kernels now (about a minute of CPU per group on a fresh install)"
DESCRIPTION = (HELP + ". strokelab compiles its numba kernels on first use and caches them on disk; run this "
               "after installing (or in a deployment's build step) so that the first fuse, process or rally "
               "runs at full speed. Run it again any time: cached kernels load in seconds.")
ORDER = 95


def add_arguments(parser) -> None:
    from ..warm_up import GROUPS

    parser.add_argument("groups", nargs="*", metavar="GROUP",
                        help=f"kernel groups to compile: {', '.join(GROUPS)} (default: all)")


def run(args) -> int:
    import sys

    from mocap.base import InputError

    from ..warm_up import GROUPS, warm_up

    unknown = [g for g in args.groups if g not in GROUPS]
    if unknown:
        raise InputError(f"unknown kernel group {unknown[0]!r} (known: {', '.join(GROUPS)})", field="GROUP")
    for group in args.groups or GROUPS:
        if not args.quiet:
            print(f"warm-up {group}: compiling or loading its kernels ...", file=sys.stderr, flush=True)
        seconds = warm_up(group)
        if not args.quiet:
            print(f"warm-up {group}: done in {seconds:.1f} s CPU")
    return 0
