"""The classifier stage: one robot's CNN trained on a dataset's ``train`` split.

Run by ``jaxtrail train`` (:mod:`jaxtrail.cli.train`) and ``jaxtrail reproduce``. Reads the
dataset (docs/DATA.md), writes the run folder of :func:`jaxtrail.train.fit` (``run.json``,
``checkpoints/``, ``metrics.json``, ``params/``: docs/CONTRACTS.md), resuming from its last
checkpoint.
"""

from __future__ import annotations

import logging
import os

from jaxtrail import train
from jaxtrail.configs import ClassifierConfig

_log = logging.getLogger(__name__)


def train_classifier(data_dir: str | os.PathLike, out_dir: str | os.PathLike, view: str,
                     classifier_cfg: ClassifierConfig = ClassifierConfig(), *, seed: int = 0, progress: bool = True,
                     arrays: dict | None = None, log=_log.info):
    """Trains ``view``'s classifier (``"ground"`` or ``"aerial"``) into ``out_dir``.

    Args:
      data_dir: the dataset.
      out_dir: the run folder (an interrupted run there resumes).
      view: which robot's images.
      classifier_cfg: network, epochs, augmentation and solver.
      seed: the run's seed.
      progress: progress bars.
      arrays: the ``train`` split already loaded (``data.load_arrays``), to share it
        between the two views; ``None`` reads it.
      log: messages ("resumed from epoch k").

    Returns:
      ``(params, metrics)`` of :func:`jaxtrail.train.fit`.
    """
    if view not in train.VIEWS:
        raise ValueError(f"view: expected one of {train.VIEWS}, got {view!r}")
    if arrays is None:
        from jaxtrail import data

        arrays = data.load_arrays(str(data_dir), "train")
    return train.fit(classifier_cfg.train, train.view_data(arrays, view), str(out_dir), seed=seed,
                     hparams=classifier_cfg.hparams(), view=view, progress=progress, log=log)


# The train_ground and train_aerial stages of jaxtrail reproduce (jaxtrail.pipeline.STAGES).
INPUTS = ("data",)
#: The sections its key draws on; :func:`config_key` hashes the classifier with one seed.
SECTIONS = ("classifier", "seed")


def config_key(cfg, view: str) -> dict:
    """The key of ``view``'s stage: the classifier section with one seed (the count of seeds is
    the seeds stage's, so a run's own classifiers stay cached when it changes) and the seed."""
    import dataclasses

    from jaxtrail import configs

    return {"view": view, "classifier": configs.section_key(dataclasses.replace(cfg.classifier, seeds=1)),
            "seed": cfg.seed}


def train_split(ctx, data_dir) -> dict:
    """The dataset's ``train`` split, read once per reproduction for the classifier stages (``ctx.cache``)."""
    if "train" not in ctx.cache:
        from jaxtrail import data

        ctx.cache["train"] = data.load_arrays(str(data_dir), "train")
    return ctx.cache["train"]


def run(cfg, inputs: dict, out, ctx, view: str) -> None:
    """Trains ``view``'s classifier on ``inputs["data"]`` into ``out`` (resuming there)."""
    train_classifier(inputs["data"], out, view, cfg.classifier, seed=cfg.seed, progress=cfg.progress,
                     arrays=train_split(ctx, inputs["data"]), log=ctx.log)

__all__ = ["train_classifier"]
