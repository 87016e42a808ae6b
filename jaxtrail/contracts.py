"""Readers of the files passed between stages that more than one stage reads.

The contracts themselves are documented in docs/CONTRACTS.md; a reader here is the one
place a contract's checks live, shared by every stage that reads that file.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from jaxtrail import labels


def prediction_combos(arrays: Mapping[str, np.ndarray], manifest: Mapping[str, Any] | None) -> list[dict]:
    """The (head, input) combos of a fuse stage's ``test.npz`` and ``manifest.json``.

    Args:
      arrays: the arrays of ``PRED_DIR/test.npz`` (``label`` and ``pred__<name>``).
      manifest: ``PRED_DIR/manifest.json`` as a dict, or None: the combos are then the
        ``pred__<name>`` arrays, in name order.

    Returns:
      One dict per combo, in the manifest's order: the manifest's fields for it and
      ``pred``, ``Int[Array, "S N"]`` (a 1-D array is one seed).

    Raises:
      ValueError: no combo, a combo without its array, an array that is not integer
        ``[S, N]``, a seed count that differs from the manifest's, or a class id out of range.
    """
    if manifest is not None and manifest.get("combos"):
        entries = [dict(c) for c in manifest["combos"]]
    else:
        entries = [{"name": k[len("pred__"):]} for k in sorted(arrays) if k.startswith("pred__")]
    if not entries:
        raise ValueError("predictions: no combo (no 'pred__<name>' array in test.npz and no manifest combos)")
    n = np.asarray(arrays["label"]).shape[0]
    for entry in entries:
        key = f"pred__{entry.get('name')}"
        if key not in arrays:
            raise ValueError(f"predictions: manifest names combo {entry.get('name')!r} but test.npz has no {key!r}")
        pred = np.asarray(arrays[key])
        if pred.ndim == 1:
            pred = pred[None]
        if pred.ndim != 2 or pred.shape[1] != n or not np.issubdtype(pred.dtype, np.integer):
            raise ValueError(f"predictions: {key} must be integer [S, {n}], got {pred.dtype} {pred.shape}")
        if "seeds" in entry and int(entry["seeds"]) != pred.shape[0]:
            raise ValueError(f"predictions: manifest says {entry['seeds']} seeds for {key}, array has {pred.shape[0]}")
        entry["pred"] = labels.check_labels(pred, where=f"predictions {key}")
    return entries


__all__ = ["prediction_combos"]
