"""The stroke classifier, the model file and train-strokes / segment --stroke-model (issue 20)."""
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mocap.base import InputError
from segment.stroke_model import StrokeModel
from segment.stroke_types import StrokeClassifier
from segment.train import DECISION_FEATURES, TYPE_FEATURES, fit_stroke_model
from strokelab.cli import main

DATA = Path(__file__).resolve().parent.parent / "data"
TYPES = ["block", "flip_left", "topspin_right"]


def _features(n_per=40, seed=0):
    """Synthetic bout features: one mean per label, unit noise; labels include rest."""
    rng = np.random.default_rng(seed)
    cols = sorted(set(DECISION_FEATURES) | set(TYPE_FEATURES))
    labels = np.repeat(TYPES + ["rest"], n_per)
    centres = {c: rng.normal(0, 3, len(cols)) for c in TYPES + ["rest"]}
    X = np.stack([centres[c] for c in labels]) + rng.normal(0, 1, (len(labels), len(cols)))
    return pd.DataFrame(X, columns=cols), labels.astype(object)


def test_model_learns_and_round_trips_through_json_exactly(tmp_path):
    F, y = _features()
    model = fit_stroke_model(F, y, "imu", "wrist", [{"name": "synthetic", "label": "mixed", "bouts": len(y)}])
    stroke = y != "rest"
    p = model.p_stroke(F)
    assert (p[stroke] > 0.5).mean() > 0.95 and (p[~stroke] < 0.5).mean() > 0.95
    types, tp = model.classify(F[stroke])
    assert (types == y[stroke]).mean() > 0.95
    path = model.save(tmp_path / "m.json")
    again = StrokeModel.load(path)
    np.testing.assert_array_equal(again.p_stroke(F), p)                 # bit for bit
    t2, p2 = again.classify(F[stroke])
    np.testing.assert_array_equal(t2, types)
    np.testing.assert_array_equal(p2, tp)
    assert again.training_sessions[0]["name"] == "synthetic"
    assert again.type_features == TYPE_FEATURES
    assert json.loads(path.read_text())["types"]["classes"] == TYPES


def test_classifier_is_a_conforming_estimator():
    from sklearn.base import clone
    from sklearn.model_selection import cross_val_score

    F, y = _features(20)
    scores = cross_val_score(clone(StrokeClassifier()), F.to_numpy(), y.astype(str), cv=3)
    assert scores.mean() > 0.9


@pytest.mark.parametrize("edit, field", [(lambda d: d.update(format="x"), "format"),
                                         (lambda d: d["types"].update(coef=[[1.0]]), None),
                                         (lambda d: d["types"].pop("mean"), "mean")])
def test_malformed_model_is_bad_input(tmp_path, edit, field):
    F, y = _features(10)
    data = fit_stroke_model(F, y, "imu", "wrist").to_dict()
    edit(data)
    (tmp_path / "m.json").write_text(json.dumps(data))
    with pytest.raises(InputError) as exc:
        StrokeModel.load(tmp_path / "m.json")
    assert field is None or exc.value.field == field


def test_cli_train_strokes_then_segment_with_the_model(tmp_path, capsys):
    rest, play = DATA / "applewatch-rest-excerpt", DATA / "applewatch-topspin-excerpt"
    model = tmp_path / "model.json"
    assert main(["-q", "train-strokes", str(rest), str(play), "--out", str(model)]) == 0
    data = json.loads(model.read_text())
    assert [s["name"] for s in data["training_sessions"]] == [rest.name, play.name]
    assert data["decision"]["features"] == DECISION_FEATURES and data["types"] is None   # one stroke type only
    out = tmp_path / "out"
    assert main(["-q", "segment", str(rest), "--source", "imu", "--out", str(out), "--stroke-model", str(model)]) == 0
    rejected = pd.read_csv(out / "rejected.csv")
    segments = pd.read_csv(out / "segments.csv")
    assert len(rejected) >= 3 and len(segments) <= 1
    # the shipped wrist model is the default for a wrist-IMU recording and adds the type columns
    out2 = tmp_path / "out2"
    assert main(["-q", "segment", str(play), "--source", "imu", "--out", str(out2)]) == 0
    seg = pd.read_csv(out2 / "segments.csv")
    assert {"stroke_type", "stroke_type_p"} <= set(seg.columns)
    # a wrist model does not fit a paddle trajectory: one line, exit 2
    assert main(["segment", str(DATA / "broad-14-excerpt"), "--source", "poses", "--out", str(tmp_path / "o3"),
                 "--stroke-model", str(model)]) == 2
    assert "stroke model is for wrist imu" in capsys.readouterr().err


