"""jaxtrail: cooperative ground/aerial trail following as pure JAX functions.

Submodules (import them directly, e.g. ``from jaxtrail import world``):

* ``labels``   class ids, the angle -> label rule, mirroring.
* ``world``    the synthetic paired ground/aerial trail world (pure JAX renderer).
"""

from jaxtrail import labels
from jaxtrail.labels import CLASS_NAMES, GS, ML, MR, NUM_CLASSES, label_from_angle, mirror_label

__version__ = "0.1.0"

__all__ = [
    "CLASS_NAMES",
    "GS",
    "ML",
    "MR",
    "NUM_CLASSES",
    "label_from_angle",
    "labels",
    "mirror_label",
]
