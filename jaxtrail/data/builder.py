"""The ``paired_trails`` TFDS builder and the atomic build that writes it.

The builder writes ``array_record`` files and runs without TensorFlow: images are raw
``uint8`` tensors (``tfds.features.Tensor``, optionally zlib-compressed), never
``tfds.features.Image`` (which needs TensorFlow to encode). Real images are decoded
and resized by OpenCV at build time (``jaxtrail.data.images``).

Configs (``BuilderConfig.name``):

* ``synthetic_<preset>``: the synthetic world (``jaxtrail.world.iter_split``), splits
  ``train``, ``fusion``, ``test``; deterministic for ``(preset, seed)``.
* ``folder``: a user's ground/aerial pairs in the paired folder layout (``manual_dir``).
* ``idsia``: ground-only IDSIA forest-trail frames (``manual_dir``), split by run.

Every config is built from its arguments (seed, image size, runs...), so none is
pre-registered; the arguments are stored in the dataset's ``metadata.json`` and in
``jaxtrail_summary.json`` beside it.

On disk: ``<data_dir>/paired_trails/<config>/<version>/``. :func:`build` writes into a
hidden temporary folder inside ``data_dir`` and renames the finished version folder
into place only once everything, including ``jaxtrail_summary.json`` (which readers
require), is written. A failed or interrupted build leaves at most a hidden
``.paired_trails-build-*`` folder, which no reader looks at.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import importlib
import logging
import os
import shutil
import tempfile
import typing
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import tensorflow_datasets as tfds
from etils import epath
from tensorflow_datasets.core import writer as tfds_writer
from tensorflow_datasets.proto import tf_example_pb2

from jaxtrail import io, specs
from jaxtrail.labels import CLASS_NAMES, GS, NUM_CLASSES, check_labels
from jaxtrail.data import folder as folder_layout
from jaxtrail.data import idsia as idsia_layout
from jaxtrail.data.images import check_image_size, read_image
from jaxtrail.data.tree import SourceTree

BUILDER_NAME = "paired_trails"
VERSION = "1.0.0"
SUMMARY_FILE = "jaxtrail_summary.json"
SOURCES = typing.get_args(specs.DataSource)
# Real images are rescaled to the papers' 224x224 unless told otherwise (docs/METHOD.md, per-robot classifiers).
DEFAULT_REAL_IMAGE_SIZE = (224, 224)
_WORLD_BATCH = 64
_DECODE_CHUNK = 64
_WORLD_KEYS = ("ground", "aerial", "label", "alpha_deg", "location", "limited_view")


def _world():
    """``jaxtrail.world``, imported when first needed (tests may substitute a fake)."""
    return importlib.import_module("jaxtrail.world")


@dataclasses.dataclass(eq=False)
class PairedTrailsConfig(tfds.core.BuilderConfig):
    """What to build. ``name`` is ``synthetic_<preset>``, ``folder`` or ``idsia``.

    Attributes:
      source: ``"synthetic"``, ``"folder"`` or ``"idsia"``.
      preset: world preset name (synthetic only).
      seed: world seed (synthetic only).
      world: ``(knob, value)`` pairs overriding the preset's world (synthetic only).
      image_size: ``(H, W)`` stored for real images (synthetic: the preset's size).
      test_runs: IDSIA runs for ``test`` (None: the default split by run).
      fusion_runs: IDSIA runs for ``fusion`` (None: no fusion split).
      compress: zlib-compress the stored images (smaller files, slower reads).
      num_workers: threads reading real images (OpenCV releases the GIL; JPEG decoding
        itself is one at a time, as its warnings are read back, docs/DATA.md).
      follow_external_links: read links in ``manual_dir`` whose target is outside it
        (real sources; default: such a link is an error, docs/DATA.md).
      allow_missing_classes: IDSIA only: accept a class with no frames, or a split of
        one class (default: an error naming the missing class).
    """

    source: str = "synthetic"
    preset: str = "quick"
    seed: int = 0
    world: tuple[tuple[str, object], ...] = ()
    image_size: tuple[int, int] = DEFAULT_REAL_IMAGE_SIZE
    test_runs: tuple[str, ...] | None = None
    fusion_runs: tuple[str, ...] | None = None
    compress: bool = False
    num_workers: int = 2
    follow_external_links: bool = False
    allow_missing_classes: bool = False


def config_name(source: str, preset: str | None = None) -> str:
    """The config (and folder) name for a source: ``synthetic_quick``, ``folder``, ``idsia``."""
    if source == "synthetic":
        return f"synthetic_{preset}"
    return source


def make_config(source: str, *, preset: str = "quick", seed: int = 0, world=None,
                image_size=None, test_runs=None, fusion_runs=None,
                compress: bool = False, num_workers: int | None = None,
                follow_external_links: bool = False,
                allow_missing_classes: bool = False) -> PairedTrailsConfig:
    """Validates build arguments and returns the config; raises ``ValueError`` naming the field."""
    if source not in SOURCES:
        raise ValueError(f"source must be one of {SOURCES}, got {source!r}")
    if source == "synthetic":
        presets = _world().PRESETS
        if preset not in presets:
            raise ValueError(f"preset: unknown world preset {preset!r}; choose one of {sorted(presets)}")
        if image_size is not None:
            raise ValueError("image_size: synthetic images have the preset's size; "
                             "choose another preset instead")
        world = tuple(sorted(dict(world or {}).items()))
        # Validates the knobs (unknown names, bad values) before anything is built.
        base = _world().get_preset(preset, **dict(world)) if world else presets[preset]
        image_size = tuple(int(v) for v in base.world.image_size)
    else:
        if world:
            raise ValueError("world: world knobs apply to source 'synthetic' only")
        world = ()
        image_size = DEFAULT_REAL_IMAGE_SIZE if image_size is None else image_size
    image_size = check_image_size(image_size)
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if source != "idsia" and (test_runs is not None or fusion_runs is not None):
        raise ValueError("test_runs / fusion_runs apply to source 'idsia' only")
    if source != "idsia" and allow_missing_classes:
        raise ValueError("allow_missing_classes applies to source 'idsia' only")
    if source == "synthetic" and follow_external_links:
        raise ValueError("follow_external_links applies to sources 'folder' and 'idsia' (they read files)")
    if num_workers is None:
        num_workers = max(1, min(4, os.cpu_count() or 1))
    if int(num_workers) < 1:
        raise ValueError(f"num_workers must be >= 1, got {num_workers!r}")
    as_runs = lambda runs: None if runs is None else tuple(str(r).strip() for r in runs)
    return PairedTrailsConfig(
        name=config_name(source, preset),
        description=f"jaxtrail paired trails from source {source!r}",
        source=source, preset=preset if source == "synthetic" else "", seed=int(seed), world=world,
        image_size=image_size, test_runs=as_runs(test_runs), fusion_runs=as_runs(fusion_runs),
        compress=bool(compress), num_workers=int(num_workers),
        follow_external_links=bool(follow_external_links),
        allow_missing_classes=bool(allow_missing_classes),
    )


class _SplitTally:
    """Counts per split, kept while examples are generated (for the summary and checks)."""

    def __init__(self):
        self.num_examples = 0
        self.label_counts = np.zeros(NUM_CLASSES, np.int64)
        self.limited_label_counts = np.zeros(NUM_CLASSES, np.int64)
        self.locations: set[int] = set()
        self.limited_locations: set[int] = set()

    def add(self, label: int, location: int, limited_view: bool):
        self.num_examples += 1
        self.label_counts[label] += 1
        self.locations.add(int(location))
        if limited_view:
            self.limited_label_counts[label] += 1
            self.limited_locations.add(int(location))

    def as_json(self) -> dict:
        names = lambda counts: {CLASS_NAMES[i]: int(c) for i, c in enumerate(counts)}
        return {
            "num_examples": self.num_examples,
            "label_counts": names(self.label_counts),
            "limited_view": int(self.limited_label_counts.sum()),
            "limited_view_label_counts": names(self.limited_label_counts),
            "num_locations": len(self.locations),
            "locations": sorted(self.locations),
            "limited_view_locations": sorted(self.limited_locations),
        }


def features_dict(image_size, compress: bool, has_aerial: bool) -> tfds.features.FeaturesDict:
    """The features of a ``paired_trails`` dataset (what ``features.json`` describes).

    Args:
      image_size: ``(H, W)`` of the stored images.
      compress: zlib-compressed images.
      has_aerial: an ``aerial`` image (False for ground-only IDSIA data).
    """
    height, width = (int(v) for v in image_size)
    encoding = tfds.features.Encoding.ZLIB if compress else tfds.features.Encoding.NONE
    image = lambda: tfds.features.Tensor(shape=(height, width, 3), dtype=np.uint8, encoding=encoding)
    features = {
        "ground": image(),
        "label": tfds.features.ClassLabel(names=list(CLASS_NAMES)),
        "location": tfds.features.Scalar(dtype=np.int32),
        "limited_view": tfds.features.Scalar(dtype=np.bool_),
        "alpha_deg": tfds.features.Scalar(dtype=np.float32),
    }
    if has_aerial:
        features["aerial"] = image()
    return tfds.features.FeaturesDict(features)


def canonical_example_bytes(serialized: bytes) -> bytes:
    """The same ``tf.train.Example`` serialized with its feature map sorted by key.

    A protobuf map (the Example's ``features.feature``) is serialized in an order that
    depends on a hash seed chosen per process, so one example serialized by two processes
    differs in bytes though it decodes equal. Deterministic serialization sorts the map,
    which makes a build's record files the same bytes for the same config (docs/DATA.md,
    where it goes, and what a failed build leaves).
    """
    return tf_example_pb2.Example.FromString(serialized).SerializeToString(deterministic=True)


class _CanonicalExampleWriter(tfds_writer.ExampleWriter):
    """TFDS's example writer, fed each record in :func:`canonical_example_bytes` form."""

    def write(self, path, examples):
        return super().write(path, ((key, canonical_example_bytes(serialized))
                                    for key, serialized in examples))


class _LocalDatasetInfo(tfds.core.DatasetInfo):
    """TFDS's DatasetInfo without its GCS lookup: a builder whose folder holds no info yet
    calls ``initialize_from_bucket``, which makes an empty temporary folder and never removes
    it (one left in the system's temporary folder per new build); jaxtrail's datasets are
    never on GCS."""

    def initialize_from_bucket(self) -> None:
        return None


class PairedTrails(tfds.core.GeneratorBasedBuilder):
    """Paired ground/aerial trail images (or ground-only IDSIA frames), TensorFlow-free."""

    VERSION = tfds.core.Version(VERSION)
    RELEASE_NOTES = {str(VERSION): "Synthetic, paired-folder and IDSIA sources; raw uint8 images."}
    BUILDER_CONFIG_CLASS = PairedTrailsConfig
    # TFDS 4.9's own ``code_path`` lookup for a builder inside a package imports the
    # ``importlib_resources`` backport, which Python >= 3.9 installs do not have; the
    # path only locates an optional checksums file next to this module.
    code_path = epath.Path(__file__)
    MANUAL_DOWNLOAD_INSTRUCTIONS = (
        "folder: <manual_dir>/<split>/<location>/{ground,aerial}/<name>.jpg + labels.csv; "
        "idsia: <manual_dir>/<run>/videos/{lc,sc,rc}/<clip>/<frame>.jpg (see docs/DATA.md)."
    )

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.tallies: dict[str, _SplitTally] = {}
        self.layout_metadata: dict[str, Any] = {}

    # -- TFDS hooks ---------------------------------------------------------------
    def _example_writer(self) -> tfds_writer.ExampleWriter:
        return _CanonicalExampleWriter(file_format=self.info.file_format)

    def _info(self) -> tfds.core.DatasetInfo:
        config: PairedTrailsConfig = self.builder_config
        return _LocalDatasetInfo(
            builder=self,
            description="Cooperative trail following pairs (DL-Cooper / SF-Cooper), jaxtrail.",
            features=features_dict(config.image_size, config.compress, config.source != "idsia"),
            # Keep generation order: index i of a split is the i-th generated example.
            disable_shuffling=True,
            metadata=tfds.core.MetadataDict(build_arguments=_config_json(config)),
        )

    def _split_generators(self, dl_manager):
        config: PairedTrailsConfig = self.builder_config
        if config.source == "synthetic":
            preset = _world().PRESETS[config.preset]
            return {split: self._generate_examples(split=split) for split in preset.splits}
        manual_dir = Path(dl_manager.manual_dir)
        tree = SourceTree(manual_dir, config.follow_external_links)
        if config.source == "folder":
            records, location_names = folder_layout.scan_folder(
                manual_dir, follow_external_links=config.follow_external_links, skipped=tree.skipped)
            self.layout_metadata = {"location_names": location_names}
        else:
            records = idsia_layout.scan_idsia(
                manual_dir, config.test_runs, config.fusion_runs,
                follow_external_links=config.follow_external_links,
                allow_missing_classes=config.allow_missing_classes, skipped=tree.skipped)
            self.layout_metadata = {
                "runs": {split: sorted({r.run for r in recs}, key=int) for split, recs in records.items()}
            }
        self.layout_metadata.update(tree.skipped_summary())
        if tree.skipped:
            logging.getLogger(__name__).warning(
                "%s: skipped %d stray or loose file(s) (Thumbs.db, desktop.ini, .DS_Store, hidden files, files "
                "beside the split, location, ground/ and aerial/ folders), e.g. %s",
                manual_dir, len(tree.skipped), ", ".join(self.layout_metadata["skipped_examples"][:3]))
        return {split: self._generate_examples(split=split, records=recs)
                for split, recs in records.items()}

    def _generate_examples(self, split: str, records=None):
        config: PairedTrailsConfig = self.builder_config
        tally = _SplitTally()
        examples = (self._synthetic_examples(split) if config.source == "synthetic"
                    else self._real_examples(records))
        for index, example in enumerate(examples):
            tally.add(int(example["label"]), int(example["location"]), bool(example["limited_view"]))
            yield index, example
        if tally.num_examples == 0:
            raise ValueError(f"split {split!r} is empty: the source gave no examples")
        for other, other_tally in self.tallies.items():
            shared = tally.locations & other_tally.locations
            if shared:
                raise ValueError(
                    f"locations {sorted(shared)[:10]} are in both split {other!r} and split "
                    f"{split!r}; splits must be disjoint by location (docs/METHOD.md, data)"
                )
        self.tallies[split] = tally

    # -- sources --------------------------------------------------------------------
    def _synthetic_examples(self, split: str) -> Iterator[dict]:
        config: PairedTrailsConfig = self.builder_config
        height, width = config.image_size
        preset = _world().get_preset(config.preset, **dict(config.world)) if config.world else config.preset
        batches = _world().iter_split(preset, split, seed=config.seed, batch_size=_WORLD_BATCH)
        for batch_number, batch in enumerate(batches):
            where = f"world preset {config.preset!r} split {split!r} batch {batch_number}"
            missing = [k for k in _WORLD_KEYS if k not in batch]
            if missing:
                raise ValueError(f"{where}: missing keys {missing}")
            arrays = {k: np.asarray(batch[k]) for k in _WORLD_KEYS}
            n = arrays["label"].shape[0]
            for k in ("ground", "aerial"):
                if arrays[k].shape != (n, height, width, 3) or arrays[k].dtype != np.uint8:
                    raise ValueError(f"{where}: {k} is {arrays[k].dtype}{list(arrays[k].shape)}, "
                                     f"expected uint8{[n, height, width, 3]}")
            labels = check_labels(arrays["label"], where)
            limited = arrays["limited_view"].astype(bool)
            if np.any(limited & (labels == GS)):
                raise ValueError(f"{where}: a limited-view pair is labelled GS (docs/METHOD.md, labels)")
            for i in range(n):
                yield {
                    "ground": arrays["ground"][i],
                    "aerial": arrays["aerial"][i],
                    "label": int(labels[i]),
                    "location": np.int32(arrays["location"][i]),
                    "limited_view": bool(limited[i]),
                    "alpha_deg": np.float32(arrays["alpha_deg"][i]),
                }

    def _real_examples(self, records) -> Iterator[dict]:
        config: PairedTrailsConfig = self.builder_config
        size = config.image_size
        paired = config.source == "folder"

        def decode(record):
            if paired:
                return read_image(record.ground_path, size), read_image(record.aerial_path, size)
            return read_image(record.path, size), None

        # Ordered, bounded read-ahead: decode one chunk on the pool while writing the last.
        with concurrent.futures.ThreadPoolExecutor(config.num_workers) as pool:
            for start in range(0, len(records), _DECODE_CHUNK):
                chunk = records[start:start + _DECODE_CHUNK]
                for record, (ground, aerial) in zip(chunk, pool.map(decode, chunk)):
                    example = {
                        "ground": ground,
                        "label": int(record.label),
                        "location": np.int32(record.location),
                        "limited_view": bool(getattr(record, "limited_view", False)),
                        "alpha_deg": np.float32(np.nan),  # real data has no trail angle
                    }
                    if paired:
                        example["aerial"] = aerial
                    yield example


def _config_json(config: PairedTrailsConfig) -> dict:
    return {
        "source": config.source,
        "preset": config.preset,
        "seed": config.seed,
        "world": {k: list(v) if isinstance(v, tuple) else v for k, v in config.world},
        "image_size": list(config.image_size),
        "test_runs": None if config.test_runs is None else list(config.test_runs),
        "fusion_runs": None if config.fusion_runs is None else list(config.fusion_runs),
        "compress": config.compress,
        "follow_external_links": config.follow_external_links,
        "allow_missing_classes": config.allow_missing_classes,
    }


@contextlib.contextmanager
def quiet_tfds_logs():
    """Hides TFDS's absl log lines (e.g. "Using custom data configuration": every config is)."""
    logger = logging.getLogger("absl")
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        yield
    finally:
        logger.setLevel(level)


def _write_json_atomic(path: Path, payload: dict):
    io.write_json(path, payload)


def dataset_path(data_dir: str | os.PathLike, name: str) -> Path:
    """``<data_dir>/paired_trails/<config name>/<version>``."""
    return Path(data_dir) / BUILDER_NAME / name / VERSION


class DatasetBusyError(FileExistsError):
    """Another build of the same dataset is running (it holds the build's lock file)."""


def _lock_path(data_dir: Path, name: str) -> Path:
    return data_dir / f".{BUILDER_NAME}-{name}.lock"


@contextlib.contextmanager
def _build_lock(data_dir: Path, name: str):
    """An exclusive lock on ``<data_dir>/.paired_trails-<name>.lock`` for one build of one dataset.

    ``fcntl.flock``: released by the kernel when the process ends, so a killed build never
    leaves a stale lock behind. The (empty, hidden) lock file stays, so that two builds
    always lock the same file.
    """
    import fcntl

    path = _lock_path(data_dir, name)
    handle = open(path, "a+b")
    try:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise DatasetBusyError(f"{dataset_path(data_dir, name)}: another build of this dataset is running "
                                   f"(it holds {path}); wait for it to finish") from None
        try:
            yield path
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)
    finally:
        handle.close()


