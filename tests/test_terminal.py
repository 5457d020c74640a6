"""Every command that shows progress, run in a pseudo-terminal (issue 16: `strokelab demo` crashed
whenever stderr was a terminal, and no test ran a command under one).

Each command runs as a new process whose stdin/stdout/stderr are a pty (like a user's terminal, and
like `script`, whose pty reports a 0 x 0 size); the test reads everything it drew.
"""
import json
import os
import pty
import select
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

REPO = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
ENV.pop("COLUMNS", None)
ENV.pop("LINES", None)

pytestmark = pytest.mark.slow


def run_in_terminal(args, cwd, env=ENV, timeout=900):
    """Run ``python -m strokelab ARGS`` with a pty as its terminal; returns (exit code, output text)."""
    master, slave = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "strokelab", *map(str, args)], stdin=slave, stdout=slave,
                            stderr=slave, cwd=cwd, env=env, close_fds=True)
    os.close(slave)
    chunks, deadline = [], time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            ready, _, _ = select.select([master], [], [], 1.0)
            if not ready:
                if proc.poll() is not None:
                    break
                continue
            try:
                data = os.read(master, 65536)
            except OSError:          # EIO: the child closed the terminal
                break
            if not data:
                break
            chunks.append(data)
        code = proc.wait(timeout=max(1.0, deadline - time.monotonic()))
    finally:
        os.close(master)
        if proc.poll() is None:
            proc.kill()
    return code, b"".join(chunks).decode("utf-8", errors="replace")


def check(code, text, bars=()):
    """Exit 0, no traceback / internal error / pybullet banner, and a bar drawn for each step in ``bars``."""
    assert code == 0, text[-3000:]
    for bad in ("Traceback", "internal error", "pybullet build time", "Errno"):
        assert bad not in text, text[-3000:]
    for name in bars:
        assert f"\r{name}: " in text, (name, text[-3000:])


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("terminal")


@pytest.fixture(scope="module")
def recording(work):
    code, text = run_in_terminal(["simulate", work / "rec", "--strokes", "4", "--seed", "3"], work)
    check(code, text, ["simulate"])
    return work / "rec"


@pytest.fixture(scope="module")
def fused(work, recording):
    code, text = run_in_terminal(["fuse", recording, "--out", work / "out"], work)
    check(code, text, ["load", "fuse"])
    assert "%|" in text           # the fusion reports its fraction done
    return work / "out"


def test_validate(recording, work):
    check(*run_in_terminal(["validate", recording], work))


def test_segment_learn_replay(fused, work):
    check(*run_in_terminal(["segment", fused], work), ["segment"])
    check(*run_in_terminal(["learn", fused], work), ["learn"])
    code, text = run_in_terminal(["replay", fused], work)
    check(code, text, ["replay", "figures"])
    assert (fused / "joint_trajectory.yaml").is_file()


def test_export_joint_space_with_a_negative_hitting_point(fused, work):
    if not (fused / "patterns.json").is_file():
        check(*run_in_terminal(["learn", fused], work))
    out = work / "stroke.yaml"
    code, text = run_in_terminal(["export", fused, "--hit", "-0.27,0.17,0.28", "--space", "joint",
                                  "--format", "yaml", "--out", out], work)
    check(code, text, ["replay"])
    assert "stamp: {sec: 0, nanosec: 0}" in out.read_text()


def test_rally(work):
    code, text = run_in_terminal(["rally", work / "rally", "--balls", "2"], work)
    check(code, text, ["rally"])
    assert len(pd.read_csv(work / "rally" / "rally.csv")) == 2


def test_report(fused, work):
    check(*run_in_terminal(["report", fused, "--force"], work), ["report"])


def test_detect(work):
    check(*run_in_terminal(["simulate", work / "framed", "--strokes", "1", "--frames"], work), ["simulate"])
    check(*run_in_terminal(["detect", work / "framed", "--out", work / "blobs"], work), ["detect"])
    assert (work / "blobs" / "markers.csv").is_file()


def test_batch_prints_integer_counts(recording, work):
    code, text = run_in_terminal(["batch", recording, "--out", work / "batch", "--workers", "1"], work)
    check(code, text, ["batch"])
    row = next(line for line in text.splitlines() if str(recording) in line and " ok " in line)
    assert " 4 " in row and "4.0" not in row, row


def test_demo_twice_from_the_quickstart_leaves_nothing_in_the_current_folder(tmp_path):
    cwd, cache = tmp_path / "clone", tmp_path / "cache"
    cwd.mkdir()
    env = {**ENV, "XDG_CACHE_HOME": str(cache)}
    for _ in range(2):                # the second run used to fail: "already exists (use --force ...)"
        code, text = run_in_terminal(["demo", "--strokes", "3"], cwd, env=env)
        check(code, text, ["simulate", "fuse", "segment", "learn", "replay", "report"])
    assert list(cwd.iterdir()) == []
    demo = cache / "strokelab" / "demo"
    assert str(demo / "results" / "report.html") in text.replace("\r\n", " ")
    manifest = json.loads((demo / "results" / "process.json").read_text())
    assert manifest["recording"] == str((demo / "recording").resolve())   # not the staging folder
    assert (demo / "results" / manifest["recording_relative"] / "session.json").is_file()
    html = (demo / "results" / "report.html").read_text()
    assert ".tmp" not in html and str(demo / "recording") in html
