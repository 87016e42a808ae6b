"""The files passed between stages: one reader (and, where the file has one producer
that is not a stage body, one writer) per file, with the file's checks at the reader.

Every stage that reads a contract reads it here, so a malformed file fails the same way,
naming the file and the field, wherever it is read. The files themselves are documented in
docs/CONTRACTS.md:

* features split (``FEATURES_DIR/<split>.npz``): :func:`read_features`, and
  :func:`fit_split`, the one rule of which split the fusion heads train on;
* threshold choice (``threshold.json``): :func:`write_threshold`, :func:`read_threshold`;
* predictions (``PRED_DIR/manifest.json``, ``test.npz``, ``fusion.npz``):
  :func:`read_manifest`, :func:`read_predictions`, :func:`prediction_combos`,
  :func:`read_fusion_split`;
* heads (``PRED_DIR/heads.npz``): :func:`head_arrays`, :func:`read_heads`, :func:`read_head`;
* latency summary (``summary.json``): :func:`read_latency_summary`;
* drive metrics (``DRIVE_DIR/drive.json``) and classifier seeds (``seeds.json``):
  :func:`read_drive`, :func:`read_seeds`;
* the run's stage folders (``stages.json``): :func:`write_stages`, :func:`run_stages`,
  :func:`stage_folder`; how a run's files record paths: :func:`run_relative`, :func:`in_run`.

* the classifier run folder (``run.json``, ``params/``): :func:`read_classifier_run`,
  :func:`load_classifier` (flax and orbax are imported only there).
"""

from __future__ import annotations

import logging
import math
import os
from typing import Any, Mapping

import numpy as np

from jaxtrail import io, labels

#: The fuse stage's fitted heads (each combo's first seed), read by the latency and drive stages.
HEADS_FILE = "heads.npz"
#: The threshold stage's eq. 7 choice.
THRESHOLD_FILE = "threshold.json"
#: The fuse stage's manifest, test predictions and out-of-fold split.
MANIFEST_FILE, TEST_FILE, FUSION_FILE = "manifest.json", "test.npz", "fusion.npz"
#: The latency stage's summary (what the analysis and the closed loop read).
LATENCY_SUMMARY_FILE = "summary.json"
#: The drive stage's metrics and the seeds stage's accuracies.
DRIVE_FILE, SEEDS_FILE = "drive.json", "seeds.json"

#: What ``jaxtrail reproduce`` writes last into its run folder: each stage's folder.
STAGES_FILE = "stages.json"
#: ``stages.json``'s ``format``: paths relative to the run folder (a file without one, written
#: before, records the paths as the run named them).
STAGES_FORMAT = "jaxtrail.stages/2"

_log = logging.getLogger("jaxtrail.contracts")

#: Arrays every features split carries (docs/CONTRACTS.md, extraction -> fusion).
FEATURE_KEYS = (
    "ground_probs", "aerial_probs", "ground_confidence", "ground_features",
    "aerial_features", "label", "location", "limited_view", "index",
)


