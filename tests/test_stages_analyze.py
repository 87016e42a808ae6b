"""The analyze stage: a fusion stage's predictions to the surface and theorem files (jaxtrail.stages.analyze,
on the kernels of jaxtrail.analysis; the jaxtrail analyze command: tests/cli)."""


import numpy as np
import pytest

from jaxtrail import analysis
from jaxtrail.stages import analyze as analyze_stage
from helpers import write_predictions


@pytest.mark.parametrize("key, value, message", [
    ("label", 3, r"test.npz 'label': label 3 is outside"),
    ("ground_probs", np.nan, r"test.npz 'ground_probs' must hold probabilities"),
    ("ground_probs", 1.5, r"test.npz 'ground_probs' must hold probabilities"),
    ("ground_confidence", np.inf, r"'ground_confidence' holds NaN or inf"),
    ("pred__svm_decision", 5, r"pred__svm_decision: label 5 is outside"),
])
def test_analysis_names_the_bad_key(tmp_path, key, value, message):
    arrays = write_predictions(tmp_path / "pred")
    bad = dict(arrays)
    bad[key] = np.array(arrays[key], copy=True)
    bad[key].reshape(-1)[0] = value
    with pytest.raises(ValueError, match=message):
        analyze_stage.analyze_predictions(bad, None)


