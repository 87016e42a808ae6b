"""Finding a built dataset in a data dir and reading it as a random-access source.

``load(data_dir, split)`` works for whichever source built ``data_dir``: it looks for
``<data_dir>/paired_trails/<config>/<version>/`` folders that hold both TFDS's
``dataset_info.json`` and our ``jaxtrail_summary.json`` (written last by
:func:`jaxtrail.data.build`, so a half-built folder is never picked). If the data dir
holds one config, that is the one; with several, name it with ``config=``.
``data_dir`` may also be a version folder itself.

A dataset folder may come from elsewhere, and TFDS imports the Python module that
``features.json`` names for each feature (and that a ``features`` field of
``dataset_info.json`` would name). So before TFDS reads a folder, :func:`check_dataset_files`
compares ``features.json`` with the features jaxtrail writes for the summary's image size,
compression and source, exactly, and checks ``dataset_info.json`` and ``label.labels.txt``;
anything else raises ``ValueError`` naming the file and the field (docs/DATA.md, datasets
from elsewhere).
"""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import tensorflow_datasets as tfds
from google.protobuf import json_format

from jaxtrail.labels import CLASS_NAMES
from jaxtrail.data.builder import BUILDER_NAME, SOURCES, SUMMARY_FILE, features_dict, quiet_tfds_logs

_INFO_FILE = "dataset_info.json"
_FEATURES_FILE = "features.json"
_LABEL_NAMES_FILE = "label.labels.txt"
_FILE_FORMAT = "array_record"
_FILEPATH_TEMPLATE = "{DATASET}-{SPLIT}.{FILEFORMAT}-{SHARD_X_OF_Y}"


def _is_complete(path: Path) -> bool:
    return (path / _INFO_FILE).is_file() and (path / SUMMARY_FILE).is_file()


def _version_key(path: Path) -> tuple:
    try:
        return tuple(int(p) for p in path.name.split("."))
    except ValueError:
        return (-1,)


def find_datasets(data_dir: str | os.PathLike) -> dict[str, Path]:
    """``{config name: newest complete version folder}`` under ``data_dir``."""
    root = Path(data_dir) / BUILDER_NAME
    found = {}
    if not root.is_dir():
        return found
    for config_dir in sorted(root.iterdir()):
        if config_dir.name.startswith(".") or not config_dir.is_dir():
            continue
        versions = [p for p in config_dir.iterdir() if p.is_dir() and _is_complete(p)]
        if versions:
            found[config_dir.name] = max(versions, key=_version_key)
    return found


def resolve(data_dir: str | os.PathLike, config: str | None = None) -> Path:
    """The version folder to read from ``data_dir`` (see the module doc).

    Raises:
      ValueError: no complete dataset, an unknown ``config``, or several configs and
        no ``config`` given.
    """
    data_dir = Path(data_dir)
    if _is_complete(data_dir):
        return data_dir
    if not data_dir.is_dir():
        raise ValueError(f"{data_dir}: data_dir does not exist")
    found = find_datasets(data_dir)
    if config is not None:
        if config not in found:
            raise ValueError(f"{data_dir}: no complete dataset for config {config!r}; "
                             f"found {sorted(found) or 'none'}")
        return found[config]
    if not found:
        raise ValueError(
            f"{data_dir}: no complete {BUILDER_NAME} dataset (expected "
            f"{data_dir}/{BUILDER_NAME}/<config>/<version>/{SUMMARY_FILE}); "
            "build one with `jaxtrail data build`"
        )
    if len(found) > 1:
        raise ValueError(f"{data_dir}: holds several datasets {sorted(found)}; pass config=NAME")
    return next(iter(found.values()))


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except OSError as err:
        raise ValueError(f"{path}: cannot read the file ({err.strerror or err})") from err
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"{path}: not a JSON file ({err})") from err


