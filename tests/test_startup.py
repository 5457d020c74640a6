"""Start-up (issue 18): ``strokelab --help`` imports no stage, so it answers in well under a second.

A behavioural check, not a timing: ``python -X importtime`` lists every module the interpreter
imported, and the heavy ones (scipy.signal, sklearn, numba, pybullet, matplotlib, cv2, pandas) must
not be among them; a subcommand's own ``--help`` still shows its stage's choices.
"""
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
HEAVY = ("scipy.signal", "sklearn", "numba", "pybullet", "matplotlib", "cv2", "pandas", "scipy.spatial")


def _imported(*args) -> tuple:
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    res = subprocess.run([sys.executable, "-X", "importtime", "-m", "strokelab", *args], env=env,
                         capture_output=True, text=True, check=True)
    names = {line.split("|")[-1].strip() for line in res.stderr.splitlines() if line.startswith("import time:")}
    return names, res.stdout


def test_help_imports_no_heavy_module():
    names, out = _imported("--help")
    assert "strokelab.cli" in names and "fuse" in out and "simulate" in out
    heavy = sorted(n for n in names if any(n == h or n.startswith(h + ".") for h in HEAVY))
    assert not heavy, f"strokelab --help imports {heavy}"


@pytest.mark.parametrize("command, shown", [("simulate", "fast-forehand"), ("segment", "truth")])
def test_command_help_still_has_its_stage_choices(command, shown):
    names, out = _imported(command, "--help")
    assert shown in out
    assert not any(n.startswith("pybullet") or n.startswith("matplotlib") for n in names)


@pytest.mark.parametrize("stated, expected", [(None, 1), ("2", min(2, os.cpu_count() or 1))])
def test_command_line_runs_blas_on_one_thread_unless_told(stated, expected):
    """The CLI's small-matrix linear algebra on one BLAS thread; a user's own setting is kept."""
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    env["PYTHONPATH"] = str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")
    if stated is not None:
        env["OPENBLAS_NUM_THREADS"] = stated
    code = ("import strokelab.cli, numpy, threadpoolctl; "
            "print(max(i['num_threads'] for i in threadpoolctl.threadpool_info() if i['user_api'] == 'blas'))")
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert int(res.stdout.split()[-1]) == expected
