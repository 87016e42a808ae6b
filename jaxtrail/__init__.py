"""jaxtrail: cooperative ground/aerial trail following as pure JAX functions.

A JAX/Flax reimplementation of DL-Cooper (IJCNN 2018) and SF-Cooper (Sensors 2019):
each robot's CNN classifies its camera image into move-left / go-straight /
move-right; when the ground robot's confidence is under a threshold, its output is
fused with the aerial robot's by an SVM, a softmax or a four-layer DNN.

Submodules (imported on first use, so ``import jaxtrail`` stays light):

* ``labels``     class ids (ML=0, GS=1, MR=2), the angle -> label rule, mirroring.
* ``world``      the synthetic paired ground/aerial trail world (pure JAX renderer).
* ``data``       datasets on disk (TFDS ``paired_trails``), real-data layouts, batches.
* ``augment``    keyed, jittable augmentation (mirror with label swap, affine, noise).
* ``models``     the classifiers (Caffe-faithful AlexNet, small CNNs) as init/apply.
* ``train``      ``make_train`` and ``make_trainer``: the pure classifier training (the checkpointed,
  resumable loop is the classifier stage's, ``stages.classifier.fit``).
* ``fusion``     the fusion heads: ``fusion.svm``, ``fusion.softmax``, ``fusion.dnn``.
* ``gate``       the confidence gate, vectorised over threshold grids.
* ``surface``    the accuracy/threshold surface and Theorem 1 quantities in one pass.
* ``theory``     Theorems 1 and 2 and DL-Cooper's eq. 7 threshold choice.
* ``latency``    measured per-decision latency (Theorem 2, Fig. 12).
* ``sweep``      heads x seeds x hparams fitted and surfaced in one call.
* ``drive``      the closed loop: courses, controller, gymnax environment, episodes.
* ``contracts``  the one reader (and writer) of each file passed between stages.
* ``stages``     one module per stage of ``jaxtrail reproduce`` (``stages.extract``: per-sample
  probabilities and features of both robots).
* ``pipeline``   ``jaxtrail reproduce``: every stage, cached; ``report``/``figures``.
* ``runtime``    the XLA:CPU flags ``import jaxtrail`` sets before JAX starts (opt out:
  ``JAXTRAIL_XLA_FLAGS=0``).
"""

from __future__ import annotations

import importlib

from jaxtrail import runtime

runtime.apply()  # XLA:CPU flags, before anything imports JAX (jaxtrail.runtime says which and why)

from jaxtrail import labels  # noqa: E402
from jaxtrail.labels import CLASS_NAMES, GS, ML, MR, NUM_CLASSES, label_from_angle, mirror_label  # noqa: E402

try:  # one version source: the package metadata (pyproject.toml)
    from importlib.metadata import PackageNotFoundError, version as _version

    __version__ = _version("jaxtrail")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0+unknown"

_SUBMODULES = ("world", "data", "augment", "models", "train", "checkpoint", "fusion", "gate", "surface", "theory",
               "latency", "sweep", "drive", "contracts", "stages", "pipeline", "report", "figures", "paper")


def __getattr__(name: str):
    if name in _SUBMODULES:
        return importlib.import_module(f"jaxtrail.{name}")
    raise AttributeError(f"module 'jaxtrail' has no attribute {name!r}")


__all__ = ["CLASS_NAMES", "GS", "ML", "MR", "NUM_CLASSES", "label_from_angle", "labels", "mirror_label",
           *_SUBMODULES]
