"""The threshold gate: strict ``psi < threshold``, every sample at ``threshold >= 1``, grid-vectorised."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxtrail import gate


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


def test_bad_shapes_raise():
    with pytest.raises(ValueError, match="ground_probs"):
        gate.gated_predictions(jnp.ones((4, 2)), jnp.zeros(4, jnp.int32), 0.5)
    with pytest.raises(ValueError, match="fused_pred"):
        gate.gated_predictions(jnp.ones((4, 3)) / 3, jnp.zeros(5, jnp.int32), 0.5)
