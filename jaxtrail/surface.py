"""The accuracy/threshold surface over limited-view splits, in one jitted pass.

What is measured (docs/METHOD.md; SF-Cooper Figs. 5, 6, 7): the gated system
takes the fusion head's decision where the gate fuses (``psi < threshold``, strict,
or every sample at ``threshold >= 1``: ``jaxtrail.gate``) and the ground decision
elsewhere. Its accuracy is measured on growing test subsets: column ``k``
holds the basic test set plus the limited-view samples of locations ``0..k-1``
(SF-Cooper Fig. 5 adds the 15 limited-view test locations one by one).

How (the cost is ``O(N log N + B (N + T L))``, never ``T x N x L``): every sample
falls in one bin of (limited-view group, ground correct?, number of thresholds
<= psi). The bins are shared by every head and seed, so the samples are sorted
by bin once; per head, one cumulative sum of "fused decision is right" along that
order, read at the bin boundaries, gives every count for every threshold; a short
cumulative sum over the groups then gives the nested subsets. The gate-only counts
(how many samples, how many fused) are the bin boundaries themselves.

Besides the accuracy ``H`` the same pass gives, per threshold and subset, the
quantities of Theorem 1 (DL-Cooper section IV.D, SF-Cooper section 4.3): the fraction fused ``mu``, ``G``,
the gate's two error rates ``p_c`` and ``p_w`` (the papers' ``p``), the papers'
prediction of ``H`` and the exact two-rate decomposition. See ``Surface`` for the definitions.
"""

from __future__ import annotations

import math
from functools import partial
from typing import Any, Mapping, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from jaxtrail import contracts, labels, paper, theory
from jaxtrail.gate import gate_confidence

__all__ = [
    "Surface",
    "accuracy_surface",
    "analyze_predictions",
    "choose_threshold",
    "gated_surface",
    "theorem2_table",
    "limited_location_index",
]

_BATCH_AXIS = "batch"


class Surface(NamedTuple):
    """Every quantity of one surface pass. ``...`` = the leading axes of ``fused_pred``.

    Column ``k`` of the last axis is the subset "basic + limited-view locations
    ``0..k-1``"; axis ``T`` follows the thresholds in the order given. A ratio whose
    denominator is 0 (an empty subset) is 0; each field says which counts it divides.

    Attributes:
      thresholds: ``Float[Array, "T"]`` the thresholds, as given.
      n_samples: ``Int[Array, "L+1"]`` size of each subset.
      ground_accuracy: ``Float[Array, "L+1"]`` G, the ground classifier's accuracy.
      fusion_rate: ``Float[Array, "T L+1"]`` mu, fraction sent to fusion (Theorem 2).
      gate_error_rate: ``Float[Array, "T L+1"]`` the gate's mistakes counted once:
        (correct ground samples sent + wrong ones not sent) / n.
      correct_sent_rate: ``Float[Array, "T L+1"]`` p_c, correct ground samples sent to
        fusion / correct ground samples.
      wrong_kept_rate: ``Float[Array, "T L+1"]`` p_w, wrong ground samples not sent /
        wrong ground samples (the papers' definition of their p).
      min_fusion_accuracy: ``Float[Array, "T L+1"]`` Theorem 1's bound: H >= G iff
        F >= this, for the measured G and p = p_w.
      accuracy: ``Float[Array, "... T L+1"]`` H, measured accuracy of the gated system.
      fusion_accuracy: ``Float[Array, "... L+1"]`` F, the fusion head's accuracy on the
        whole subset (every sample fused: the theorem's F).
      fusion_accuracy_correct_sent: ``Float[Array, "... T L+1"]`` F_c, fusion accuracy
        on the correct ground samples sent to fusion (0 where none is sent).
      fusion_accuracy_wrong_sent: ``Float[Array, "... T L+1"]`` F_w, fusion accuracy on
        the wrong ground samples sent (0 where none is sent).
      theorem1_papers: ``Float[Array, "... T L+1"]`` H by the papers' Theorem 1 from
        G, p = p_w and F.
      theorem1_two_rate: ``Float[Array, "... T L+1"]`` the exact decomposition
        G (1 - p_c) + G p_c F_c + (1 - G)(1 - p_w) F_w; equals ``accuracy`` to rounding.
      max_false_positive_rate: ``Float[Array, "... L+1"]`` Theorem 1's bound: H >= G
        iff p <= this, for the measured G and F (the papers' p = p_w).
    """

    thresholds: jax.Array
    n_samples: jax.Array
    ground_accuracy: jax.Array
    fusion_rate: jax.Array
    gate_error_rate: jax.Array
    correct_sent_rate: jax.Array
    wrong_kept_rate: jax.Array
    min_fusion_accuracy: jax.Array
    accuracy: jax.Array
    fusion_accuracy: jax.Array
    fusion_accuracy_correct_sent: jax.Array
    fusion_accuracy_wrong_sent: jax.Array
    theorem1_papers: jax.Array
    theorem1_two_rate: jax.Array
    max_false_positive_rate: jax.Array