def build(source: str, data_dir: str | os.PathLike, *, preset: str = "quick", seed: int = 0, world=None,
          manual_dir: str | os.PathLike | None = None, image_size=None, test_runs=None,
          fusion_runs=None, compress: bool = False, overwrite: bool = False,
          num_workers: int | None = None, follow_external_links: bool = False,
          allow_missing_classes: bool = False) -> Path:
    """Builds a ``paired_trails`` dataset into ``data_dir``, atomically.

    Args:
      source: ``"synthetic"``, ``"folder"`` or ``"idsia"``.
      data_dir: where datasets live; created if missing.
      preset: world preset (synthetic).
      seed: world seed (synthetic); the same seed gives a byte-identical dataset.
      world: ``{knob: value}`` overriding the preset's world knobs (synthetic).
      manual_dir: the layout's root folder (folder, idsia); only ever read.
      image_size: ``(H, W)`` for real images (default 224x224).
      test_runs: IDSIA runs for ``test`` (default: the last quarter of the runs).
      fusion_runs: IDSIA runs for ``fusion`` (default: none).
      compress: zlib-compress the stored images.
      overwrite: replace an existing dataset of the same config.
      num_workers: image decoding threads (real data).
      follow_external_links: read links in ``manual_dir`` that point outside it (default:
        such a link is an error naming it and its target).
      allow_missing_classes: IDSIA: accept a camera (class) with no frames in any run, or
        a split of one class (default: an error naming the missing class).

    Returns:
      The finished dataset folder ``<data_dir>/paired_trails/<config>/<version>``.

    Raises:
      ValueError: bad arguments, or any bad input (naming the file and the problem).
      FileExistsError: the dataset exists, or appeared while this build ran, and
        ``overwrite`` is False.
      DatasetBusyError: another build of the same dataset is running (a lock).
    """
    config = make_config(source, preset=preset, seed=seed, world=world, image_size=image_size,
                         test_runs=test_runs, fusion_runs=fusion_runs, compress=compress,
                         num_workers=num_workers, follow_external_links=follow_external_links,
                         allow_missing_classes=allow_missing_classes)
    if source == "synthetic":
        if manual_dir is not None:
            raise ValueError("manual_dir: the synthetic source reads no files; leave it out")
    else:
        if manual_dir is None:
            raise ValueError(f"manual_dir: source {source!r} needs the folder holding the images")
        manual_dir = Path(manual_dir).resolve()
        if not manual_dir.is_dir():
            raise ValueError(f"{manual_dir}: manual_dir is not a folder")
    data_dir = Path(data_dir).resolve()
    final = dataset_path(data_dir, config.name)
    if final.exists() and not overwrite:
        raise FileExistsError(f"{final}: dataset exists; pass overwrite=True (--overwrite) to replace it")
    if manual_dir is not None and (data_dir == manual_dir or manual_dir in data_dir.parents):
        raise ValueError(f"data_dir {data_dir} is inside manual_dir {manual_dir}; "
                         "the source folder is never written to")
    created = not data_dir.exists()
    data_dir.mkdir(parents=True, exist_ok=True)
    try:
        with _build_lock(data_dir, config.name):
            return _build_locked(config, data_dir, final, manual_dir, overwrite)
    except BaseException:
        lock = _lock_path(data_dir, config.name)
        if created and data_dir.is_dir() and all(p == lock for p in data_dir.iterdir()):
            lock.unlink(missing_ok=True)
            data_dir.rmdir()  # a failed build into a new folder leaves no folder behind
        raise


