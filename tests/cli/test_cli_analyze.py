"""``jaxtrail analyze``: the surface, the theorem tables and the threshold of a PRED_DIR, as JSON."""

import json

import numpy as np
import pytest

from helpers import write_predictions
from jaxtrail import cli, surface
from jaxtrail.cli import analyze
from jaxtrail.stages.analyze import OUTPUT_FILES


def _read(out) -> dict:
    return {name: json.loads((out / name).read_text()) for name in OUTPUT_FILES}


@pytest.mark.slow
def test_analyze_command(tmp_path):
    arrays = write_predictions(tmp_path / "pred")
    np.testing.assert_allclose(analyze.parse_thresholds(["0.5", "0.7"]), [0.5, 0.7])
    assert analyze.main(["--predictions", str(tmp_path / "pred"), "--out", str(tmp_path / "out"),
                         "--thresholds", "0.3:1.0:0.1"]) == 0
    out = _read(tmp_path / "out")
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
        analyze.main(["--predictions", str(tmp_path), "--out", str(tmp_path / "o")])
    with pytest.raises(ValueError, match="thresholds"):
        analyze.parse_thresholds("1:0:0.1")


def test_a_bad_threshold_range_is_a_parse_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        cli.main(["analyze", "--predictions", str(tmp_path), "--out", str(tmp_path / "o"), "--thresholds", "1:0:0.1"])
    assert stop.value.code == 2
    assert "--thresholds: expected START:STOP:STEP" in " ".join(capsys.readouterr().err.split())


def test_the_analysis_flags_and_a_threshold_folder(tmp_path):
    write_predictions(tmp_path / "pred")
    # The analysis section's flags reach the analysis: eq. 7's least count where the threshold
    # is chosen here, Theorem 1's extra rows, the grid of --analysis.threshold-steps.
    assert cli.main(["analyze", "--predictions", str(tmp_path / "pred"), "--out", str(tmp_path / "a"),
                     "--analysis.eq7-min-count", "2", "--analysis.theorem1-thresholds", "0.6",
                     "--analysis.threshold-steps", "11"]) == 0
    first = _read(tmp_path / "a")
    assert first["threshold.json"]["min_count"] == 2
    assert first["theorems.json"]["theorem1_condition"]["thresholds"]["requested"] == [0.6]
    assert set(np.round(np.linspace(0, 1, 11), 6).tolist()) <= set(first["surface.json"]["thresholds"])
    # --threshold DIR: that folder's threshold.json is used, not chosen again with these options.
    assert cli.main(["analyze", "--predictions", str(tmp_path / "pred"), "--out", str(tmp_path / "b"),
                     "--threshold", str(tmp_path / "a"), "--analysis.eq7-min-count", "7"]) == 0
    second = _read(tmp_path / "b")["threshold.json"]
    assert second["threshold"] == first["threshold.json"]["threshold"] and second["min_count"] == 2
    assert cli.main(["analyze", "--predictions", str(tmp_path / "pred"), "--out", str(tmp_path / "c"),
                     "--threshold", str(tmp_path / "nowhere")]) == 2
