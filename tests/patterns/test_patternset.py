"""PatternSet: learn, patterns.json (schema, round trip, bad files), bad input."""
import json
from pathlib import Path

import numpy as np
import pytest

from mocap.base import rotations as quat
from mocap.base import InputError
from mocap.sim import simulate_session
from mocap.base import Trajectory
from patterns.patternset import PatternSet, learn
from segment.resample import resample_strokes
from tests.helpers.stroke_family import make_strokes

SCHEMA = Path(__file__).resolve().parents[2] / "docs" / "schemas" / "patterns.schema.json"


@pytest.fixture(scope="module")
def learned():
    s = make_strokes(14, seed=11, n=70)
    return s, learn(s, n_knots=9)


def test_patterns_follow_their_demonstrations(learned):
    s, ps = learned
    assert len(ps) == len(s) and len(ps.knot_indices) == 9
    for i in range(len(s)):
        pat = ps.patterns[i]
        tr = pat.evaluate(s.times[i] - pat.t0)
        pos = np.sqrt(np.mean(np.sum((tr.p - s.records[i, :, :3]) ** 2, axis=1)))
        ang = np.rad2deg(np.sqrt(np.mean(quat.angle_between(tr.q, s.quaternions[i]) ** 2)))
        assert pos < 3e-3 and ang < 1.5
        assert pat.hit_time == pytest.approx(s.hit_times[i] - s.times[i, 0], abs=1e-9)


def test_learned_patterns_are_those_fit_stroke_gives(learned):
    s, ps = learned
    for i in (0, len(s) - 1):          # learn reuses the set's alignment; fit_stroke aligns the stroke alone
        a, b = ps.patterns[i].to_dict(), ps.fit_stroke(s, i).to_dict()
        assert json.dumps(a) == json.dumps(b)


def test_patterns_json_validates_and_round_trips(learned, tmp_path):
    jsonschema = pytest.importorskip("jsonschema")
    _, ps = learned
    path = ps.save(tmp_path / "patterns.json")
    doc = json.loads(path.read_text())
    jsonschema.validate(doc, json.loads(SCHEMA.read_text()))
    again = PatternSet.load(path)
    t = np.linspace(0, ps.patterns[2].duration, 50)
    np.testing.assert_allclose(again.patterns[2].evaluate(t).p, ps.patterns[2].evaluate(t).p, atol=1e-12)
    np.testing.assert_allclose(again.pca.inverse_transform(again.pca.scores_),
                               ps.pca.inverse_transform(ps.pca.scores_), atol=1e-12)
    hit = ps.hit_positions.mean(axis=0)
    np.testing.assert_allclose(again.synthesize(hit).sample(200).p, ps.synthesize(hit).sample(200).p, atol=1e-9)
    # a broken document fails the schema
    doc["patterns"][0]["knots"][0].pop("velocity")
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(doc, json.loads(SCHEMA.read_text()))


def test_bad_patterns_files_are_input_errors(learned, tmp_path):
    _, ps = learned
    with pytest.raises(InputError, match="not found"):
        PatternSet.load(tmp_path / "missing.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(InputError, match="JSON"):
        PatternSet.load(tmp_path / "bad.json")
    doc = ps.to_dict()
    doc["version"] = 2
    (tmp_path / "v2.json").write_text(json.dumps(doc))
    with pytest.raises(InputError, match="version"):
        PatternSet.load(tmp_path / "v2.json")
    doc = ps.to_dict()
    del doc["pca"]["mean"]
    (tmp_path / "nomean.json").write_text(json.dumps(doc))
    with pytest.raises(InputError) as exc:
        PatternSet.load(tmp_path / "nomean.json")
    assert exc.value.field == "pca"


def test_bad_learning_input_is_refused():
    s = make_strokes(6, seed=12, n=40)
    with pytest.raises(InputError, match="modes"):
        learn(s, n_components=6)
    with pytest.raises(InputError, match="at least 3 strokes"):
        learn(s.subset([0, 1]))
    with pytest.raises(InputError, match="knots"):
        learn(s, n_knots=2)
    bad = s.subset(range(6))
    bad.velocities[4, 3, 0] = np.inf
    with pytest.raises(InputError, match="NaN or inf in stroke 4") as exc:
        learn(bad)
    assert exc.value.field == "velocities"


def test_simulated_session_held_out_strokes_from_their_patterns():
    rec = simulate_session(n_strokes=14, seed=5)
    s = resample_strokes(Trajectory.from_frame(rec.truth), rec.strokes, n=100)
    for j in (0, 7):
        ps = learn(s.subset([i for i in range(len(s)) if i != j]), n_knots=10)
        pat = ps.fit_stroke(s, j)
        tr = pat.evaluate(s.times[j] - s.times[j, 0])
        pos = np.sqrt(np.mean(np.sum((tr.p - s.records[j, :, :3]) ** 2, axis=1)))
        ang = np.rad2deg(np.sqrt(np.mean(quat.angle_between(tr.q, s.quaternions[j]) ** 2)))
        assert pos < 3e-3 and ang < 1.5
