"""The four-layer DNN head: shapes, seeds, the early stop, a nonlinear fusion, weight decay."""


import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import decision_data

from jaxtrail.fusion import dnn, softmax

SMALL = dnn.DNNConfig(transform_units=8, fusion_units=8, max_epochs=25, batch_size=32)

softmax_fit = jax.jit(softmax.fit_with_info)
dnn_fit = jax.jit(dnn.fit_with_info, static_argnames="config")


@pytest.mark.slow
def test_dnn_shapes_determinism_and_vmapped_seeds():
    train, labels = decision_data(4, 96)
    keys = jax.random.split(jax.random.key(5), 2)
    params, info = dnn_fit(keys[0], train, labels, config=SMALL)
    assert params.transform_w[0].shape == (3, 8) and params.fusion_w[1].shape == (8, 8)
    assert params.output_w.shape == (8, 3)
    assert dnn.predict(params, train).shape == (96, 3)
    chex.assert_trees_all_equal(params, dnn_fit(keys[0], train, labels, config=SMALL)[0])
    batched = jax.jit(jax.vmap(lambda k: dnn.fit(k, train, labels, config=SMALL)))(keys)
    for s in range(2):
        single, _ = dnn_fit(keys[s], train, labels, config=SMALL)
        chex.assert_trees_all_close(jax.tree.map(lambda x: x[s], batched), single, atol=1e-5)
    assert int(info.epochs) >= 1


def test_dnn_early_stop_ignores_two_equal_ends_of_a_moving_window():
    # Errors that go down and back up: E_10 == E_0, but they moved by 0.2 in between. The
    # two-ends rule |E_e - E_{e-10}| < tol would stop here; the papers' "stopped decreasing
    # in the last ten epochs" must not.
    history = jnp.concatenate([1.0 - 0.04 * jnp.arange(6.0), 0.8 + 0.04 * jnp.arange(1.0, 6.0)])
    assert abs(float(history[10]) - float(history[0])) < 1e-5
    assert not bool(dnn.stopped_decreasing(history, 1e-5))
    assert bool(dnn.stopped_decreasing(jnp.full((11,), 0.3) + 1e-6 * (jnp.arange(11) % 2), 1e-5))


def test_dnn_early_stop_fires_by_the_rule():
    train, labels = decision_data(6, 64)
    # Learning rate 0: the training error never changes, so the rule fires at the
    # first epoch it can be checked, epoch == window.
    frozen = dnn.default_hparams()._replace(learning_rate=0.0)
    _, info = dnn_fit(jax.random.key(0), train, labels, frozen, config=SMALL)
    assert int(info.epochs) == SMALL.window and bool(info.stopped_early)
    # A negative tolerance never fires: the epoch cap ends training.
    _, info = dnn_fit(jax.random.key(0), train, labels, dnn.default_hparams()._replace(tol=-1.0), config=SMALL)
    assert int(info.epochs) == SMALL.max_epochs and not bool(info.stopped_early)
    # Default run: the stop epoch is the first e >= window whose last window + 1 errors
    # E_{e-window} .. E_e lie within tol (max - min), not just the two ends.
    hp = dnn.default_hparams()._replace(tol=0.05)
    _, info = dnn_fit(jax.random.key(1), train, labels, hp, config=SMALL)
    history = np.asarray(info.loss_history)
    window = lambda e: history[e - SMALL.window:e + 1]  # noqa: E731
    fired = [e for e in range(SMALL.window, SMALL.max_epochs + 1) if np.ptp(window(e)) < 0.05]
    expected = fired[0] if fired else SMALL.max_epochs
    assert int(info.epochs) == expected
    assert np.all(np.isnan(history[int(info.epochs) + 1:]))


def test_a_fit_the_cap_ended_converged_only_if_its_error_settled():
    # The papers' cap ("at most 300 epochs") ends SGD at their step of 0.7 on the jitter of
    # the error; converged then means the last ten epochs moved the mean error by less than
    # TAIL_FRACTION of its fall since epoch 0 (dnn.settled), else the warning is due.
    config = dnn.DNNConfig(max_epochs=40)  # window 10

    def ended(errors):
        errors = np.asarray(errors, np.float32)
        history = np.full(config.max_epochs + 1, np.nan, np.float32)
        history[:errors.size] = errors
        info = dnn.DNNInfo(epochs=jnp.int32(errors.size - 1), loss_history=jnp.asarray(history),
                           stopped_early=jnp.bool_(False))
        return bool(dnn.settled(info, config=config)), bool(dnn.convergence(info, config=config).converged)

    rng = np.random.default_rng(0)
    jitter = 0.01 * rng.standard_normal(40)
    tail = np.r_[1.1, 0.3 + 0.5 * np.exp(-np.arange(1, 41) / 3.0) + np.r_[jitter[:39], 0.0] * 0.5]
    assert ended(tail) == (True, True)  # fell 0.8, the last block moved its mean by ~1e-3
    assert ended(1.1 - 0.02 * np.arange(41)) == (False, False)  # still falling 0.2 per block
    assert ended(np.r_[tail[:-3], 2.0, 2.0, 2.0]) == (False, False)  # the last block sits on a spike
    assert ended(np.r_[1.1, np.full(40, 1.1)]) == (False, False)  # never fell
    assert ended(np.r_[tail[:-1], np.nan]) == (False, False)
    assert ended(tail[:15]) == (False, False)  # shorter than two blocks
    # A fit the early stop ended is converged whatever its tail.
    info = dnn.DNNInfo(epochs=jnp.int32(12), loss_history=jnp.full((41,), 0.5), stopped_early=jnp.bool_(True))
    assert bool(dnn.convergence(info, config=config).converged)


