"""The classifier-seeds stage: how much each robot's accuracy moves with the classifier's seed.

Run by ``jaxtrail reproduce`` when ``classifier.seeds`` is above 1 (docs/METHOD.md,
"Intervals and the claims"). The run's own classifiers (seed ``seed``, the train stages')
feed every other stage; this stage trains ``seeds - 1`` more per robot, seeds ``seed + 1``,
``seed + 2``, ..., on the same data with the same network and recipe (each in its own
resumable run folder, ``<view>-seed<k>/``), and measures every seed's two classifiers on the
test split: accuracy on all pairs, on basic pairs and on limited-view pairs, by the
definitions of the extract stage's ``meta.json`` (the argmax of each robot's probabilities
against the label).

Writes ``SEEDS_FILE`` (``seeds.json``): ``seeds`` (the seeds, the run's first), ``runs`` (seed
-> view -> the classifier's folder, in a run relative to the run folder), ``per_seed``
(one row of accuracies per seed) and ``spread`` (per robot and subset: ``values``,
``mean``, ``std`` with ``ddof=1``, ``min``, ``max``). The fusion heads are fitted on the
first seed's classifiers only, so the spread is that of the robots alone.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from jaxtrail import contracts, io, labels, train
from jaxtrail.configs import ClassifierConfig
from jaxtrail.stages.classifier import train_classifier
from jaxtrail.stages.extract import _accuracies, _read_batch, make_predict

_log = logging.getLogger(__name__)

SEEDS_FILE = "seeds.json"
#: The accuracies measured per seed and robot, as ``<view>_accuracy<suffix>``.
SUBSETS = {"all": "", "basic": "_basic", "limited_view": "_limited_view"}


def test_accuracies(source, ground: tuple, aerial: tuple, *, batch_size: int = 64, where: str = "test") -> dict:
    """Each robot's accuracy on ``source`` (random-access examples, as the extract stage
    reads them), on all, basic and limited-view pairs (the last two only when the split
    has both kinds): the extract stage's ``meta.json`` accuracies, by the same code.

    Args:
      source: the split (``len``, ``[i]`` -> dict with ``ground``, ``aerial``, ``label``,
        ``limited_view``).
      ground, aerial: ``(model, params)`` of each robot's classifier.
      batch_size: examples per jitted call.
      where: the split's name, for errors.

    Returns:
      ``{"num_examples", "num_limited_view", "<view>_accuracy", "<view>_accuracy_basic",
      "<view>_accuracy_limited_view"}`` for ``view`` in ``ground``, ``aerial``, and
      ``both_wrong`` (the share of pairs where both robots are wrong).
    """
    total = len(source)
    if total == 0:
        raise ValueError(f"{where}: the split is empty")
    predicts = {view: (make_predict(model), params) for view, (model, params) in (("ground", ground),
                                                                                     ("aerial", aerial))}
    arrays = {f"{view}_probs": np.empty((total, labels.NUM_CLASSES), np.float32) for view in predicts}
    arrays["label"] = np.empty(total, np.int32)
    arrays["limited_view"] = np.empty(total, bool)
    for start in range(0, total, batch_size):
        batch, count = _read_batch(source, start, batch_size)
        rows = slice(start, start + count)
        for view, (predict, params) in predicts.items():
            probs, _ = jax.device_get(predict(params, jnp.asarray(batch[view])))
            arrays[f"{view}_probs"][rows] = probs[:count]
        arrays["label"][rows] = labels.check_labels(batch["label"][:count], where=f"{where} labels")
        arrays["limited_view"][rows] = np.asarray(batch["limited_view"][:count], bool)
    return _accuracies(arrays)


def spread(values) -> dict:
    """``values`` (one per seed) with their ``mean``, ``std`` (``ddof=1``; None for one
    value), ``min`` and ``max``."""
    values = [float(v) for v in values]
    if not values:
        raise ValueError("values: need at least one seed's value")
    array = np.asarray(values)
    return {"values": values, "mean": float(array.mean()), "std": float(array.std(ddof=1)) if len(values) > 1 else None,
            "min": float(array.min()), "max": float(array.max())}


def summarize(per_seed: list[dict]) -> dict:
    """Per robot and subset, the :func:`spread` of the rows' accuracies (subsets every row has)."""
    out: dict = {}
    for view in ("ground", "aerial"):
        for subset, suffix in SUBSETS.items():
            name = f"{view}_accuracy{suffix}"
            if per_seed and all(name in row for row in per_seed):
                out.setdefault(view, {})[subset] = spread([row[name] for row in per_seed])
    return out


