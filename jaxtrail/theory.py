"""The papers' two theorems and DL-Cooper's threshold choice, as array functions.

Notation (docs/METHOD.md; DL-Cooper section IV.D, SF-Cooper section 4.3):

* ``G`` ground accuracy (DL-Cooper writes ``M``), ``F`` fusion accuracy (``P``),
  ``mu`` the fraction of samples sent to fusion.
* The gate's two errors: ``p_c`` = correct ground samples sent to fusion / correct
  ground samples, ``p_w`` = wrong ground samples not sent / wrong ground samples.
  The papers define their single ``p`` as the rate of wrong ground decisions that
  are not sent to fusion, i.e. ``p = p_w``, and then use the same ``p`` for the
  correct samples that are sent.
* Theorem 1 (the papers): ``H = G (1 - p) + G p F + (1 - G)(1 - p) F`` and
  ``H >= G`` iff ``F >= G p / (G p + (1 - G)(1 - p))``. Kept apart, the two rates
  and the fusion accuracies on the two subsets sent give the exact
  ``H = G (1 - p_c) + G p_c F_c + (1 - G)(1 - p_w) F_w`` (:func:`theorem1_two_rate`).
* Theorem 2 (the papers): ``l_s = l_g + mu l_f`` and ``l_s < l_f`` iff
  ``mu < 1 - l_g / l_f``, where ``l_g`` is the ground classifier's latency and
  ``l_f`` the latency of the system that always fuses. A pipeline that reuses the
  ground output when it fuses costs ``l_g + l_extra`` per fused decision, where
  ``l_extra`` is the fusion path alone (aerial classifier, link, head); its mean is
  ``l_g + mu l_extra`` (:func:`theorem2_reuse_latency`), below always fusing
  (``l_g + l_extra``) for every ``mu < 1``.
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

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxtrail.gate import fuse_mask, gate_confidence

__all__ = [
    "EQ7_MIN_COUNT",
    "EQ7_SMOOTHING",
    "GateRates",
    "eq7_choice",
    "gate_rates",
    "select_threshold",
    "theorem1_accuracy",
    "theorem1_max_false_positive",
    "theorem1_min_fusion_accuracy",
    "theorem1_two_rate",
    "theorem2_latency",
    "theorem2_max_fusion_rate",
    "theorem2_reuse_latency",
]

#: Added to each of eq. 7's four counts by default (Haldane-Anscombe); see select_threshold.
EQ7_SMOOTHING = 0.5

#: The least number of decisions each of eq. 7's four counts (correct sent, correct kept, wrong
#: sent, wrong kept) needs at a candidate threshold, by default; 0 and 1 are the interior rule
#: ``0 < CL < 1``, ``0 < WL < 1`` (docs/METHOD.md, threshold choice). See select_threshold.
EQ7_MIN_COUNT = 5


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
    """Total accuracy of the gated system by Theorem 1 (DL-Cooper section IV.D, eq. 4; SF-Cooper eq. 3).

    ``H = G (1 - p) + G p F + (1 - G)(1 - p) F``: correct ground decisions kept, plus
    correct ground samples wrongly sent to fusion and fixed there, plus wrong ground
    samples rightly sent and fixed. The papers use one rate ``p`` for both gate
    errors and define it as ``p_w``, the rate of wrong ground decisions not sent.

    Args:
      G: ``Float[Array, "..."]`` ground accuracy in [0, 1].
      p: ``Float[Array, "..."]`` the gate's error rate in [0, 1] (the papers: ``p_w``).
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
      p: ``Float[Array, "..."]`` the gate's error rate in [0, 1] (the papers: ``p_w``).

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


