"""The paired folder layout for a user's own ground/aerial image pairs.

Layout (one folder per split, one per location inside it)::

    <root>/<split>/<location>/ground/<name>.jpg     (.jpg, .jpeg or .png)
    <root>/<split>/<location>/aerial/<name>.jpg     (same <name>: its partner)
    <root>/<split>/<location>/labels.csv            header: name,label[,limited_view]

* Splits are the folders under ``<root>`` (hidden ones ignored); ``train`` and ``test``
  are required, ``fusion`` (held out from the classifiers) and others are optional.
* ``labels.csv`` has one row per pair. ``name`` is the image name with or without
  its suffix; ``label`` is ``ML``/``GS``/``MR`` (also ``move left``, ``go straight``,
  ``move right``, or the ids ``0``/``1``/``2``; case-insensitive); ``limited_view`` is
  ``1``/``0``, ``true``/``false`` or ``yes``/``no`` (empty or missing column: false).
  A limited-view pair carries the aerial robot's instruction, ML or MR, never GS
  (docs/METHOD.md, labels).
* A location is a scene: it must not appear in two splits (docs/METHOD.md, data, splits are
  disjoint by scene). Location ids are the positions of the location names in the
  sorted list of all names, so they are unique across splits.

Every problem (a ground image without its aerial partner or the reverse, a row for a
missing image, an image with no row, an unknown label, an empty split, a location
in two splits) raises ``ValueError`` naming the file and the problem. Nothing under
``<root>`` is ever written.
"""

from __future__ import annotations

import csv
import dataclasses
import re
from pathlib import Path

from jaxtrail.labels import CLASS_LONG_NAMES, CLASS_NAMES, GS
from jaxtrail.data.images import is_image_file

REQUIRED_SPLITS = ("train", "test")
LABELS_FILE = "labels.csv"
_SPLIT_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")

_LABEL_WORDS = {
    **{name.lower(): i for i, name in enumerate(CLASS_NAMES)},
    **{name.lower(): i for i, name in enumerate(CLASS_LONG_NAMES)},
    **{str(i): i for i in range(len(CLASS_NAMES))},
}
_TRUE_WORDS = frozenset(["1", "true", "yes", "y", "t"])
_FALSE_WORDS = frozenset(["0", "false", "no", "n", "f", ""])


@dataclasses.dataclass(frozen=True)
class PairRecord:
    """One ground/aerial pair found on disk (nothing decoded yet)."""

    ground_path: Path
    aerial_path: Path
    label: int
    limited_view: bool
    location: int
    location_name: str
    name: str


def natural_key(text: str) -> tuple:
    """Sort key that orders digit runs by value: ``frame2`` before ``frame10``."""
    return tuple(int(part) if part.isdigit() else part for part in re.split(r"(\d+)", text))


def parse_label(text: str, where: str) -> int:
    """Maps a label cell to a class id; raises ``ValueError`` naming ``where``."""
    key = " ".join(text.strip().lower().replace("_", " ").split())
    if key not in _LABEL_WORDS:
        raise ValueError(
            f"{where}: unknown label {text!r}; use ML, GS or MR "
            f"(or move left / go straight / move right, or 0 / 1 / 2)"
        )
    return _LABEL_WORDS[key]


def parse_flag(text: str, where: str) -> bool:
    """Maps a limited_view cell to a bool; raises ``ValueError`` naming ``where``."""
    key = text.strip().lower()
    if key in _TRUE_WORDS:
        return True
    if key in _FALSE_WORDS:
        return False
    raise ValueError(f"{where}: limited_view must be 1/0, true/false or yes/no, got {text!r}")


def _images_by_name(folder: Path) -> dict[str, Path]:
    """``{stem: path}`` for the image files in ``folder``; duplicate stems are an error."""
    if not folder.is_dir():
        raise ValueError(f"{folder}: missing folder (each location needs ground/ and aerial/)")
    images: dict[str, Path] = {}
    for path in sorted(folder.iterdir()):
        if path.name.startswith(".") or not path.is_file():
            continue
        if not is_image_file(path):
            raise ValueError(f"{path}: not an image (.jpg, .jpeg or .png expected)")
        if path.stem in images:
            raise ValueError(f"{path}: two images named {path.stem!r} ({images[path.stem].name} too)")
        images[path.stem] = path
    return images


