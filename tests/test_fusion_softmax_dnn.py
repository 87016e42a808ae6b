"""SOFTMAX and four-layer DNN heads, the orchestration and the ``jaxtrail fuse`` command."""

import json
import os

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from sklearn.linear_model import LogisticRegression

from jaxtrail import cli, fusion
from jaxtrail.fusion import dnn, softmax
from helpers import decision_data





SMALL = dnn.DNNConfig(transform_units=8, fusion_units=8, max_epochs=25, batch_size=32)


softmax_fit = jax.jit(softmax.fit_with_info)
dnn_fit = jax.jit(dnn.fit_with_info, static_argnames="config")


def test_softmax_agrees_with_sklearn_multinomial():
    train, labels = decision_data(0, 300)
    test, _ = decision_data(1, 300)
    l2 = 1e-3
    params, info = softmax_fit(jax.random.key(0), train, labels, softmax.default_hparams()._replace(l2=l2))
    assert float(info.grad_norm) < 1e-4
    # scikit-learn minimises C * sum CE + |W|^2 / 2, i.e. mean CE + |W|^2 / (2 C n).
    reference = LogisticRegression(C=1.0 / (l2 * 300), tol=1e-10, max_iter=10_000)
    reference.fit(np.concatenate(train, axis=1), labels)
    ours = np.asarray(softmax.predict_labels(params, test))
    assert np.mean(ours == reference.predict(np.concatenate(test, axis=1))) >= 0.99
    probs = softmax.predict(params, test)
    assert probs.shape == (300, 3)
    np.testing.assert_allclose(np.asarray(probs).sum(-1), 1.0, rtol=1e-5)


def test_softmax_seeds_vmapped_equal_separate_and_deterministic():
    train, labels = decision_data(2, 120)
    hp = softmax.default_hparams()._replace(max_steps=5)  # unconverged: seeds differ
    keys = jax.random.split(jax.random.key(3), 3)
    batched = jax.jit(jax.vmap(softmax.fit, in_axes=(0, None, None, None)))(keys, train, labels, hp)
    for s in range(3):
        single, _ = softmax_fit(keys[s], train, labels, hp)
        chex.assert_trees_all_close(jax.tree.map(lambda x: x[s], batched), single, atol=1e-5)
    again, _ = softmax_fit(keys[0], train, labels, hp)
    chex.assert_trees_all_equal(again, softmax_fit(keys[0], train, labels, hp)[0])
    assert not np.allclose(batched.weights[0], batched.weights[1])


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


def test_three_views_and_no_recompile():
    views, labels = decision_data(8, 48, views=3)
    other, other_labels = decision_data(9, 48, views=3)
    counted_dnn = jax.jit(chex.assert_max_traces(lambda k, v, y: dnn.fit(k, v, y, config=SMALL), n=1))
    counted_softmax = jax.jit(chex.assert_max_traces(softmax.fit, n=1))
    for v, y in ((views, labels), (other, other_labels)):
        params = counted_dnn(jax.random.key(0), v, y)
        assert len(params.transform_w) == 3 and dnn.predict(params, v).shape == (48, 3)
        weights = counted_softmax(jax.random.key(0), v, y)
        assert softmax.predict(weights, v).shape == (48, 3)


@pytest.mark.parametrize("module", [softmax, dnn])
def test_bad_inputs_raise(module):
    views, labels = decision_data(10, 20)
    nan_view = views[0].copy()
    nan_view[2, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        module.fit(jax.random.key(0), (nan_view, views[1]), labels)
    with pytest.raises(ValueError, match="outside 0..2"):
        module.fit(jax.random.key(0), views, np.where(labels == 0, -1, labels).astype(np.int32))
    with pytest.raises(ValueError, match="different sample counts"):
        module.fit(jax.random.key(0), (views[0], views[1][:-2]), labels)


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
