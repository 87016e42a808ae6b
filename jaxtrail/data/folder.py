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

``labels.csv`` is read as UTF-8; a byte-order mark selects UTF-8, UTF-16 (LE/BE) or
UTF-32 instead, as spreadsheets write them. Its delimiter is the first of comma, tab or
semicolon that the header holds. Blank rows are ignored; a row with more non-empty cells
than the header has columns is an error naming the file and line.

Every problem (a ground image without its aerial partner or the reverse, a row for a
missing image, an image with no row, an unknown label, an empty split, a location
in two splits, a labels file that is not UTF-8, a link that leaves ``<root>`` or whose
target is missing) raises ``ValueError`` naming the file and the problem. Stray files
(``Thumbs.db``, ``desktop.ini``, ``.DS_Store``, hidden files) are skipped and counted
(``jaxtrail.data.tree``). Nothing under ``<root>`` is ever written (docs/DATA.md).
"""

from __future__ import annotations

import codecs
import csv
import dataclasses
import io
import re
from pathlib import Path

from jaxtrail.labels import CLASS_LONG_NAMES, CLASS_NAMES, GS
from jaxtrail.data.images import is_image_file
from jaxtrail.data.tree import SourceTree

REQUIRED_SPLITS = ("train", "test")
#: The split folders a source may hold: any other is an error (a ``Fusion/`` or ``val/``
#: folder was built and then never read: the heads trained on the classifiers' own split).
SPLITS = ("train", "fusion", "test")
LABELS_FILE = "labels.csv"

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


def _images_by_name(folder: Path, tree: SourceTree) -> dict[str, Path]:
    """``{stem: path}`` for the image files in ``folder``; duplicate stems are an error."""
    tree.check(folder)
    if not folder.is_dir():
        raise ValueError(f"{folder}: missing folder (each location needs ground/ and aerial/)")
    images: dict[str, Path] = {}
    for path in tree.entries(folder):
        if path.is_dir():
            raise ValueError(f"{path}: a folder inside {folder.name}/; its images must be directly in it")
        if not is_image_file(path):
            raise ValueError(f"{path}: not an image (.jpg, .jpeg or .png expected)")
        if path.stem in images:
            raise ValueError(f"{path}: two images named {path.stem!r} ({images[path.stem].name} too)")
        images[path.stem] = path
    return images


# Byte-order marks, longest first (the UTF-32 LE mark starts with the UTF-16 LE one).
_BOMS = (
    (codecs.BOM_UTF32_LE, "utf-32-le", "UTF-32 LE"),
    (codecs.BOM_UTF32_BE, "utf-32-be", "UTF-32 BE"),
    (codecs.BOM_UTF8, "utf-8", "UTF-8"),
    (codecs.BOM_UTF16_LE, "utf-16-le", "UTF-16 LE"),
    (codecs.BOM_UTF16_BE, "utf-16-be", "UTF-16 BE"),
)
_DELIMITERS = (",", "\t", ";")


def decode_text(data: bytes, where: str) -> str:
    """Decodes a text file: UTF-8, or the encoding its byte-order mark names.

    Raises:
      ValueError: naming ``where`` and the byte offset, for bytes that are not UTF-8
        (e.g. Latin-1 or UTF-16 without a byte-order mark) or not the marked encoding.
    """
    encoding, label, offset = "utf-8", "UTF-8", 0
    for bom, codec, name in _BOMS:
        if data.startswith(bom):
            encoding, label, offset = codec, name, len(bom)
            break
    try:
        text = data[offset:].decode(encoding)
    except UnicodeDecodeError as err:
        at = offset + err.start
        if offset:
            raise ValueError(f"{where}: not valid {label} at byte {at} although it starts with a "
                             f"{label} byte-order mark; save it as UTF-8") from None
        raise ValueError(
            f"{where}: not UTF-8 at byte {at} (bytes {data[at:at + 4]!r}; Latin-1 or another "
            "legacy encoding?); save it as UTF-8 (a spreadsheet's 'CSV UTF-8')"
        ) from None
    if "\x00" in text:
        at = data.index(b"\x00")
        raise ValueError(f"{where}: a NUL byte at byte {at} (UTF-16 without a byte-order mark?); "
                         "save it as UTF-8")
    return text


def _read_labels(csv_path: Path, tree: SourceTree) -> dict[str, tuple[int, bool, str]]:
    """``{name: (label, limited_view, 'file:line')}`` from one location's labels.csv."""
    tree.check(csv_path)
    if not csv_path.is_file():
        raise ValueError(f"{csv_path}: missing labels file")
    try:
        data = csv_path.read_bytes()
    except OSError as err:
        raise ValueError(f"{csv_path}: cannot read the file ({err.strerror or err})") from err
    text = decode_text(data, str(csv_path))
    header_line = text.splitlines()[0] if text else ""
    delimiter = next((d for d in _DELIMITERS if d in header_line), ",")
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=delimiter)
    rows: dict[str, tuple[int, bool, str]] = {}
    fields = None
    line_number = 1
    try:
        for cells in reader:
            where = f"{csv_path}:{line_number}"
            line_number = reader.line_num + 1  # the line the next row starts on
            cells = [c.strip() for c in cells]
            if not any(cells):
                continue  # a blank row (spreadsheets write trailing ones as ",,")
            if fields is None:
                while cells and not cells[-1]:
                    cells.pop()
                fields = [c.lower() for c in cells]
                if "name" not in fields or "label" not in fields:
                    raise ValueError(f"{where}: header must name the columns "
                                     f"name,label[,limited_view]; got {fields}")
                twice = sorted({f for f in fields if fields.count(f) > 1})
                if twice:
                    raise ValueError(f"{where}: header names column(s) {twice} twice")
                continue
            extra = cells[len(fields):]
            if any(extra):
                raise ValueError(
                    f"{where}: {len(fields) + len(extra)} cells but the header has {len(fields)} "
                    f"columns ({','.join(fields)}); extra cells {[c for c in extra if c]}"
                )
            row = dict(zip(fields, cells))
            name = row.get("name", "")
            if not name:
                raise ValueError(f"{where}: empty name")
            if is_image_file(name):
                name = Path(name).stem
            if name in rows:
                raise ValueError(f"{where}: name {name!r} listed twice (first at {rows[name][2]})")
            label = parse_label(row.get("label", ""), where)
            limited = parse_flag(row.get("limited_view", ""), where)
            if limited and label == GS:
                raise ValueError(
                    f"{where}: {name!r} is limited_view with label GS; a limited-view pair "
                    "carries the aerial robot's instruction, ML or MR (docs/METHOD.md, labels)"
                )
            rows[name] = (label, limited, where)
    except csv.Error as err:
        raise ValueError(f"{csv_path}:{reader.line_num}: not a readable CSV row ({err})") from None
    if fields is None:
        raise ValueError(f"{csv_path}: empty labels file (expected a header name,label[,limited_view])")
    return rows


