"""Probabilities for the SVM's decision values (``jaxtrail.fusion.calibrate``)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtrail.fusion import calibrate, svm
from jaxtrail.fusion._common import first_argmax


def _scores(rng, n, temperature):
    """Scores whose softmax at slope 1 / temperature is the true class distribution."""
    logits = rng.normal(size=(n, 3)) * 2.0
    p = np.exp(logits - logits.max(1, keepdims=True))
    p /= p.sum(1, keepdims=True)
    labels = np.array([rng.choice(3, p=row) for row in p])
    return (logits * temperature).astype(np.float32), labels


def test_the_fitted_slope_recovers_a_known_temperature_and_minimises_the_likelihood():
    rng = np.random.default_rng(0)
    scores, labels = _scores(rng, 4000, temperature=4.0)  # true slope 0.25
    a = float(calibrate.fit_slope(scores, labels))
    assert a == pytest.approx(0.25, rel=0.1)
    nll = lambda s: float(calibrate.negative_log_likelihood(s, scores, labels))  # noqa: E731
    assert nll(a) <= min(nll(a * 0.8), nll(a * 1.25), nll(1.0))
    # A grid search agrees with Newton's optimum.
    grid = np.geomspace(0.01, 10.0, 400)
    best = grid[np.argmin([nll(g) for g in grid])]
    assert a == pytest.approx(best, rel=0.03)


def test_probabilities_are_in_range_sum_to_one_and_keep_the_svms_argmax():
    rng = np.random.default_rng(1)
    n = 120
    x = rng.normal(size=(n, 3)).astype(np.float32)
    labels = np.argmax(x + rng.normal(scale=0.7, size=(n, 3)), axis=1).astype(np.int32)
    head = svm.head()
    params = head.fit(jax.random.PRNGKey(0), (jnp.asarray(x),), jnp.asarray(labels))
    scores = head.predict(params, (jnp.asarray(x),))
    a = calibrate.fit_slope(scores, labels)
    p = np.asarray(calibrate.calibrated_proba(scores, a))
    assert np.all((p >= 0) & (p <= 1)) and np.allclose(p.sum(1), 1.0, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(first_argmax(jnp.asarray(p))), np.asarray(head.predict_labels(params, (x,))))
    assert calibrate.A_MIN <= float(a) <= calibrate.A_MAX


def test_separable_scores_push_the_slope_to_its_bound_and_ties_keep_the_first_class():
    scores = np.float32([[2.0, -1.0, -1.0], [-1.0, 2.0, -1.0], [-1.0, -1.0, 2.0]])
    a = calibrate.fit_slope(scores, np.array([0, 1, 2]))
    assert float(a) > 3.0  # pushed up until the true class's probability is one to float precision
    assert np.all(np.diag(np.asarray(calibrate.calibrated_proba(scores, a))) > 0.999)
    tied = calibrate.calibrated_proba(np.float32([[1.0, 1.0, 0.0]]), 2.0)
    assert int(first_argmax(tied)[0]) == 0
