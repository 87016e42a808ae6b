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
from jaxtrail.commands import fuse


pytestmark = pytest.mark.usefixtures("fast_compile")  # compile time dominates these tiny fits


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
    # The SVM: the cheapest head to compile (SOFTMAX's L-BFGS loop takes twice as long).
    extra = fuse.fuse_features(str(root), str(out), heads=["svm"], kinds=["decision"], seeds=2,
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
    printed = capsys.readouterr().out
    assert "fusion.npz not found" in printed and "training the heads on the 'train' split" in printed
    manifest, arrays = read_outputs(out)
    assert manifest["train_split"] == "train"
    # Trained on train.npz: its shifted rule shows in the test predictions.
    pred = arrays["pred__svm_decision"]
    assert pred.shape == (1, 90)
    assert agreement(pred, (seen + 1) % 3) >= 0.95
    assert agreement(pred, seen) <= 0.05
