"""The one head interface (jaxtrail.fusion.head.Head): every head jits, vmaps and predicts alike."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtrail import fusion
from jaxtrail.fusion import dnn

STATIC = {"dnn": {"config": dnn.DNNConfig(max_epochs=80, batch_size=30)}}


def _case(seed=0, n=90):
    rng = np.random.default_rng(seed)
    labels = rng.integers(0, 3, n).astype(np.int32)
    ground = (np.eye(3)[labels] * 0.6 + rng.random((n, 3)) * 0.4).astype(np.float32)
    aerial = (np.eye(3)[labels] * 0.5 + rng.random((n, 3)) * 0.5).astype(np.float32)
    return (ground, aerial), labels


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(fusion.HEADS))
def test_every_head_jits_vmaps_and_predicts_the_same_way(name):
    chex.clear_trace_counter()  # every head's fit shares one code object (make_head)
    head = fusion.make(name, **STATIC.get(name, {}))
    assert isinstance(head, fusion.Head) and head.name == name
    inputs, labels = _case()
    fit = jax.jit(chex.assert_max_traces(head.fit, n=1))
    params = fit(jax.random.key(0), inputs, labels)
    again = fit(jax.random.key(0), tuple(v + 0.0 for v in inputs), labels)  # same shapes: no new trace
    chex.assert_trees_all_close(params, again)
    proba = head.predict_proba(params, inputs)
    chex.assert_shape(proba, (90, 3))
    np.testing.assert_allclose(np.asarray(proba).sum(-1), 1.0, rtol=1e-5)
    scores = np.asarray(head.predict(params, inputs))
    np.testing.assert_array_equal(np.asarray(head.predict_labels(params, inputs)), scores.argmax(-1))
    np.testing.assert_array_equal(np.asarray(proba).argmax(-1), scores.argmax(-1))
    assert head.scores_are_probabilities == bool(np.allclose(scores.sum(-1), 1.0, atol=1e-5) and scores.min() >= 0)
    # Learned something: better than a third on its own training data.
    assert float(np.mean(scores.argmax(-1) == labels)) > 0.5
    # Seeds vmapped in one call; a head that ignores the key gives one fit for every seed.
    keys = jax.random.split(jax.random.key(1), 3)
    batched = jax.jit(jax.vmap(head.fit, in_axes=(0, None, None)))(keys, inputs, labels)
    first = jax.tree.map(lambda x: x[0], batched)
    alone = jax.jit(head.fit)(keys[0], inputs, labels)
    chex.assert_trees_all_close(first, alone, atol=1e-3)  # batched float32 arithmetic rounds apart
    np.testing.assert_array_equal(np.asarray(head.predict_labels(first, inputs)),
                                  np.asarray(head.predict_labels(alone, inputs)))
    if not head.uses_key:
        chex.assert_trees_all_close(jax.tree.map(lambda x: x[2], batched), first)
    # An untrained head has the fitted one's interface.
    untrained = head.init(jax.random.key(2), (3, 3))
    chex.assert_shape(head.predict(untrained, inputs), (90, 3))
    fitted, info = head.fit_with_info(jax.random.key(0), inputs, labels)
    # Eager vs jitted arithmetic rounds apart (the SVM's duals reach hundreds at C = 5e3).
    agree = np.mean(np.asarray(head.predict_labels(fitted, inputs)) == scores.argmax(-1))
    assert agree >= 0.98
    assert info is not None


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(fusion.HEADS))
def test_uses_key_is_true_iff_two_keys_fit_apart(name):
    """``Head.uses_key`` against the truth: two keys give bit-identical params iff it is False
    (the fuse stage and sweeps fit such a head once). The SVM's solver never reads its key;
    SOFTMAX starts from random weights (converged seeds agree only to its tolerance); the
    DNN draws its weights and batch order from the key."""
    head = fusion.make(name, **({"config": dnn.DNNConfig(max_epochs=2, batch_size=8, transform_units=4,
                                                         fusion_units=4)} if name == "dnn" else {}))
    inputs, labels = _case(6, n=24)
    fit = jax.jit(head.fit)
    a, b = (jax.tree.leaves(fit(jax.random.key(k), inputs, labels)) for k in (0, 1))
    identical = all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(a, b))
    assert identical == (not head.uses_key), (name, head.uses_key)
    assert head.uses_key == (name != "svm")


def test_hparams_are_arrays_and_swept_by_vmap():
    head = fusion.make("softmax")
    inputs, labels = _case(1)
    grid = head.default_hparams()._replace(l2=jnp.asarray([1e-4, 1e-1]))
    axes = jax.tree.map(lambda _: None, head.default_hparams())._replace(l2=0)
    fits = jax.jit(jax.vmap(head.fit, in_axes=(None, None, None, axes)))(jax.random.key(0), inputs, labels, grid)
    weights = np.asarray(fits.weights)
    assert np.linalg.norm(weights[1]) < np.linalg.norm(weights[0])  # the stronger penalty shrinks


def test_make_names_the_bad_argument():
    with pytest.raises(ValueError, match="'forest'"):
        fusion.make("forest")
    with pytest.raises(ValueError, match="svm"):
        fusion.make("svm", config=dnn.DNNConfig())
    with pytest.raises(ValueError, match="kernel"):
        fusion.make("svm", kernel="dense")
    with pytest.raises(ValueError, match="DNNConfig"):
        fusion.make("dnn", config={"max_epochs": 3})


def test_a_weight_of_two_is_the_sample_twice():
    head = fusion.make("softmax")
    inputs, labels = _case(4, n=40)
    doubled = tuple(np.concatenate([v, v[:5]]) for v in inputs)
    twice = jax.jit(head.fit)(jax.random.key(0), doubled, np.concatenate([labels, labels[:5]]))
    weighted = jax.jit(head.fit)(jax.random.key(0), inputs, labels, None, jnp.asarray(np.r_[2.0 * np.ones(5), np.ones(35)]))
    chex.assert_trees_all_close(weighted, twice, atol=1e-4)


def test_bad_weights_are_named():
    head = fusion.make("svm")
    inputs, labels = _case(5, n=12)
    for bad, match in ((np.ones(11), r"weights: expected shape \(12,\)"), (-np.ones(12), "sample 0 has -1.0"),
                       (np.r_[np.nan, np.ones(11)], "sample 0 has nan"), (np.zeros(12), "every weight is 0")):
        with pytest.raises(ValueError, match=match):
            head.fit(jax.random.key(0), inputs, labels, None, bad)
    from jaxtrail.fusion.head import make_head

    plain = make_head("plain", init=head.init, fit_with_info=lambda k, x, y, hp=None: head.fit_with_info(k, x, y, hp),
                      predict=head.predict, default_hparams=head.default_hparams, convergence=head.convergence,
                      uses_key=False, scores_are_probabilities=False)
    assert not plain.supports_weights
    with pytest.raises(ValueError, match="takes no per-sample weights"):
        plain.fit(jax.random.key(0), inputs, labels, None, np.ones(12))
    plain.fit(jax.random.key(0), inputs, labels)  # without weights it fits
