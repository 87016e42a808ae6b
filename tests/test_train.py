"""Training: schedule, loss goes down, determinism, resume (the classifier stage's loop), vmapped seeds, no recompiles."""

import dataclasses
import json
import os

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtrail import augment, contracts, models, tracking, train
from jaxtrail.stages import classifier as classifier_stage


SIZE = 16


def toy_data(n=96, seed=0):
    """Label = which third of the image is bright (mirror-consistent: left <-> right)."""
    rng = np.random.default_rng(seed)
    label = rng.integers(0, 3, n).astype(np.int32)
    image = rng.integers(0, 60, (n, SIZE, SIZE, 3)).astype(np.uint8)
    third = SIZE // 3
    for i, c in enumerate(label):
        image[i, :, c * third:(c + 1) * third + (1 if c == 2 else 0)] += 180
    return {"image": image, "label": label}


def config(epochs=2, **kwargs):
    defaults = dict(model=models.ModelConfig("tiny", image_size=(SIZE, SIZE)), epochs=epochs, batch_size=16,
                    augment=augment.AugmentConfig(affine=False))
    defaults.update(kwargs)
    return train.TrainConfig(**defaults)


HP = train.default_hparams(learning_rate=0.05)


def test_learning_rate_schedule():
    hp = train.default_hparams()
    np.testing.assert_allclose(train.learning_rate(0, hp), 0.005, rtol=1e-6)
    np.testing.assert_allclose(train.learning_rate(1, hp), 0.00475, rtol=1e-6)
    np.testing.assert_allclose(train.learning_rate(89, hp), 0.005 * 0.95 ** 89, rtol=1e-5)
    # The optimizer's schedule steps once per epoch (count // steps_per_epoch).
    tx = train.make_optimizer(hp._replace(momentum=jnp.float32(0.0), weight_decay=jnp.float32(0.0)), 4)
    params = {"w": jnp.zeros(())}
    state = tx.init(params)
    steps = []
    for _ in range(9):
        update, state = tx.update({"w": jnp.ones(())}, state, params)
        steps.append(-float(update["w"]))
    np.testing.assert_allclose(steps, [0.005] * 4 + [0.00475] * 4 + [0.005 * 0.95 ** 2], rtol=1e-5)


def test_optimizer_is_caffe_sgd():
    hp = train.default_hparams()
    tx = train.make_optimizer(hp, 10)
    params = {"kernel": jnp.full((2,), 2.0), "bias": jnp.full((2,), 2.0)}
    grads = {"kernel": jnp.ones(2), "bias": jnp.ones(2)}
    state = tx.init(params)
    u1, state = tx.update(grads, state, params)
    u2, _ = tx.update(grads, state, params)
    g_kernel = 1 + 5e-4 * 2.0  # decay on weights only (Caffe decay_mult 0 on biases)
    np.testing.assert_allclose(u1["kernel"], -0.005 * g_kernel, rtol=1e-6)
    np.testing.assert_allclose(u1["bias"], -0.005, rtol=1e-6)
    np.testing.assert_allclose(u2["kernel"], -0.005 * (g_kernel + 0.9 * g_kernel), rtol=1e-6)


@pytest.fixture(scope="module")
def data():
    return {k: jnp.asarray(v) for k, v in toy_data().items()}


@pytest.fixture(scope="module")
def two_seed_run(data):
    train_fn = train.make_train(config(epochs=3))
    keys = jax.random.split(jax.random.key(0), 2)
    return keys, jax.jit(jax.vmap(train_fn, (0, None, None)))(keys, data, HP)


@pytest.mark.slow
def test_training_lowers_the_loss(two_seed_run):
    _, (params, metrics) = two_seed_run
    assert metrics["loss"].shape == (2, 3)
    assert np.all(metrics["loss"][:, -1] < metrics["loss"][:, 0])
    np.testing.assert_allclose(metrics["learning_rate"][0], 0.05 * 0.95 ** np.arange(3), rtol=1e-6)