# Fields with the leading (head/seed) axes; the others describe the gate only.
_BATCHED_FIELDS = (
    "accuracy",
    "fusion_accuracy",
    "fusion_accuracy_correct_sent",
    "fusion_accuracy_wrong_sent",
    "theorem1_papers",
    "theorem1_two_rate",
    "max_false_positive_rate",
)


def limited_location_index(location, limited_view) -> tuple[np.ndarray, int]:
    """The ``limited_location`` argument of the surface for a test split.

    Args:
      location: ``Int[Array, "N"]`` location id of each sample (docs/CONTRACTS.md).
      limited_view: ``Bool[Array, "N"]`` True for a limited-view sample.

    Returns:
      ``(limited_location, n_locations)``: ``Int[Array, "N"]`` int32, -1 for a basic
      sample and otherwise the rank of the sample's location among the sorted distinct
      limited-view locations; and the number of those locations.

    Raises:
      ValueError: if the shapes differ or the dtypes are not integer / boolean.
    """
    location = np.asarray(location)
    limited_view = np.asarray(limited_view)
    if location.ndim != 1 or limited_view.shape != location.shape:
        raise ValueError(
            f"location and limited_view must be vectors of one length, got shapes "
            f"{location.shape} and {limited_view.shape}"
        )
    if not np.issubdtype(location.dtype, np.integer):
        raise ValueError(f"location must be integer ids, got dtype {location.dtype}")
    if limited_view.dtype != np.bool_:
        if not np.issubdtype(limited_view.dtype, np.integer) or np.any((limited_view != 0) & (limited_view != 1)):
            raise ValueError(f"limited_view must be boolean, got dtype {limited_view.dtype}")
        limited_view = limited_view.astype(bool)
    distinct = np.unique(location[limited_view])
    rank = np.searchsorted(distinct, location).astype(np.int32)
    return np.where(limited_view, rank, -1).astype(np.int32), int(distinct.size)


def _cumsum_groups(x: jax.Array) -> jax.Array:
    """Cumulative sum over the last (short) axis as one matmul: fast on XLA:CPU,
    where ``jnp.cumsum`` is several times slower. Exact for float32 counts < 2**24."""
    n = x.shape[-1]
    upper = jnp.triu(jnp.ones((n, n), x.dtype))  # upper[g, k] = 1 for g <= k
    return x @ upper


def _prefix_sum(x: jax.Array, axis: int) -> jax.Array:
    """Inclusive cumulative sum; the parallel scan beats ``jnp.cumsum`` on XLA:CPU."""
    return jax.lax.associative_scan(jnp.add, x, axis=axis)


def _ratio(numerator, denominator):
    """Float32 ``numerator / denominator`` and 0 where ``denominator == 0``."""
    numerator = numerator.astype(jnp.float32)
    denominator = denominator.astype(jnp.float32)
    zero = denominator == 0
    return jnp.where(zero, 0.0, numerator / jnp.where(zero, 1.0, denominator))


