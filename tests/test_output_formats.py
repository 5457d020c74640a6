"""docs/output-formats.md and docs/schemas/*.schema.json agree with what `strokelab process` writes.

The pipeline runs once on data/sample; the column lists and the strokes.npz array table are parsed
from the documentation itself, so the docs and the code cannot drift apart.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mocap.base import TRAJECTORY_COLUMNS as COLUMNS
from playback.robot import REPLAY_COLUMNS
from segment.strokes import SEGMENT_COLUMNS

jsonschema = pytest.importorskip("jsonschema")

DOCS = Path(__file__).resolve().parent.parent / "docs"
DOC = DOCS / "output-formats.md"
SCHEMAS = DOCS / "schemas"
DEFAULT_POINTS = 100
"""Points per stroke of strokes.npz when not asked otherwise (documented default)."""


# ----------------------------------------------------------------------------- parsing the docs
def _section(name: str) -> str:
    """Text of the ``## `name` `` section of output-formats.md (up to the next ``## ``)."""
    text = DOC.read_text(encoding="utf-8")
    m = re.search(rf"^## `{re.escape(name)}`\s*$(.*?)(?=^## |\Z)", text, flags=re.M | re.S)
    assert m, f"docs/output-formats.md has no section '## `{name}`'"
    return m.group(1)


def _table(name: str, first_header: str) -> list[list[str]]:
    """Body rows (cells) of the first table in section ``name`` whose first header cell is ``first_header``."""
    lines = _section(name).splitlines()
    for i, line in enumerate(lines):
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("|") and cells[0] == first_header:
            rows = []
            for row in lines[i + 2:]:
                if not row.startswith("|"):
                    break
                rows.append([c.strip() for c in row.strip().strip("|").split("|")])
            return rows
    raise AssertionError(f"section `{name}` has no table starting with '{first_header}'")


def documented_columns(name: str) -> list[str]:
    """Column names of a CSV, in the documented order (one backticked name per table row)."""
    cols = []
    for cells in _table(name, "column"):
        names = re.findall(r"`([^`]+)`", cells[0])
        assert len(names) == 1, f"{name}: a column row must name exactly one column: {cells[0]!r}"
        cols.append(names[0])
    return cols


def documented_arrays() -> dict:
    """strokes.npz: ``{array: (shape tokens, dtype)}`` from the documented array table."""
    out = {}
    for cells in _table("strokes.npz", "array"):
        name = re.fullmatch(r"`([^`]+)`", cells[0]).group(1)
        shape = tuple(s.strip() for s in cells[1].strip("()").split(",") if s.strip())
        out[name] = (shape, cells[2])
    return out


def schema(name: str) -> dict:
    s = json.loads((SCHEMAS / f"{name}.schema.json").read_text(encoding="utf-8"))
    jsonschema.Draft202012Validator.check_schema(s)
    return s


# ----------------------------------------------------------------------------- the outputs
@pytest.fixture
def out(processed_sample) -> Path:
    """The outputs of ``strokelab process data/sample`` (run once per test session, in conftest)."""
    return processed_sample


@pytest.mark.parametrize("name", ["fusion", "replay", "process"])
def test_json_outputs_validate_against_their_schema(out, name):
    data = json.loads((out / f"{name}.json").read_text(encoding="utf-8"))
    jsonschema.Draft202012Validator(schema(name)).validate(data)


@pytest.mark.parametrize("name", ["fusion", "replay", "process"])
def test_schemas_reject_a_file_missing_a_required_key(out, name):
    s = schema(name)
    data = json.loads((out / f"{name}.json").read_text(encoding="utf-8"))
    validator = jsonschema.Draft202012Validator(s)
    for key in s["required"]:
        broken = {k: v for k, v in data.items() if k != key}
        assert not validator.is_valid(broken), f"{name}.schema.json accepts a file without '{key}'"


def test_fusion_json_has_the_groups_of_the_mode_that_ran(out):
    data = json.loads((out / "fusion.json").read_text(encoding="utf-8"))
    assert data["used_mode"] == "fused"       # data/sample has imu.csv and markers.csv
    broken = {k: v for k, v in data.items() if k != "gating"}       # optional in general, required when fused
    assert not jsonschema.Draft202012Validator(schema("fusion")).is_valid(broken)


