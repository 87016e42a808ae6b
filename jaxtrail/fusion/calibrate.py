"""Probabilities from class scores that are not probabilities (the SVM's decision values).

The papers' controller steers by class probabilities (docs/METHOD.md, control). SOFTMAX and the
DNN give them; the SVM gives one-vs-rest decision values. This module fits the one-parameter
form of Platt scaling that keeps the SVM's decision: ``P = softmax(a * f)`` with one slope
``a > 0`` shared by the three classes and no offset, fitted by maximum likelihood on scores the
head did not train on (out-of-fold decision values of the fusion split). With ``a > 0`` the
argmax of ``P`` is the argmax of ``f`` (the first one on ties, as :func:`first_argmax`), so the
calibrated head decides exactly as the SVM; only how sure it says it is changes. A per-class
offset (full Platt scaling) could move the decision, which is why there is none.

The negative log-likelihood ``L(a) = mean(logsumexp(a f) - a f_y)`` is convex in ``a`` (its
second derivative is the mean variance of ``f`` under ``P``), so Newton's method from ``a = 1``
finds the optimum; ``a`` is kept in ``[A_MIN, A_MAX]``. Scores that separate the classes
perfectly have no finite optimum: ``a`` grows until the probabilities are one-hot to float
precision, where the steps stall.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["A_MAX", "A_MIN", "calibrated_proba", "fit_slope", "negative_log_likelihood"]

A_MIN, A_MAX = 1e-3, 1e3
_NEWTON_STEPS = 50


def negative_log_likelihood(a, scores, labels):
    """``mean(-log softmax(a * scores)[label])``: ``scores [n, k]``, ``labels [n]`` int."""
    logp = jax.nn.log_softmax(a * jnp.asarray(scores, jnp.float32), axis=-1)
    return -jnp.mean(jnp.take_along_axis(logp, jnp.asarray(labels)[:, None], axis=-1))


@jax.jit
def fit_slope(scores, labels) -> jax.Array:
    """The slope ``a`` of ``softmax(a * scores)`` that maximises the likelihood of ``labels``.

    Args:
      scores: ``Float[Array, "n k"]`` class scores whose argmax is the decision.
      labels: ``Int[Array, "n"]`` the true classes.

    Returns:
      ``Float[Array, ""]`` in ``[A_MIN, A_MAX]``.
    """
    f = jnp.asarray(scores, jnp.float32)
    f_y = jnp.take_along_axis(f, jnp.asarray(labels)[:, None], axis=-1)[:, 0]

    def step(_, a):
        p = jax.nn.softmax(a * f, axis=-1)
        mean_f = jnp.sum(p * f, axis=-1)
        grad = jnp.mean(mean_f - f_y)
        hess = jnp.mean(jnp.sum(p * f * f, axis=-1) - mean_f ** 2)
        newton = a - grad / jnp.maximum(hess, 1e-12)
        # A flat or concave-looking step (float round-off) falls back to a bounded move.
        moved = jnp.where(hess > 1e-12, newton, jnp.where(grad < 0, 2.0 * a, 0.5 * a))
        return jnp.clip(moved, A_MIN, A_MAX)

    return jax.lax.fori_loop(0, _NEWTON_STEPS, step, jnp.float32(1.0))


def calibrated_proba(scores, a) -> jax.Array:
    """``softmax(a * scores)``: probabilities with the scores' argmax (``a > 0``)."""
    return jax.nn.softmax(jnp.asarray(a, jnp.float32) * jnp.asarray(scores, jnp.float32), axis=-1)