def _surface_fields(confidence, ground_pred, fused_pred, label, limited_location, thresholds, n_locations):
    """The pass itself (traced by the jitted wrappers below).

    Args: as ``gated_surface``, with ``fused_pred`` flattened to ``Int[Array, "B N"]``.
    """
    n = confidence.shape[0]
    n_thresholds = thresholds.shape[0]
    n_groups = n_locations + 1
    stride = n_thresholds + 1  # bins per (group, correct) segment: j in 0..T
    ground_correct = ground_pred == label
    fused_correct = fused_pred == label[None]
    group = limited_location + 1  # 0 = basic, k = limited-view location k-1

    # j = number of thresholds <= psi; with the thresholds sorted, a sample is fused at
    # the m-th threshold iff psi < t_m iff j <= m (jaxtrail.gate: strict below 1).
    # psi is clipped below 1 (gate.gate_confidence) so that a threshold >= 1 fuses all.
    threshold_order = jnp.argsort(thresholds)
    j = jnp.searchsorted(thresholds[threshold_order], gate_confidence(confidence), side="right").astype(jnp.int32)
    key = (2 * group + ground_correct.astype(jnp.int32)) * stride + j
    n_bins = 2 * n_groups * stride

    # Sort the samples by bin once. Packing (key, index) into one integer makes a plain
    # sort, which XLA:CPU does several times faster than an argsort.
    if n_bins * n < 2**31:
        order = jnp.sort(key * n + jnp.arange(n, dtype=jnp.int32)) % n
    else:
        order = jnp.argsort(key, stable=True)
    # below[b] = number of samples with key < b, for b in 0..n_bins.
    below = jnp.concatenate(
        [jnp.zeros((1,), jnp.int32), _prefix_sum(jnp.bincount(key, length=n_bins).astype(jnp.int32), axis=0)]
    )

    # Positions in the sorted order, per (group, correct) segment c = 0 (wrong), 1
    # (correct): its start, its end, and the end of its fused part at each threshold,
    # laid out [T, group] with the thresholds back in the caller's order.
    segment_start = (2 * jnp.arange(n_groups, dtype=jnp.int32)[:, None] + jnp.arange(2)[None]) * stride  # [G, 2]
    rank_of_threshold = jnp.argsort(threshold_order).astype(jnp.int32)  # inverse permutation
    start_index = below[segment_start]  # [G, 2]
    total_end_index = below[segment_start + stride]  # [G, 2]
    fused_end_index = [below[segment_start[None, :, c] + rank_of_threshold[:, None] + 1] for c in (0, 1)]  # [T, G]

    # Gate-only counts, cumulated over the groups: column k = groups 0..k.
    segment_size = _cumsum_groups((total_end_index - start_index).astype(jnp.float32).T)  # [2, G]
    n_wrong, n_correct = segment_size[0], segment_size[1]
    n_samples = n_wrong + n_correct
    wrong_sent, correct_sent = (
        _cumsum_groups((fused_end_index[c] - start_index[None, :, c]).astype(jnp.float32)) for c in (0, 1)
    )  # [T, G] each

    # Per head: one cumulative sum of "fused decision right" along the shared order,
    # read at the segment boundaries (float32 counts are exact below 2**24 samples).
    hits = jnp.concatenate(
        [
            jnp.zeros(fused_correct.shape[:1] + (1,), jnp.float32),
            _prefix_sum(fused_correct[:, order].astype(jnp.float32), axis=1),
        ],
        axis=1,
    )  # [B, N+1]
    hits_start = hits[:, start_index]  # [B, G, 2]
    wrong_sent_hits, correct_sent_hits = (
        _cumsum_groups(jnp.take(hits, fused_end_index[c], axis=1) - hits_start[:, None, :, c]) for c in (0, 1)
    )  # [B, T, G] each
    fusion_hits = _cumsum_groups((hits[:, total_end_index] - hits_start).sum(-1))  # [B, G]

    ground_accuracy = _ratio(n_correct, n_samples)
    fusion_rate = _ratio(correct_sent + wrong_sent, n_samples[None])
    correct_sent_rate = _ratio(correct_sent, n_correct[None])
    wrong_kept_rate = _ratio(n_wrong[None] - wrong_sent, n_wrong[None])
    gate_error_rate = _ratio(correct_sent + n_wrong[None] - wrong_sent, n_samples[None])
    accuracy = _ratio(
        (n_correct[None] - correct_sent)[None] + correct_sent_hits + wrong_sent_hits, n_samples[None, None]
    )
    fusion_accuracy = _ratio(fusion_hits, n_samples[None])
    fusion_accuracy_correct_sent = _ratio(correct_sent_hits, correct_sent[None])
    fusion_accuracy_wrong_sent = _ratio(wrong_sent_hits, wrong_sent[None])

    g_t = jnp.broadcast_to(ground_accuracy[None], fusion_rate.shape)  # [T, G]
    # Theorem 1 with the papers' one p = p_w for both gate errors, and the exact split.
    theorem1_papers = theory.theorem1_accuracy(g_t[None], wrong_kept_rate[None], fusion_accuracy[:, None])
    theorem1_two_rate = (
        g_t[None] * (1 - correct_sent_rate[None])
        + (g_t * correct_sent_rate)[None] * fusion_accuracy_correct_sent
        + ((1 - g_t) * (1 - wrong_kept_rate))[None] * fusion_accuracy_wrong_sent
    )
    return Surface(
        thresholds=thresholds,
        n_samples=n_samples.astype(jnp.int32),
        ground_accuracy=ground_accuracy,
        fusion_rate=fusion_rate,
        gate_error_rate=gate_error_rate,
        correct_sent_rate=correct_sent_rate,
        wrong_kept_rate=wrong_kept_rate,
        min_fusion_accuracy=theory.theorem1_min_fusion_accuracy(g_t, wrong_kept_rate),
        accuracy=accuracy,
        fusion_accuracy=fusion_accuracy,
        fusion_accuracy_correct_sent=fusion_accuracy_correct_sent,
        fusion_accuracy_wrong_sent=fusion_accuracy_wrong_sent,
        theorem1_papers=theorem1_papers,
        theorem1_two_rate=theorem1_two_rate,
        max_false_positive_rate=theory.theorem1_max_false_positive(ground_accuracy[None], fusion_accuracy),
    )


def _unflatten(result: Surface, lead: tuple[int, ...]) -> Surface:
    return result._replace(
        **{name: getattr(result, name).reshape(lead + getattr(result, name).shape[1:]) for name in _BATCHED_FIELDS}
    )


@partial(jax.jit, static_argnames=("n_locations", "lead"))
def _surface_pass(confidence, ground_pred, fused_pred, label, limited_location, thresholds, n_locations, lead):
    """Jitted full pass; ``fused_pred`` is ``[B, N]`` and ``lead`` the shape of B's axes."""
    result = _surface_fields(confidence, ground_pred, fused_pred, label, limited_location, thresholds, n_locations)
    return _unflatten(result, lead) if lead is not None else result


