"""The SOFTMAX head (multinomial logistic regression by L-BFGS) against scikit-learn, seeds, views."""


import chex
import jax
import numpy as np
import pytest
from sklearn.linear_model import LogisticRegression

from jaxtrail.fusion import dnn, softmax
from helpers import decision_data

SMALL = dnn.DNNConfig(transform_units=8, fusion_units=8, max_epochs=25, batch_size=32)

softmax_fit = jax.jit(softmax.fit_with_info)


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