def theorem1_two_rate(G, p_c, p_w, F_c, F_w):
    """Accuracy of the gated system with the gate's two errors kept apart (exact).

    ``H = G (1 - p_c) + G p_c F_c + (1 - G)(1 - p_w) F_w``: correct ground samples
    kept, correct ones sent and still right after fusion (``F_c`` = fusion accuracy
    on them), wrong ones sent and fixed (``F_w``). With the rates and accuracies of
    one set of samples this is an identity; with those of another set (the fusion
    split) it predicts H.

    Args:
      G: ``Float[Array, "..."]`` ground accuracy in [0, 1].
      p_c: ``Float[Array, "..."]`` correct ground samples sent / correct ones.
      p_w: ``Float[Array, "..."]`` wrong ground samples kept / wrong ones.
      F_c: ``Float[Array, "..."]`` fusion accuracy on the correct samples sent.
      F_w: ``Float[Array, "..."]`` fusion accuracy on the wrong samples sent.

    Returns:
      ``Float[Array, "..."]`` H.
    """
    for name, value in (("G", G), ("p_c", p_c), ("p_w", p_w), ("F_c", F_c), ("F_w", F_w)):
        _check_range(name, value, 0.0, 1.0)
    G, p_c, p_w, F_c, F_w = (_as_float(v) for v in (G, p_c, p_w, F_c, F_w))
    return G * (1 - p_c) + G * p_c * F_c + (1 - G) * (1 - p_w) * F_w


class GateRates(NamedTuple):
    """What Theorem 1 needs, measured on one set of samples (:func:`gate_rates`).

    Ratios with an empty denominator are 0. ``...`` = the leading axes of the fused
    predictions (heads, seeds).

    Attributes:
      n: ``Float[Array, ""]`` samples counted.
      G: ground accuracy.
      mu: fraction sent to fusion.
      p_c: correct ground samples sent / correct ground samples.
      p_w: wrong ground samples kept / wrong ground samples (the papers' ``p``).
      n_correct_sent: correct ground samples sent.
      n_wrong_sent: wrong ground samples sent.
      F: ``Float[Array, "..."]`` fusion accuracy on every sample (all fused).
      F_c: ``Float[Array, "..."]`` fusion accuracy on the correct samples sent.
      F_w: ``Float[Array, "..."]`` fusion accuracy on the wrong samples sent.
      H: ``Float[Array, "..."]`` accuracy of the gated system on these samples.
    """

    n: jax.Array
    G: jax.Array
    mu: jax.Array
    p_c: jax.Array
    p_w: jax.Array
    n_correct_sent: jax.Array
    n_wrong_sent: jax.Array
    F: jax.Array
    F_c: jax.Array
    F_w: jax.Array
    H: jax.Array


def gate_rates(confidence, ground_correct, fused_correct, threshold, mask=None) -> GateRates:
    """Theorem 1's rates and accuracies from predictions, at one threshold.

    Args:
      confidence: ``Float[Array, "n"]`` ground confidence psi.
      ground_correct: ``Bool[Array, "n"]`` whether the ground decision is right.
      fused_correct: ``Bool[Array, "... n"]`` whether the fusion head is right.
      threshold: a scalar; fused where :func:`jaxtrail.gate.fuse_mask`.
      mask: optional ``Bool[Array, "n"]``: only True samples count.

    Returns:
      A :class:`GateRates`; ``theorem1_two_rate(G, p_c, p_w, F_c, F_w)`` equals its
      ``H`` up to rounding.
    """
    confidence = jnp.asarray(confidence, jnp.float32)
    ground_correct = jnp.asarray(ground_correct, bool)
    fused_correct = jnp.asarray(fused_correct, bool)
    weight = jnp.ones(confidence.shape, jnp.float32) if mask is None else jnp.asarray(mask, jnp.float32)
    sent = fuse_mask(confidence, jnp.asarray(threshold, jnp.float32)).astype(jnp.float32) * weight
    right = ground_correct.astype(jnp.float32) * weight
    wrong = (~ground_correct).astype(jnp.float32) * weight
    lead = lambda x: jnp.broadcast_to(x, fused_correct.shape)  # noqa: E731 (rank promotion is explicit)
    fused_right = fused_correct.astype(jnp.float32) * lead(weight)
    n, n_right, n_wrong = jnp.sum(weight), jnp.sum(right), jnp.sum(wrong)
    right_sent, wrong_sent = jnp.sum(right * sent), jnp.sum(wrong * sent)
    hits_right_sent = jnp.sum(fused_right * lead(right * sent), axis=-1)
    hits_wrong_sent = jnp.sum(fused_right * lead(wrong * sent), axis=-1)
    H = (n_right - right_sent + hits_right_sent + hits_wrong_sent)
    return GateRates(
        n=n,
        G=_safe_divide(n_right, n, 0.0),
        mu=_safe_divide(right_sent + wrong_sent, n, 0.0),
        p_c=_safe_divide(right_sent, n_right, 0.0),
        p_w=_safe_divide(n_wrong - wrong_sent, n_wrong, 0.0),
        n_correct_sent=right_sent,
        n_wrong_sent=wrong_sent,
        F=_safe_divide(jnp.sum(fused_right, axis=-1), n, 0.0),
        F_c=_safe_divide(hits_right_sent, right_sent, 0.0),
        F_w=_safe_divide(hits_wrong_sent, wrong_sent, 0.0),
        H=_safe_divide(H, n, 0.0),
    )