def test_process_json_lists_every_stage_done(out):
    data = json.loads((out / "process.json").read_text(encoding="utf-8"))
    assert [s["stage"] for s in data["stages"]] == ["fuse", "segment", "learn", "replay", "report"]
    assert all(s["status"] == "done" for s in data["stages"])
    assert (out / data["recording_relative"] / "session.json").is_file()


@pytest.mark.parametrize("name", ["trajectory.csv", "segments.csv", "replay.csv"])
def test_csv_outputs_have_exactly_the_documented_columns(out, name):
    written = list(pd.read_csv(out / name, nrows=0).columns)
    assert written == documented_columns(name)


def test_documented_columns_are_the_code_constants():
    assert documented_columns("trajectory.csv") == list(COLUMNS)
    assert documented_columns("segments.csv") == list(SEGMENT_COLUMNS)
    assert documented_columns("replay.csv") == list(REPLAY_COLUMNS)


def test_strokes_npz_holds_the_documented_arrays_and_shapes(out):
    segments = pd.read_csv(out / "segments.csv")
    sizes = {"k": len(segments), "n": DEFAULT_POINTS}
    assert sizes["k"] > 0
    doc = documented_arrays()
    kinds = {"float": "f", "int": "iu", "str": "U"}
    with np.load(out / "strokes.npz", allow_pickle=False) as z:
        assert sorted(z.files) == sorted(doc)
        for name, (shape, dtype) in doc.items():
            expected = tuple(sizes[s] if s in sizes else int(s) for s in shape)
            assert z[name].shape == expected, name
            assert z[name].dtype.kind in kinds[dtype], (name, z[name].dtype)
        assert int(z["version"]) == 1 and str(z["euler_seq"]) == "xyz"
        np.testing.assert_array_equal(z["segment_ids"], segments["stroke"].to_numpy())
        np.testing.assert_allclose(z["hit_times"], segments["hit_time"].to_numpy(), atol=1e-6)
        np.testing.assert_allclose(z["times"][:, 0], segments["t_start"].to_numpy(), atol=1e-6)
        np.testing.assert_allclose(z["times"][:, -1], segments["t_end"].to_numpy(), atol=1e-6)


def test_documented_units_hold_on_the_sample(out):
    """A few documented meanings checked on the numbers: unit quaternions, duration = t_end - t_start,
    pos_err = |p - p_des|, replay.csv joints in replay.json order and at its rate."""
    traj = pd.read_csv(out / "trajectory.csv")
    np.testing.assert_allclose(np.linalg.norm(traj[["qw", "qx", "qy", "qz"]].to_numpy(), axis=1), 1.0, atol=1e-6)
    seg = pd.read_csv(out / "segments.csv")
    np.testing.assert_allclose(seg["duration"], seg["t_end"] - seg["t_start"], atol=1e-6)
    assert ((seg["hit_time"] >= seg["t_start"]) & (seg["hit_time"] <= seg["t_end"])).all()
    rep = pd.read_csv(out / "replay.csv")
    info = json.loads((out / "replay.json").read_text(encoding="utf-8"))
    err = np.linalg.norm(rep[["px", "py", "pz"]].to_numpy() - rep[["px_des", "py_des", "pz_des"]].to_numpy(), axis=1)
    np.testing.assert_allclose(rep["pos_err"], err, atol=1e-6)
    np.testing.assert_allclose(np.diff(rep["t"]), 1.0 / info["rate_hz"], atol=1e-6)
    assert len(info["joints"]) == sum(c.startswith("q") and c[1:].isdigit() for c in rep.columns)
    assert abs(info["metrics"]["pos_rmse_m"] - float(np.sqrt(np.mean(rep["pos_err"] ** 2)))) < 1e-6


def test_report_figures_are_the_documented_ones(out):
    documented = {re.fullmatch(r"`figures/([^`]+)`", cells[0]).group(1) for cells in _table("report.html` and `figures/", "file")}
    written = {p.name for p in (out / "figures").glob("*.png")}
    assert written == documented        # data/sample has every input, so every figure is drawn
    html = (out / "report.html").read_text(encoding="utf-8")
    assert "src=\"data:image/png;base64," in html and "<img src=\"figures/" not in html
