"""Readers of the files passed between stages that more than one stage reads, and of the
run's record of its stage folders (``stages.json``).

The contracts themselves are documented in docs/CONTRACTS.md; a reader here is the one
place a contract's checks live, shared by every stage that reads that file.
"""

from __future__ import annotations

import os
from typing import Any, Mapping

import numpy as np

from jaxtrail import io, labels

#: The fuse stage's fitted heads (each combo's first seed), read by the drive stage.
HEADS_FILE = "heads.npz"

#: What ``jaxtrail reproduce`` writes last into its run folder: each stage's folder.
STAGES_FILE = "stages.json"


def run_stages(run_dir: str | os.PathLike) -> dict:
    """The stage folders of a reproduction, from its ``stages.json``.

    Folders are recorded relative to where the run started; one that does not exist as
    recorded is looked for under ``run_dir`` (the run folder may have been moved or be
    read from elsewhere).

    Returns:
      ``{"stages": {name: folder}, "data_dir": folder or None}``; no stages when the file
      records none (:func:`stage_folder` then names the missing stage).

    Raises:
      FileNotFoundError: no ``stages.json`` in ``run_dir``.
      ValueError: the file is not valid JSON, naming it.
    """
    path = os.path.join(os.fspath(run_dir), STAGES_FILE)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path} does not exist (not a folder of jaxtrail reproduce)")
    recorded = io.read_json(path, "stages")
    recorded = recorded if isinstance(recorded, dict) else {}
    stages = recorded.get("stages") if isinstance(recorded.get("stages"), dict) else {}
    out = str(recorded.get("out", ""))

    def local(folder):
        if folder is None or os.path.isabs(folder) or os.path.exists(folder):
            return folder
        inside = os.path.relpath(folder, out) if out else os.path.basename(folder)
        return os.path.join(os.fspath(run_dir), inside)

    return {"stages": {name: local(folder) for name, folder in stages.items()},
            "data_dir": local(recorded.get("data_dir"))}


def stage_folder(run_dir: str | os.PathLike, name: str) -> str:
    """The folder of stage ``name`` of a reproduction (:func:`run_stages`); raises
    ``ValueError`` when the run has no such stage."""
    stages = run_stages(run_dir)["stages"]
    if name not in stages:
        raise ValueError(f"{os.path.join(os.fspath(run_dir), STAGES_FILE)} names no {name} stage")
    return stages[name]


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


def check_probabilities(probs, where: str) -> np.ndarray:
    """``Float[Array, "n 3"]`` class probabilities in [0, 1]; raises ``ValueError`` naming ``where``."""
    probs = np.asarray(probs)
    if probs.ndim != 2 or probs.shape[1] != labels.NUM_CLASSES:
        raise ValueError(f"{where} must have shape [{probs.shape[0] if probs.ndim else 'n'}, "
                         f"{labels.NUM_CLASSES}], got {probs.shape}")
    if probs.size and (not np.all(np.isfinite(probs)) or probs.min() < 0 or probs.max() > 1):
        raise ValueError(f"{where} must hold probabilities in [0, 1] (found NaN, inf or a value outside; "
                         f"min {np.nanmin(probs)!r}, max {np.nanmax(probs)!r})")
    return probs


__all__ = ["STAGES_FILE", "check_probabilities", "prediction_combos", "run_stages", "stage_folder"]


def head_arrays(name: str, params) -> dict:
    """The leaves of one head's parameters as ``{"<name>__<i>": array}`` (flattening order)."""
    import jax

    return {f"{name}__{i}": np.asarray(leaf) for i, leaf in enumerate(jax.tree.leaves(params))}


def read_head(arrays: Mapping[str, np.ndarray], name: str, template, where: str):
    """One head's parameters from :func:`head_arrays`' arrays, in the structure of
    ``template`` (e.g. ``jax.eval_shape`` of the head's fit on the same training shapes).

    Raises:
      ValueError: a missing leaf, or a leaf whose shape or dtype differs from the
        template's, naming ``where`` and the leaf.
    """
    import jax

    leaves, treedef = jax.tree.flatten(template)
    out = []
    for i, expected in enumerate(leaves):
        key = f"{name}__{i}"
        if key not in arrays:
            raise ValueError(f"{where}: missing {key!r} (the heads of combo {name!r})")
        leaf = arrays[key]
        if tuple(leaf.shape) != tuple(expected.shape) or leaf.dtype != expected.dtype:
            raise ValueError(f"{where}: {key!r} is {leaf.dtype}{list(leaf.shape)}, expected "
                             f"{expected.dtype}{list(expected.shape)}")
        out.append(leaf)
    return jax.tree.unflatten(treedef, out)

