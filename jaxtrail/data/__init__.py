"""Datasets on disk: the ``paired_trails`` TFDS builder, real-data layouts, batches.

* :func:`build` writes a dataset (synthetic world, paired folder layout, or IDSIA
  frames) into a data dir as TFDS ``array_record`` files, atomically, without
  TensorFlow. ``jaxtrail data build`` is its command line.
* :func:`load` opens one split of whatever a data dir holds as a random-access source;
  :func:`info` summarises it (``jaxtrail data info``).
* :func:`batches` streams fixed-shape (padded and masked for evaluation) batches;
  :func:`load_arrays` / :func:`load_to_device` hold a whole small split in memory.

Layouts for real data are documented in ``docs/DATA.md`` and in
``jaxtrail.data.folder`` and ``jaxtrail.data.idsia``.
"""

from jaxtrail.data.batching import batches, load_arrays, load_to_device, stack_source
from jaxtrail.data.builder import (
    BUILDER_NAME,
    DEFAULT_REAL_IMAGE_SIZE,
    SOURCES,
    VERSION,
    DatasetBusyError,
    PairedTrails,
    PairedTrailsConfig,
    build,
    config_name,
    dataset_path,
)
from jaxtrail.data.images import read_image
from jaxtrail.data.source import PairedSource, find_datasets, format_info, info, load

__all__ = [
    "BUILDER_NAME",
    "DEFAULT_REAL_IMAGE_SIZE",
    "DatasetBusyError",
    "PairedSource",
    "PairedTrails",
    "PairedTrailsConfig",
    "SOURCES",
    "VERSION",
    "batches",
    "build",
    "config_name",
    "dataset_path",
    "find_datasets",
    "format_info",
    "info",
    "load",
    "load_arrays",
    "load_to_device",
    "read_image",
    "stack_source",
]