@partial(jax.jit, static_argnames=("n_locations", "lead"))
def _accuracy_pass(confidence, ground_pred, fused_pred, label, limited_location, thresholds, n_locations, lead):
    """Jitted accuracy only: XLA drops the work the other fields need."""
    accuracy = _surface_fields(
        confidence, ground_pred, fused_pred, label, limited_location, thresholds, n_locations
    ).accuracy
    return accuracy.reshape(lead + accuracy.shape[1:]) if lead is not None else accuracy


def _check_int_vector(name: str, value, n: int | None) -> np.ndarray:
    arr = np.asarray(value)
    if not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{name} must hold integer ids, got dtype {arr.dtype}")
    if arr.ndim != 1 or (n is not None and arr.shape[0] != n):
        raise ValueError(f"{name} must have shape [{n if n is not None else 'N'}], got {arr.shape}")
    return arr


def _validate(confidence, ground_pred, fused_pred, label, limited_location, thresholds, n_locations):
    """Checks concrete inputs; returns the NumPy arrays the pass needs."""
    if isinstance(n_locations, bool) or not isinstance(n_locations, (int, np.integer)) or n_locations < 0:
        raise ValueError(f"n_locations must be an int >= 0, got {n_locations!r}")
    confidence = np.asarray(confidence)
    if confidence.ndim != 1 or confidence.shape[0] == 0:
        raise ValueError(f"confidence must have shape [N] with N > 0, got {confidence.shape}")
    if not np.issubdtype(confidence.dtype, np.floating) or not np.all(np.isfinite(confidence)):
        raise ValueError(f"confidence must be finite floats, got dtype {confidence.dtype} (or a NaN/inf value)")
    n = confidence.shape[0]
    label = _check_int_vector("label", label, n)
    ground_pred = _check_int_vector("ground_pred", ground_pred, n)
    limited_location = _check_int_vector("limited_location", limited_location, n)
    bad = (limited_location < -1) | (limited_location >= n_locations)
    if np.any(bad):
        raise ValueError(
            f"limited_location must be -1 (basic) or 0..{n_locations - 1}, got {limited_location[bad][0]!r}"
        )
    fused_pred = np.asarray(fused_pred) if not isinstance(fused_pred, jax.Array) else fused_pred
    if not jnp.issubdtype(fused_pred.dtype, jnp.integer):
        raise ValueError(f"fused_pred must hold integer class ids, got dtype {fused_pred.dtype}")
    if fused_pred.ndim < 1 or fused_pred.shape[-1] != n:
        raise ValueError(f"fused_pred must have shape [..., {n}], got {fused_pred.shape}")
    thresholds = np.asarray(thresholds)
    if thresholds.ndim != 1 or thresholds.shape[0] == 0:
        raise ValueError(f"thresholds must be a non-empty vector [T], got shape {thresholds.shape}")
    if not np.issubdtype(thresholds.dtype, np.number) or np.any(np.isnan(thresholds)):
        raise ValueError("thresholds must be numbers without NaN")
    return confidence, ground_pred, fused_pred, label, limited_location, thresholds


def _mesh() -> Mesh:
    return Mesh(np.asarray(jax.devices()), (_BATCH_AXIS,))