def _gate_case():
    """100 test pairs, one location each ten: 60 right ground decisions with psi 0.99 and 40 wrong
    ones, 20 with psi 0.6, 10 with 0.8 and 10 with 0.9 (the class after the label). Two heads:
    ``svm_decision`` always right; ``dnn_feature`` right only on the 20 wrong decisions with psi 0.6."""
    n = 100
    label = (np.arange(n) % 3).astype(np.int32)
    psi = np.where(np.arange(n) < 60, 0.99, np.where(np.arange(n) < 80, 0.6, np.where(np.arange(n) < 90, 0.8, 0.9)))
    ground_pred = np.where(np.arange(n) < 60, label, (label + 1) % 3)
    ground_probs = np.full((n, 3), 0.0, np.float32)
    ground_probs[:] = ((1 - psi) / 2)[:, None]
    ground_probs[np.arange(n), ground_pred] = psi
    adversarial = np.where((np.arange(n) >= 60) & (np.arange(n) < 80), label, (label + 1) % 3)
    return dict(
        label=label, location=(np.arange(n) // 10).astype(np.int32), limited_view=np.zeros(n, bool),
        ground_probs=ground_probs, ground_confidence=ground_probs.max(1),
        pred__svm_decision=label[None].astype(np.int32), pred__dnn_feature=adversarial[None].astype(np.int32),
    )


MANIFEST = {"combos": [{"name": "svm_decision", "head": "svm", "input": "decision", "seeds": 1,
                        "train_accuracy": [0.97]},
                       {"name": "dnn_feature", "head": "dnn", "input": "feature", "seeds": 1,
                        "train_accuracy": [0.9, 0.8]}],
            "out_of_fold_folds": 5}


def test_theorem1_condition_rows_where_the_gate_keeps_wrong_decisions():
    arrays = _gate_case()
    grid = np.round(np.linspace(0.0, 1.0, 21), 6)
    result = analyze_stage.analyze_predictions(arrays, MANIFEST, thresholds=grid,
                                          threshold_choice={"threshold": 0.95, "split": "fusion"})
    condition = result["theorems"]["theorem1_condition"]
    assert condition["thresholds"] == {"chosen": 0.95, "extra": [0.75, 0.85], "requested": [0.75, 0.85], "one": 1.0}
    rows = {(r["combo"], r["threshold"]): r for r in condition["rows"]}
    assert len(rows) == len(condition["rows"]) == 8  # 2 combos x the basic set x 4 thresholds
    # t = 0.75 sends the 20 wrong decisions with psi 0.6 (p_w = 1/2), t = 0.85 also those with 0.8
    # (p_w = 1/4); t = 0.95 and 1 send all 40: p_w = 0, trivial.
    for combo in ("svm_decision", "dnn_feature"):
        assert rows[(combo, 0.75)]["p_w"] == pytest.approx(0.5) and rows[(combo, 0.85)]["p_w"] == pytest.approx(0.25)
        assert [rows[(combo, t)]["which"] for t in (0.95, 0.75, 0.85, 1.0)] == ["chosen", "extra", "extra", "one"]
        for t in (0.95, 1.0):
            assert rows[(combo, t)]["p_w"] == 0.0 and rows[(combo, t)]["trivial"] and rows[(combo, t)]["right"] is None
    # The perfect head: F = 1, p_max = 1, so p_w <= p_max says gain, and H = 0.8, 0.9 >= G = 0.6: right.
    for t, H in ((0.75, 0.8), (0.85, 0.9)):
        row = rows[("svm_decision", t)]
        assert row["G"] == pytest.approx(0.6) and row["p_max"] == pytest.approx(1.0)
        assert row["H_measured"] == pytest.approx(H) and row["predicted_gain"] and row["right"] is True
    # The other head: F = 0.2, p_max = 0.2 * 0.4 / (0.6 * 0.8 + 0.2 * 0.4) = 1/7 < p_w, so the condition
    # says no gain; but it is right exactly on the decisions the gate sends: H = 0.8 >= G. Wrong.
    for t in (0.75, 0.85):
        row = rows[("dnn_feature", t)]
        assert row["p_max"] == pytest.approx(1 / 7) and row["H_measured"] == pytest.approx(0.8)
        assert not row["predicted_gain"] and row["measured_gain"] and row["right"] is False
    # At t = 1 that head is worse than the ground (H = F = 0.2 < G) while p_w = 0 "predicts" a gain:
    # a trivial row, counted apart, not as a right or wrong verdict.
    one = rows[("dnn_feature", 1.0)]
    assert one["predicted_gain"] and not one["measured_gain"] and one["trivial"]
    assert condition["summary"] == {"n_rows": 8, "n_trivial": 4, "n_nontrivial": 4, "n_right": 2, "n_wrong": 2,
                                    "n_measured_gain": 7, "n_measured_gain_nontrivial": 4}


def test_theorem1_condition_takes_the_nearest_grid_value_once():
    arrays = _gate_case()
    grid = np.round(np.linspace(0.0, 1.0, 21), 6)
    rows = analyze_stage.analyze_predictions(arrays, MANIFEST, thresholds=grid,
                                        threshold_choice={"threshold": 0.75, "split": "fusion"})["theorems"]["theorem1"]
    # 0.76 is nearest 0.75, the chosen threshold (not repeated); 0.99 is nearest 1 (not repeated).
    condition = analysis.theorem1_condition(rows, 0.75, (0.76, 0.86, 0.99))
    assert condition["thresholds"]["extra"] == [0.85]
    assert [r["which"] for r in condition["rows"][:3]] == ["chosen", "extra", "one"]
    assert analysis.theorem1_condition(rows, 0.75, ())["summary"]["n_rows"] == 4


@pytest.mark.slow
def test_prediction_rows_give_the_heads_accuracy_three_ways():
    arrays = _gate_case()
    fusion_arrays = dict(arrays)
    fusion_arrays["oof__svm_decision"] = np.where(np.arange(100) < 90, arrays["label"], (arrays["label"] + 1) % 3)
    fusion_arrays["oof__dnn_feature"] = arrays["pred__dnn_feature"][0]
    result = analyze_stage.analyze_predictions(arrays, MANIFEST, fusion_arrays=fusion_arrays,
                                          threshold_choice={"threshold": 0.95, "split": "fusion"})
    rows = {r["combo"]: r for r in result["theorems"]["theorem1_prediction"] if r["subset"] == "basic"}
    assert rows["svm_decision"]["F"] == pytest.approx(0.9) and rows["svm_decision"]["F_test"] == pytest.approx(1.0)
    assert rows["svm_decision"]["train_accuracy"] == pytest.approx(0.97)
    assert rows["dnn_feature"]["train_accuracy"] == pytest.approx(0.85)  # mean over seeds
    assert rows["dnn_feature"]["F_test"] == pytest.approx(0.2) and rows["dnn_feature"]["n_folds"] == 5
    assert analyze_stage.analyze_predictions(arrays, None, fusion_arrays=fusion_arrays)["theorems"][
        "theorem1_prediction"][0]["train_accuracy"] is None


def test_analyze_dir_uses_the_analysis_section_given_or_the_defaults(tmp_path):
    from jaxtrail import configs

    write_predictions(tmp_path / "pred")
    cfg = configs.AnalysisConfig(theorem1_thresholds=(0.7,), eq7_min_count=3)
    out = analyze_stage.analyze_dir(tmp_path / "pred", tmp_path / "out", log=lambda m: None, analysis_cfg=cfg)
    assert out["threshold"]["min_count"] == 3  # chosen here (no threshold.json): the section's least count
    assert out["theorems"]["theorem1_condition"]["thresholds"]["requested"] == [0.7]
    default = analyze_stage.analyze_dir(tmp_path / "pred", tmp_path / "out", log=lambda m: None)
    assert default["threshold"]["min_count"] == configs.AnalysisConfig().eq7_min_count
    assert analyze_stage.analysis_config(None) == configs.AnalysisConfig()
