"""``jaxtrail fuse``: the heads fitted on the features, the test split's predictions, the run's threshold."""

import json
import os

import numpy as np
import pytest

from helpers import agreement, features_split, read_outputs, write_shifted_features
from jaxtrail import analysis, cli, configs, contracts


@pytest.fixture
def features(tmp_path):
    """FEATURES_DIR with train (shifted labels), fusion and test (true labels)."""
    return write_shifted_features(tmp_path / "features")


@pytest.mark.slow
def test_fuse_command_writes_the_contract(tmp_path, capsys):
    features, out = tmp_path / "features", tmp_path / "pred"
    features.mkdir()
    np.savez(features / "train.npz", **features_split(11, 60))
    np.savez(features / "test.npz", **features_split(12, 40))
    code = cli.main([
        "fuse", "--features", str(features), "--out", str(out), "--heads", "svm", "softmax", "dnn",
        "--inputs", "decision", "feature", "--seeds", "2", "--dnn-max-epochs", "3",
    ])
    assert code == 0
    assert "training the heads on the 'train' split" in capsys.readouterr().err
    manifest = json.loads((out / "manifest.json").read_text())
    names = [c["name"] for c in manifest["combos"]]
    assert names == [f"{h}_{k}" for h in ("svm", "softmax", "dnn") for k in ("decision", "feature")]
    assert manifest["train_split"] == "train"
    # The SVM ignores the seed: one fit, recorded as one seed (of the two asked for).
    fits = {c["name"]: 1 if c["head"] == "svm" else 2 for c in manifest["combos"]}
    assert all(c["seeds"] == fits[c["name"]] and c["seeds_requested"] == 2
               and c["deterministic"] == (c["head"] == "svm") for c in manifest["combos"])
    with np.load(out / "test.npz", allow_pickle=False) as pred:
        for name in names:
            s = fits[name]
            assert pred[f"scores__{name}"].shape == (s, 40, 3) and pred[f"scores__{name}"].dtype == np.float32
            assert pred[f"pred__{name}"].shape == (s, 40) and pred[f"pred__{name}"].dtype == np.int32
        for key in fusion_copied():
            np.testing.assert_array_equal(pred[key], features_split(12, 40)[key])
    assert all(len(c["fit_seconds"]) == fits[c["name"]] for c in manifest["combos"])
    assert not [p for p in os.listdir(out) if p.startswith(".tmp-")]
    # The run's eq. 7 threshold beside the predictions, chosen on the split the heads trained on.
    choice = contracts.read_threshold(out)
    assert choice["split"] == "train" and choice["min_count"] == configs.RunConfig().analysis.eq7_min_count


def test_fuse_command_reports_missing_keys(tmp_path, capsys):
    features = tmp_path / "features"
    features.mkdir()
    split = features_split(13, 20)
    del split["aerial_probs"]
    np.savez(features / "fusion.npz", **split)
    np.savez(features / "test.npz", **features_split(14, 20))
    assert cli.main(["fuse", "--features", str(features), "--out", str(tmp_path / "o")]) == 2
    assert "aerial_probs" in capsys.readouterr().err


def fusion_copied():
    from jaxtrail.stages.fuse import COPIED_KEYS

    return COPIED_KEYS


@pytest.mark.slow
def test_cli_falls_back_to_train_without_fusion_and_says_so(features, tmp_path, capsys):
    root, _, seen = features
    (root / "fusion.npz").unlink()
    out = tmp_path / "pred"
    code = cli.main(["fuse", "--features", str(root), "--out", str(out), "--heads", "svm",
                     "--inputs", "decision", "--seeds", "1"])
    assert code == 0
    printed = capsys.readouterr().err
    assert "fusion.npz not found" in printed and "training the heads on the 'train' split" in printed
    manifest, arrays = read_outputs(out)
    assert manifest["train_split"] == "train"
    # Trained on train.npz: its shifted rule shows in the test predictions.
    pred = arrays["pred__svm_decision"]
    assert pred.shape == (1, 90)
    assert agreement(pred, (seen + 1) % 3) >= 0.95
    assert agreement(pred, seen) <= 0.05


@pytest.mark.slow
def test_the_analysis_flags_choose_the_threshold_beside_the_predictions(features, tmp_path):
    root, _, _ = features
    out = tmp_path / "pred"
    assert cli.main(["fuse", "--features", str(root), "--out", str(out), "--fusion.heads", "softmax",
                     "--fusion.inputs", "decision", "--fusion.seeds", "1", "--analysis.eq7-min-count", "2",
                     "--analysis.eq7-smoothing", "1.0"]) == 0
    choice = contracts.read_threshold(out)
    assert choice["split"] == "fusion" and choice["min_count"] == 2
    expected = analysis.choose_threshold(contracts.read_features(root, "fusion"), "fusion", smoothing=1.0,
                                         min_count=2)
    assert choice["threshold"] == expected["threshold"]
    manifest, _ = read_outputs(out)
    assert [c["name"] for c in manifest["combos"]] == ["softmax_decision"]


def test_bad_options_are_named(tmp_path, capsys):
    for flags, message in ((["--heads", "knn"], "knn"), (["--fusion.seeds", "0"], "fusion.seeds: must be >= 1"),
                           (["--analysis.eq7-min-count", "-1"], "eq7_min_count: must be an integer >= 0")):
        with pytest.raises(SystemExit) as stop:
            cli.main(["fuse", "--features", str(tmp_path), "--out", str(tmp_path / "o"), *flags])
        assert stop.value.code == 2
        assert message in " ".join(capsys.readouterr().err.split()), flags