def run_seeds(out_dir, *, data_dir, ground_run, aerial_run, classifier_cfg: ClassifierConfig = ClassifierConfig(),
              seed: int = 0, progress: bool = True, arrays: dict | None = None,
              log: Callable[[str], None] = _log.info, run_dir=None) -> dict:
    """Trains the extra seeds' classifiers into ``out_dir`` and writes ``seeds.json`` there.

    Args:
      out_dir: the stage folder (an interrupted run resumes each classifier from its last
        checkpoint).
      data_dir: the dataset (its ``train`` and ``test`` splits).
      ground_run, aerial_run: the run's own classifiers (seed ``seed``).
      classifier_cfg: the classifiers' settings (the train stages'); ``classifier_cfg.seeds``
        is how many seeds in all.
      seed: the run's seed, the first of the seeds.
      progress: progress bars.
      arrays: the ``train`` split already loaded (``data.load_arrays``), or ``None``.
      log: messages.
      run_dir: the run folder when the seeds are a stage of one: ``seeds.json`` records the
        classifiers' folders relative to it (:func:`jaxtrail.contracts.run_relative`); None: as given.

    Returns:
      The ``seeds.json`` payload (see the module docstring).
    """
    from jaxtrail import data

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    runs = {0: {"ground": str(ground_run), "aerial": str(aerial_run)}}
    if classifier_cfg.seeds > 1 and arrays is None:
        arrays = data.load_arrays(str(data_dir), "train")
    for k in range(1, classifier_cfg.seeds):
        runs[k] = {}
        for view in train.VIEWS:
            folder = out_dir / f"{view}-seed{seed + k}"
            log(f"seeds: training the {view} classifier with seed {seed + k} -> {folder}")
            train_classifier(data_dir, folder, view, classifier_cfg, seed=seed + k, progress=progress, arrays=arrays,
                             log=log)
            runs[k][view] = str(folder)
    test = data.load(str(data_dir), "test")
    per_seed = []
    for k, folders in runs.items():
        stats = test_accuracies(test, contracts.load_classifier(folders["ground"]), contracts.load_classifier(folders["aerial"]),
                                where=f"{data_dir} test")
        per_seed.append({"seed": seed + k, **stats})
        log(f"seeds: seed {seed + k}: ground {stats['ground_accuracy']:.4f}, aerial {stats['aerial_accuracy']:.4f} "
            "on the test split")
    recorded = {str(seed + k): {view: contracts.run_relative(folder, run_dir) if run_dir is not None else folder
                                for view, folder in folders.items()} for k, folders in runs.items()}
    payload = {"seeds": [seed + k for k in runs], "runs": recorded,
               "per_seed": per_seed, "spread": summarize(per_seed)}
    io.write_json(os.path.join(out_dir, SEEDS_FILE), payload)
    return payload


# The seeds stage of jaxtrail reproduce (jaxtrail.pipeline.STAGES).
INPUTS = ("data", "train_ground", "train_aerial")
SECTIONS = ("classifier", "seed")


def enabled(cfg) -> bool:
    """The stage runs only where the run asks for more than one classifier seed."""
    return cfg.classifier.seeds > 1


def run(cfg, inputs: dict, out, ctx) -> None:
    """:func:`run_seeds` on the run's dataset and its own two classifiers."""
    from jaxtrail.stages.classifier import train_split

    run_seeds(out, data_dir=inputs["data"], ground_run=inputs["train_ground"], aerial_run=inputs["train_aerial"],
              classifier_cfg=cfg.classifier, seed=cfg.seed, progress=cfg.progress,
              arrays=train_split(ctx, inputs["data"]), log=ctx.log, run_dir=Path(out).parent)

__all__ = ["SEEDS_FILE", "SUBSETS", "run_seeds", "spread", "summarize", "test_accuracies"]
