"""Feature extraction: contract shapes, no pickle, streaming (the train and extract commands: tests/cli)."""

import json
import os

import jax
import numpy as np
import pytest

from helpers import TINY_SIZE, as_source, train_tiny_runs
from helpers import image_pairs as pairs
from jaxtrail import contracts, models
from jaxtrail.stages import extract

SIZE = TINY_SIZE


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    return train_tiny_runs(tmp_path_factory.mktemp("runs"))


@pytest.mark.slow
def test_extract_writes_the_contract(runs, tmp_path):
    ground_run, aerial_run = runs
    splits = {"fusion": pairs(37, 1), "test": pairs(21, 2)}  # not multiples of the batch
    sources = {name: as_source(arrays) for name, arrays in splits.items()}
    meta = extract.extract(ground_run, aerial_run, sources, str(tmp_path), batch_size=8)
    model, params = contracts.load_classifier(ground_run)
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
