"""Finding a built dataset in a data dir and reading it as a random-access source.

``load(data_dir, split)`` works for whichever source built ``data_dir``: it looks for
``<data_dir>/paired_trails/<config>/<version>/`` folders that hold both TFDS's
``dataset_info.json`` and our ``jaxtrail_summary.json`` (written last by
:func:`jaxtrail.data.build`, so a half-built folder is never picked). If the data dir
holds one config, that is the one; with several, name it with ``config=``.
``data_dir`` may also be a version folder itself.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import tensorflow_datasets as tfds

from jaxtrail.data.builder import BUILDER_NAME, SUMMARY_FILE, quiet_tfds_logs

_INFO_FILE = "dataset_info.json"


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


def read_summary(data_dir: str | os.PathLike, config: str | None = None) -> dict[str, Any]:
    """The build summary (arguments, per-split counts) of the dataset in ``data_dir``."""
    path = resolve(data_dir, config)
    summary = json.loads((path / SUMMARY_FILE).read_text())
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
        return self._convert(self._source[self._position(index)])

    def __getitems__(self, indices: Sequence[int]) -> list[dict[str, Any]]:
        """Reads several examples in one call (faster than one at a time)."""
        positions = [self._position(i) for i in indices]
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
    with quiet_tfds_logs():
        builder = tfds.builder_from_directory(str(path))
        tfds_source = builder.as_data_source(split=split)
    return PairedSource(tfds_source, split, path, summary)



def info(data_dir: str | os.PathLike, config: str | None = None) -> dict[str, Any]:
    """What ``data_dir`` holds: build arguments and, per split, sizes and counts.

    Returns:
      The build summary: ``config``, ``source``, ``preset``, ``seed``, ``image_size``,
      ``has_aerial``, ``path`` and ``splits[split]`` with ``num_examples``,
      ``label_counts`` (by class name), ``limited_view``, ``limited_view_label_counts``,
      ``num_locations``, ``locations`` (ids) and ``limited_view_locations``; folder data
      adds ``location_names``, IDSIA data ``runs`` per split.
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
    return "\n".join(lines)