# (ground class, aerial class) -> label. Each label fills three cells, and no per-view
# additive scores A[g, c] + B[a, c] pick the label in every cell (an LP has no
# solution), so a linear head on the joined probabilities cannot fit it; either view
# alone recovers at most 5 of 9 cells.
NONLINEAR_TABLE = np.asarray([[2, 2, 1], [2, 1, 0], [0, 0, 1]], np.int32)


def nonlinear_fusion_data(seed, n):
    """Ground/aerial probability triples; the label is NONLINEAR_TABLE[ground, aerial]."""
    rng = np.random.default_rng(seed)
    classes = rng.integers(0, 3, (2, n))
    views = []
    for c in classes:
        logits = 3.0 * np.eye(3)[c] + 0.5 * rng.standard_normal((n, 3))
        probs = np.exp(logits)
        views.append((probs / probs.sum(1, keepdims=True)).astype(np.float32))
    return tuple(views), NONLINEAR_TABLE[classes[0], classes[1]]


def best_single_view_accuracy(view, labels):
    """The best any rule of one view's arg-max class can do: the majority label per class."""
    seen = view.argmax(1)
    return sum(np.bincount(labels[seen == c], minlength=3).max() for c in range(3)) / labels.shape[0]


@pytest.mark.slow
def test_dnn_learns_a_nonlinear_fusion_with_the_papers_hyperparameters():
    # SF-Cooper section 4.1: lambda 3e-5, learning rate 0.7, at most 300 epochs, stop when
    # the training error changes by < 1e-5 over ten epochs; 256-unit layers (section 3.2).
    hp = dnn.default_hparams()
    np.testing.assert_allclose([float(hp.l2), float(hp.learning_rate), float(hp.tol)], [3e-5, 0.7, 1e-5], rtol=1e-6)
    config = dnn.DNNConfig()
    assert (config.max_epochs, config.window, config.transform_units, config.fusion_units) == (300, 10, 256, 256)
    train, labels = nonlinear_fusion_data(0, 300)
    test, test_labels = nonlinear_fusion_data(1, 600)
    params, info = dnn_fit(jax.random.key(0), train, labels)  # the defaults throughout
    epochs = int(info.epochs)
    assert 1 <= epochs <= 300 and (bool(info.stopped_early) or epochs == 300)
    assert bool(dnn.convergence(info).converged)  # the cap ended it settled: no warning
    history = np.asarray(info.loss_history)
    assert history[epochs] < 0.5 * history[0]
    train_acc = np.mean(np.asarray(dnn.predict_labels(params, train)) == labels)
    test_acc = np.mean(np.asarray(dnn.predict_labels(params, test)) == test_labels)
    assert train_acc >= 0.97 and test_acc >= 0.95, (train_acc, test_acc)
    single = max(best_single_view_accuracy(v, test_labels) for v in test)
    assert single <= 0.65 and test_acc >= single + 0.3, (single, test_acc)
    # The problem needs the hidden layers: the linear SOFTMAX head on the same 6 values falls short.
    linear = softmax_fit(jax.random.key(0), train, labels, softmax.default_hparams())[0]
    assert np.mean(np.asarray(softmax.predict_labels(linear, test)) == test_labels) <= test_acc - 0.1


@pytest.mark.slow
def test_dnn_weight_decay_enters_the_loss_as_specified():
    views, labels = decision_data(7, 40)
    params = dnn.init(jax.random.key(0), (3, 3), config=SMALL)
    l2 = 0.37
    with_penalty = jax.grad(dnn.loss)(params, views, labels, l2)
    without = jax.grad(dnn.loss)(params, views, labels, 0.0)
    difference = jax.tree.map(lambda a, b: a - b, with_penalty, without)
    weights = list(params.transform_w) + list(params.fusion_w) + [params.output_w]
    got = list(difference.transform_w) + list(difference.fusion_w) + [difference.output_w]
    for w, g in zip(weights, got):
        np.testing.assert_allclose(g, l2 * w, rtol=1e-4, atol=1e-6)  # d/dW lambda/2 |W|^2
    for b in list(difference.transform_b) + [difference.fusion_b, difference.output_b]:
        np.testing.assert_allclose(b, 0.0, atol=1e-6)  # biases are not penalised
    expected = 0.5 * l2 * sum(float(jnp.sum(w**2)) for w in weights)
    np.testing.assert_allclose(float(dnn.penalty(params, l2)), expected, rtol=1e-5)