def theorem2_latency(l_g, mu, l_f):
    """Mean latency per decision of the gated system, Theorem 2 as the papers state it.

    ``l_s = l_g + mu l_f``: every decision runs the ground classifier; the fraction
    ``mu`` sent to fusion also pays ``l_f``, the latency of the system that always
    fuses. A pipeline that reuses the ground output when it fuses pays less: see
    :func:`theorem2_reuse_latency`.

    Args:
      l_g: ``Float[Array, "..."]`` ground classifier latency (seconds), >= 0.
      mu: ``Float[Array, "..."]`` fraction of samples fused, in [0, 1].
      l_f: ``Float[Array, "..."]`` latency per decision of the always-fusing system
        (seconds), >= 0.

    Returns:
      ``Float[Array, "..."]`` l_s in seconds.
    """
    return _ground_plus_fused(l_g, mu, l_f, "l_f")


def _ground_plus_fused(l_g, mu, path, path_name: str):
    """``l_g + mu path``, range-checked; ``path_name`` names ``path`` in errors."""
    _check_range("l_g", l_g, 0.0, None)
    _check_range("mu", mu, 0.0, 1.0)
    _check_range(path_name, path, 0.0, None)
    return _as_float(l_g) + _as_float(mu) * _as_float(path)


def theorem2_reuse_latency(l_g, mu, l_extra):
    """Mean latency per decision when a fused decision reuses the ground output.

    ``l_s = l_g + mu l_extra`` with ``l_extra`` the fusion path alone (aerial
    classifier, link, head): a fused decision costs ``l_g + l_extra``, the same as
    a decision of the always-fusing system, so the gate is faster than always fusing
    for every ``mu < 1`` (if ``l_extra > 0``). Against the papers' Theorem 2 with
    ``l_f = l_g + l_extra`` this is smaller by ``mu l_g``.

    Args:
      l_g: ``Float[Array, "..."]`` ground classifier latency (seconds), >= 0.
      mu: ``Float[Array, "..."]`` fraction of samples fused, in [0, 1].
      l_extra: ``Float[Array, "..."]`` fusion path latency (seconds), >= 0.

    Returns:
      ``Float[Array, "..."]`` l_s in seconds.
    """
    return _ground_plus_fused(l_g, mu, l_extra, "l_extra")