@pytest.mark.slow
def test_vmapped_seeds_equal_separate_runs(two_seed_run, data):
    keys, (params, metrics) = two_seed_run
    single = jax.jit(train.make_train(config(epochs=3)))
    for i in range(2):
        p_i, m_i = single(keys[i], data, HP)
        chex.assert_trees_all_close(jax.tree_util.tree_map(lambda x: x[i], params), p_i, rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(metrics["loss"][i], m_i["loss"], rtol=1e-4)
    assert not np.allclose(params["fc2"]["kernel"][0], params["fc2"]["kernel"][1])


@pytest.mark.slow
def test_chunks_do_not_recompile_and_are_deterministic(data):
    cfg = config(chunk_steps=4)
    trainer = train.make_trainer(cfg, 96)
    assert (trainer.steps_per_epoch, trainer.chunk_steps) == (4, 4)  # whole chunks only
    init = jax.jit(trainer.init)

    @jax.jit
    @chex.assert_max_traces(n=1)
    def run_chunk(state, data, hparams):
        return trainer.run_chunk(state, data, hparams)

    results = []
    for _ in range(2):
        state = init(jax.random.key(3), HP)
        losses = []
        for _ in range(3):  # crosses an epoch boundary with the same compiled function
            state, m = run_chunk(state, data, HP)
            losses.append(np.asarray(m["loss"]))
        results.append((state, np.concatenate(losses)))
    assert int(results[0][0].step) == 12
    chex.assert_trees_all_equal(results[0][0].params, results[1][0].params)
    np.testing.assert_array_equal(results[0][1], results[1][1])


@pytest.mark.slow
def test_resume_after_crash_gives_the_same_parameters(tmp_path):
    cfg, data = config(epochs=3, chunk_steps=3), toy_data()
    full_params, full_metrics = classifier_stage.fit(cfg, data, str(tmp_path / "full"), seed=5, hparams=HP,
                                                     progress=False)
    crashed = str(tmp_path / "crashed")
    _, part = classifier_stage.fit(cfg, data, crashed, seed=5, hparams=HP, progress=False, max_epochs_this_call=1)
    assert len(part) == 1 and not os.path.exists(os.path.join(crashed, contracts.CLASSIFIER_PARAMS_DIR))
    messages = []
    resumed_params, resumed_metrics = classifier_stage.fit(cfg, data, crashed, seed=5, hparams=HP, progress=False,
                                                           log=messages.append)
    assert any("resumed from epoch 1 of 3" in m for m in messages), messages  # the log says so
    chex.assert_trees_all_equal(full_params, resumed_params)
    assert [m["loss"] for m in resumed_metrics] == [m["loss"] for m in full_metrics]
    with open(os.path.join(crashed, contracts.CLASSIFIER_METRICS_FILE)) as handle:
        assert [e["epoch"] for e in json.load(handle)["epochs"]] == [1, 2, 3]
    # The curve as TensorBoard reads it: the resumed run's three epochs, once each.
    curves = tracking.read_scalars(os.path.join(crashed, tracking.EVENTS_DIR))
    assert curves["train/loss"][0] == [1, 2, 3]
    np.testing.assert_allclose(curves["train/loss"][1], [m["loss"] for m in full_metrics], rtol=1e-6)
    model, loaded = contracts.load_classifier(crashed)
    assert model.config == cfg.model
    chex.assert_trees_all_equal(jax.device_get(full_params), loaded)
    with pytest.raises(ValueError, match="different setup"):
        classifier_stage.fit(dataclasses.replace(cfg, batch_size=8), data, crashed, seed=5, hparams=HP, progress=False)


def test_bad_data_raises():
    with pytest.raises(ValueError, match="'image' and 'label'"):
        train.make_train(config())(jax.random.key(0), {"label": jnp.zeros(4, jnp.int32)}, HP)
    with pytest.raises(ValueError, match="smaller than one batch"):
        train.make_trainer(config(), 8)
    with pytest.raises(ValueError, match="aerial"):
        train.view_data({"ground": np.zeros((2, 4, 4, 3), np.uint8), "label": np.zeros(2)}, "aerial")