def _scan_location(location_dir: Path, tree: SourceTree) -> list[tuple[str, Path, Path, int, bool]]:
    for path in tree.entries(location_dir):  # checks links, counts stray files
        if path.name not in ("ground", "aerial", LABELS_FILE):
            tree.skipped.append(path)  # a loose file or folder: listed in the summary and the log
    ground = _images_by_name(location_dir / "ground", tree)
    aerial = _images_by_name(location_dir / "aerial", tree)
    labels = _read_labels(location_dir / LABELS_FILE, tree)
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


def scan_folder(root: str | Path, *, follow_external_links: bool = False,
                skipped: list[Path] | None = None) -> tuple[dict[str, list[PairRecord]], list[str]]:
    """Finds and checks every pair under ``root`` (nothing decoded, nothing written).

    Args:
      root: the layout's root folder (``--manual-dir``).
      follow_external_links: read links whose target is outside ``root``.
      skipped: if given, the stray entries skipped (``jaxtrail.data.tree``) are appended.

    Returns:
      ``(records, location_names)``: ``records`` has the splits in the order train,
      fusion, test; ``records[split]`` lists the split's pairs in a
      fixed order (location name, then natural order of the image name);
      ``location_names[i]`` is the folder name of location id ``i``.

    Raises:
      ValueError: naming the file or folder, for every problem in the module doc.
    """
    root = Path(root)
    if not root.is_dir():
        raise ValueError(f"{root}: manual_dir is not a folder")
    tree = SourceTree(root, follow_external_links)
    split_dirs = {}
    for path in tree.entries(root):
        if not path.is_dir():
            tree.skipped.append(path)  # a loose file beside the splits: listed in the summary and the log
            continue
        if path.name not in SPLITS:
            near = [s for s in SPLITS if s == path.name.lower()] or (["fusion"] if path.name.lower() in
                                                                     ("val", "valid", "validation", "dev") else [])
            hint = f"; rename it to {near[0]!r}" if near else ""
            raise ValueError(f"{path}: unknown split folder {path.name!r}: the splits are {list(SPLITS)} (train and "
                             f"test required; fusion, the fusion heads' own split, optional){hint}, or move it "
                             "out of the folder")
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
        for location_dir in tree.entries(split_dir, key=lambda p: natural_key(p.name)):
            if not location_dir.is_dir():
                tree.skipped.append(location_dir)  # a loose file beside the locations: listed, not read
                continue
            name = location_dir.name
            if name in seen_in:
                raise ValueError(
                    f"{location_dir}: location {name!r} is in both split {seen_in[name]!r} "
                    f"and split {split!r}; splits must be disjoint by location"
                )
            seen_in[name] = split
            locations[name] = _scan_location(location_dir, tree)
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
    if skipped is not None:
        skipped.extend(tree.skipped)
    return records, location_names
