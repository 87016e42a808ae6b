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
leading axes of the fused predictions (heads, seeds). The accuracy over a whole grid
comes from one sort (:func:`jaxtrail.surface.accuracy_surface`), which counts with
:func:`gate_confidence` so that it follows this rule exactly.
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
    ``psi < t or t >= 1``: the sorted algorithms (``jaxtrail.surface``,
    ``jaxtrail.theory``) count fused samples with one ``searchsorted`` on these values.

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


__all__ = [
    "confidence",
    "fuse_mask",
    "gate_confidence",
    "gated_predictions",
]
