"""The papers' two theorems and DL-Cooper's threshold choice, as array functions.

Notation (SPEC section 6; DL-Cooper section IV.C, SF-Cooper section 3.4):

* ``G`` ground accuracy (DL-Cooper writes ``M``), ``F`` fusion accuracy (``P``),
  ``p`` the gate's false-positive rate, ``mu`` the fraction of samples sent to fusion,
  ``l_g`` / ``l_f`` the latency of the ground classifier alone / of ground + aerial +
  fusion (DL-Cooper's ``lp``).
* Theorem 1: ``H = G (1 - p) + G p F + (1 - G)(1 - p) F`` and ``H >= G`` iff
  ``F >= G p / (G p + (1 - G)(1 - p))``.
* Theorem 2: ``l_s = l_g + mu l_f`` and ``l_s < l_f`` if ``mu < 1 - l_g / l_f``.
* DL-Cooper eq. 7: the threshold maximises
  ``f(t) = (1 - CL(t)) WL(t) / (CL(t) (1 - WL(t)))``.

Every function is elementwise over broadcast-compatible arrays (the same rank: the
suite runs with ``jax_numpy_rank_promotion="raise"``), jittable and vmappable.
Concrete (non-traced) inputs are range-checked and raise ``ValueError`` naming the
argument; traced inputs are not checked. Where a formula's denominator is 0 the
result is the value the limit or the theorem's statement gives, documented per
function, never NaN.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "select_threshold",
    "theorem1_accuracy",
    "theorem1_max_false_positive",
    "theorem1_min_fusion_accuracy",
    "theorem2_latency",
    "theorem2_max_fusion_rate",
]


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def _check_range(name: str, x, low: float | None, high: float | None) -> None:
    """Raises ``ValueError`` naming ``name`` if a concrete ``x`` leaves ``[low, high]``."""
    if not _is_concrete(x):
        return
    arr = np.asarray(x)
    if not np.issubdtype(arr.dtype, np.number) and arr.dtype != np.bool_:
        raise ValueError(f"{name} must be numeric, got dtype {arr.dtype}")
    arr = arr.astype(np.float64)
    if np.any(np.isnan(arr)):
        raise ValueError(f"{name} contains NaN")
    if low is not None and np.any(arr < low):
        raise ValueError(f"{name} must be >= {low}, got {arr.min()!r}")
    if high is not None and np.any(arr > high):
        raise ValueError(f"{name} must be <= {high}, got {arr.max()!r}")


def _as_float(x) -> jax.Array:
    x = jnp.asarray(x)
    return x if jnp.issubdtype(x.dtype, jnp.floating) else x.astype(jnp.float32)


def _safe_divide(numerator, denominator, where_zero):
    """``numerator / denominator``, and ``where_zero`` where ``denominator == 0``."""
    zero = denominator == 0
    return jnp.where(zero, where_zero, numerator / jnp.where(zero, 1, denominator))


def theorem1_accuracy(G, p, F):
    """Total accuracy of the gated system by Theorem 1 (DL-Cooper section IV.C).

    ``H = G (1 - p) + G p F + (1 - G)(1 - p) F``: correct ground decisions kept, plus
    correct ground samples wrongly sent to fusion and fixed there, plus wrong ground
    samples rightly sent and fixed. The paper uses one rate ``p`` for both gate errors.

    Args:
      G: ``Float[Array, "..."]`` ground accuracy in [0, 1].
      p: ``Float[Array, "..."]`` gate false-positive rate in [0, 1].
      F: ``Float[Array, "..."]`` fusion accuracy in [0, 1].

    Returns:
      ``Float[Array, "..."]`` H, the broadcast shape of the inputs.
    """
    for name, value in (("G", G), ("p", p), ("F", F)):
        _check_range(name, value, 0.0, 1.0)
    G, p, F = _as_float(G), _as_float(p), _as_float(F)
    return G * (1 - p) + G * p * F + (1 - G) * (1 - p) * F


def theorem1_min_fusion_accuracy(G, p):
    """The smallest fusion accuracy with ``H >= G`` (Theorem 1's bound).

    ``F_min = G p / (G p + (1 - G)(1 - p))``. The denominator is 0 only for
    ``(G, p) = (1, 0)`` or ``(0, 1)``; there ``H = G`` whatever ``F`` is, so the result
    is 0.

    Args:
      G: ``Float[Array, "..."]`` ground accuracy in [0, 1].
      p: ``Float[Array, "..."]`` gate false-positive rate in [0, 1].

    Returns:
      ``Float[Array, "..."]`` F_min in [0, 1].
    """
    _check_range("G", G, 0.0, 1.0)
    _check_range("p", p, 0.0, 1.0)
    G, p = _as_float(G), _as_float(p)
    return _safe_divide(G * p, G * p + (1 - G) * (1 - p), 0.0)


def theorem1_max_false_positive(G, F):
    """The largest gate false-positive rate with ``H >= G`` (Theorem 1 solved for p).

    ``H - G = F (G p + (1 - G)(1 - p)) - G p >= 0`` gives
    ``p <= F (1 - G) / (G (1 - F) + F (1 - G))``; the paper's G = 0.775, F = 0.952
    give 0.852. The denominator is 0 only for ``(G, F) = (1, 1)`` or ``(0, 0)``, where
    ``H = G`` for every ``p``, so the result is 1.

    Args:
      G: ``Float[Array, "..."]`` ground accuracy in [0, 1].
      F: ``Float[Array, "..."]`` fusion accuracy in [0, 1].

    Returns:
      ``Float[Array, "..."]`` p_max in [0, 1].
    """
    _check_range("G", G, 0.0, 1.0)
    _check_range("F", F, 0.0, 1.0)
    G, F = _as_float(G), _as_float(F)
    return _safe_divide(F * (1 - G), G * (1 - F) + F * (1 - G), 1.0)


def theorem2_latency(l_g, mu, l_f):
    """Mean latency per decision of the gated system (Theorem 2).

    ``l_s = l_g + mu l_f``: every decision runs the ground classifier; the fraction
    ``mu`` sent to fusion also pays the fusion path.

    Args:
      l_g: ``Float[Array, "..."]`` ground classifier latency (seconds), >= 0.
      mu: ``Float[Array, "..."]`` fraction of samples fused, in [0, 1].
      l_f: ``Float[Array, "..."]`` ground + aerial + fusion latency (seconds), >= 0.

    Returns:
      ``Float[Array, "..."]`` l_s in seconds.
    """
    _check_range("l_g", l_g, 0.0, None)
    _check_range("mu", mu, 0.0, 1.0)
    _check_range("l_f", l_f, 0.0, None)
    return _as_float(l_g) + _as_float(mu) * _as_float(l_f)


def theorem2_max_fusion_rate(l_g, l_f):
    """The fusion rate below which gating beats always fusing (Theorem 2).

    ``l_s < l_f`` iff ``mu < 1 - l_g / l_f``. The result is not clipped: a value
    <= 0 means no fusion rate helps. For ``l_f = 0`` no ``mu`` gives ``l_s < 0``, so
    the result is 0.

    Args:
      l_g: ``Float[Array, "..."]`` ground classifier latency (seconds), >= 0.
      l_f: ``Float[Array, "..."]`` fusion-path latency (seconds), >= 0.

    Returns:
      ``Float[Array, "..."]`` the bound on mu (strict).
    """
    _check_range("l_g", l_g, 0.0, None)
    _check_range("l_f", l_f, 0.0, None)
    l_g, l_f = _as_float(l_g), _as_float(l_f)
    return _safe_divide(l_f - l_g, l_f, 0.0)


def _count_below(values, include, thresholds):
    """Number of included ``values`` strictly below each threshold: ``[T]`` int32."""
    # Excluded values become +inf, which is never < t: one sort, one searchsorted.
    keyed = jnp.sort(jnp.where(include, values, jnp.inf))
    return jnp.searchsorted(keyed, thresholds, side="left").astype(jnp.int32)


@jax.jit
def _select_threshold(confidence, correct, thresholds, mask, smoothing=0.0):
    correct = correct & mask
    wrong = (~correct) & mask
    n_correct = jnp.sum(correct).astype(jnp.float32)
    n_wrong = jnp.sum(wrong).astype(jnp.float32)
    # SPEC section 4: CL(t) / WL(t) = fraction of correct / wrong ground samples whose
    # confidence is below t (strict, the gate's rule); 0 for an empty class.
    cl = _safe_divide(_count_below(confidence, correct, thresholds).astype(jnp.float32), n_correct, 0.0)
    wl = _safe_divide(_count_below(confidence, wrong, thresholds).astype(jnp.float32), n_wrong, 0.0)
    # With smoothing s > 0, each count gets +s (the Haldane-Anscombe correction of an odds
    # ratio): f = (n_c - c + s)(w + s) / ((c + s)(n_w - w + s)), always finite. s = 0 is
    # eq. 7 exactly, since (1 - CL) WL / (CL (1 - WL)) = (n_c - c) w / (c (n_w - w)).
    c = cl * n_correct
    w = wl * n_wrong
    numerator = jnp.where(smoothing > 0, (n_correct - c + smoothing) * (w + smoothing), (1 - cl) * wl)
    denominator = jnp.where(smoothing > 0, (c + smoothing) * (n_wrong - w + smoothing), cl * (1 - wl))
    # DL-Cooper eq. 7. A zero denominator with a positive numerator is a perfect split
    # on one side (no correct sample sent, or every wrong one sent): +inf. 0/0 means the
    # gate sends nothing or everything, which separates nothing: 0.
    f_curve = jnp.where(
        denominator > 0,
        numerator / jnp.where(denominator > 0, denominator, 1.0),
        jnp.where(numerator > 0, jnp.inf, 0.0),
    )
    # First index of the maximum (faster than argmax on CPU, same tie rule).
    index = jnp.min(jnp.where(f_curve == jnp.max(f_curve), jnp.arange(f_curve.shape[0]), f_curve.shape[0]))
    return thresholds[index], f_curve


def select_threshold(confidence, correct, thresholds, *, mask=None, smoothing: float = 0.0):
    """DL-Cooper's threshold choice (eq. 7): the ``t`` maximising ``f(t)``.

    ``f(t) = (1 - CL(t)) WL(t) / (CL(t) (1 - WL(t)))``, the odds that a wrong ground
    sample is sent to fusion over the odds that a correct one is, where CL(t) / WL(t)
    are the fractions of correctly / wrongly classified ground samples with confidence
    strictly below ``t`` (SPEC section 4). Where the denominator is 0, ``f`` is +inf if
    the numerator is positive and 0 otherwise. Ties go to the first threshold in the
    given order. Vmappable over any argument.

    Args:
      confidence: ``Float[Array, "n"]`` ground confidence psi (max softmax).
      correct: ``Bool[Array, "n"]`` whether the ground decision is right.
      thresholds: ``Float[Array, "t"]`` candidate thresholds (any order).
      mask: optional ``Bool[Array, "n"]``; False leaves a sample out (padding).
      smoothing: 0 (default) is eq. 7 exactly. As written, eq. 7 is +inf wherever no
        correct sample is sent (a low ``t`` that sends a single wrong sample) or every
        wrong one is, so its first maximum is often such a degenerate ``t``. ``s > 0``
        adds ``s`` to each of the four counts (Haldane-Anscombe; 0.5 is customary),
        which keeps ``f`` finite and ranks those thresholds by their evidence.

    Returns:
      ``(best_threshold, f_curve)``: a float32 scalar and ``Float[Array, "t"]``.
    """
    if smoothing < 0:
        raise ValueError(f"smoothing must be >= 0, got {smoothing}")
    confidence = jnp.asarray(confidence, jnp.float32)
    correct = jnp.asarray(correct)
    thresholds = jnp.asarray(thresholds, jnp.float32)
    if confidence.ndim < 1 or correct.shape != confidence.shape:
        raise ValueError(
            f"confidence and correct must have the same shape [n], got {confidence.shape} and {correct.shape}"
        )
    if thresholds.ndim != 1 or thresholds.shape[0] == 0:
        raise ValueError(f"thresholds must be a non-empty vector [t], got shape {thresholds.shape}")
    if mask is None:
        mask = jnp.ones(confidence.shape, bool)
    mask = jnp.asarray(mask, bool)
    if mask.shape != confidence.shape:
        raise ValueError(f"mask must have the shape of confidence {confidence.shape}, got {mask.shape}")
    _check_range("thresholds", thresholds, None, None)
    _check_range("confidence", confidence, None, None)
    if correct.dtype != jnp.bool_:
        correct = correct != 0
    if confidence.ndim > 1:
        batched = jax.vmap(lambda c, k, m: _select_threshold(c, k, thresholds, m, smoothing))
        flat = batched(
            confidence.reshape(-1, confidence.shape[-1]),
            correct.reshape(-1, confidence.shape[-1]),
            mask.reshape(-1, confidence.shape[-1]),
        )
        lead = confidence.shape[:-1]
        return flat[0].reshape(lead), flat[1].reshape(lead + thresholds.shape)
    return _select_threshold(confidence, correct, thresholds, mask, jnp.float32(smoothing))