def _existing(path: str | os.PathLike, what: str) -> str:
    """``path`` of a contract file, which must exist: raises ``FileNotFoundError`` naming it and ``what``."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: no such file ({what})")
    return path


def _in_folder(folder_or_file: str | os.PathLike, name: str) -> str:
    """``folder_or_file/name`` where it is a folder, else the file itself."""
    path = os.fspath(folder_or_file)
    return os.path.join(path, name) if os.path.isdir(path) else path


def _finite_number(value) -> bool:
    """A JSON number (not a bool) that is finite."""
    return not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)


def fit_split(features_dir: str | os.PathLike) -> str:
    """The split the fusion heads train on (and eq. 7 chooses the threshold on): ``"fusion"``
    where ``FEATURES_DIR/fusion.npz`` exists, else ``"train"`` (the classifiers' own split,
    which a dataset without a fusion split leaves as the only one; docs/METHOD.md)."""
    return "fusion" if os.path.isfile(os.path.join(os.fspath(features_dir), "fusion.npz")) else "train"


def read_features(features_dir: str | os.PathLike, split: str) -> dict:
    """``FEATURES_DIR/<split>.npz``, loaded without pickles, its arrays checked.

    Raises:
      FileNotFoundError: the file is missing.
      ValueError: a key is missing, the arrays' lengths disagree, a label is outside
        0..2, probabilities are not ``[n, 3]`` in [0, 1], or a value is NaN or inf,
        naming the file and the key.
    """
    path = _existing(os.path.join(os.fspath(features_dir), f"{split}.npz"), "a features split")
    arrays = io.read_npz(path)
    missing = [k for k in FEATURE_KEYS if k not in arrays]
    if missing:
        raise ValueError(f"{path}: missing key(s) {missing}")
    n = arrays["label"].shape[0] if arrays["label"].ndim == 1 else -1
    if n < 1:
        raise ValueError(f"{path}: 'label' must be a non-empty vector, got shape {arrays['label'].shape}")
    for k in FEATURE_KEYS:
        if arrays[k].shape[:1] != (n,):
            raise ValueError(f"{path}: '{k}' has {arrays[k].shape[:1]} rows, 'label' has {n}")
    arrays["label"] = labels.check_labels(arrays["label"], where=f"{path}: 'label'")
    for k in ("ground_probs", "aerial_probs"):
        check_probabilities(arrays[k], f"{path}: '{k}'")
    for k in ("ground_confidence", "ground_features", "aerial_features"):
        if not np.all(np.isfinite(arrays[k])):
            raise ValueError(f"{path}: '{k}' holds NaN or inf")
    return arrays


def read_fit_split(features_dir: str | os.PathLike) -> tuple[str, dict]:
    """``(name, arrays)`` of the split the heads train on (:func:`fit_split`, :func:`read_features`)."""
    name = fit_split(features_dir)
    return name, read_features(features_dir, name)


def write_threshold(folder: str | os.PathLike, choice: Mapping[str, Any]) -> str:
    """Writes ``folder/threshold.json`` (atomically) from :func:`jaxtrail.analysis.choose_threshold`'s
    choice, checked as :func:`read_threshold` checks it; returns the path."""
    path = os.path.join(os.fspath(folder), THRESHOLD_FILE)
    _check_threshold(choice, path)
    io.write_json(path, dict(choice))
    return path


def read_threshold(folder: str | os.PathLike) -> dict:
    """The eq. 7 choice in ``folder/threshold.json`` (``folder`` may also be the file).

    Returns:
      The choice as written (docs/CONTRACTS.md, threshold); ``choice["threshold"]`` is the
      run's gate threshold.

    Raises:
      FileNotFoundError: no such file.
      ValueError: not JSON, not an object, or ``threshold`` is not a number in [0, 1],
        ``split`` not a string or ``thresholds`` not a list of numbers, naming the file and field.
    """
    path = _existing(_in_folder(folder, THRESHOLD_FILE), "the threshold stage's eq. 7 choice")
    choice = io.read_json(path, "threshold")
    _check_threshold(choice, path)
    return choice


def _check_threshold(choice, where: str) -> None:
    if not isinstance(choice, Mapping):
        raise ValueError(f"{where}: expected a JSON object, got {type(choice).__name__}")
    value = choice.get("threshold")
    if not _finite_number(value) or not 0.0 <= value <= 1.0:
        raise ValueError(f"{where}: 'threshold' must be a number in [0, 1], got {value!r}")
    if not isinstance(choice.get("split"), str):
        raise ValueError(f"{where}: 'split' must be the name of the split it was chosen on, got "
                         f"{choice.get('split')!r}")
    grid = choice.get("thresholds")
    if not isinstance(grid, list) or not all(isinstance(t, (int, float)) and not isinstance(t, bool) for t in grid):
        raise ValueError(f"{where}: 'thresholds' must be a list of numbers")


def read_manifest(pred_dir: str | os.PathLike) -> dict:
    """``PRED_DIR/manifest.json``: an object whose ``combos`` is a list of objects with a ``name``.

    Raises:
      FileNotFoundError: no such file. ValueError: otherwise malformed, naming the file and field.
    """
    path = _existing(os.path.join(os.fspath(pred_dir), MANIFEST_FILE), "the fuse stage's manifest")
    manifest = io.read_json(path, "fuse manifest")
    if not isinstance(manifest, dict) or not isinstance(manifest.get("combos"), list):
        raise ValueError(f"{path}: expected an object with a 'combos' list")
    for i, combo in enumerate(manifest["combos"]):
        if not isinstance(combo, dict) or not isinstance(combo.get("name"), str):
            raise ValueError(f"{path}: 'combos'[{i}] must be an object with a 'name' string")
    return manifest


def read_predictions(pred_dir: str | os.PathLike) -> tuple[dict[str, np.ndarray], dict | None]:
    """``PRED_DIR/test.npz`` (no pickles) and its manifest (:func:`read_manifest`; None if absent).

    The arrays' combos are checked by :func:`prediction_combos`, where they are used.

    Raises:
      FileNotFoundError: no ``test.npz``. ValueError: a malformed manifest.
    """
    npz_path = _existing(os.path.join(os.fspath(pred_dir), TEST_FILE), "the fuse stage's test predictions")
    arrays = io.read_npz(npz_path)
    has_manifest = os.path.isfile(os.path.join(os.fspath(pred_dir), MANIFEST_FILE))
    return arrays, (read_manifest(pred_dir) if has_manifest else None)


def read_fusion_split(pred_dir: str | os.PathLike) -> dict | None:
    """``PRED_DIR/fusion.npz`` (the heads' training split with each head's out-of-fold
    predictions), or None where the fuse stage wrote none."""
    path = os.path.join(os.fspath(pred_dir), FUSION_FILE)
    if not os.path.isfile(path):
        return None
    arrays = io.read_npz(path)
    if "label" not in arrays:
        raise ValueError(f"{path}: missing key 'label'")
    labels.check_labels(arrays["label"], where=f"{path}: 'label'")
    return arrays


def read_heads(pred_dir: str | os.PathLike) -> tuple[dict[str, np.ndarray], str]:
    """``(arrays, path)`` of ``PRED_DIR/heads.npz``; a head is rebuilt from them by :func:`read_head`.

    Raises:
      FileNotFoundError: no such file, naming it. ValueError: an array holding NaN or inf
        (a diverged fit or a corrupted file), naming the file and the array.
    """
    path = _existing(os.path.join(os.fspath(pred_dir), HEADS_FILE),
                     "the fuse stage's fitted heads; run the fuse stage again")
    arrays = io.read_npz(path)
    for name, value in arrays.items():
        if np.issubdtype(value.dtype, np.floating) and not np.all(np.isfinite(value)):
            raise ValueError(f"{path}: {name!r} holds NaN or inf: a fit that diverged (fit it with other "
                             "hyperparameters) or a corrupted file (delete the fuse stage's folder and run it again)")
    return arrays, path


_LATENCY_TERMS = ("l_g", "l_extra", "l_f", "mu", "gated_mean")


def read_latency_summary(path: str | os.PathLike) -> dict:
    """The latency stage's ``summary.json`` (``path`` may be its folder).

    Returns:
      ``{"threshold", "threshold_split", "decisions", "kinds": {kind: {...}}}``; every kind
      holds the Theorem 2 terms ``l_g``, ``l_extra``, ``l_f``, ``mu``, ``gated_mean`` as
      finite numbers (seconds; ``mu`` a share in [0, 1]).

    Raises:
      FileNotFoundError: no such file. ValueError: a missing or non-numeric term, naming
        the file, the kind and the term.
    """
    path = _existing(_in_folder(path, LATENCY_SUMMARY_FILE), "the latency stage's summary")
    summary = io.read_json(path, "latency summary")
    kinds = summary.get("kinds") if isinstance(summary, dict) else None
    if not isinstance(kinds, dict) or not kinds:
        raise ValueError(f"{path}: expected an object with a non-empty 'kinds' object (one entry per timed input kind)")
    for kind, values in kinds.items():
        for term in _LATENCY_TERMS:
            value = values.get(term) if isinstance(values, dict) else None
            if not _finite_number(value):
                raise ValueError(f"{path}: kinds.{kind}.{term} must be a finite number, got {value!r}")
        if not 0.0 <= values["mu"] <= 1.0:
            raise ValueError(f"{path}: kinds.{kind}.mu must be a share in [0, 1], got {values['mu']!r}")
    return summary


def _read_versioned(path: str, what: str, required: tuple[str, ...]) -> dict:
    path = _existing(path, what)
    payload = io.read_json(path, what)
    if not isinstance(payload, dict):
        raise ValueError(f"{path}: expected a JSON object ({what})")
    missing = [k for k in required if k not in payload]
    if missing:
        raise ValueError(f"{path}: missing field(s) {missing} ({what})")
    return payload


def read_drive(drive_dir: str | os.PathLike) -> dict:
    """``DRIVE_DIR/drive.json`` (docs/CONTRACTS.md, drive); raises naming the file and field."""
    return _read_versioned(os.path.join(os.fspath(drive_dir), DRIVE_FILE), "the drive stage's metrics",
                           ("courses",))


def read_seeds(seeds_dir: str | os.PathLike) -> dict:
    """``seeds.json`` of the seeds stage (docs/CONTRACTS.md, classifier seeds)."""
    return _read_versioned(os.path.join(os.fspath(seeds_dir), SEEDS_FILE), "the seeds stage's accuracies",
                           ("seeds", "per_seed", "spread"))


def run_relative(path: str | os.PathLike, run_dir: str | os.PathLike) -> str:
    """``path`` as a file of run folder ``run_dir`` records it: relative to ``run_dir`` (``/``
    separators; ``"."`` for the folder itself) where it lies inside it, so that a copied or moved
    run reads its own files; else absolute (a dataset given with ``--data.data-dir``), so that it
    is found from wherever the run is read. A relative ``path`` is taken from the working folder."""
    path, root = os.path.abspath(os.fspath(path)), os.path.abspath(os.fspath(run_dir))
    inside = os.path.relpath(path, root)
    if inside.split(os.sep)[0] == os.pardir:
        return path
    return inside.replace(os.sep, "/")


def in_run(recorded: str | None, run_dir: str | os.PathLike) -> str | None:
    """A path that a file of run folder ``run_dir`` records (:func:`run_relative`), as one to
    open: a relative one under ``run_dir``, an absolute one as it is; None stays None."""
    if recorded is None:
        return None
    recorded = os.fspath(recorded)
    if os.path.isabs(recorded):
        return recorded
    parts = [p for p in recorded.split("/") if p not in ("", os.curdir)]
    return os.path.join(os.fspath(run_dir), *parts) if parts else os.fspath(run_dir)


def write_stages(run_dir: str | os.PathLike, stages: Mapping[str, str | os.PathLike], data_dir: str | os.PathLike,
                 **fields) -> dict:
    """Writes ``run_dir/stages.json`` (atomically): each stage's folder and the dataset, as
    :func:`run_relative` records them (a stage folder ``<stage>-<key>``, a dataset built in
    the run ``data-<key>/data``, one outside it absolute), ``format`` :data:`STAGES_FORMAT`,
    and ``fields`` (the stages that ran and were cached, the run's config). Returns what it wrote.
    """
    record = {"format": STAGES_FORMAT,
              "stages": {name: run_relative(folder, run_dir) for name, folder in stages.items()},
              "data_dir": run_relative(data_dir, run_dir), **fields}
    io.write_json(os.path.join(os.fspath(run_dir), STAGES_FILE), record)
    return record


#: The legacy stages.json files already warned about (one warning per file and process).
_WARNED: set[str] = set()


def run_stages(run_dir: str | os.PathLike) -> dict:
    """The stage folders of a reproduction, from its ``stages.json``.

    The file records them relative to the run folder (:func:`write_stages`), so they are read
    under ``run_dir``: a copied run reads its own copies, never the original's (which may have
    changed since, or be gone), and a moved run, or one read from another working folder, finds
    its stages. A folder outside the run (a dataset given with ``--data.data-dir``) is recorded,
    and read, as an absolute path.

    A file written before (no ``format``) records the folders as the run named them, under its
    ``out`` (absolute paths, or relative to the folder the run was started from): it is still
    read, a folder inside the recorded ``out`` under ``run_dir`` wherever it is there (else
    where it was recorded), and a warning (logger ``jaxtrail.contracts``, once per file) names
    the file.

    Returns:
      ``{"stages": {name: folder}, "data_dir": folder or None, "config": the run's config
      dict or None}``; no stages when the file records none (:func:`stage_folder` then
      names the missing stage).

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
    config = recorded.get("config") if isinstance(recorded.get("config"), dict) else None
    if recorded.get("format") == STAGES_FORMAT:
        return {"stages": {name: in_run(folder, run_dir) for name, folder in stages.items()},
                "data_dir": in_run(recorded.get("data_dir"), run_dir), "config": config}

    out = str(recorded.get("out", ""))

    def local(folder):
        if folder is None:
            return None
        inside = os.path.relpath(folder, out) if out else os.path.basename(folder)
        if inside.split(os.sep)[0] == os.pardir:  # outside the run: where it was recorded
            return folder
        candidate = os.path.join(os.fspath(run_dir), inside)
        return candidate if os.path.exists(candidate) or not os.path.exists(folder) else folder

    if stages and os.path.abspath(path) not in _WARNED:
        _WARNED.add(os.path.abspath(path))
        absolute = any(os.path.isabs(str(folder)) for folder in stages.values())
        how = ("absolute paths" if absolute else
               f"paths relative to the folder it was started from (out {out!r})")
        _log.warning(f"{path}: the run records its stage folders as {how}, not relative to the run folder "
                     f"(a run written by an older jaxtrail); those inside the run are read under {run_dir}. "
                     f"A reproduction into the run (`jaxtrail reproduce --config "
                     f"{os.path.join(os.fspath(run_dir), 'config.json')}`) writes the file anew.")
    return {"stages": {name: local(folder) for name, folder in stages.items()},
            "data_dir": local(recorded.get("data_dir")), "config": config}


