"""The wheel carries data/ (issue 16: after `pip install .` demo, simulate and rally could not find the
rigs, the URDF or the sample recording).

The wheel is built from a copy of the checkout and unpacked into a folder that is then the first
entry of the path (what an install does, without the network a fresh venv needs; .ci/run installs
it in a fresh venv as well); the commands run from a folder outside the checkout.
"""
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent

pytestmark = pytest.mark.slow

DATA_FILES = ["strokelab_data/rigs/default.json", "strokelab_data/rigs/forehand.json",
              "strokelab_data/robots/humanoid_right_arm.urdf", "strokelab_data/sample/session.json",
              "strokelab_data/sample/imu.csv", "strokelab_data/sample/markers.csv",
              "mocap/io/schemas/session.schema.json"]


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """The wheel's contents unpacked into a site folder (returns that folder)."""
    base = tmp_path_factory.mktemp("wheel")
    src = base / "src"
    ignore = shutil.ignore_patterns(".git", "__pycache__", "build", "*.egg-info", ".pytest_cache", ".hypothesis")
    shutil.copytree(REPO, src, ignore=ignore)
    built = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(base / "dist"),
                            str(src)], capture_output=True, text=True)
    if built.returncode != 0:
        pytest.skip(f"cannot build a wheel here: {built.stderr.strip().splitlines()[-1:]}")
    wheel = next((base / "dist").glob("strokelab-*.whl"))
    with zipfile.ZipFile(wheel) as zf:
        names = set(zf.namelist())
        missing = [f for f in DATA_FILES if f not in names]
        assert not missing, f"not in the wheel: {missing}"
        assert not any(n.startswith("data/") for n in names)       # no top-level 'data' package
        zf.extractall(base / "site")
    return base / "site"


def _run(site: Path, cwd: Path, *args):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(site)
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=cwd, env=env, timeout=900)


def test_data_is_found_inside_the_installed_package(installed, tmp_path):
    out = _run(installed, tmp_path, "-c", "import mocap.io as r, playback.robot as a; "
               "print(r.DATA_DIR); print(a.DEFAULT_URDF.is_file())")
    assert out.returncode == 0, out.stderr
    data_dir, urdf = out.stdout.split()
    assert Path(data_dir) == installed / "strokelab_data" and urdf == "True"


def test_simulate_and_rally_run_from_the_wheel(installed, tmp_path):
    sim = _run(installed, tmp_path, "-m", "strokelab", "simulate", "rec", "--strokes", "2")
    assert sim.returncode == 0, sim.stderr
    rally = _run(installed, tmp_path, "-m", "strokelab", "rally", "rally", "--balls", "1")
    assert rally.returncode == 0, rally.stderr
    assert (tmp_path / "rally" / "rally.csv").is_file() and rally.stderr == ""
