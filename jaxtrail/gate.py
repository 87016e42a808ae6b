"""The "threshold" gate: fuse only when the ground robot is unsure (docs/METHOD.md, the gate).

SF-Cooper Algorithm 1: ``psi`` is the largest of the ground classifier's three
softmax probabilities. Rule used everywhere in jaxtrail (docs/CONTRACTS.md):
fuse where ``psi < threshold`` or ``threshold >= 1``. Below 1 the rule is
strict: a tie ``psi == threshold`` keeps the ground decision (DL-Cooper's eq. 1 writes
"<=", we do not); threshold 0 never fuses. A threshold of 1 or more fuses every
sample, including those with ``psi == 1.0`` exactly, which a confident float32
softmax does produce: "threshold 1" means "always fuse", as in the papers'
Table 3, in every table and figure.

Final decision = the fused decision where fused, else the ground decision
(the ground classifier's first argmax).

Everything is vectorised over a whole threshold grid at once, and over any
leading axes of the fused predictions (heads, seeds). :func:`accuracy_curve`
uses the sort-and-cumulative-sum algorithm: sort ``psi`` once, then the accuracy at every threshold is a prefix sum read at
``searchsorted(psi_sorted, t, side="left")`` = the number of samples with
``psi < t``; its cost is O(n log n + T log n) instead of O(T n).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxtrail.fusion._common import first_argmax


def confidence(ground_probs: jax.Array) -> jax.Array:
    """``psi`` = the maximum ground probability.

    Args:
      ground_probs: ``Float[Array, "... n 3"]``.

    Returns:
      ``Float[Array, "... n"]``.
    """
    return jnp.max(jnp.asarray(ground_probs), axis=-1)


def gate_confidence(psi: jax.Array) -> jax.Array:
    """``psi`` clipped to the largest float below 1, so that ``< t`` is the gate's rule.

    For float thresholds of the same dtype, ``gate_confidence(psi) < t`` holds iff
    ``psi < t or t >= 1``: the sorted algorithms (:func:`accuracy_curve`,
    ``jaxtrail.surface``, ``jaxtrail.theory``) count fused samples with one
    ``searchsorted`` on these values.

    Args:
      psi: ``Float[Array, "..."]`` ground confidences.

    Returns:
      ``Float[Array, "..."]`` of the same dtype.
    """
    psi = jnp.asarray(psi)
    if not jnp.issubdtype(psi.dtype, jnp.floating):
        psi = psi.astype(jnp.float32)
    below_one = jnp.nextafter(jnp.ones((), psi.dtype), jnp.zeros((), psi.dtype))
    return jnp.minimum(psi, below_one)


def fuse_mask(psi: jax.Array, thresholds: jax.Array) -> jax.Array:
    """Where to fuse: ``psi < threshold`` (strict), or everywhere for ``threshold >= 1``.

    Args:
      psi: ``Float[Array, "n"]`` ground confidences.
      thresholds: ``Float[Array, "T"]`` (or a scalar).

    Returns:
      ``Bool[Array, "T n"]`` (``[n]`` for a scalar threshold).
    """
    psi = jnp.asarray(psi)
    thresholds = jnp.asarray(thresholds, psi.dtype)
    if thresholds.ndim == 0:
        return (psi < thresholds) | (thresholds >= 1)
    return (psi[None, :] < thresholds[:, None]) | (thresholds[:, None] >= 1)


def gated_predictions(ground_probs: jax.Array, fused_pred: jax.Array, thresholds: jax.Array) -> jax.Array:
    """Final decisions for every threshold: fused where :func:`fuse_mask`, else ground.

    Args:
      ground_probs: ``Float[Array, "n 3"]``.
      fused_pred: ``Int[Array, "... n"]`` fused class ids; leading axes are kept
        (heads, seeds).
      thresholds: ``Float[Array, "T"]``.

    Returns:
      ``Int[Array, "... T n"]``.
    """
    ground_probs = jnp.asarray(ground_probs)
    fused_pred = jnp.asarray(fused_pred)
    if ground_probs.ndim != 2 or ground_probs.shape[-1] != 3:
        raise ValueError(f"ground_probs: expected shape [n, 3], got {ground_probs.shape}")
    if fused_pred.shape[-1:] != ground_probs.shape[:1]:
        raise ValueError(
            f"fused_pred: last axis {fused_pred.shape[-1:]} must match ground_probs' n = {ground_probs.shape[0]}"
        )
    thresholds = jnp.atleast_1d(jnp.asarray(thresholds, ground_probs.dtype))
    ground_pred = first_argmax(ground_probs)
    mask = fuse_mask(confidence(ground_probs), thresholds)  # [T, n]
    out_shape = fused_pred.shape[:-1] + mask.shape
    fused = jnp.broadcast_to(fused_pred[..., None, :], out_shape)
    ground = jnp.broadcast_to(ground_pred, out_shape)
    return jnp.where(jnp.broadcast_to(mask, out_shape), fused, ground).astype(jnp.int32)


def accuracy_curve(
    ground_probs: jax.Array,
    fused_pred: jax.Array,
    labels: jax.Array,
    thresholds: jax.Array,
    sample_mask: jax.Array | None = None,
):
    """Gated accuracy and fusion rate over a threshold grid, by sort + cumulative sums.

    Args:
      ground_probs: ``Float[Array, "n 3"]``.
      fused_pred: ``Int[Array, "... n"]`` fused class ids (leading axes: heads, seeds).
      labels: ``Int[Array, "n"]``.
      thresholds: ``Float[Array, "T"]``.
      sample_mask: optional ``Bool[Array, "n"]``; only True samples count (e.g.
        the basic test set, or a number of limited-view locations).

    Returns:
      ``(accuracy, fused_fraction)``: ``Float[Array, "... T"]`` and
      ``Float[Array, "T"]`` (the fraction of counted samples sent to fusion,
      the papers' mu).
    """
    ground_probs = jnp.asarray(ground_probs)
    fused_pred = jnp.asarray(fused_pred)
    labels = jnp.asarray(labels)
    n = ground_probs.shape[0]
    if ground_probs.shape != (n, 3) or labels.shape != (n,) or fused_pred.shape[-1:] != (n,):
        raise ValueError(
            f"shapes: ground_probs {ground_probs.shape}, fused_pred {fused_pred.shape}, labels {labels.shape} "
            "must be [n, 3], [..., n], [n]"
        )
    weight = jnp.ones((n,), jnp.float32) if sample_mask is None else jnp.asarray(sample_mask, jnp.float32)
    if weight.shape != (n,):
        raise ValueError(f"sample_mask: expected shape ({n},), got {weight.shape}")
    thresholds = jnp.atleast_1d(jnp.asarray(thresholds, ground_probs.dtype))
    psi = gate_confidence(confidence(ground_probs))
    ground_correct = (first_argmax(ground_probs) == labels).astype(jnp.float32) * weight  # [n]
    fused_correct = (fused_pred == jnp.broadcast_to(labels, fused_pred.shape)).astype(jnp.float32)
    fused_correct = fused_correct * jnp.broadcast_to(weight, fused_pred.shape)  # [..., n]
    order = jnp.argsort(psi)
    psi_sorted = psi[order]
    # Gain of fusing each sample instead of keeping the ground decision, in psi order.
    gain = jnp.take(fused_correct - jnp.broadcast_to(ground_correct, fused_correct.shape), order, axis=-1)
    zero = jnp.zeros(gain.shape[:-1] + (1,), gain.dtype)
    gain_prefix = jnp.concatenate([zero, jnp.cumsum(gain, axis=-1)], axis=-1)  # [..., n+1]
    weight_prefix = jnp.concatenate([jnp.zeros((1,), jnp.float32), jnp.cumsum(weight[order])])
    # Number of fused samples: psi < t (strict, a tie is not fused), all of them at t >= 1.
    num_fused = jnp.searchsorted(psi_sorted, thresholds, side="left")  # [T]
    total = jnp.maximum(jnp.sum(weight), 1.0)
    correct = jnp.sum(ground_correct) + jnp.take(gain_prefix, num_fused, axis=-1)
    return correct / total, weight_prefix[num_fused] / total


__all__ = [
    "accuracy_curve",
    "confidence",
    "fuse_mask",
    "gate_confidence",
    "gated_predictions",
]