def test_learn_one_pattern_set_per_type(tmp_path, sample_path):
    out = tmp_path / "out"
    assert main(["-q", "segment", str(sample_path), "--source", "truth", "--out", str(out)]) == 0
    seg = pd.read_csv(out / "segments.csv")
    seg["stroke_type"] = np.where(seg["stroke"] % 2 == 0, "block", "flip_left")
    seg.to_csv(out / "segments.csv", index=False)
    assert main(["-q", "learn", str(out), "--per-type", "--components", "2", "--knots", "5"]) == 0
    for name in ("block", "flip_left"):
        data = json.loads((out / f"patterns_{name}.json").read_text())
        ids = data["demonstrations"]["segment_ids"]
        assert sorted(ids) == sorted(seg.loc[seg["stroke_type"] == name, "stroke"].tolist())


def test_type_figures_draw_and_the_confusion_counts():
    from segment.plots import plot_stroke_types, plot_type_confusion
    from segment.stroke_model import type_accuracy

    acc, m = type_accuracy(np.array(["a", "a", "b"], dtype=object), np.array(["a", "b", "b"], dtype=object), ["a", "b"])
    assert acc == pytest.approx(2 / 3) and m.tolist() == [[1, 1], [0, 1]]
    seg = pd.DataFrame({"t_start": [1.0, 3.0], "t_end": [1.5, 3.4], "stroke_type": ["a", "b"]})
    t = np.linspace(0, 5, 251)
    fig = plot_stroke_types(t, np.abs(np.sin(t)), seg, seg.iloc[:1], window=(0, 5))
    assert len(fig.axes[0].patches) == 3
    assert plot_type_confusion(m, ["a", "b"]).axes[0].get_xlabel() == "predicted"


def test_rejected_csv_columns_are_documented():
    import re

    from segment.stroke_model import REJECTED_COLUMNS

    text = (Path(__file__).resolve().parents[2] / "docs" / "output-formats.md").read_text()
    section = re.search(r"^## `rejected.csv`\s*$(.*?)(?=^## |\Z)", text, flags=re.M | re.S).group(1)
    assert re.findall(r"^\| `([^`]+)` \|", section, flags=re.M) == REJECTED_COLUMNS


def test_training_warnings_name_their_recording(monkeypatch):
    """A warning raised while one training recording's bouts are found says which recording (once)."""
    import warnings
    from types import SimpleNamespace

    import segment.train as train

    F, y = _features(n_per=10)

    def features(rec, source):
        for _ in range(2):
            warnings.warn("stopping detector: the two classes are barely separated", RuntimeWarning)
        return F, y, "imu"

    monkeypatch.setattr(train, "labelled_features", features)
    monkeypatch.setattr(train, "recording_placement", lambda session: "wrist")
    monkeypatch.setattr(train, "session_label", lambda rec: None)
    recs = [SimpleNamespace(path=Path("/data") / name, session={}) for name in ("day1-block", "day2-flip")]
    with pytest.warns(RuntimeWarning) as caught:
        train.train_stroke_model(recs, "imu")
    said = [str(w.message) for w in caught if "barely separated" in str(w.message)]
    assert said == ["day1-block: stopping detector: the two classes are barely separated",
                    "day2-flip: stopping detector: the two classes are barely separated"]