def theorem2_max_fusion_rate(l_g, l_f):
    """The fusion rate below which gating beats always fusing (Theorem 2, the papers).

    ``l_s < l_f`` iff ``mu < 1 - l_g / l_f``, with ``l_f`` the latency of the system
    that always fuses. The result is not clipped: a value <= 0 means no fusion rate
    helps. For ``l_f = 0`` no ``mu`` gives ``l_s < 0``, so the result is 0.

    Args:
      l_g: ``Float[Array, "..."]`` ground classifier latency (seconds), >= 0.
      l_f: ``Float[Array, "..."]`` always-fusing latency (seconds), >= 0.

    Returns:
      ``Float[Array, "..."]`` the bound on mu (strict).
    """
    _check_range("l_g", l_g, 0.0, None)
    _check_range("l_f", l_f, 0.0, None)
    l_g, l_f = _as_float(l_g), _as_float(l_f)
    return _safe_divide(l_f - l_g, l_f, 0.0)


def _count_below(values, include, thresholds):
    """Number of included ``values`` the gate sends at each threshold: ``[T]`` int32.

    ``values < t`` on :func:`jaxtrail.gate.gate_confidence`, i.e. ``psi < t`` or
    ``t >= 1``, the gate's rule.
    """
    # Excluded values become +inf, which is never < t: one sort, one searchsorted.
    keyed = jnp.sort(jnp.where(include, gate_confidence(values), jnp.inf))
    return jnp.searchsorted(keyed, thresholds, side="left").astype(jnp.int32)


def _first_max(values):
    """First index of the maximum (faster than argmax on CPU, same tie rule)."""
    return jnp.min(jnp.where(values == jnp.max(values), jnp.arange(values.shape[0]), values.shape[0]))


def _eq7_counts(confidence, correct, thresholds, mask):
    """``(c, w, n_correct, n_wrong)``: correct / wrong samples sent at each threshold ``[T]``
    (float32; ``psi < t``, strict, everything at ``t >= 1``) and the two totals."""
    correct = correct & mask
    wrong = (~correct) & mask
    n_correct = jnp.sum(correct).astype(jnp.float32)
    n_wrong = jnp.sum(wrong).astype(jnp.float32)
    c = _count_below(confidence, correct, thresholds).astype(jnp.float32)
    w = _count_below(confidence, wrong, thresholds).astype(jnp.float32)
    return c, w, n_correct, n_wrong


@jax.jit
def _eq7(confidence, correct, thresholds, mask, smoothing, min_count):
    """``(f_curve, CL, WL, interior, supported, c, w)`` over the thresholds, each ``[T]``.

    ``interior``: ``0 < c < n_c`` and ``0 < w < n_w``; ``supported``: each of the four
    counts ``c``, ``n_c - c``, ``w``, ``n_w - w`` is at least ``max(min_count, 1)``
    (so ``min_count`` 0 or 1 gives ``interior``).
    """
    c, w, n_correct, n_wrong = _eq7_counts(confidence, correct, thresholds, mask)
    # CL(t) / WL(t) = fraction of correct / wrong ground samples the gate sends at t
    # (psi < t, strict); 0 for an empty class.
    cl = _safe_divide(c, n_correct, 0.0)
    wl = _safe_divide(w, n_wrong, 0.0)
    # With smoothing s > 0, each count gets +s (the Haldane-Anscombe correction of an odds
    # ratio): f = (n_c - c + s)(w + s) / ((c + s)(n_w - w + s)), always finite. s = 0 is
    # eq. 7 exactly, since (1 - CL) WL / (CL (1 - WL)) = (n_c - c) w / (c (n_w - w)).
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
    # Where the gate sends some but not all of each kind, f is finite as written.
    interior = (c > 0) & (c < n_correct) & (w > 0) & (w < n_wrong)
    # Where each of the four counts holds at least k decisions (k = 1: interior).
    k = jnp.maximum(min_count, 1).astype(jnp.float32)
    supported = (c >= k) & (n_correct - c >= k) & (w >= k) & (n_wrong - w >= k)
    return f_curve, cl, wl, interior, supported, c, w


