"""Helpers for the recording-format tests: a small simulated recording, text-level CSV edits, a
folder snapshot and the check that loading fails with an InputError naming file, row and field."""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mocap.base import InputError
from mocap.base import rotations as quat
from mocap.io import STREAM_COLUMNS, read_recording
from mocap.sim import simulate_session

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "data" / "sample"


def make_recording(folder: Path, n_strokes: int = 2, seed: int = 3) -> Path:
    """A small valid recording (imu, markers, truth, strokes) written to ``folder``."""
    simulate_session(n_strokes=n_strokes, seed=seed).save(folder)
    return folder


def base_recording(tmp_root: Path) -> Path:
    """data/sample when it exists, else a 2-stroke simulated recording in ``tmp_root``."""
    if (SAMPLE / "session.json").is_file():
        return SAMPLE
    return make_recording(tmp_root / "base")


def read_rows(path: Path) -> list:
    """A CSV file as a list of rows (lists of str), header first."""
    return [line.split(",") for line in path.read_text().splitlines()]


def write_rows(path: Path, rows: list) -> None:
    path.write_text("\n".join(",".join(r) for r in rows) + "\n")


def edit_session(folder: Path, edit) -> None:
    path = folder / "session.json"
    session = json.loads(path.read_text())
    edit(session)
    path.write_text(json.dumps(session))


def snapshot(folder: Path) -> dict:
    """name → (size, mtime_ns) of everything under ``folder`` (to prove nothing was written)."""
    out = {}
    for root, dirs, files in os.walk(folder):
        for name in dirs + files:
            p = Path(root) / name
            st = p.lstat()
            out[str(p.relative_to(folder))] = (st.st_size, st.st_mtime_ns)
    return out


def expect_error(folder: Path, file: str, row=None, field=None) -> InputError:
    """Load ``folder``; assert an InputError naming ``file`` (and ``row``/``field`` when given)."""
    with pytest.raises(InputError) as info:
        read_recording(folder)
    exc = info.value
    assert exc.file is not None and Path(exc.file).name == file, exc.one_line()
    if row is not None:
        assert exc.row == row, exc.one_line()
    if field is not None:
        assert exc.field == field, exc.one_line()
    assert "\n" not in exc.one_line()
    return exc


def optical_variant(rec_dir: Path, kind: str) -> None:
    """Replace markers.csv by markers3d.csv or poses.csv computed from truth.csv."""
    rec = read_recording(rec_dir)
    truth = rec.truth.iloc[::7]
    p = truth[["px", "py", "pz"]].to_numpy()
    q = truth[["qw", "qx", "qy", "qz"]].to_numpy()
    if kind == "poses":
        frame = truth[STREAM_COLUMNS["poses"]]
    else:
        m = rec.rig.paddle.markers
        world = p[:, None, :] + quat.rotate(q[:, None, :], m[None, :, :])
        k = len(m)
        frame = pd.DataFrame({"t": np.repeat(truth["t"].to_numpy(), k),
                              "marker": np.tile(np.arange(k), len(truth)),
                              "x": world[..., 0].ravel(), "y": world[..., 1].ravel(), "z": world[..., 2].ravel()})
    frame.to_csv(rec_dir / f"{kind}.csv", index=False, float_format="%.9g")
    (rec_dir / "markers.csv").unlink()

    def files(s):
        s["files"].pop("markers")
        s["files"][kind] = f"{kind}.csv"
    edit_session(rec_dir, files)