def _first_difference(got: Any, expected: Any, where: str = "") -> tuple[str, Any, Any] | None:
    """``(dotted field, got, expected)`` for the first place two JSON values differ, or None."""
    if isinstance(expected, dict) and isinstance(got, dict):
        for key in sorted(set(expected) | set(got)):
            field = f"{where}.{key}" if where else key
            if key not in got:
                return field, "<missing>", expected[key]
            if key not in expected:
                return field, got[key], "<no such field>"
            difference = _first_difference(got[key], expected[key], field)
            if difference is not None:
                return difference
        return None
    if isinstance(expected, list) and isinstance(got, list) and len(got) == len(expected):
        for i, (g, e) in enumerate(zip(got, expected)):
            difference = _first_difference(g, e, f"{where}[{i}]")
            if difference is not None:
                return difference
        return None
    return None if (type(got) is type(expected) and got == expected) else (where or "<top>", got, expected)


def _short(value: Any) -> str:
    if isinstance(value, str):
        text = value if value.startswith("<") and value.endswith(">") else repr(value)
    else:
        text = json.dumps(value)
    return text if len(text) <= 120 else text[:117] + "..."


def _summary_field(summary: dict, field: str, path: Path, check) -> Any:
    value = summary.get(field, "<missing>")
    if not check(value):
        raise ValueError(f"{path / SUMMARY_FILE}: field {field!r} is {_short(value)}, "
                         "not what jaxtrail writes")
    return value


def check_dataset_files(path: Path, summary: dict[str, Any]) -> None:
    """Refuses a dataset folder whose TFDS files are not the ones jaxtrail writes.

    Checked before TFDS reads the folder (TFDS imports the module each feature's
    ``pythonClassName`` names): ``features.json`` must equal, field for field, the
    features :func:`jaxtrail.data.builder.features_dict` gives for the summary's
    ``image_size``, ``compress`` and ``has_aerial``; ``dataset_info.json`` must name the
    ``paired_trails`` builder, the ``array_record`` format and the summary's config and
    splits, with the default file names and no ``features`` field; ``label.labels.txt``
    must hold ML, GS, MR (docs/DATA.md, datasets from elsewhere).

    Raises:
      ValueError: naming the file and the field that differs.
    """
    _summary_field(summary, "source", path, lambda v: v in SOURCES)
    size = _summary_field(summary, "image_size", path, lambda v: isinstance(v, list) and len(v) == 2 and all(
        isinstance(x, int) and not isinstance(x, bool) and 0 < x <= 1 << 16 for x in v))
    compress = _summary_field(summary, "compress", path, lambda v: isinstance(v, bool))
    has_aerial = _summary_field(summary, "has_aerial", path,
                                lambda v: v is (summary["source"] != "idsia"))
    config = _summary_field(summary, "config", path, lambda v: isinstance(v, str) and v)
    splits = _summary_field(summary, "splits", path, lambda v: isinstance(v, dict) and v and all(
        isinstance(k, str) and isinstance(x, dict) for k, x in v.items()))

    features_file = path / _FEATURES_FILE
    expected = json_format.MessageToDict(features_dict(size, compress, has_aerial).to_proto())
    difference = _first_difference(_read_json(features_file), expected)
    if difference is not None:
        field, got, want = difference
        raise ValueError(
            f"{features_file}: field {field} is {_short(got)}, expected {_short(want)}; not the "
            "features jaxtrail writes, so TFDS is not let read it (it would import the modules "
            "the file names)"
        )

    info_file = path / _INFO_FILE
    info = _read_json(info_file)
    if not isinstance(info, dict):
        raise ValueError(f"{info_file}: expected a JSON object, got {_short(info)}")
    if "features" in info:
        raise ValueError(f"{info_file}: field features is not written by jaxtrail (features "
                         f"belong in {_FEATURES_FILE}); TFDS would import the modules it names")
    wanted = {"name": BUILDER_NAME, "fileFormat": _FILE_FORMAT, "configName": config}
    for field, want in wanted.items():
        if info.get(field, "<missing>") != want:
            raise ValueError(f"{info_file}: field {field} is {_short(info.get(field, '<missing>'))}, "
                             f"expected {_short(want)}")
    info_splits = info.get("splits")
    if not isinstance(info_splits, list) or not all(isinstance(x, dict) for x in info_splits):
        raise ValueError(f"{info_file}: field splits is {_short(info_splits)}, expected a list of splits")
    names = [x.get("name") for x in info_splits]
    if sorted(map(str, names)) != sorted(splits):
        raise ValueError(f"{info_file}: field splits names {_short(names)}, but "
                         f"{SUMMARY_FILE} has {_short(sorted(splits))}")
    for i, split in enumerate(info_splits):
        template = split.get("filepathTemplate", _FILEPATH_TEMPLATE)
        if template != _FILEPATH_TEMPLATE:
            raise ValueError(f"{info_file}: field splits[{i}].filepathTemplate is {_short(template)}, "
                             f"expected {_short(_FILEPATH_TEMPLATE)}")

    labels_file = path / _LABEL_NAMES_FILE
    try:
        label_names = [n.strip() for n in labels_file.read_text(encoding="utf-8").split("\n") if n.strip()]
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"{labels_file}: cannot read the class names ({err})") from err
    if label_names != list(CLASS_NAMES):
        raise ValueError(f"{labels_file}: class names {_short(label_names)}, expected "
                         f"{_short(list(CLASS_NAMES))}")