def stage_folder(run_dir: str | os.PathLike, name: str) -> str:
    """The folder of stage ``name`` of a reproduction (:func:`run_stages`), its files checked
    against its ``DONE.json`` (:func:`verify_stage`); raises ``ValueError`` when the run has
    no such stage or a file of it changed."""
    stages = run_stages(run_dir)["stages"]
    if name not in stages:
        raise ValueError(f"{os.path.join(os.fspath(run_dir), STAGES_FILE)} names no {name} stage")
    verify_stage(stages[name])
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



def stored_head(stored: Mapping[str, np.ndarray], where: str, name: str, head, hparams, fit_arrays: Mapping,
                key) -> Any:
    """Combo ``name`` (``<head>_<input>``) as the fuse stage fitted it, from ``heads.npz``'s arrays.

    The structure is the head's fit on the training split's shapes (``jax.eval_shape``: no
    fit runs), so a file that does not match the head's options fails naming the leaf.

    Args:
      stored, where: :func:`read_heads`' arrays and path.
      name: the combo. head, hparams: the head (:class:`jaxtrail.fusion.Head`) and its options.
      fit_arrays: the split the heads trained on (:func:`read_fit_split`).
      key: a PRNG key of the fit's kind (only its shape and dtype matter).
    """
    import jax
    import jax.numpy as jnp

    from jaxtrail import fusion

    kind = name.rsplit("_", 1)[1]
    inputs = fusion.select_inputs(fit_arrays, kind)
    template = jax.eval_shape(head.fit, key, inputs, jnp.asarray(fit_arrays["label"], jnp.int32), hparams)
    return read_head(stored, name, template, where)


