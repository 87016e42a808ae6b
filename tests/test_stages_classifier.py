"""The classifier stage refuses, before training, a dataset the later stages cannot use."""

import pytest

from jaxtrail.stages import classifier


def _summary(**locations):
    return {"splits": {name: {"num_examples": 10 * n, "num_locations": n} for name, n in locations.items()}}


def test_a_fit_split_of_one_location_is_refused_before_training():
    """One location per split failed in the fuse stage, after both classifiers had trained."""
    classifier.check_splits(_summary(train=3, fusion=2, test=1), "D")
    classifier.check_splits(_summary(train=2, test=1), "D")  # no fusion split: the heads train on train
    with pytest.raises(ValueError, match=r"D: the fusion split, which the fusion heads train on, has 1 location"):
        classifier.check_splits(_summary(train=5, fusion=1, test=2), "D")
    with pytest.raises(ValueError, match=r"D: the train split, which the fusion heads train on, has 1 location"):
        classifier.check_splits(_summary(train=1, test=2), "D")
    with pytest.raises(ValueError, match=r"D: the dataset has no test split \(it has \['fusion', 'train'\]\)"):
        classifier.check_splits(_summary(train=3, fusion=2), "D")
