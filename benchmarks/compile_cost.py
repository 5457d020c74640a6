"""Cold numba compile cost of the warm-up parts (:data:`strokelab.warm_up.PARTS`), kernel by kernel.

Run: ``python benchmarks/compile_cost.py [PART ...] [--top N] [--opt LEVEL]``.

Each PART (default: every part, each group's parts in order in one process per group, as the test
suite's workers run them) runs in a fresh process with an empty numba cache (a temporary
``NUMBA_CACHE_DIR``) at ``NUMBA_OPT=LEVEL`` (default 1, the test suite's level). A comma joins parts
run in sequence in one process (``fusion-pixels,fusion-pose``: the second part's cost without the
kernels the first compiled). It prints each part's CPU time (s, ``time.process_time``) and the
``--top`` kernels by exclusive compile CPU: the time numba spent compiling that dispatcher for one
signature, less the time spent compiling the callees it compiled meanwhile, summed over its
signatures, with the number of signatures (``n``; more than one: the same kernel compiled for
several argument types, layouts, read-only flags or literal values). ``numba.*`` rows are numba's
own implementations (np.median, np.linalg, error messages), compiled again in every process that
compiles a kernel needing them; they are not in numba's on-disk cache.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def profile_parts(parts: list) -> tuple:
    """Run warm-up ``parts`` in this process, recording numba's compile events.

    Returns
    -------
    (dict, dict, dict)
        ``{part: CPU s}``, ``{kernel: exclusive compile CPU s}``, ``{kernel: set of signatures}``
        (kernel: ``module.qualname`` of the dispatcher's Python function).
    """
    from numba.core import event

    stack, exclusive, signatures = [], defaultdict(float), defaultdict(set)

    class Listener(event.Listener):
        def on_start(self, ev):
            stack.append([time.process_time(), 0.0])

        def on_end(self, ev):
            start, callees = stack.pop()
            spent = time.process_time() - start
            fn = ev.data["dispatcher"].py_func
            name = f"{fn.__module__}.{fn.__qualname__}"
            exclusive[name] += spent - callees
            signatures[name].add(str(ev.data["args"]))
            if stack:
                stack[-1][1] += spent

    event.register("numba:compile", Listener())
    from strokelab.warm_up import warm_up_part

    cpu = {}
    for part in parts:
        start = time.process_time()
        warm_up_part(part)
        cpu[part] = time.process_time() - start
    return cpu, exclusive, signatures


def report(parts: list, top: int) -> None:
    """Profile ``parts`` in this process (see :func:`profile_parts`) and print the table."""
    cpu, exclusive, signatures = profile_parts(parts)
    for part, seconds in cpu.items():
        print(f"part {part}: {seconds:.1f} s CPU")
    total = sum(exclusive.values())
    print(f"compiles: {sum(map(len, signatures.values()))} signatures of {len(exclusive)} kernels, "
          f"{total:.1f} s exclusive compile CPU "
          f"({sum(v for k, v in exclusive.items() if k.startswith('numba.')):.1f} s in numba's own)")
    print(f"{'s':>6} {'n':>3}  kernel")
    for name, seconds in sorted(exclusive.items(), key=lambda kv: -kv[1])[:top]:
        print(f"{seconds:6.2f} {len(signatures[name]):3d}  {name}")


def main(argv=None) -> int:
    """Profile each requested part (or group sequence) in a fresh process with a cold cache."""
    sys.path.insert(0, str(REPO))                     # this tree's strokelab, whatever the install
    from strokelab.warm_up import PARTS

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("parts", nargs="*", help="parts (comma: in sequence in one process); default: each group")
    ap.add_argument("--top", type=int, default=25, help="kernels listed per run (default 25)")
    ap.add_argument("--opt", default="1", help="NUMBA_OPT of the runs (default 1, the test suite's)")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        report(args.parts[0].split(","), args.top)
        return 0
    known = {p for group in PARTS.values() for p in group}
    runs = args.parts or [",".join(group) for group in PARTS.values()]
    for run in runs:
        unknown = set(run.split(",")) - known
        if unknown:
            print(f"error: unknown part {sorted(unknown)[0]!r}: one of {', '.join(sorted(known))}", file=sys.stderr)
            return 2
    for run in runs:
        with tempfile.TemporaryDirectory() as cache:
            env = dict(os.environ, NUMBA_CACHE_DIR=cache, NUMBA_OPT=args.opt, OPENBLAS_NUM_THREADS="1",
                       NUMBA_DISABLE_ERROR_MESSAGE_HIGHLIGHTING="1",
                       PYTHONPATH=os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")])))
            print(f"== {run} (cold cache, NUMBA_OPT={args.opt})", flush=True)
            subprocess.run([sys.executable, __file__, "--child", "--top", str(args.top), run], env=env,
                           check=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
