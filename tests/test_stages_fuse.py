"""``jaxtrail fuse`` trains the heads on the ``fusion`` split, and only falls back to ``train``.

The two splits are built with contradicting labels: in ``fusion.npz`` (and ``test.npz``)
the label is the class both robots see, in ``train.npz`` it is the next class,
``(seen + 1) % 3``. Whichever split the heads were fitted on shows in the test
predictions, so the manifest's ``train_split`` can be checked against what happened.
"""

import json

import numpy as np
import pytest

from jaxtrail import cli
from jaxtrail import configs
from jaxtrail.stages import fuse




WIDTH = 4  # feature-vector width (unused by --inputs decision, but part of the contract)


def make_split(seed, n, *, shift):
    """A features split (docs/CONTRACTS.md keys) whose label is ``(seen class + shift) % 3``."""
    rng = np.random.default_rng(seed)
    seen = rng.integers(0, 3, n)

    def probs():
        logits = 3.0 * np.eye(3)[seen] + 0.5 * rng.standard_normal((n, 3))
        p = np.exp(logits)
        return (p / p.sum(1, keepdims=True)).astype(np.float32)

    ground, aerial = probs(), probs()
    split = {
        "ground_probs": ground,
        "aerial_probs": aerial,
        "ground_confidence": ground.max(1),
        "ground_features": rng.random((n, WIDTH), dtype=np.float32),
        "aerial_features": rng.random((n, WIDTH), dtype=np.float32),
        "label": ((seen + shift) % 3).astype(np.int32),
        "location": (np.arange(n) // 10).astype(np.int32),
        "limited_view": np.zeros(n, bool),
        "index": np.arange(n, dtype=np.int32) + 1000 * seed,
    }
    assert set(split) == set(fuse.SPLIT_KEYS)
    return split, seen


@pytest.fixture
def features(tmp_path):
    """FEATURES_DIR with train (shifted labels), fusion and test (true labels)."""
    root = tmp_path / "features"
    root.mkdir()
    np.savez(root / "train.npz", **make_split(1, 150, shift=1)[0])
    np.savez(root / "fusion.npz", **make_split(2, 120, shift=0)[0])
    test, seen = make_split(3, 90, shift=0)
    np.savez(root / "test.npz", **test)
    return root, test, seen


def read_outputs(out):
    manifest = json.loads((out / "manifest.json").read_text())
    with np.load(out / "test.npz", allow_pickle=False) as pred:
        arrays = {k: pred[k] for k in pred.files}
    return manifest, arrays


def agreement(pred, expected):
    return float(np.mean(pred == expected[None, :]))


def test_fuse_trains_on_the_fusion_split(features, tmp_path):
    root, test, seen = features
    out = tmp_path / "pred"
    messages = []
    # The SVM: the cheapest head to compile.
    extra = fuse.fuse_features(str(root), str(out), configs.FusionConfig(heads=("svm",), inputs=("decision",), seeds=2),
                               log=messages.append)
    assert extra["train_split"] == "fusion"
    assert not [m for m in messages if "not found" in m or "'train' split" in m], messages
    manifest, arrays = read_outputs(out)
    assert manifest["train_split"] == "fusion" and manifest["test_split"] == "test"
    assert [c["name"] for c in manifest["combos"]] == ["svm_decision"]
    pred = arrays["pred__svm_decision"]
    assert pred.shape == (2, 90)
    # The fusion split's rule (label = the class seen), not the train split's.
    assert agreement(pred, seen) >= 0.95
    assert agreement(pred, (seen + 1) % 3) <= 0.05
    np.testing.assert_array_equal(arrays["label"], test["label"])
    np.testing.assert_array_equal(arrays["index"], test["index"])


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


def _corrupt(split, key, change):
    if change == "label 3":
        split["label"] = split["label"].copy()
        split["label"][5] = 3
    elif change == "nan":
        split[key] = split[key].copy()
        split[key][2, 0] = np.nan
    elif change == "above one":
        split[key] = split[key] * 1.5
    elif change == "width 4":
        split[key] = np.concatenate([split[key], split[key][:, :1]], axis=1)
    elif change == "one row short":
        split[key] = split[key][1:]
    elif change == "one class":
        split["label"] = np.zeros_like(split["label"])
    return split


@pytest.mark.parametrize("key, change, message", [
    ("label", "label 3", r"'label': label 3 is outside 0\.\.2"),
    ("ground_probs", "nan", "'ground_probs' must hold probabilities"),
    ("aerial_probs", "above one", "'aerial_probs' must hold probabilities"),
    ("aerial_probs", "width 4", r"'aerial_probs' must have shape \[120, 3\]"),
    ("ground_features", "nan", "'ground_features' holds NaN"),
    ("aerial_features", "one row short", "'aerial_features' has"),
    ("label", "one class", "every training label is ML"),
])
def test_bad_features_are_named_by_file_and_key(features, tmp_path, key, change, message):
    root, _, _ = features
    split = _corrupt(dict(np.load(root / "fusion.npz")), key, change)
    np.savez(root / "fusion.npz", **split)
    with pytest.raises(ValueError, match=message) as err:
        fuse.fuse_features(str(root), str(tmp_path / "pred"), configs.FusionConfig(heads=("svm",), inputs=("decision",), seeds=1),
                           log=lambda m: None)
    assert "fusion.npz" in str(err.value)
    assert not (tmp_path / "pred" / "manifest.json").exists()
