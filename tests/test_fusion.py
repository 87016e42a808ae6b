"""The fusion orchestration (fit_predict_all, convergence per seed) and the jaxtrail fuse command."""

import json
import os

import jax
import numpy as np
import pytest

from jaxtrail import cli, fusion
from jaxtrail.fusion import dnn
from helpers import decision_data


def _features_split(seed, n, width=5):
    (ground, aerial), labels = decision_data(seed, n)
    rng = np.random.default_rng(seed)
    return {
        "ground_probs": ground, "aerial_probs": aerial, "ground_confidence": ground.max(1),
        "ground_features": rng.random((n, width), dtype=np.float32),
        "aerial_features": rng.random((n, width), dtype=np.float32),
        "label": labels, "location": np.arange(n, dtype=np.int32) // 10,
        "limited_view": np.zeros(n, bool), "index": np.arange(n, dtype=np.int32),
    }


def test_fuse_command_writes_the_contract(tmp_path, capsys):
    features, out = tmp_path / "features", tmp_path / "pred"
    features.mkdir()
    np.savez(features / "train.npz", **_features_split(11, 60))
    np.savez(features / "test.npz", **_features_split(12, 40))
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
    with np.load(out / "test.npz", allow_pickle=False) as pred:
        for name in names:
            assert pred[f"scores__{name}"].shape == (2, 40, 3) and pred[f"scores__{name}"].dtype == np.float32
            assert pred[f"pred__{name}"].shape == (2, 40) and pred[f"pred__{name}"].dtype == np.int32
        for key in fusion_copied():
            np.testing.assert_array_equal(pred[key], _features_split(12, 40)[key])
    assert all(len(c["fit_seconds"]) == 2 for c in manifest["combos"])
    assert not [p for p in os.listdir(out) if p.startswith(".tmp-")]


def test_fuse_command_reports_missing_keys(tmp_path, capsys):
    features = tmp_path / "features"
    features.mkdir()
    split = _features_split(13, 20)
    del split["aerial_probs"]
    np.savez(features / "fusion.npz", **split)
    np.savez(features / "test.npz", **_features_split(14, 20))
    assert cli.main(["fuse", "--features", str(features), "--out", str(tmp_path / "o")]) == 2
    assert "aerial_probs" in capsys.readouterr().err


def fusion_copied():
    from jaxtrail.stages.fuse import COPIED_KEYS

    return COPIED_KEYS


def test_fit_predict_all_unknown_head():
    with pytest.raises(ValueError, match="unknown head"):
        fusion.fit_predict_all(jax.random.key(0), _features_split(1, 10), _features_split(2, 10), heads=("knn",))


def test_fit_predict_reports_each_seeds_convergence(caplog):
    import logging

    train, test = _features_split(21, 60), _features_split(22, 30)
    with caplog.at_level(logging.WARNING, logger="jaxtrail.fusion"):
        results = fusion.fit_predict_all(jax.random.key(0), train, test, heads=("softmax", "dnn"),
                                         input_kinds=("decision",), num_seeds=2,
                                         dnn_config=dnn.DNNConfig(max_epochs=3, batch_size=32))
    by_name = {r.name: r.convergence for r in results}
    assert by_name["softmax_decision"]["converged"] == [True, True]
    assert by_name["dnn_decision"] == {"steps": [3, 3], "residual": by_name["dnn_decision"]["residual"],
                                       "converged": [False, False]}
    assert "dnn_decision: seed(s) [0, 1] did not converge" in caplog.text
