"""The analysis of a fusion stage's predictions (jaxtrail.analysis) and the jaxtrail analyze command."""

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from jaxtrail import analysis, surface
from jaxtrail.cli import analyze
from jaxtrail.stages.analyze import OUTPUT_FILES


def _write_predictions(folder: Path):
    rng = np.random.default_rng(5)
    n = 90
    label = rng.integers(0, 3, n).astype(np.int32)
    limited_view = np.arange(n) >= 60
    location = np.where(limited_view, 100 + (np.arange(n) % 3), 7).astype(np.int32)
    ground_probs = rng.dirichlet(np.ones(3), n).astype(np.float32)
    arrays = dict(
        label=label, location=location, limited_view=limited_view, ground_probs=ground_probs,
        aerial_probs=rng.dirichlet(np.ones(3), n).astype(np.float32),
        ground_confidence=ground_probs.max(1), index=np.arange(n, dtype=np.int32),
        pred__svm_decision=np.where(rng.random((2, n)) < 0.9, label, 0).astype(np.int32),
        scores__svm_decision=rng.random((2, n, 3)).astype(np.float32),
        pred__dnn_feature=np.where(rng.random((3, n)) < 0.8, label, 1).astype(np.int32),
        scores__dnn_feature=rng.random((3, n, 3)).astype(np.float32),
    )
    folder.mkdir(parents=True, exist_ok=True)
    np.savez(folder / "test.npz", **arrays)
    manifest = {"combos": [{"name": "svm_decision", "head": "svm", "input": "decision", "seeds": 2},
                           {"name": "dnn_feature", "head": "dnn", "input": "feature", "seeds": 3}],
                "features_dir": "unused"}
    (folder / "manifest.json").write_text(json.dumps(manifest))
    return arrays


def test_analyze_command(tmp_path):
    arrays = _write_predictions(tmp_path / "pred")
    parser = argparse.ArgumentParser()
    analyze.register(parser.add_subparsers())
    args = parser.parse_args(["analyze", "--predictions", str(tmp_path / "pred"), "--out", str(tmp_path / "out"),
                              "--thresholds", "0.3:1.0:0.1"])
    np.testing.assert_allclose(analyze.parse_thresholds(["0.5", "0.7"]), [0.5, 0.7])
    assert args.func(args) == 0
    out = {name: json.loads((tmp_path / "out" / name).read_text()) for name in OUTPUT_FILES}
    surf = out["surface.json"]
    chosen = out["threshold.json"]["threshold"]
    # Without fusion.npz the threshold is chosen on the test split, and says so.
    assert out["threshold.json"]["split"] == "test"
    grid = np.round(np.arange(0.3, 1.01, 0.1), 6)
    assert surf["thresholds"] == sorted(set(grid.tolist()) | {chosen})
    svm = surf["combos"][0]
    assert svm["name"] == "svm_decision" and np.asarray(svm["accuracy"]).shape == (2, len(surf["thresholds"]), 4)
    # The library result equals a direct surface call for the same seed.
    limited_location, _ = surface.limited_location_index(arrays["location"], arrays["limited_view"])
    direct = surface.accuracy_surface(arrays["ground_confidence"], arrays["ground_probs"].argmax(1).astype(np.int32),
                                      arrays["pred__dnn_feature"], arrays["label"], limited_location,
                                      np.asarray(surf["thresholds"], np.float32), 3)
    np.testing.assert_allclose(np.asarray(surf["combos"][1]["accuracy"]), np.asarray(direct), atol=1e-6)
    theorems = out["theorems.json"]
    assert round(theorems["theorem1_paper_check"]["max_false_positive_rate"], 3) == 0.852
    assert {row["locations"] for row in theorems["theorem1"]} == {0, 3}
    assert theorems["theorem2"]["source"] == "paper"
    assert theorems["theorem2"]["rows"][0]["bound"] == pytest.approx(1 - 0.18 / 1.92)
    assert theorems["theorem1_prediction"] == []  # no fusion split: no prediction
    with pytest.raises(FileNotFoundError, match="test.npz"):
        analyze.run(parser.parse_args(["analyze", "--predictions", str(tmp_path), "--out", str(tmp_path / "o")]))
    with pytest.raises(ValueError, match="thresholds"):
        analyze.parse_thresholds("1:0:0.1")


@pytest.mark.parametrize("key, value, message", [
    ("label", 3, r"test.npz 'label': label 3 is outside"),
    ("ground_probs", np.nan, r"test.npz 'ground_probs' must hold probabilities"),
    ("ground_probs", 1.5, r"test.npz 'ground_probs' must hold probabilities"),
    ("ground_confidence", np.inf, r"'ground_confidence' holds NaN or inf"),
    ("pred__svm_decision", 5, r"pred__svm_decision: label 5 is outside"),
])
def test_analysis_names_the_bad_key(tmp_path, key, value, message):
    arrays = _write_predictions(tmp_path / "pred")
    bad = dict(arrays)
    bad[key] = np.array(arrays[key], copy=True)
    bad[key].reshape(-1)[0] = value
    with pytest.raises(ValueError, match=message):
        analysis.analyze_predictions(bad, None)