def _candidates(interior, supported):
    """The thresholds eq. 7 chooses among: ``supported`` ones, else ``interior`` ones, else all."""
    return jnp.where(jnp.any(supported), supported, jnp.where(jnp.any(interior), interior, jnp.ones_like(interior)))


def _choose(f_curve, candidates):
    """The first maximum of ``f`` among the candidate thresholds."""
    return _first_max(jnp.where(candidates, f_curve, -jnp.inf))


@jax.jit
def _select_threshold(confidence, correct, thresholds, mask, smoothing, interior_only, min_count):
    f_curve, _, _, interior, supported, _, _ = _eq7(confidence, correct, thresholds, mask, smoothing, min_count)
    candidates = jnp.where(interior_only, _candidates(interior, supported), jnp.ones_like(interior))
    return thresholds[_choose(f_curve, candidates)], f_curve


def _eq7_arguments(confidence, correct, thresholds, mask, smoothing):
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
    return confidence, correct, thresholds, mask


def _check_min_count(min_count) -> int:
    if isinstance(min_count, bool) or int(min_count) != min_count or min_count < 0:
        raise ValueError(f"min_count must be an integer >= 0, got {min_count!r}")
    return int(min_count)


def select_threshold(confidence, correct, thresholds, *, mask=None, smoothing: float = EQ7_SMOOTHING,
                     interior_only: bool = True, min_count: int = EQ7_MIN_COUNT):
    """DL-Cooper's threshold choice (eq. 7): the ``t`` maximising ``f(t)``.

    ``f(t) = (1 - CL(t)) WL(t) / (CL(t) (1 - WL(t)))``, the odds that a wrong ground
    sample is sent to fusion over the odds that a correct one is, where CL(t) / WL(t)
    are the fractions of correctly / wrongly classified ground samples the gate sends
    at ``t`` (``psi < t``; every sample at ``t >= 1``). Where the denominator is 0,
    ``f`` is +inf if the numerator is positive and 0 otherwise. Ties go to the first
    threshold in the given order. Vmappable over any argument. The pipeline calls it
    with these defaults, on the fusion split (:func:`eq7_choice`).

    Args:
      confidence: ``Float[Array, "n"]`` ground confidence psi (max softmax).
      correct: ``Bool[Array, "n"]`` whether the ground decision is right.
      thresholds: ``Float[Array, "t"]`` candidate thresholds (any order).
      mask: optional ``Bool[Array, "n"]``; False leaves a sample out (padding).
      smoothing: ``s`` added to each of the four counts (Haldane-Anscombe; default
        0.5), which ranks thresholds by their evidence instead of letting a single
        sample decide; 0 is eq. 7 exactly.
      interior_only: choose only among thresholds where the gate's step is supported
        (default): each of the four counts (correct sent ``c``, correct kept
        ``n_c - c``, wrong sent ``w``, wrong kept ``n_w - w``) holds at least
        ``max(min_count, 1)`` decisions. If none qualifies, among the interior
        thresholds (``0 < CL < 1`` and ``0 < WL < 1``, where eq. 7 is finite as
        written); if none of those either, every threshold is a candidate. False:
        every threshold is a candidate.
      min_count: the least count above (docs/METHOD.md, threshold choice); 0 and 1
        are the interior rule alone, under which the one wrong decision with the
        highest psi can set the threshold.

    Returns:
      ``(best_threshold, f_curve)``: a float32 scalar and ``Float[Array, "t"]``.
    """
    confidence, correct, thresholds, mask = _eq7_arguments(confidence, correct, thresholds, mask, smoothing)
    args = (jnp.float32(smoothing), jnp.asarray(bool(interior_only)), jnp.int32(_check_min_count(min_count)))
    if confidence.ndim > 1:
        batched = jax.vmap(lambda c, k, m: _select_threshold(c, k, thresholds, m, *args))
        flat = batched(
            confidence.reshape(-1, confidence.shape[-1]),
            correct.reshape(-1, confidence.shape[-1]),
            mask.reshape(-1, confidence.shape[-1]),
        )
        lead = confidence.shape[:-1]
        return flat[0].reshape(lead), flat[1].reshape(lead + thresholds.shape)
    return _select_threshold(confidence, correct, thresholds, mask, *args)