def _prepare(confidence, ground_pred, fused_pred, label, limited_location, thresholds, n_locations, shard):
    """Validates, flattens the leading axes and (optionally) shards them over devices."""
    confidence, ground_pred, fused_pred, label, limited_location, thresholds = _validate(
        confidence, ground_pred, fused_pred, label, limited_location, thresholds, n_locations
    )
    n = confidence.shape[0]
    lead = tuple(int(d) for d in fused_pred.shape[:-1])
    batch = math.prod(lead)
    if isinstance(fused_pred, jax.Array):
        fused = fused_pred.astype(jnp.int32).reshape(batch, n)
    else:
        fused = jax.device_put(np.asarray(fused_pred, np.int32).reshape(batch, n))
    # One transfer for the shared vectors (each call to the device costs dispatch time).
    shared = jax.device_put(
        (
            np.asarray(confidence, np.float32),
            np.asarray(ground_pred, np.int32),
            np.asarray(label, np.int32),
            np.asarray(limited_location, np.int32),
            np.asarray(thresholds, np.float32),
        )
    )
    n_devices = jax.device_count()
    if shard is None:
        shard = n_devices > 1
    if shard and batch > 0:
        padded = -(-batch // n_devices) * n_devices
        # Pad with copies of the first row so every device gets the same share; the
        # padding is cut off after the pass.
        fused = jnp.concatenate([fused, jnp.broadcast_to(fused[:1], (padded - batch, n))], axis=0)
        mesh = _mesh()
        replicated = NamedSharding(mesh, PartitionSpec())
        shared = tuple(jax.device_put(a, replicated) for a in shared)
        fused = jax.device_put(fused, NamedSharding(mesh, PartitionSpec(_BATCH_AXIS, None)))
    else:
        shard = False
    confidence, ground_pred, label, limited_location, thresholds = shared
    args = (confidence, ground_pred, fused, label, limited_location, thresholds)
    return args, lead, batch, shard


def gated_surface(
    confidence,
    ground_pred,
    fused_pred,
    label,
    limited_location,
    thresholds,
    n_locations: int,
    *,
    shard: bool | None = None,
) -> Surface:
    """The accuracy surface and Theorem 1's quantities for every head and seed at once.

    Args:
      confidence: ``Float[Array, "N"]`` ground confidence psi (max ground softmax).
      ground_pred: ``Int[Array, "N"]`` ground classifier's decision.
      fused_pred: ``Int[Array, "... N"]`` fusion heads' decisions; the leading axes
        (heads, seeds, anything) are kept in every per-head output.
      label: ``Int[Array, "N"]`` true class.
      limited_location: ``Int[Array, "N"]`` -1 for a basic sample, 0..L-1 for the
        limited-view test location (see ``limited_location_index``).
      thresholds: ``Float[Array, "T"]`` gate thresholds, any order; fuse where
        ``psi < threshold`` (a tie is not fused).
      n_locations: L, a Python int (static: a new value compiles anew; new data of the
        same shapes does not).
      shard: split the leading axes over a 1-D mesh of all devices (``jax.sharding``).
        None: when more than one device exists. Results equal the unsharded ones.

    Returns:
      A ``Surface``; see its fields for shapes and definitions.

    Raises:
      ValueError: on a shape, dtype or value that does not fit, naming the argument.
    """
    args, lead, batch, sharded = _prepare(
        confidence, ground_pred, fused_pred, label, limited_location, thresholds, n_locations, shard
    )
    if not sharded:
        return _surface_pass(*args, n_locations=int(n_locations), lead=lead)
    result = _surface_pass(*args, n_locations=int(n_locations), lead=None)
    return _unflatten(result._replace(**{k: getattr(result, k)[:batch] for k in _BATCHED_FIELDS}), lead)


def accuracy_surface(
    confidence, ground_pred, fused_pred, label, limited_location, thresholds, n_locations: int, *, shard=None
) -> jax.Array:
    """Accuracy of the gated system over thresholds and limited-view subsets.

    Computes only what the accuracy needs (``gated_surface`` gives every field).

    Args: as ``gated_surface``.

    Returns:
      ``Float[Array, "... T L+1"]``: entry ``[..., i, k]`` is the accuracy at
      ``thresholds[i]`` on the basic set plus limited-view locations ``0..k-1``.
    """
    args, lead, batch, sharded = _prepare(
        confidence, ground_pred, fused_pred, label, limited_location, thresholds, n_locations, shard
    )
    if not sharded:
        return _accuracy_pass(*args, n_locations=int(n_locations), lead=lead)
    accuracy = _accuracy_pass(*args, n_locations=int(n_locations), lead=None)
    return accuracy[:batch].reshape(lead + accuracy.shape[1:])


# ---------------------------------------------------------------------------------
# The analysis of a fusion stage's predictions (``jaxtrail analyze``).

#: The gate thresholds of the surface and the candidates of the eq. 7 choice: 0.00, 0.01, ..., 1.00.
def threshold_grid(steps: int = 101) -> np.ndarray:
    """``steps`` evenly spaced thresholds from 0 to 1, rounded to 6 decimals (101: a step of 0.01)."""
    if int(steps) != steps or steps < 2:
        raise ValueError(f"threshold steps: must be an integer >= 2, got {steps!r}")
    return np.round(np.linspace(0.0, 1.0, int(steps)), 6)


#: The run's threshold grid: 0, 0.01, ..., 1.
DEFAULT_THRESHOLDS = threshold_grid(101)


def choose_threshold(split: Mapping[str, np.ndarray], split_name: str, thresholds=None, *,
                     smoothing: float = theory.EQ7_SMOOTHING) -> dict:
    """The run's gate threshold: :func:`jaxtrail.theory.eq7_choice` on every pair of a split.

    Args:
      split: arrays with ``ground_probs`` ``[n, 3]``, ``ground_confidence`` ``[n]``, ``label`` ``[n]``.
      split_name: recorded as ``"split"`` in the result.
      thresholds: candidate thresholds (``None``: :data:`DEFAULT_THRESHOLDS`).
      smoothing: eq. 7's smoothing (docs/METHOD.md, threshold choice).

    Returns:
      The JSON-ready choice (``threshold.json``).
    """
    thresholds = DEFAULT_THRESHOLDS if thresholds is None else np.asarray(thresholds, np.float64)
    correct = _first_argmax(np.asarray(split["ground_probs"])) == np.asarray(split["label"])
    choice = theory.eq7_choice(split["ground_confidence"], correct, thresholds, smoothing=smoothing)
    choice["split"] = split_name
    return choice

_REQUIRED_KEYS = ("label", "location", "limited_view", "ground_probs", "ground_confidence")


def _first_argmax(probs: np.ndarray) -> np.ndarray:
    return np.argmax(probs, axis=-1).astype(np.int32)


def _tolist(x) -> Any:
    """JSON-ready nested lists; non-finite floats become None (JSON has no inf)."""
    arr = np.asarray(x)
    if np.issubdtype(arr.dtype, np.floating):
        out = np.round(arr.astype(np.float64), 7).astype(object)
        out[~np.isfinite(arr)] = None
        return out.tolist()
    return arr.tolist()


def _fused_rows(arrays: Mapping[str, np.ndarray], prefix: str, combos: list[dict], where: str) -> dict:
    out = {}
    for combo in combos:
        key = f"{prefix}{combo['name']}"
        if key in arrays:
            out[combo["name"]] = np.asarray(arrays[key]).astype(np.int32)
    return out


def _binomial_se(p: float, n: float) -> float:
    return float(np.sqrt(max(p * (1 - p), 0.0) / n)) if n > 0 else float("nan")


def _theorem1_prediction(fusion_arrays, arrays, combos, threshold: float, limited_location) -> list[dict]:
    """Theorem 1 as a prediction: the gate's rates and the fusion accuracies on the
    fusion split (out-of-fold), with the ground accuracy G measured on the test split
    (the theorem gives H from G), predict H on the test split; against H measured there."""
    f_label = np.asarray(fusion_arrays["label"])
    f_conf = np.asarray(fusion_arrays["ground_confidence"], np.float32)
    f_ground_correct = _first_argmax(np.asarray(fusion_arrays["ground_probs"])) == f_label
    f_limited = np.asarray(fusion_arrays["limited_view"], bool)
    t_label = np.asarray(arrays["label"])
    t_conf = np.asarray(arrays["ground_confidence"], np.float32)
    t_ground_correct = _first_argmax(np.asarray(arrays["ground_probs"])) == t_label
    oof = _fused_rows(fusion_arrays, "oof__", combos, "fusion.npz")
    rows = []
    for combo in combos:
        if combo["name"] not in oof:
            continue
        for subset, f_mask, t_mask in (("basic", ~f_limited, limited_location < 0),
                                       ("all", np.ones_like(f_limited), np.ones_like(t_label, bool))):
            est = jax.device_get(theory.gate_rates(f_conf, f_ground_correct, oof[combo["name"]] == f_label,
                                                   threshold, f_mask))
            measured = jax.device_get(theory.gate_rates(t_conf, t_ground_correct, combo["pred"] == t_label[None],
                                                        threshold, t_mask))
            G = float(measured.G)
            predicted = float(theory.theorem1_two_rate(G, est.p_c, est.p_w, est.F_c, est.F_w))
            papers = float(theory.theorem1_accuracy(G, est.p_w, est.F))
            h = float(np.mean(measured.H))
            se_measured = _binomial_se(h, float(measured.n))
            se_predicted = _binomial_se(predicted, float(est.n))
            se = float(np.hypot(se_measured, se_predicted))
            rows.append({
                "combo": combo["name"], "subset": subset, "threshold": float(threshold),
                "n_fusion": int(est.n), "n_test": int(measured.n),
                "G": G, "G_fusion": float(est.G), "mu": float(est.mu), "p_c": float(est.p_c),
                "p_w": float(est.p_w),
                "F": float(est.F), "F_c": float(est.F_c), "F_w": float(est.F_w),
                "H_predicted": predicted, "H_papers": papers, "H_measured": h,
                "H_measured_seeds": _tolist(measured.H),
                "se_measured": se_measured, "se_predicted": se_predicted,
                "error": predicted - h, "z": (predicted - h) / se if se > 0 else None,
                "papers_error": papers - h,
            })
    return rows


def theorem2_table(l_g: float, l_f: float, mu: float, *, l_extra: float | None = None,
                   measured_s: float | None = None) -> dict:
    """Theorem 2 in the papers' terms beside the reuse decomposition, as a JSON dict.

    Args:
      l_g: ground classifier latency (s).
      l_f: latency per decision of the system that always fuses (s): the papers' l_f.
      mu: fraction of decisions fused.
      l_extra: the fusion path alone (aerial classifier, link, head), or None.
      measured_s: measured mean latency per decision of the gated run, or None.

    Returns:
      ``papers_s`` (l_g + mu l_f), ``bound`` (1 - l_g / l_f), ``condition_holds``
      (mu < bound), ``predicted_faster`` (papers_s < l_f), ``reuse_s`` (l_g + mu
      l_extra), the errors against ``measured_s``, ``measured_faster`` and
      ``follows`` (``"reuse"`` or ``"papers"``: the model nearer the measurement).
    """
    papers = float(theory.theorem2_latency(l_g, mu, l_f))
    bound = float(theory.theorem2_max_fusion_rate(l_g, l_f))
    out = {"l_g": float(l_g), "l_f": float(l_f), "mu": float(mu), "papers_s": papers, "bound": bound,
           "condition_holds": bool(mu < bound), "predicted_faster": bool(papers < l_f),
           "l_extra": None if l_extra is None else float(l_extra), "reuse_s": None, "measured_s": None,
           "papers_error_s": None, "reuse_error_s": None, "measured_faster": None, "follows": None,
           "double_counted_s": float(mu * l_g)}
    if l_extra is not None:
        out["reuse_s"] = float(theory.theorem2_reuse_latency(l_g, mu, l_extra))
    if measured_s is not None:
        out["measured_s"] = float(measured_s)
        out["measured_faster"] = bool(measured_s < l_f)
        out["papers_error_s"] = papers - float(measured_s)
        if out["reuse_s"] is not None:
            out["reuse_error_s"] = out["reuse_s"] - float(measured_s)
            out["follows"] = "reuse" if abs(out["reuse_error_s"]) <= abs(out["papers_error_s"]) else "papers"
    return out


def analyze_predictions(
    arrays: Mapping[str, np.ndarray],
    manifest: Mapping[str, Any] | None = None,
    *,
    thresholds: Sequence[float] | np.ndarray | None = None,
    fusion_arrays: Mapping[str, np.ndarray] | None = None,
    threshold_choice: Mapping[str, Any] | None = None,
    latency: Mapping[str, Any] | None = None,
) -> dict[str, dict]:
    """The surface, the theorem tables and the threshold of a fusion stage's output.

    One surface pass covers every combo and seed (their rows are stacked).

    Args:
      arrays: the arrays of ``PRED_DIR/test.npz`` (docs/CONTRACTS.md): ``pred__<name>``
        ``Int[Array, "S N"]``, ``label``, ``location``, ``limited_view``,
        ``ground_probs`` ``[N, 3]``, ``ground_confidence`` ``[N]``.
      manifest: ``PRED_DIR/manifest.json`` as a dict, or None (combos found from keys).
      thresholds: the gate thresholds of the surface; default 0.00, 0.01, ..., 1.00.
      fusion_arrays: ``PRED_DIR/fusion.npz`` (the heads' training split with each
        head's out-of-fold ``oof__<name>``), or None: no Theorem 1 prediction.
      threshold_choice: ``PRED_DIR/threshold.json`` (the run's eq. 7 threshold). None:
        chosen here by :func:`jaxtrail.theory.eq7_choice` on ``fusion_arrays``, or, if
        those are absent too, on the test split (marked ``"split": "test"``).
      latency: the latency stage's ``summary.json`` (``kinds``: per input kind ``l_g``,
        ``l_extra``, ``l_f`` = the measured always-fusing mean, ``mu``, ``gated_mean``),
        or None: Theorem 2 with the papers' l_g and l_f and this run's mu.

    Returns:
      ``{"surface": ..., "theorems": ..., "threshold": ...}``, each a JSON-ready dict
      (lists of numbers; infinities as None).

    Raises:
      ValueError: a missing key or a shape that does not fit, naming it.
    """
    for key in _REQUIRED_KEYS:
        if key not in arrays:
            raise ValueError(f"predictions: test.npz lacks the array {key!r}")
        if fusion_arrays is not None and key not in fusion_arrays:
            raise ValueError(f"predictions: fusion.npz lacks the array {key!r}")
    label = np.asarray(arrays["label"])
    n = label.shape[0] if label.ndim == 1 else -1
    ground_probs = np.asarray(arrays["ground_probs"])
    if ground_probs.shape != (n, 3):
        raise ValueError(f"predictions: ground_probs must have shape [{n}, 3], got {ground_probs.shape}")
    confidence = np.asarray(arrays["ground_confidence"], np.float32)
    if confidence.shape != (n,):
        raise ValueError(f"predictions: ground_confidence must have shape [{n}], got {confidence.shape}")
    labels.check_labels(label, where="predictions: test.npz 'label'")
    contracts.check_probabilities(ground_probs, "predictions: test.npz 'ground_probs'")
    if not np.all(np.isfinite(confidence)):
        raise ValueError("predictions: test.npz 'ground_confidence' holds NaN or inf")
    if fusion_arrays is not None:
        labels.check_labels(fusion_arrays["label"], where="predictions: fusion.npz 'label'")
        contracts.check_probabilities(fusion_arrays["ground_probs"], "predictions: fusion.npz 'ground_probs'")
    thresholds = DEFAULT_THRESHOLDS if thresholds is None else np.asarray(thresholds, np.float64)
    limited_location, n_locations = limited_location_index(arrays["location"], arrays["limited_view"])
    location_ids = np.unique(np.asarray(arrays["location"])[np.asarray(arrays["limited_view"], bool)])
    ground_pred = _first_argmax(ground_probs)
    combos = contracts.prediction_combos(arrays, manifest)
    rows = np.concatenate([c["pred"] for c in combos], axis=0).astype(np.int32)

    # The run's one threshold (DL-Cooper eq. 7), chosen on the heads' training split.
    if threshold_choice is None:
        threshold_choice = (choose_threshold(fusion_arrays, "fusion") if fusion_arrays is not None
                            else choose_threshold(arrays, "test"))
    chosen = float(threshold_choice["threshold"])
    # The surface always holds the chosen threshold and 1 (Table 3: every pair fused).
    thresholds = np.unique(np.concatenate([thresholds, [chosen, 1.0]]))

    surface = jax.device_get(
        gated_surface(confidence, ground_pred, rows, label, limited_location, thresholds, n_locations)
    )
    gate = {
        "n_samples": _tolist(surface.n_samples),
        "ground_accuracy": _tolist(surface.ground_accuracy),
        "fusion_rate": _tolist(surface.fusion_rate),
        "gate_error_rate": _tolist(surface.gate_error_rate),
        "correct_sent_rate": _tolist(surface.correct_sent_rate),
        "wrong_kept_rate": _tolist(surface.wrong_kept_rate),
        "min_fusion_accuracy": _tolist(surface.min_fusion_accuracy),
        "share_psi_one": {"basic": float(np.mean(confidence[limited_location < 0] >= 1.0)),
                          "all": float(np.mean(confidence >= 1.0))},
    }
    per_head = ("accuracy",) + _BATCHED_FIELDS[1:]
    surface_combos, theorem1_rows = [], []
    start = 0
    for combo in combos:
        stop = start + combo["pred"].shape[0]
        entry = {k: v for k, v in combo.items() if k != "pred"}
        entry["seeds"] = int(stop - start)
        for name in per_head:
            values = np.asarray(getattr(surface, name))[start:stop]
            entry[name] = _tolist(values)
        accuracy = np.asarray(surface.accuracy)[start:stop]
        entry["accuracy_mean"] = _tolist(accuracy.mean(0))
        entry["accuracy_std"] = _tolist(accuracy.std(0))
        surface_combos.append(entry)
        # Theorem 1 table, mean over seeds, on the basic set (k = 0) and on all (k = L).
        # p is the papers' p = p_w; the two-rate H is an identity on the same samples.
        for k in sorted({0, n_locations}):
            theorem1_rows.append(
                {
                    "combo": combo["name"],
                    "locations": int(k),
                    "threshold": _tolist(thresholds),
                    "G": float(surface.ground_accuracy[k]),
                    "mu": _tolist(surface.fusion_rate[:, k]),
                    "p": _tolist(surface.wrong_kept_rate[:, k]),
                    "p_c": _tolist(surface.correct_sent_rate[:, k]),
                    "p_w": _tolist(surface.wrong_kept_rate[:, k]),
                    "F": float(np.asarray(surface.fusion_accuracy)[start:stop, k].mean()),
                    "F_c": _tolist(np.asarray(surface.fusion_accuracy_correct_sent)[start:stop, :, k].mean(0)),
                    "F_w": _tolist(np.asarray(surface.fusion_accuracy_wrong_sent)[start:stop, :, k].mean(0)),
                    "H_measured": _tolist(accuracy[:, :, k].mean(0)),
                    "H_papers": _tolist(np.asarray(surface.theorem1_papers)[start:stop, :, k].mean(0)),
                    "H_two_rate": _tolist(np.asarray(surface.theorem1_two_rate)[start:stop, :, k].mean(0)),
                    "min_fusion_accuracy": _tolist(surface.min_fusion_accuracy[:, k]),
                    "max_false_positive_rate": float(
                        np.asarray(surface.max_false_positive_rate)[start:stop, k].mean()
                    ),
                }
            )
        start = stop

    i_chosen = int(np.flatnonzero(thresholds == chosen)[0])
    theorem2 = {"threshold": chosen, "rows": []}
    kinds = (latency or {}).get("kinds") or {}
    if kinds:
        theorem2["source"] = "measured"
        for kind, values in kinds.items():
            row = theorem2_table(values["l_g"], values["l_f"], values["mu"], l_extra=values.get("l_extra"),
                                 measured_s=values.get("gated_mean"))
            theorem2["rows"].append({"input": kind, **row})
    else:
        theorem2["source"] = "paper"
        mu = float(np.asarray(surface.fusion_rate)[i_chosen, n_locations])
        row = theorem2_table(paper.THEOREM2_EXAMPLE["ground_latency_s"], paper.THEOREM2_EXAMPLE["fusion_latency_s"],
                             mu)
        theorem2["rows"].append({"input": "paper", **row})

    prediction = []
    if fusion_arrays is not None:
        prediction = _theorem1_prediction(fusion_arrays, arrays, combos, chosen, limited_location)

    return {
        "surface": {
            "thresholds": _tolist(thresholds),
            "n_locations": int(n_locations),
            "location_ids": _tolist(location_ids),
            "columns": "k = basic set + limited-view locations 0..k-1",
            "gate_rule": "fuse where psi < threshold; a threshold of one or more fuses every pair",
            "gate": gate,
            "combos": surface_combos,
        },
        "theorems": {
            "theorem1": theorem1_rows,
            "theorem1_prediction": prediction,
            "theorem1_paper_check": {
                "G": paper.THEOREM1_EXAMPLE["G"],
                "F": paper.THEOREM1_EXAMPLE["F"],
                "max_false_positive_rate": float(theory.theorem1_max_false_positive(
                    paper.THEOREM1_EXAMPLE["G"], paper.THEOREM1_EXAMPLE["F"])),
            },
            "theorem2": theorem2,
        },
        "threshold": dict(threshold_choice),
    }