#: The classifier run folder (docs/CONTRACTS.md): its config, per-epoch metrics, final
#: parameters and checkpoints, written by :func:`jaxtrail.stages.classifier.fit`.
CLASSIFIER_RUN_FILE = "run.json"
CLASSIFIER_METRICS_FILE = "metrics.json"
CLASSIFIER_PARAMS_DIR = "params"
CLASSIFIER_CHECKPOINT_DIR = "checkpoints"


def read_classifier_run(run_dir: str | os.PathLike) -> dict:
    """The ``run.json`` of a classifier run folder (model and training config), as
    :func:`jaxtrail.stages.classifier.fit` wrote it.

    Raises:
      FileNotFoundError: no ``run.json``. ValueError: not JSON, not an object, or no
        ``model`` object, naming the file and field.
    """
    path = os.path.join(run_dir, CLASSIFIER_RUN_FILE)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path} not found: is {run_dir!r} a `jaxtrail train` output folder?")
    run = io.read_json(path, "classifier run")
    if not isinstance(run, dict):
        raise ValueError(f"{path}: expected a JSON object, got {type(run).__name__}")
    if not isinstance(run.get("model"), dict):
        raise ValueError(f"{path}: 'model' must be the model's config (an object), got {run.get('model')!r}")
    return run


def load_classifier(run_dir: str | os.PathLike):
    """``(Model, params)`` of a finished classifier run folder (flax parameters restored with orbax).

    Raises:
      FileNotFoundError: no ``run.json`` or parameters. ValueError: a bad ``run.json``
        (naming the field), parameters that do not fit its model, or a parameter holding
        NaN or inf (a corrupted or diverged run), naming the file and the parameter.
    """
    import jax

    from jaxtrail import checkpoint, models  # flax and orbax: only where a classifier is loaded

    run = read_classifier_run(run_dir)
    path = os.path.join(run_dir, CLASSIFIER_RUN_FILE)
    try:
        model = models.from_config(models.ModelConfig.from_dict(run["model"]))
    except (TypeError, ValueError, KeyError) as err:
        raise ValueError(f"{path}: 'model' is no model config this package builds: {err}") from err
    template = jax.eval_shape(model.init, jax.random.key(0))
    template = jax.tree_util.tree_map(lambda s: np.zeros(s.shape, s.dtype), template)
    params_path = os.path.join(run_dir, CLASSIFIER_PARAMS_DIR)
    params = checkpoint.load_pytree(params_path, template)
    for leaf_path, leaf in jax.tree_util.tree_leaves_with_path(params):
        if not np.all(np.isfinite(np.asarray(leaf))):
            raise ValueError(f"{params_path}: parameter {jax.tree_util.keystr(leaf_path)} holds NaN or inf "
                             "(a corrupted or diverged run: train it again)")
    return model, params


