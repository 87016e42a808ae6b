"""Input checks and view joining shared by the fusion heads (docs/METHOD.md, the fusion heads).

Every head takes ``inputs``: a tuple of per-view arrays ``(ground, aerial, ...)``,
each ``Float[Array, "n d_v"]`` with the same ``n``, and ``labels``
``Int[Array, "n"]`` with ids ML=0, GS=1, MR=2.

Shape checks always run (shapes are static, so they also run under ``jit`` and
``vmap``). Value checks (finite inputs, labels in 0..2) need concrete arrays;
under a transformation they are skipped, so call :func:`check_inputs` on the
concrete arrays before vmapping a grid (``jaxtrail.stages.fuse.fit_predict_all`` does).
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxtrail.labels import NUM_CLASSES, check_labels


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def check_views(inputs, where: str = "inputs") -> tuple:
    """Checks a tuple of per-view arrays and returns it as a tuple.

    Args:
      inputs: sequence of ``Float[Array, "n d_v"]``, one per view, equal ``n``.
      where: name used in error messages.

    Returns:
      The views as a tuple (unchanged arrays).

    Raises:
      ValueError: not a non-empty sequence of 2-D arrays, differing sample counts,
        a non-float dtype, or (for concrete arrays) a NaN/inf value.
    """
    if isinstance(inputs, (np.ndarray, jax.Array)) or not isinstance(inputs, Sequence):
        raise ValueError(
            f"{where}: expected a tuple of per-view arrays (ground, aerial, ...), "
            f"got {type(inputs).__name__}"
        )
    views = tuple(inputs)
    if not views:
        raise ValueError(f"{where}: needs at least one view, got an empty tuple")
    counts = []
    for v, view in enumerate(views):
        shape = np.shape(view)
        if len(shape) != 2:
            raise ValueError(f"{where}[{v}]: expected a 2-D array [n, d], got shape {shape}")
        if shape[1] == 0:
            raise ValueError(f"{where}[{v}]: has zero feature columns (shape {shape})")
        dtype = jnp.result_type(view)
        if not jnp.issubdtype(dtype, jnp.floating):
            raise ValueError(f"{where}[{v}]: expected a float array, got dtype {dtype}")
        counts.append(shape[0])
    if len(set(counts)) != 1:
        raise ValueError(
            f"{where}: views have different sample counts {counts}; every view needs "
            "one row per sample"
        )
    if counts[0] == 0:
        raise ValueError(f"{where}: no samples (n = 0)")
    for v, view in enumerate(views):
        if _is_concrete(view):
            arr = np.asarray(view)
            finite = np.isfinite(arr)
            if not finite.all():
                row, col = np.argwhere(~finite)[0]
                raise ValueError(
                    f"{where}[{v}]: non-finite value {arr[row, col]!r} at row {row}, "
                    f"column {col} ({int((~finite).sum())} bad values)"
                )
    return views


def check_inputs(inputs, labels=None, where: str = "inputs") -> tuple:
    """Checks views and (optionally) labels together.

    Args:
      inputs: per-view arrays, see :func:`check_views`.
      labels: optional ``Int[Array, "n"]`` class ids in 0..2.
      where: name used in error messages.

    Returns:
      ``(views, labels)``; ``labels`` as given (``None`` stays ``None``).

    Raises:
      ValueError: bad views, labels of the wrong shape or (concrete) outside 0..2.
    """
    views = check_views(inputs, where)
    if labels is not None:
        shape = np.shape(labels)
        n = np.shape(views[0])[0]
        if shape != (n,):
            raise ValueError(f"labels: expected shape ({n},) to match {where}, got {shape}")
        if not jnp.issubdtype(jnp.result_type(labels), jnp.integer):
            raise ValueError(f"labels: expected integer class ids, got dtype {jnp.result_type(labels)}")
        if _is_concrete(labels):
            check_labels(np.asarray(labels), where="labels")
    return views, labels


def check_weights(weights, n: int, where: str = "weights"):
    """Checks per-sample weights of a fit and returns them as float32 (``None`` stays ``None``).

    Args:
      weights: ``None`` (every sample counts alike) or ``Float[Array, "n"]``, each >= 0, at
        least one > 0. A sample of weight 0 takes no part in the fit (the heads' docs say
        how a weight enters each): padding a fit's inputs with zero-weight rows keeps its
        shapes, so fits of different sizes share one compiled program.
      n: the number of samples.
      where: name used in error messages.

    Raises:
      ValueError: a wrong shape, or (for concrete arrays) a negative, non-finite or
        all-zero weight vector.
    """
    if weights is None:
        return None
    shape = np.shape(weights)
    if shape != (n,):
        raise ValueError(f"{where}: expected shape ({n},), one weight per sample, got {shape}")
    if _is_concrete(weights):
        w = np.asarray(weights, np.float64)
        bad = ~np.isfinite(w) | (w < 0)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"{where}: each weight must be finite and >= 0; sample {i} has {float(w[i])}")
        if not (w > 0).any():
            raise ValueError(f"{where}: every weight is 0; at least one sample must count")
    return jnp.asarray(weights, jnp.float32)


def weighted_mean(values: jax.Array, weights) -> jax.Array:
    """The mean of ``values`` over their first axis; weighted (``sum w v / sum w``) unless
    ``weights`` is ``None``, where it is ``jnp.mean`` itself (the same bits as before weights)."""
    if weights is None:
        return jnp.mean(values, axis=0)
    w = weights.reshape((-1,) + (1,) * (values.ndim - 1))
    return jnp.sum(w * values, axis=0) / jnp.sum(weights)


def join_views(views: tuple) -> jax.Array:
    """Concatenates per-view features in view order (docs/METHOD.md, the fusion heads: "spliced in order").

    Args:
      views: tuple of ``Float[Array, "n d_v"]``.

    Returns:
      ``Float[Array, "n sum_v(d_v)"]`` float32.
    """
    return jnp.concatenate([jnp.asarray(v, jnp.float32) for v in views], axis=1)


def one_hot(labels: jax.Array) -> jax.Array:
    """``Int[Array, "n"]`` -> ``Float[Array, "n 3"]``."""
    return jax.nn.one_hot(labels, NUM_CLASSES, dtype=jnp.float32)


def first_argmax(values: jax.Array, axis: int = -1) -> jax.Array:
    """Index of the first maximum along ``axis`` (ties -> lowest index, as ``np.argmax``).

    "Max, then the first index equal to it": on XLA:CPU this is several times faster
    than ``jnp.argmax`` (measured with experiments/bench_fusion.py).

    Args:
      values: ``Float[Array, "... k ..."]``.
      axis: the reduced axis.

    Returns:
      ``Int[Array, "..."]`` int32 indices.
    """
    axis = axis % values.ndim
    size = values.shape[axis]
    top = jnp.max(values, axis=axis, keepdims=True)
    iota = jax.lax.broadcasted_iota(jnp.int32, values.shape, axis)
    return jnp.min(jnp.where(values == top, iota, size), axis=axis).astype(jnp.int32)
