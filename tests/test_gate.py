"""The threshold gate: strict ``psi < threshold``, every sample at ``threshold >= 1``, grid-vectorised,
sort-based curve."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxtrail import gate


def accuracy_curve_dense(ground_probs, fused_pred, labels, thresholds, sample_mask=None):
    """Reference for ``gate.accuracy_curve`` by the direct [T, n] rule (small n)."""
    labels = jnp.asarray(labels)
    n = labels.shape[0]
    weight = jnp.ones((n,), jnp.float32) if sample_mask is None else jnp.asarray(sample_mask, jnp.float32)
    final = gate.gated_predictions(ground_probs, fused_pred, thresholds)  # [..., T, n]
    total = jnp.maximum(jnp.sum(weight), 1.0)
    hits = (final == jnp.broadcast_to(labels, final.shape)).astype(jnp.float32)
    accuracy = jnp.sum(hits * jnp.broadcast_to(weight, final.shape), axis=-1) / total
    mask = gate.fuse_mask(gate.confidence(ground_probs), jnp.atleast_1d(jnp.asarray(thresholds, jnp.float32)))
    return accuracy, jnp.sum(mask.astype(jnp.float32) * weight[None, :], axis=-1) / total


def test_tie_is_not_fused_and_threshold_one_fuses_everything():
    # psi = 0.75 exactly (representable), and psi = 1.0 exactly, as a confident float32 softmax gives.
    ground_probs = jnp.asarray([[0.75, 0.125, 0.125], [1.0, 0.0, 0.0], [0.5, 0.25, 0.25]], jnp.float32)
    psi = gate.confidence(ground_probs)
    np.testing.assert_array_equal(psi, [0.75, 1.0, 0.5])
    mask = gate.fuse_mask(psi, jnp.asarray([0.75, 1.0, 0.0, 1.5]))
    np.testing.assert_array_equal(
        mask, [[False, False, True], [True, True, True], [False, False, False], [True, True, True]])
    fused = jnp.asarray([2, 2, 2])
    final = gate.gated_predictions(ground_probs, fused, jnp.asarray([0.75, 1.0]))
    np.testing.assert_array_equal(final, [[0, 0, 2], [2, 2, 2]])
    assert gate.fuse_mask(psi, 0.75).shape == (3,)
    assert bool(gate.fuse_mask(jnp.float32(1.0), 1.0))
    # The sorted curve agrees: at t = 1 every sample takes the fused decision.
    accuracy, fused_fraction = gate.accuracy_curve(ground_probs, fused, jnp.asarray([0, 1, 2]),
                                                   jnp.asarray([0.99, 1.0]))
    np.testing.assert_allclose(fused_fraction, [2 / 3, 1.0])
    np.testing.assert_allclose(accuracy, [1 / 3, 1 / 3])


def test_gate_confidence_is_the_rule_for_sorted_counts():
    psi = jnp.asarray([0.0, 0.5, 0.99999994, 1.0], jnp.float32)
    thresholds = jnp.asarray([0.0, 0.5, 0.99999994, 1.0, 2.0], jnp.float32)
    direct = gate.fuse_mask(psi, thresholds)
    sorted_rule = gate.gate_confidence(psi)[None, :] < thresholds[:, None]
    np.testing.assert_array_equal(direct, sorted_rule)


def test_leading_axes_heads_and_seeds():
    rng = np.random.default_rng(0)
    probs = rng.dirichlet(np.ones(3), size=20).astype(np.float32)
    fused = rng.integers(0, 3, (4, 5, 20))  # heads x seeds x n
    final = gate.gated_predictions(probs, fused, jnp.linspace(0, 1, 7))
    assert final.shape == (4, 5, 7, 20)
    np.testing.assert_array_equal(final[:, :, 0], np.broadcast_to(probs.argmax(1), (4, 5, 20)))


@pytest.mark.parametrize("with_mask", [False, True])
def test_sorted_curve_equals_dense_rule_with_ties(with_mask):
    rng = np.random.default_rng(1)
    n = 200
    # Confidences on a coarse grid so many samples tie with the thresholds.
    top = rng.integers(4, 9, n) / 8.0
    rest = (1.0 - top)[:, None] * np.array([0.5, 0.5])
    probs = np.concatenate([top[:, None], rest], axis=1)
    probs = np.take_along_axis(probs, rng.permuted(np.tile(np.arange(3), (n, 1)), axis=1), axis=1)
    probs = probs.astype(np.float32)
    labels = rng.integers(0, 3, n)
    fused = rng.integers(0, 3, (3, n))
    thresholds = jnp.asarray(np.arange(0, 9) / 8.0, jnp.float32)
    mask = rng.random(n) < 0.6 if with_mask else None
    accuracy, mu = gate.accuracy_curve(probs, fused, labels, thresholds, mask)
    dense_accuracy, dense_mu = accuracy_curve_dense(probs, fused, labels, thresholds, mask)
    np.testing.assert_allclose(accuracy, dense_accuracy, atol=1e-6)
    np.testing.assert_allclose(mu, dense_mu, atol=1e-6)
    psi = probs.max(1)
    weight = np.ones(n) if mask is None else mask.astype(float)
    np.testing.assert_allclose(mu[8], 1.0, atol=1e-6)  # t = 1 fuses every sample, psi = 1 included
    np.testing.assert_allclose(mu[7], (weight * (psi < 7 / 8)).sum() / weight.sum(), atol=1e-6)
    np.testing.assert_allclose(mu[0], 0.0)


def test_bad_shapes_raise():
    with pytest.raises(ValueError, match="ground_probs"):
        gate.gated_predictions(jnp.ones((4, 2)), jnp.zeros(4, jnp.int32), 0.5)
    with pytest.raises(ValueError, match="fused_pred"):
        gate.gated_predictions(jnp.ones((4, 3)) / 3, jnp.zeros(5, jnp.int32), 0.5)