def _json_floats(x) -> list:
    """A JSON-ready list: floats rounded to 7 digits, infinities as None."""
    arr = np.asarray(x, np.float64)
    return [None if not np.isfinite(v) else round(float(v), 7) for v in arr]


def _neighbours(grid: np.ndarray, sent: np.ndarray, wrong_sent: np.ndarray, index: int) -> dict:
    """The decisions between ``grid[index]`` and the grid values on either side of it.

    ``previous``: the decisions the chosen threshold sends and the next smaller grid value
    keeps (``t_prev <= psi < t``); ``next``: those it keeps and the next larger one sends
    (``t <= psi < t_next``, or every kept decision when ``t_next >= 1``). Each is
    ``{"threshold", "n_decisions", "n_wrong"}``, or None at an end of the grid.
    """
    t = grid[index]
    out = {}
    for side, others in (("previous", np.flatnonzero(grid < t)), ("next", np.flatnonzero(grid > t))):
        if others.size == 0:
            out[side] = None
            continue
        j = int(others[np.argmax(grid[others])] if side == "previous" else others[np.argmin(grid[others])])
        out[side] = {"threshold": round(float(grid[j]), 7), "n_decisions": int(abs(sent[j] - sent[index])),
                     "n_wrong": int(abs(wrong_sent[j] - wrong_sent[index]))}
    return out


def _edge(grid: np.ndarray, candidates: np.ndarray, index: int) -> str | None:
    """``"upper"`` / ``"lower"`` where ``grid[index]`` is the largest / smallest candidate
    threshold (the bound the candidate rule draws, not an interior maximum of f, then sets
    the choice), else None."""
    values = grid[candidates]
    if values.size > 1 and grid[index] == values.max():
        return "upper"
    if values.size > 1 and grid[index] == values.min():
        return "lower"
    return None