def read_summary(data_dir: str | os.PathLike, config: str | None = None) -> dict[str, Any]:
    """The build summary (arguments, per-split counts) of the dataset in ``data_dir``.

    Raises:
      ValueError: no complete dataset, or one whose files are not what jaxtrail writes
        (:func:`check_dataset_files`), naming the file and the field.
    """
    path = resolve(data_dir, config)
    summary = _read_json(path / SUMMARY_FILE)
    if not isinstance(summary, dict):
        raise ValueError(f"{path / SUMMARY_FILE}: expected a JSON object, got {_short(summary)}")
    check_dataset_files(path, summary)
    summary["path"] = str(path)
    return summary


class PairedSource(Sequence):
    """A random-access split: ``len(src)``, ``src[i]`` -> one example dict.

    Example keys (docs/CONTRACTS.md): ``ground`` uint8 [H,W,3], ``aerial`` uint8 [H,W,3]
    (absent for ground-only IDSIA data), ``label`` int32, ``location`` int32,
    ``limited_view`` bool, ``alpha_deg`` float32 (NaN for real data). Values are NumPy
    scalars and arrays.

    Attributes:
      split: the split name.
      path: the dataset version folder.
      summary: the build summary (see :func:`read_summary`).
    """

    def __init__(self, tfds_source, split: str, path: Path, summary: dict[str, Any]):
        self._source = tfds_source
        self.split = split
        self.path = path
        self.summary = summary
        self._length = len(tfds_source)

    def __len__(self) -> int:
        return self._length

    def _position(self, index) -> int:
        if not isinstance(index, (int, np.integer)) or isinstance(index, bool):
            raise TypeError(f"index must be an int, got {type(index).__name__}")
        position = int(index) + (self._length if index < 0 else 0)
        if not 0 <= position < self._length:
            raise IndexError(f"index {index} out of range for split {self.split!r} of {self._length}")
        return position

    @staticmethod
    def _convert(raw: dict[str, Any]) -> dict[str, Any]:
        example = {
            "ground": np.asarray(raw["ground"], np.uint8),
            "label": np.int32(raw["label"]),
            "location": np.int32(raw["location"]),
            "limited_view": np.bool_(raw["limited_view"]),
            "alpha_deg": np.float32(raw["alpha_deg"]),
        }
        if "aerial" in raw:
            example["aerial"] = np.asarray(raw["aerial"], np.uint8)
        return example

    def __getitem__(self, index) -> dict[str, Any]:
        position = self._position(index)
        with corrupt_records(self.path, self.split):
            return self._convert(self._source[position])

    def __getitems__(self, indices: Sequence[int]) -> list[dict[str, Any]]:
        """Reads several examples in one call (faster than one at a time)."""
        positions = [self._position(i) for i in indices]
        with corrupt_records(self.path, self.split):
            return [self._convert(raw) for raw in self._source.__getitems__(positions)]

    def __repr__(self) -> str:
        return f"PairedSource(split={self.split!r}, len={self._length}, path={str(self.path)!r})"