def _read_labels(csv_path: Path) -> dict[str, tuple[int, bool, str]]:
    """``{name: (label, limited_view, 'file:line')}`` from one location's labels.csv."""
    if not csv_path.is_file():
        raise ValueError(f"{csv_path}: missing labels file")
    rows: dict[str, tuple[int, bool, str]] = {}
    with csv_path.open(newline="", encoding="utf-8-sig") as handle:
        reader = csv.DictReader(handle)
        fields = [f.strip().lower() for f in (reader.fieldnames or [])]
        if "name" not in fields or "label" not in fields:
            raise ValueError(
                f"{csv_path}: header must name the columns name,label[,limited_view]; got {fields}"
            )
        reader.fieldnames = fields
        for line_number, row in enumerate(reader, start=2):
            where = f"{csv_path}:{line_number}"
            name = (row.get("name") or "").strip()
            if not name:
                raise ValueError(f"{where}: empty name")
            if is_image_file(name):
                name = Path(name).stem
            if name in rows:
                raise ValueError(f"{where}: name {name!r} listed twice (first at {rows[name][2]})")
            label = parse_label(row.get("label") or "", where)
            limited = parse_flag(row.get("limited_view") or "", where)
            if limited and label == GS:
                raise ValueError(
                    f"{where}: {name!r} is limited_view with label GS; a limited-view pair "
                    "carries the aerial robot's instruction, ML or MR (docs/METHOD.md, labels)"
                )
            rows[name] = (label, limited, where)
    return rows


def _scan_location(location_dir: Path) -> list[tuple[str, Path, Path, int, bool]]:
    ground = _images_by_name(location_dir / "ground")
    aerial = _images_by_name(location_dir / "aerial")
    labels = _read_labels(location_dir / LABELS_FILE)
    for name, path in ground.items():
        if name not in aerial:
            raise ValueError(f"{path}: ground image has no aerial partner "
                             f"(expected {location_dir / 'aerial' / name}.*)")
        if name not in labels:
            raise ValueError(f"{path}: no row for {name!r} in {location_dir / LABELS_FILE}")
    for name, path in aerial.items():
        if name not in ground:
            raise ValueError(f"{path}: aerial image has no ground partner "
                             f"(expected {location_dir / 'ground' / name}.*)")
    for name, (_, _, where) in labels.items():
        if name not in ground:
            raise ValueError(f"{where}: row for {name!r} but no image ground/{name}.*")
    return [
        (name, ground[name], aerial[name], labels[name][0], labels[name][1])
        for name in sorted(ground, key=natural_key)
    ]


def scan_folder(root: str | Path) -> tuple[dict[str, list[PairRecord]], list[str]]:
    """Finds and checks every pair under ``root`` (nothing decoded, nothing written).

    Args:
      root: the layout's root folder (``--manual-dir``).

    Returns:
      ``(records, location_names)``: ``records`` has the splits in the order train,
      fusion, test, then any others by name; ``records[split]`` lists the split's pairs in a
      fixed order (location name, then natural order of the image name);
      ``location_names[i]`` is the folder name of location id ``i``.

    Raises:
      ValueError: naming the file or folder, for every problem in the module doc.
    """
    root = Path(root)
    if not root.is_dir():
        raise ValueError(f"{root}: manual_dir is not a folder")
    split_dirs = {}
    for path in sorted(root.iterdir()):
        if path.name.startswith(".") or not path.is_dir():
            continue
        if not _SPLIT_NAME.match(path.name):
            raise ValueError(f"{path}: split folder names must be identifiers like train, test")
        split_dirs[path.name] = path
    for split in REQUIRED_SPLITS:
        if split not in split_dirs:
            raise ValueError(f"{root / split}: missing split folder (train and test are required; "
                             f"found {sorted(split_dirs)})")

    canonical = ("train", "fusion", "test")
    ordered = sorted(split_dirs, key=lambda s: (canonical.index(s) if s in canonical else 3, s))
    found: dict[str, dict[str, list]] = {}
    seen_in: dict[str, str] = {}
    for split in ordered:
        split_dir = split_dirs[split]
        locations = {}
        for location_dir in sorted(split_dir.iterdir(), key=lambda p: natural_key(p.name)):
            if location_dir.name.startswith(".") or not location_dir.is_dir():
                continue
            name = location_dir.name
            if name in seen_in:
                raise ValueError(
                    f"{location_dir}: location {name!r} is in both split {seen_in[name]!r} "
                    f"and split {split!r}; splits must be disjoint by location"
                )
            seen_in[name] = split
            locations[name] = _scan_location(location_dir)
        if not any(locations.values()):
            raise ValueError(f"{split_dir}: split {split!r} is empty (no labelled pairs)")
        found[split] = locations

    location_names = sorted(seen_in, key=natural_key)
    location_id = {name: i for i, name in enumerate(location_names)}
    records = {
        split: [
            PairRecord(ground_path=g, aerial_path=a, label=label, limited_view=limited,
                       location=location_id[loc], location_name=loc, name=name)
            for loc, pairs in locations.items()
            for name, g, a, label, limited in pairs
        ]
        for split, locations in found.items()
    }
    return records, location_names