#: A finished stage's marker (written last by :class:`jaxtrail.pipeline.Stages`), with the
#: size and SHA-256 of every file the stage wrote into its folder.
DONE_FILE = "DONE.json"


def stage_manifest(folder: str | os.PathLike) -> dict[str, dict]:
    """``{relative path: {"size", "sha256"}}`` of every file under a stage folder but its
    ``DONE.json``: what :func:`verify_stage` checks later."""
    folder = os.fspath(folder)
    files = {}
    for root, dirs, names in os.walk(folder):
        dirs.sort()
        for name in sorted(names):
            path = os.path.join(root, name)
            rel = os.path.relpath(path, folder).replace(os.sep, "/")
            if rel != DONE_FILE:
                files[rel] = {"size": os.path.getsize(path), "sha256": io.sha256_file(path)}
    return files


def verify_stage(folder: str | os.PathLike) -> None:
    """Checks that every file a finished stage recorded in its ``DONE.json`` is still there,
    of the size and SHA-256 it was written with (a folder without ``DONE.json``, or one
    written before the files were recorded, is not checked).

    Raises:
      ValueError: a missing or changed file, naming it and the stage folder.
    """
    done = os.path.join(os.fspath(folder), DONE_FILE)
    if not os.path.isfile(done):
        return
    recorded = io.read_json(done, "stage marker")
    files = recorded.get("files") if isinstance(recorded, dict) else None
    if not isinstance(files, dict):
        return
    for rel, entry in files.items():
        path = os.path.join(os.fspath(folder), rel)
        if not os.path.isfile(path):
            raise ValueError(f"{path}: missing; the stage wrote it (its {DONE_FILE} lists it)")
        if os.path.getsize(path) != entry.get("size") or io.sha256_file(path) != entry.get("sha256"):
            raise ValueError(f"{path}: changed since the stage wrote it (size or SHA-256 differs from its "
                             f"{DONE_FILE}): a corrupted or edited file")


__all__ = [
    "CLASSIFIER_CHECKPOINT_DIR", "CLASSIFIER_METRICS_FILE", "CLASSIFIER_PARAMS_DIR", "CLASSIFIER_RUN_FILE",
    "DONE_FILE", "DRIVE_FILE", "FEATURE_KEYS", "FUSION_FILE", "HEADS_FILE", "LATENCY_SUMMARY_FILE",
    "MANIFEST_FILE", "SEEDS_FILE", "STAGES_FILE", "STAGES_FORMAT", "TEST_FILE", "THRESHOLD_FILE",
    "check_probabilities", "fit_split", "head_arrays", "in_run", "load_classifier", "stored_head", "prediction_combos", "read_drive", "read_features", "read_fit_split",
    "read_classifier_run", "read_fusion_split", "read_head", "read_heads", "read_latency_summary", "read_manifest", "read_predictions",
    "read_seeds", "read_threshold", "run_relative", "run_stages", "stage_folder", "stage_manifest", "verify_stage",
    "write_stages", "write_threshold",
]