def eq7_choice(confidence, correct, thresholds, *, mask=None, smoothing: float = EQ7_SMOOTHING,
               min_count: int = EQ7_MIN_COUNT) -> dict:
    """Eq. 7 both ways, exact and smoothed, among the thresholds with enough support.

    The one threshold choice of a run: the pipeline calls this once, on the fusion
    split, and uses ``threshold`` (the smoothed choice) everywhere. Candidates are as in
    :func:`select_threshold` (``interior_only=True``): each of the four counts at least
    ``max(min_count, 1)``, else the interior thresholds, else all; ``min_count`` 0 or 1
    is the interior rule alone, reported beside the choice as ``threshold_interior``.

    Args:
      confidence, correct, thresholds, mask: as :func:`select_threshold` (one set).
      smoothing: the smoothing of the choice that is used (> 0).
      min_count: the least count of each of eq. 7's four counts at a candidate (>= 0).

    Returns:
      A JSON-ready dict: ``threshold`` (used: the smoothed choice), ``threshold_exact``
      (eq. 7 as written, same candidates), ``threshold_interior`` (the smoothed choice
      under the interior rule alone, ``min_count`` 1), ``smoothing``, ``min_count``,
      ``candidates`` (bool list), ``n_candidates``, ``candidate_rule`` (``"min_count"``,
      or the fallback used: ``"interior"``, ``"all"``), ``thresholds``, ``f`` and
      ``f_exact`` (the two curves; infinities as None), ``CL``, ``WL``, ``correct_sent``
      and ``wrong_sent`` (counts per threshold), ``interior`` (bool list),
      ``n_interior``, ``n_correct``, ``n_wrong``, ``wrong_kept`` / ``wrong_sent_at_choice``
      (at the threshold used), ``edge`` (``"upper"`` / ``"lower"`` where the threshold used is
      the largest / smallest candidate, else None), ``note`` (says so, and says where the threshold
      keeps at most one wrong decision; else None), ``neighbours`` (the decisions between the threshold used
      and the grid values either side, :func:`_neighbours`) and ``share_psi_one`` (the
      fraction of samples with ``psi >= 1``, which only ``t >= 1`` sends).
    """
    if not smoothing > 0:
        raise ValueError(f"smoothing must be > 0 for the choice that is used, got {smoothing}")
    min_count = _check_min_count(min_count)
    confidence, correct, thresholds, mask = _eq7_arguments(confidence, correct, thresholds, mask, smoothing)
    if confidence.ndim != 1:
        raise ValueError(f"eq7_choice: confidence must be a vector [n], got shape {confidence.shape}")
    f_smooth, cl, wl, interior, supported, c, w = _eq7(confidence, correct, thresholds, mask, jnp.float32(smoothing),
                                                       jnp.int32(min_count))
    f_exact = _eq7(confidence, correct, thresholds, mask, jnp.float32(0.0), jnp.int32(min_count))[0]
    candidates = _candidates(interior, supported)
    used, exact = int(_choose(f_smooth, candidates)), int(_choose(f_exact, candidates))
    old = int(_choose(f_smooth, _candidates(interior, interior)))
    grid = np.asarray(thresholds, np.float64)
    correct_in = np.asarray(correct & mask)
    n_wrong = int(np.asarray(mask).sum() - correct_in.sum())
    c, w = np.asarray(c, np.int64), np.asarray(w, np.int64)
    rule = "min_count" if np.any(np.asarray(supported)) else "interior" if np.any(np.asarray(interior)) else "all"
    k = max(min_count, 1)
    edge, kept = _edge(grid, np.asarray(candidates), used), n_wrong - int(w[used])
    notes = []
    if edge is not None:
        notes.append(f"the {'largest' if edge == 'upper' else 'smallest'} candidate: the candidate rule "
                     f"({rule}, least count {k}), not a maximum of f inside the candidates, sets the threshold")
    if kept <= 1 < n_wrong:
        notes.append(f"it keeps {kept} wrong decision(s): one decision sets the threshold")
    return {
        "threshold": round(float(grid[used]), 7),
        "threshold_exact": round(float(grid[exact]), 7),
        "threshold_interior": round(float(grid[old]), 7),
        "used": "smoothed",
        "smoothing": float(smoothing),
        "min_count": min_count,
        "rule": f"f(t) = (1-CL)WL / (CL(1-WL)) over the thresholds where each of the four counts (correct sent, "
                f"correct kept, wrong sent, wrong kept) is at least {k} (if none: 0 < CL < 1 and 0 < WL < 1; if none: "
                "all); the smoothed curve adds `smoothing` to each count (Haldane-Anscombe); the first maximum is "
                "chosen",
        "candidate_rule": rule,
        "candidates": [bool(v) for v in np.asarray(candidates)],
        "n_candidates": int(np.sum(np.asarray(candidates))),
        "thresholds": _json_floats(grid),
        "f": _json_floats(f_smooth),
        "f_exact": _json_floats(f_exact),
        "CL": _json_floats(cl),
        "WL": _json_floats(wl),
        "correct_sent": c.tolist(),
        "wrong_sent": w.tolist(),
        "interior": [bool(v) for v in np.asarray(interior)],
        "n_interior": int(np.sum(np.asarray(interior))),
        "share_psi_one": float(np.mean(np.asarray(confidence)[np.asarray(mask)] >= 1.0)) if np.any(mask) else 0.0,
        "n_correct": int(correct_in.sum()),
        "n_wrong": n_wrong,
        "edge": edge,
        "note": "; ".join(notes) or None,
        "wrong_sent_at_choice": int(w[used]),
        "wrong_kept": kept,
        "neighbours": _neighbours(grid, c + w, w, used),
    }