def load(data_dir: str | os.PathLike, split: str, *, config: str | None = None) -> PairedSource:
    """Opens one split of the dataset built in ``data_dir`` for random access.

    Args:
      data_dir: the ``--data-dir`` of ``jaxtrail data build`` (or a version folder).
      split: ``"train"``, ``"fusion"``, ``"test"`` or another split the source has.
      config: which dataset, if ``data_dir`` holds several (e.g. ``"synthetic_quick"``).

    Returns:
      A :class:`PairedSource`.

    Raises:
      ValueError: no complete dataset, or an unknown split (naming the ones present).
    """
    summary = read_summary(data_dir, config)
    path = Path(summary["path"])
    splits = summary["splits"]
    if split not in splits:
        raise ValueError(f"{path}: no split {split!r}; splits are {sorted(splits)}")
    with quiet_tfds_logs(), corrupt_records(path, split):
        builder = tfds.builder_from_directory(str(path))
        tfds_source = builder.as_data_source(split=split)
    return PairedSource(tfds_source, split, path, summary)


@contextlib.contextmanager
def corrupt_records(path: Path, split: str):
    """Turns the record reader's own errors (a truncated or bit-flipped ``array_record``
    file ends in a bare ``RuntimeError`` from Riegeli) into a ValueError naming the split's
    record files and the fix."""
    try:
        yield
    except (RuntimeError, OSError, ValueError) as err:
        files = sorted(p.name for p in Path(path).glob(f"*-{split}.array_record*")) or [f"*-{split}.array_record*"]
        raise ValueError(f"{path}: the {split!r} records {files} cannot be read ({type(err).__name__}: "
                         f"{err or 'no message'}): the file is truncated or corrupted; build the dataset again "
                         "(jaxtrail data build, or delete the run's data stage folder)") from err



def info(data_dir: str | os.PathLike, config: str | None = None) -> dict[str, Any]:
    """What ``data_dir`` holds: build arguments and, per split, sizes and counts.

    Returns:
      The build summary: ``config``, ``source``, ``preset``, ``seed``, ``image_size``,
      ``has_aerial``, ``path`` and ``splits[split]`` with ``num_examples``,
      ``label_counts`` (by class name), ``limited_view``, ``limited_view_label_counts``,
      ``num_locations``, ``locations`` (ids) and ``limited_view_locations``; folder data
      adds ``location_names``, IDSIA data ``runs`` per split; real data adds
      ``skipped_files`` (how many stray files the build skipped) and ``skipped_examples``
      (the first few, relative to the source folder).
    """
    return read_summary(data_dir, config)


def format_info(summary: dict[str, Any]) -> str:
    """A human-readable table of :func:`info`'s summary."""
    size = "x".join(str(v) for v in summary["image_size"])
    what = summary["source"] + (f" preset {summary['preset']!r} seed {summary['seed']}"
                                if summary["source"] == "synthetic" else "")
    lines = [
        f"dataset   {summary['builder']}/{summary['config']} v{summary['version']}",
        f"path      {summary['path']}",
        f"source    {what}; images {size}"
        + ("" if summary["has_aerial"] else " (ground only)"),
        "",
        f"{'split':<8} {'pairs':>7} {'ML':>7} {'GS':>7} {'MR':>7} {'locations':>9} "
        f"{'limited':>7} {'lv-locs':>7}",
    ]
    for split, s in summary["splits"].items():
        counts = s["label_counts"]
        lines.append(
            f"{split:<8} {s['num_examples']:>7} {counts['ML']:>7} {counts['GS']:>7} "
            f"{counts['MR']:>7} {s['num_locations']:>9} {s['limited_view']:>7} "
            f"{len(s['limited_view_locations']):>7}"
        )
    for split, s in summary["splits"].items():
        locations = s["locations"]
        shown = ", ".join(str(v) for v in locations[:12]) + (" ..." if len(locations) > 12 else "")
        lines.append(f"locations {split}: {shown}")
    if "runs" in summary:
        for split, runs in summary["runs"].items():
            lines.append(f"runs {split}: {', '.join(runs)}")
    if summary.get("skipped_files"):
        examples = summary.get("skipped_examples", [])
        more = " ..." if summary["skipped_files"] > len(examples) else ""
        lines.append(f"skipped {summary['skipped_files']} stray or loose file(s) (Thumbs.db, desktop.ini, "
                     f".DS_Store, hidden, beside the folders of the layout): {', '.join(examples)}{more}")
    return "\n".join(lines)
