"""Fixed-shape batches: drop/pad with mask, keyed shuffling, whole splits in memory."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxtrail.data as data
from helpers import FAKE_SPLITS, fake_split_arrays, install_fake_world


def _list_source(n: int, size=(4, 5)) -> list[dict]:
    rng = np.random.default_rng(n)
    return [
        {"ground": rng.integers(0, 256, (*size, 3), dtype=np.uint8),
         "label": np.int32(i % 3), "location": np.int32(i // 4),
         "limited_view": np.bool_(i % 5 == 0), "alpha_deg": np.float32(i)}
        for i in range(n)
    ]


def test_drop_remainder_and_padding():
    source = _list_source(11)
    train = list(data.batches(source, 4))
    assert len(train) == 2 and "mask" not in train[0]
    assert all(b["ground"].shape == (4, 4, 5, 3) and b["label"].dtype == np.int32 for b in train)
    np.testing.assert_array_equal(np.concatenate([b["index"] for b in train]), np.arange(8))
    evaluation = list(data.batches(source, 4, drop_remainder=False))
    assert len(evaluation) == 3
    last = evaluation[-1]
    np.testing.assert_array_equal(last["mask"], [True, True, True, False])
    np.testing.assert_array_equal(last["index"], [8, 9, 10, -1])
    assert not last["ground"][3].any() and last["ground"].shape == (4, 4, 5, 3)
    np.testing.assert_array_equal(last["alpha_deg"][:3], [8, 9, 10])
    with pytest.raises(ValueError, match="fewer than batch_size"):
        list(data.batches(source, 12))
    with pytest.raises(ValueError, match="batch_size"):
        list(data.batches(source, 0))
    assert len(list(data.batches(source, 12, drop_remainder=False))) == 1


def test_keyed_shuffle_is_a_deterministic_permutation():
    source = _list_source(10)
    key = jax.random.key(0)
    first = np.concatenate([b["index"] for b in data.batches(source, 2, key=key)])
    again = np.concatenate([b["index"] for b in data.batches(source, 2, key=key)])
    other = np.concatenate([b["index"] for b in data.batches(source, 2, key=jax.random.fold_in(key, 1))])
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(np.sort(first), np.arange(10))
    assert not np.array_equal(first, other) and not np.array_equal(first, np.arange(10))
    batch = next(data.batches(source, 2, key=key))
    np.testing.assert_array_equal(batch["alpha_deg"], batch["index"].astype(np.float32))


def test_padded_evaluation_gives_the_same_accuracy_without_recompiling():
    source = _list_source(23)
    # A fixed "classifier": the label predicted from mean brightness.
    weights = jnp.array([0.0, 1.0, 2.0])

    @jax.jit
    @chex.assert_max_traces(n=1)
    def correct_count(batch):
        brightness = batch["ground"].astype(jnp.float32).mean(axis=(1, 2, 3)) / 255.0
        predicted = jnp.argmin(jnp.abs(brightness[:, None] * 2.0 - weights[None, :]), axis=1)
        return jnp.sum((predicted == batch["label"]) & batch["mask"]), jnp.sum(batch["mask"])

    correct = total = 0
    for batch in data.batches(source, 5, drop_remainder=False):
        c, t = correct_count({k: batch[k] for k in ("ground", "label", "mask")})
        correct, total = correct + int(c), total + int(t)
    full = {k: np.stack([e[k] for e in source]) for k in ("ground", "label")}
    brightness = full["ground"].astype(np.float32).mean(axis=(1, 2, 3)) / 255.0
    predicted = np.argmin(np.abs(brightness[:, None] * 2.0 - np.array([0.0, 1.0, 2.0])[None, :]), axis=1)
    assert total == 23
    assert correct / total == pytest.approx(float(np.mean(predicted == full["label"])))


def test_load_arrays_and_device_split(tmp_path, monkeypatch):
    install_fake_world(monkeypatch)
    data.build("synthetic", tmp_path, preset="tiny", seed=4)
    source = data.load(tmp_path, "train")
    streamed = list(data.batches(source, 3, drop_remainder=False))
    expected = fake_split_arrays("train", 4)
    got = np.concatenate([b["ground"][b["mask"]] for b in streamed])
    np.testing.assert_array_equal(got, expected["ground"])
    on_device = data.load_to_device(tmp_path, "test")
    assert isinstance(on_device["ground"], jax.Array)
    assert on_device["ground"].dtype == jnp.uint8 and on_device["ground"].shape[0] == FAKE_SPLITS["test"]
    np.testing.assert_array_equal(np.asarray(on_device["label"]), fake_split_arrays("test", 4)["label"])
    with pytest.raises(ValueError, match="max_bytes"):
        data.load_to_device(tmp_path, "test", max_bytes=100)
    with pytest.raises(IndexError):
        source[len(source)]