def _build_locked(config, data_dir: Path, final: Path, manual_dir, overwrite: bool) -> Path:
    """The build itself, under the dataset's lock (:func:`build`)."""
    if final.exists() and not overwrite:  # finished while this build waited for nothing
        raise FileExistsError(f"{final}: dataset exists; pass overwrite=True (--overwrite) to replace it")
    scratch = Path(tempfile.mkdtemp(prefix=f".{BUILDER_NAME}-build-", dir=data_dir))
    try:
        with quiet_tfds_logs():
            builder = PairedTrails(data_dir=str(scratch), config=config, file_format="array_record")
            builder.download_and_prepare(
                download_dir=str(scratch / "downloads"),
                download_config=tfds.download.DownloadConfig(
                    manual_dir=None if manual_dir is None else str(manual_dir),
                    compute_stats=tfds.download.ComputeStatsMode.SKIP,
                ),
            )
        built = Path(str(builder.data_dir))
        splits = {split: tally.as_json() for split, tally in builder.tallies.items()}
        written = {name: info.num_examples for name, info in builder.info.splits.items()}
        expected = {split: s["num_examples"] for split, s in splits.items()}
        if written != expected:
            raise ValueError(f"{built}: TFDS wrote {written} examples but the source gave {expected}")
        summary = {
            "format": f"jaxtrail/{BUILDER_NAME}",
            "builder": BUILDER_NAME,
            "version": VERSION,
            "config": config.name,
            **_config_json(config),
            "has_aerial": config.source != "idsia",
            "splits": splits,
            **builder.layout_metadata,
        }
        # Readers require this file, so it is written last, before the rename.
        _write_json_atomic(built / SUMMARY_FILE, summary)
        final.parent.mkdir(parents=True, exist_ok=True)
        if final.exists() and not overwrite:
            raise FileExistsError(f"{final}: a dataset appeared there while this build ran; it is kept. Pass "
                                  "overwrite=True (--overwrite) to replace it")
        if final.exists():
            os.replace(final, scratch / "replaced")
        os.replace(built, final)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return final
