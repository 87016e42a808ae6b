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
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from jaxtrail import theory
from jaxtrail.gate import gate_confidence

__all__ = [
    "Surface",
    "accuracy_surface",
    "gated_surface",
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


def _check_shapes(confidence, ground_pred, fused_pred, label, limited_location, thresholds, n_locations) -> int:
    """The checks that need no values (``n_locations``, shapes, dtypes), for host arrays and
    traced ones alike; ``thresholds`` already at least 1-D. Returns N."""
    if isinstance(n_locations, bool) or not isinstance(n_locations, (int, np.integer)) or n_locations < 0:
        raise ValueError(f"n_locations must be a Python int >= 0 (static under jit), got {n_locations!r}")
    if confidence.ndim != 1 or confidence.shape[0] == 0:
        raise ValueError(f"confidence must have shape [N] with N > 0, got {confidence.shape}")
    if not jnp.issubdtype(confidence.dtype, jnp.floating):
        raise ValueError(f"confidence must be floats, got dtype {confidence.dtype}")
    n = confidence.shape[0]
    for name, value in (("label", label), ("ground_pred", ground_pred), ("limited_location", limited_location)):
        if not jnp.issubdtype(value.dtype, jnp.integer):
            raise ValueError(f"{name} must hold integer ids, got dtype {value.dtype}")
        if value.shape != (n,):
            raise ValueError(f"{name} must have shape [{n}], got {value.shape}")
    if not jnp.issubdtype(fused_pred.dtype, jnp.integer):
        raise ValueError(f"fused_pred must hold integer class ids, got dtype {fused_pred.dtype}")
    if fused_pred.ndim < 1 or fused_pred.shape[-1] != n:
        raise ValueError(f"fused_pred must have shape [..., {n}], got {fused_pred.shape}")
    if thresholds.ndim != 1 or thresholds.shape[0] == 0:
        raise ValueError(f"thresholds must be a non-empty vector [T], got shape {thresholds.shape}")
    if not jnp.issubdtype(thresholds.dtype, jnp.number):
        raise ValueError(f"thresholds must be numbers, got dtype {thresholds.dtype}")
    return n


def _validate(confidence, ground_pred, fused_pred, label, limited_location, thresholds, n_locations):
    """Checks concrete inputs (:func:`_check_shapes`, then their values); returns the NumPy
    arrays the pass needs (``fused_pred`` a JAX array stays one)."""
    confidence, ground_pred, label, limited_location = (
        np.asarray(v) for v in (confidence, ground_pred, label, limited_location))
    fused_pred = np.asarray(fused_pred) if not isinstance(fused_pred, jax.Array) else fused_pred
    thresholds = np.atleast_1d(np.asarray(thresholds))  # a scalar is one threshold
    _check_shapes(confidence, ground_pred, fused_pred, label, limited_location, thresholds, n_locations)
    if not np.all(np.isfinite(confidence)):
        raise ValueError("confidence must be finite floats, got a NaN/inf value")
    if np.any(limited_location < -1):
        raise ValueError(f"limited_location must be -1 (basic) or a location 0..L-1, got "
                         f"{limited_location[limited_location < -1][0]!r}")
    if limited_location.size and limited_location.max() >= n_locations:
        raise ValueError(f"n_locations ({n_locations}) must exceed the largest limited_location "
                         f"({limited_location.max()}); limited_location_index returns both")
    if np.any(np.isnan(thresholds)):
        raise ValueError("thresholds must be numbers without NaN")
    return confidence, ground_pred, fused_pred, label, limited_location, thresholds


def _is_traced(*values) -> bool:
    return any(isinstance(v, jax.core.Tracer) for v in jax.tree.leaves(values))


def _traced_args(confidence, ground_pred, fused_pred, label, limited_location, thresholds, n_locations):
    """Under the caller's ``jit``/``vmap``: :func:`_check_shapes` (values cannot be checked),
    then the pass's arguments as traced arrays and the leading axes of ``fused_pred``."""
    confidence, ground_pred, fused_pred, label, limited_location = (
        jnp.asarray(v) for v in (confidence, ground_pred, fused_pred, label, limited_location))
    thresholds = jnp.atleast_1d(jnp.asarray(thresholds))
    n = _check_shapes(confidence, ground_pred, fused_pred, label, limited_location, thresholds, n_locations)
    lead = tuple(int(d) for d in fused_pred.shape[:-1])
    fused = fused_pred.astype(jnp.int32).reshape(math.prod(lead), n)
    int32 = lambda v: v.astype(jnp.int32)  # noqa: E731
    return (confidence.astype(jnp.float32), int32(ground_pred), fused, int32(label), int32(limited_location),
            thresholds.astype(jnp.float32)), lead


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

    Inside the caller's ``jit`` or ``vmap`` (any argument traced) it is the pure pass,
    traced into the caller's program: shapes and dtypes are checked, values (NaN, a
    ``limited_location`` of ``L`` or more) cannot be and are not, and ``shard`` is the
    caller's business (its own shardings apply). ``n_locations`` stays a Python int.

    Returns:
      A ``Surface``; see its fields for shapes and definitions.

    Raises:
      ValueError: on a shape, dtype or value that does not fit, naming the argument.
    """
    if _is_traced(confidence, ground_pred, fused_pred, label, limited_location, thresholds):
        args, lead = _traced_args(confidence, ground_pred, fused_pred, label, limited_location, thresholds,
                                  n_locations)
        return _unflatten(_surface_fields(*args, n_locations=int(n_locations)), lead)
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

    Computes only what the accuracy needs (``gated_surface`` gives every field). Inside the
    caller's ``jit`` or ``vmap`` it traces into the caller's program, as ``gated_surface``.

    Args: as ``gated_surface``.

    Returns:
      ``Float[Array, "... T L+1"]``: entry ``[..., i, k]`` is the accuracy at
      ``thresholds[i]`` on the basic set plus limited-view locations ``0..k-1``.
    """
    if _is_traced(confidence, ground_pred, fused_pred, label, limited_location, thresholds):
        args, lead = _traced_args(confidence, ground_pred, fused_pred, label, limited_location, thresholds,
                                  n_locations)
        accuracy = _surface_fields(*args, n_locations=int(n_locations)).accuracy
        return accuracy.reshape(lead + accuracy.shape[1:])
    args, lead, batch, sharded = _prepare(
        confidence, ground_pred, fused_pred, label, limited_location, thresholds, n_locations, shard
    )
    if not sharded:
        return _accuracy_pass(*args, n_locations=int(n_locations), lead=lead)
    accuracy = _accuracy_pass(*args, n_locations=int(n_locations), lead=None)
    return accuracy[:batch].reshape(lead + accuracy.shape[1:])
