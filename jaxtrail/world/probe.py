"""A label-leak probe: can a linear classifier on tiny thumbnails tell ML from MR?

A limited-view ground image (docs/METHOD.md, labels) shows no trail, so nothing in it should say
which way the aerial robot will tell the ground robot to turn. If the scenery is laid out
differently on the trail's side (trees only in a corridor along the trail, say), a camera
turned away from the trail sees a side cue, and a classifier can learn the label from
the scenery instead of the trail. The probe measures that: 8x8 thumbnails (OpenCV
``INTER_AREA``), flattened and standardised, logistic regression, cross-validated with
folds disjoint by location (``GroupKFold``), so it scores what generalises to new
scenes. Chance is 50% on the balanced ML/MR limited-view sets; the same probe on the
aerial images of the same pairs (which do show the trail) is well above chance, so the
probe has power.

Needs scikit-learn (a test dependency), imported when the probe runs.
"""

from __future__ import annotations

import numpy as np

from jaxtrail.world.config import Preset, SplitSpec, WorldConfig


def thumbnails(images: np.ndarray, size: int = 8) -> np.ndarray:
    """``UInt8[Array, "n h w 3"]`` -> ``Float32[Array, "n size*size*3"]`` area-averaged thumbnails."""
    import cv2

    images = np.asarray(images)
    out = np.stack([cv2.resize(im, (size, size), interpolation=cv2.INTER_AREA) for im in images])
    return out.reshape(len(images), -1).astype(np.float32)


def side_probe(images: np.ndarray, labels: np.ndarray, groups: np.ndarray, *, folds: int = 5,
               size: int = 8, C: float = 1.0) -> tuple[float, np.ndarray]:
    """Location-disjoint cross-validated accuracy of a linear probe on thumbnails.

    Args:
      images: ``UInt8[Array, "n h w 3"]``.
      labels: int [n] class ids (the limited-view ML/MR labels).
      groups: int [n] location ids; no fold has a location in both its train and test part.
      folds: number of ``GroupKFold`` folds.
      size: thumbnail side.
      C: inverse L2 penalty of ``LogisticRegression``.

    Returns:
      ``(mean accuracy over the folds, per-fold accuracies)``. Deterministic.
    """
    from sklearn.linear_model import LogisticRegression
    from sklearn.model_selection import GroupKFold
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    x = thumbnails(images, size)
    y = np.asarray(labels)
    scores = []
    for train, test in GroupKFold(n_splits=folds).split(x, y, np.asarray(groups)):
        clf = make_pipeline(StandardScaler(), LogisticRegression(C=C, max_iter=2000))
        clf.fit(x[train], y[train])
        scores.append(float(np.mean(clf.predict(x[test]) == y[test])))
    scores = np.asarray(scores)
    return float(scores.mean()), scores


def limited_view_preset(world: WorldConfig, locations: int = 40, pairs_per_location: int = 40) -> Preset:
    """A one-split preset of only limited-view locations, for :func:`side_probe`."""
    return Preset(name="side-probe", world=world,
                  splits={"train": SplitSpec(0, 1, locations, pairs_per_location)})
