"""Fixed-shape batches streamed from a random-access source, and whole splits in memory.

Every batch has the same shapes, so a jitted step compiles once: training drops the
remainder; evaluation pads the last batch with zeros and carries ``mask`` (True = a
real example), as big_vision's evaluators do. Batches are read from the source one
batch at a time, so a split larger than memory streams.
"""

from __future__ import annotations

import os
from typing import Any, Iterator, Sequence

import jax
import numpy as np

from jaxtrail.data.source import load


def _check_batch_size(batch_size) -> int:
    if not isinstance(batch_size, (int, np.integer)) or isinstance(batch_size, bool) or batch_size < 1:
        raise ValueError(f"batch_size must be a positive integer, got {batch_size!r}")
    return int(batch_size)


def _read(source: Sequence[dict], indices: np.ndarray) -> list[dict]:
    getitems = getattr(source, "__getitems__", None)
    if getitems is not None:
        return list(getitems([int(i) for i in indices]))
    return [source[int(i)] for i in indices]


def _stack_into(examples: list[dict], batch_size: int) -> dict[str, np.ndarray]:
    """Stacks examples into zero-filled arrays of leading size ``batch_size``."""
    first = examples[0]
    out = {}
    for key, value in first.items():
        value = np.asarray(value)
        array = np.zeros((batch_size, *value.shape), value.dtype)
        for row, example in enumerate(examples):
            array[row] = example[key]
        out[key] = array
    return out


def batches(source: Sequence[dict], batch_size: int, *, key: jax.Array | None = None,
            drop_remainder: bool = True) -> Iterator[dict[str, np.ndarray]]:
    """One pass over ``source`` in fixed-shape batches.

    Args:
      source: a random-access source (``len``, ``[i]`` -> example dict), e.g. from
        :func:`jaxtrail.data.load`; ``__getitems__`` is used when present.
      batch_size: examples per batch.
      key: a JAX PRNG key; if given, the pass visits the examples in the order
        ``jax.random.permutation(key, len(source))`` (fold in the epoch for a new order
        each epoch). None: source order.
      drop_remainder: True (training) drops the last partial batch; False (evaluation)
        pads it with zeros and adds ``mask``.

    Yields:
      Dicts of NumPy arrays, each with leading dimension ``batch_size``: the source's
      keys (``ground`` uint8 [B,H,W,3], ``aerial``, ``label`` int32 [B], ...), plus
      ``index`` int32 [B] (position in the source; -1 for padding) and, when
      ``drop_remainder`` is False, ``mask`` bool [B].

    Raises:
      ValueError: a bad ``batch_size``, or ``drop_remainder`` with fewer than
        ``batch_size`` examples (the pass would yield nothing).
    """
    batch_size = _check_batch_size(batch_size)
    n = len(source)
    if drop_remainder and n < batch_size:
        raise ValueError(f"source has {n} examples, fewer than batch_size {batch_size}, "
                         "so drop_remainder=True would yield no batch")
    if key is None:
        order = np.arange(n, dtype=np.int64)
    else:
        order = np.asarray(jax.random.permutation(key, n), dtype=np.int64)
    stop = (n // batch_size) * batch_size if drop_remainder else n
    for start in range(0, stop, batch_size):
        indices = order[start:start + batch_size]
        batch = _stack_into(_read(source, indices), batch_size)
        batch["index"] = np.full(batch_size, -1, np.int32)
        batch["index"][:len(indices)] = indices
        if not drop_remainder:
            batch["mask"] = batch["index"] >= 0
        yield batch


def stack_source(source: Sequence[dict], *, chunk: int = 256) -> dict[str, np.ndarray]:
    """Every example of ``source`` stacked into arrays with leading size ``len(source)``."""
    n = len(source)
    if n == 0:
        raise ValueError("source is empty")
    out: dict[str, np.ndarray] = {}
    for start in range(0, n, chunk):
        examples = _read(source, np.arange(start, min(start + chunk, n)))
        if not out:
            for key, value in examples[0].items():
                value = np.asarray(value)
                out[key] = np.zeros((n, *value.shape), value.dtype)
        for row, example in enumerate(examples, start=start):
            for key in out:
                out[key][row] = example[key]
    return out


def load_arrays(data_dir: str | os.PathLike, split: str, *,
                config: str | None = None) -> dict[str, np.ndarray]:
    """A whole split as stacked NumPy arrays (for small splits).

    Args:
      data_dir: as for :func:`jaxtrail.data.load`.
      split: the split name.
      config: which dataset, if ``data_dir`` holds several.

    Returns:
      ``ground`` uint8 [N,H,W,3], ``aerial`` uint8 [N,H,W,3] (paired data), ``label``
      int32 [N], ``location`` int32 [N], ``limited_view`` bool [N], ``alpha_deg``
      float32 [N]; row i is example i of the split.
    """
    return stack_source(load(data_dir, split, config=config))


def load_to_device(data_dir: str | os.PathLike, split: str, *, config: str | None = None,
                   max_bytes: int = 2 << 30, device=None) -> dict[str, jax.Array]:
    """A whole small split as device arrays, for ``lax.scan`` training over it.

    Args:
      data_dir, split, config: as for :func:`load_arrays`.
      max_bytes: refuse splits larger than this (default 2 GiB); stream with
        :func:`batches` instead.
      device: a ``jax.Device`` or sharding for ``jax.device_put`` (default device if None).

    Returns:
      The :func:`load_arrays` dict with every value a ``jax.Array`` (images stay uint8;
      convert to float32 in [0, 1] inside the step).

    Raises:
      ValueError: the split is larger than ``max_bytes``.
    """
    source = load(data_dir, split, config=config)
    first = source[0]
    per_example = sum(np.asarray(v).nbytes for v in first.values())
    total = per_example * len(source)
    if total > max_bytes:
        raise ValueError(f"split {split!r} needs {total / 2**20:.0f} MiB, over max_bytes "
                         f"{max_bytes / 2**20:.0f} MiB; stream it with jaxtrail.data.batches")
    arrays: dict[str, Any] = stack_source(source)
    return jax.device_put(arrays, device)
