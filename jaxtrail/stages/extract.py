"""Running both trained classifiers over the data splits (docs/METHOD.md, per-robot classifiers and the fusion heads).

For every sample, the ground and aerial decisions (softmax, 3 values each), the
ground confidence psi = max ground probability (docs/METHOD.md, per-robot classifiers), both feature
vectors (FC7 for AlexNet), and the sample's label, location and limited-view
flag. Output follows docs/CONTRACTS.md: ``FEATURES_DIR/<split>.npz`` (opened with
``allow_pickle=False``) and ``FEATURES_DIR/meta.json``.

Extraction streams: each split is read ``batch_size`` examples at a time, run
through one jitted function with fixed shapes (the last batch is padded and
masked), and written into memory-mapped ``.npy`` files that are zipped into the
``.npz`` at the end, so memory stays bounded by a batch, not by the split.
Every file is written under a temporary name and moved into place.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import zipfile
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxtrail import contracts, io, labels, models
from jaxtrail.world.config import SPLITS  # the dataset's splits, each extracted where present
META_FILE = "meta.json"


def make_predict(model: models.Model) -> Callable:
    """``predict(params, images) -> (probs, features)`` (jitted, eval mode).

    Args:
      model: the classifier.

    Returns:
      A function of ``params`` and ``UInt8[Array, "B H W 3"]`` images (any size:
      they are resized to the model's) returning ``Float[Array, "B 3"]`` and
      ``Float[Array, "B D"]``.
    """

    def predict(params, images):
        _, aux = model.apply(params, models.prepare_images(images, model.image_size))
        return aux["probs"], aux["features"]

    return jax.jit(predict)


def _read_batch(source, start: int, batch_size: int) -> tuple[dict, int]:
    """Examples ``start .. start+batch_size`` stacked, padded with the last one."""
    stop = min(start + batch_size, len(source))
    indices = list(range(start, stop))
    if hasattr(source, "__getitems__"):
        examples = source.__getitems__(indices)
    else:
        examples = [source[i] for i in indices]
    count = len(examples)
    examples = examples + [examples[-1]] * (batch_size - count)
    keys = ("ground", "aerial", "label", "location", "limited_view")
    missing = [k for k in keys if k not in examples[0]]
    if missing:
        raise ValueError(f"data examples lack {missing} (extraction needs ground and aerial pairs)")
    return {k: np.stack([np.asarray(ex[k]) for ex in examples]) for k in keys}, count


def extract_split(source: Sequence, ground: tuple, aerial: tuple, out_path: str, *,
                  batch_size: int = 64, progress: bool = False) -> dict:
    """Writes one split's ``.npz`` (contract keys) and returns its accuracies.

    Args:
      source: random-access examples (``len``, ``[i]`` -> dict with ``ground``,
        ``aerial`` uint8 [H,W,3], ``label``, ``location``, ``limited_view``).
      ground: ``(model, params)`` of the ground classifier.
      aerial: ``(model, params)`` of the aerial classifier.
      out_path: the ``.npz`` to write.
      batch_size: examples per jitted call.
      progress: show a tqdm bar.

    Returns:
      ``{"num_examples", "ground_accuracy", "aerial_accuracy",
      "ground_accuracy_limited_view", ...}`` (limited-view entries when present).
    """
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    total = len(source)
    if total == 0:
        raise ValueError(f"{out_path}: the split is empty")
    (ground_model, ground_params), (aerial_model, aerial_params) = ground, aerial
    ground_predict, aerial_predict = make_predict(ground_model), make_predict(aerial_model)
    shapes = {
        "ground_probs": ((total, labels.NUM_CLASSES), np.float32),
        "aerial_probs": ((total, labels.NUM_CLASSES), np.float32),
        "ground_confidence": ((total,), np.float32),
        "ground_features": ((total, ground_model.feature_dim), np.float32),
        "aerial_features": ((total, aerial_model.feature_dim), np.float32),
        "label": ((total,), np.int32),
        "location": ((total,), np.int32),
        "limited_view": ((total,), np.bool_),
        "index": ((total,), np.int32),
    }
    folder = os.path.dirname(os.path.abspath(out_path))
    os.makedirs(folder, exist_ok=True)
    scratch = tempfile.mkdtemp(dir=folder, prefix=".extract-")
    try:
        arrays = {
            name: np.lib.format.open_memmap(os.path.join(scratch, name + ".npy"), mode="w+", dtype=dtype,
                                            shape=shape)
            for name, (shape, dtype) in shapes.items()
        }
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=total, desc=os.path.basename(out_path), unit="pair")
        for start in range(0, total, batch_size):
            batch, count = _read_batch(source, start, batch_size)
            g_probs, g_feats = jax.device_get(ground_predict(ground_params, jnp.asarray(batch["ground"])))
            a_probs, a_feats = jax.device_get(aerial_predict(aerial_params, jnp.asarray(batch["aerial"])))
            rows = slice(start, start + count)
            arrays["ground_probs"][rows] = g_probs[:count]
            arrays["aerial_probs"][rows] = a_probs[:count]
            arrays["ground_confidence"][rows] = g_probs[:count].max(axis=-1)
            arrays["ground_features"][rows] = g_feats[:count]
            arrays["aerial_features"][rows] = a_feats[:count]
            arrays["label"][rows] = labels.check_labels(batch["label"][:count], where=f"{out_path} labels")
            arrays["location"][rows] = batch["location"][:count]
            arrays["limited_view"][rows] = batch["limited_view"][:count]
            arrays["index"][rows] = np.arange(start, start + count, dtype=np.int32)
            if bar is not None:
                bar.update(count)
        if bar is not None:
            bar.close()
        stats = _accuracies(arrays)
        for array in arrays.values():
            array.flush()
        del arrays
        tmp_zip = os.path.join(scratch, "out.npz")
        with zipfile.ZipFile(tmp_zip, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as archive:
            for name in shapes:
                archive.write(os.path.join(scratch, name + ".npy"), arcname=name + ".npy")
        os.replace(tmp_zip, out_path)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return stats


def _accuracies(arrays: dict) -> dict:
    label = np.asarray(arrays["label"])
    limited = np.asarray(arrays["limited_view"])
    ground_pred = np.asarray(arrays["ground_probs"]).argmax(axis=-1)
    aerial_pred = np.asarray(arrays["aerial_probs"]).argmax(axis=-1)
    stats = {
        "num_examples": int(label.size),
        "num_limited_view": int(limited.sum()),
        "ground_accuracy": float(np.mean(ground_pred == label)),
        "aerial_accuracy": float(np.mean(aerial_pred == label)),
    }
    for name, mask in (("basic", ~limited), ("limited_view", limited)):
        if mask.any() and limited.any():
            stats[f"ground_accuracy_{name}"] = float(np.mean(ground_pred[mask] == label[mask]))
            stats[f"aerial_accuracy_{name}"] = float(np.mean(aerial_pred[mask] == label[mask]))
    stats["both_wrong"] = float(np.mean((ground_pred != label) & (aerial_pred != label)))
    return stats


def extract(ground_run: str, aerial_run: str, sources: dict, out_dir: str, *, batch_size: int = 64,
            data_dir: str = "", progress: bool = False, run_dir: str | None = None) -> dict:
    """Extracts every split in ``sources`` and writes ``meta.json``.

    Args:
      ground_run: a ``jaxtrail train --view ground`` output folder.
      aerial_run: a ``jaxtrail train --view aerial`` output folder.
      sources: split name -> random-access source.
      out_dir: FEATURES_DIR.
      batch_size: examples per call.
      data_dir: recorded in ``meta.json``.
      progress: show tqdm bars.
      run_dir: the run folder when the extraction is a stage of one: the classifiers' folders and
        the dataset are recorded relative to it where they lie inside it
        (:func:`jaxtrail.contracts.run_relative`); None: absolute.

    Returns:
      The ``meta.json`` payload: ``models`` (per view: run dir, model config,
      feature size) and ``accuracies`` (per split).
    """
    runs = {"ground": ground_run, "aerial": aerial_run}
    loaded = {}
    for view, folder in runs.items():
        trained = contracts.read_classifier_run(folder).get("view")
        if trained and trained != view:
            raise ValueError(f"--{view} {folder!r} holds a classifier trained on the {trained!r} view")
        loaded[view] = contracts.load_classifier(folder)
    if not sources:
        raise ValueError("no splits to extract")
    os.makedirs(out_dir, exist_ok=True)
    accuracies = {}
    for split, source in sources.items():
        accuracies[split] = extract_split(
            source, loaded["ground"], loaded["aerial"], os.path.join(out_dir, f"{split}.npz"),
            batch_size=batch_size, progress=progress,
        )

    def recorded(path):
        return contracts.run_relative(path, run_dir) if run_dir is not None else os.path.abspath(path)

    meta = {
        "models": {
            view: {
                "run_dir": recorded(runs[view]),
                "model": loaded[view][0].config.to_dict(),
                "feature_dim": loaded[view][0].feature_dim,
            }
            for view in runs
        },
        "data_dir": recorded(data_dir) if data_dir else "",
        "splits": list(sources),
        "accuracies": accuracies,
    }
    io.write_json(os.path.join(out_dir, META_FILE), meta)
    return meta


# The extract stage of jaxtrail reproduce (jaxtrail.pipeline.STAGES).
INPUTS = ("data", "train_ground", "train_aerial")
SECTIONS = ()


def load_sources(data_dir, splits: Sequence[str] | None = None) -> dict:
    """The dataset's splits to extract, as random-access sources (``jaxtrail.data.load``).

    ``splits``: those asked for, each of which must be there (its error is raised); None:
    every split of :data:`SPLITS` the dataset has (``fusion`` is optional).

    Raises:
      ValueError: an asked-for split is absent, or the dataset has none of :data:`SPLITS`.
    """
    from jaxtrail import data

    requested = list(splits or SPLITS)
    sources = {}
    for split in requested:
        try:
            sources[split] = data.load(str(data_dir), split)
        except ValueError:
            if splits:  # asked for explicitly: say what is wrong
                raise
    if not sources:
        raise ValueError(f"{data_dir}: none of the splits {requested} is present")
    return sources


def run(cfg, inputs: dict, out, ctx) -> None:
    """:func:`extract` of every split the dataset has (``fusion`` is optional)."""
    ctx.cache.clear()  # the classifier stages' train split is no longer needed
    sources = load_sources(inputs["data"])
    extract(str(inputs["train_ground"]), str(inputs["train_aerial"]), sources, str(out),
            data_dir=str(inputs["data"]), progress=cfg.progress, run_dir=os.path.dirname(os.path.abspath(out)))
