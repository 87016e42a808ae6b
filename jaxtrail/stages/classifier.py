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


__all__ = ["train_classifier"]
