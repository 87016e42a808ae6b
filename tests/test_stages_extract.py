"""Feature extraction: contract shapes, no pickle, streaming; the train/extract CLI."""

import json
import os
import sys
import types

import jax
import numpy as np
import pytest

import jaxtrail

from jaxtrail import augment, cli, configs, models, train
from jaxtrail.stages import extract


SIZE = 16


def pairs(n, seed):
    rng = np.random.default_rng(seed)
    label = rng.integers(0, 3, n).astype(np.int32)
    return {
        "ground": rng.integers(0, 256, (n, SIZE, SIZE, 3)).astype(np.uint8),
        "aerial": rng.integers(0, 256, (n, SIZE, SIZE, 3)).astype(np.uint8),
        "label": label,
        "location": (np.arange(n) // 5).astype(np.int32),
        "limited_view": (np.arange(n) % 4 == 0) & (label != 1),
        "alpha_deg": np.zeros(n, np.float32),
    }


def as_source(arrays):
    """An in-memory random-access source following docs/CONTRACTS.md."""
    n = len(arrays["label"])
    return [{k: v[i] for k, v in arrays.items()} for i in range(n)]


CFG = train.TrainConfig(models.ModelConfig("tiny", image_size=(SIZE, SIZE)), epochs=1, batch_size=16,
                        augment=augment.NO_AUGMENT)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    data = pairs(32, 0)
    for view in ("ground", "aerial"):
        train.fit(CFG, train.view_data(data, view), str(root / view), seed=1, view=view, progress=False)
    return str(root / "ground"), str(root / "aerial")


def test_extract_writes_the_contract(runs, tmp_path):
    ground_run, aerial_run = runs
    splits = {"fusion": pairs(37, 1), "test": pairs(21, 2)}  # not multiples of the batch
    sources = {name: as_source(arrays) for name, arrays in splits.items()}
    meta = extract.extract(ground_run, aerial_run, sources, str(tmp_path), batch_size=8)
    model, params = train.load_params(ground_run)
    for name, arrays in splits.items():
        n = len(arrays["label"])
        with np.load(tmp_path / f"{name}.npz", allow_pickle=False) as npz:
            out = {k: npz[k] for k in npz.files}
        expect = {"ground_probs": ((n, 3), np.float32), "aerial_probs": ((n, 3), np.float32),
                  "ground_confidence": ((n,), np.float32), "ground_features": ((n, 128), np.float32),
                  "aerial_features": ((n, 128), np.float32), "label": ((n,), np.int32),
                  "location": ((n,), np.int32), "limited_view": ((n,), np.bool_), "index": ((n,), np.int32)}
        assert {k: (v.shape, v.dtype) for k, v in out.items()} == expect
        np.testing.assert_array_equal(out["index"], np.arange(n))
        for key in ("label", "location", "limited_view"):
            np.testing.assert_array_equal(out[key], arrays[key])
        np.testing.assert_allclose(out["ground_confidence"], out["ground_probs"].max(-1))
        _, aux = jax.jit(model.apply)(params, models.prepare_images(arrays["ground"], (SIZE, SIZE)))
        np.testing.assert_allclose(out["ground_probs"], aux["probs"], rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(out["ground_features"], aux["features"], rtol=1e-5, atol=1e-5)
        acc = meta["accuracies"][name]
        assert acc["num_examples"] == n
        np.testing.assert_allclose(acc["ground_accuracy"], np.mean(out["ground_probs"].argmax(-1) == arrays["label"]))
        assert "ground_accuracy_limited_view" in acc
    with open(tmp_path / extract.META_FILE) as handle:
        on_disk = json.load(handle)
    assert on_disk["models"]["ground"]["model"]["name"] == "tiny"
    assert not [f for f in os.listdir(tmp_path) if f.startswith(".")]  # no temporaries left


def test_extract_rejects_swapped_runs(runs, tmp_path):
    ground_run, aerial_run = runs
    with pytest.raises(ValueError, match="aerial"):
        extract.extract(aerial_run, ground_run, {"test": as_source(pairs(4, 3))}, str(tmp_path))
    with pytest.raises(FileNotFoundError, match="run.json"):
        extract.extract(str(tmp_path), aerial_run, {"test": as_source(pairs(4, 3))}, str(tmp_path))


def test_cli_train_and_extract(monkeypatch, tmp_path, runs):
    splits = {"train": pairs(32, 0), "test": pairs(10, 4)}

    def load(data_dir, split):
        if split not in splits:
            raise ValueError(f"{data_dir}: no split {split!r}")
        return as_source(splits[split])

    fake = types.ModuleType("jaxtrail.data")
    fake.load = load
    fake.load_arrays = lambda data_dir, split: splits[split]
    monkeypatch.setitem(sys.modules, "jaxtrail.data", fake)
    # `from jaxtrail import data` reads the package attribute once jaxtrail.data was imported.
    monkeypatch.setattr(jaxtrail, "data", fake, raising=False)
    monkeypatch.setitem(configs.PROFILES, "quick", lambda: configs.replace(configs.quick(), {"classifier.train": CFG}))
    out = tmp_path / "ground"
    argv = ["train", "--view", "ground", "--data-dir", "DD", "--out", str(out), "--seed", "1",
            "--compile-cache", "", "--no-progress"]
    assert cli.main(argv) == 0
    with open(out / train.METRICS_FILE) as handle:
        assert len(json.load(handle)["epochs"]) == 1
    assert train.read_run(str(out))["view"] == "ground"
    features = tmp_path / "features"
    assert cli.main(["extract", "--ground", str(out), "--aerial", runs[1], "--data-dir", "DD",
                     "--out", str(features), "--compile-cache", "", "--no-progress"]) == 0
    assert sorted(os.listdir(features)) == ["meta.json", "test.npz", "train.npz"]
    with pytest.raises(SystemExit) as stop:  # tyro names the field and exits 2
        cli.main(["train", "--view", "aerial", "--data-dir", "DD", "--out", str(tmp_path / "x"),
                  "--learning-rate", "-1", "--compile-cache", ""])
    assert stop.value.code == 2
