"""The IDSIA forest-trail layout: single-robot ground frames from three cameras.

Layout::

    <root>/<run>/videos/{lc,sc,rc}/<clip>/<frame>.jpg

* ``lc`` looks left of the trail, so the trail is to its right: label MR (move right).
  ``rc`` looks right: label ML. ``sc`` looks along the trail: label GS.
* Runs are folders of digits (``001``, ``002``, ...); the run number is the location id.
* Frames are named ``00000001.jpg`` or ``frame123.jpg``: they are ordered by the number
  in the name, not as strings (``frame10`` after ``frame9``). Two frames of one clip
  with the same number are an error.
* Splits are by run, never by frame (consecutive frames are near copies, and a split by
  frame would leak the test scenes into training, docs/METHOD.md, data). ``test_runs`` and
  ``fusion_runs`` name runs explicitly; every other run is ``train``. By default (neither
  given) the last quarter of the runs in numeric order, rounded up, is ``test`` and the
  rest ``train``; e.g. with runs ``001``..``012``: train ``001``..``009``, test
  ``010``..``012``. This is our default, not a split from the IDSIA paper.

* Frames directly in a camera folder (``lc/<frame>.jpg``, no clip folder) are read as
  one clip, before the camera's clip folders.
* Every class must be there: a camera folder with no frames in any run, or a split whose
  frames are all of one class, is an error naming the missing classes, unless
  ``allow_missing_classes`` is set.
* A file in a camera or clip folder that is not a ``.jpg``/``.jpeg``/``.png`` image is an
  error; stray files (``Thumbs.db``, ``desktop.ini``, ``.DS_Store``, hidden files) are
  skipped and counted, and links are checked, as ``jaxtrail.data.tree`` describes.

The data is ground-only: there is no aerial image, ``limited_view`` is False and
``alpha_deg`` is NaN (docs/DATA.md).
"""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path
from typing import Sequence

from jaxtrail.labels import CLASS_NAMES, GS, ML, MR
from jaxtrail.data.folder import natural_key
from jaxtrail.data.images import is_image_file
from jaxtrail.data.tree import SourceTree

# lc sees the trail on its right -> move right; rc -> move left (issue 3, IDSIA layout).
CAMERA_LABELS = {"lc": MR, "sc": GS, "rc": ML}
CAMERAS = ("lc", "sc", "rc")
_FRAME_NUMBER = re.compile(r"(\d+)(?!.*\d)")


@dataclasses.dataclass(frozen=True)
class FrameRecord:
    """One ground frame found on disk (nothing decoded yet)."""

    path: Path
    label: int
    location: int
    run: str
    camera: str
    clip: str
    frame: int


def frame_number(path: Path) -> int:
    """The last run of digits in the file stem: ``frame123.jpg`` -> 123, ``00000001.jpg`` -> 1."""
    match = _FRAME_NUMBER.search(path.stem)
    if match is None:
        raise ValueError(f"{path}: frame name has no number (expected e.g. 00000001.jpg or frame1.jpg)")
    return int(match.group(1))


def _runs(root: Path, tree: SourceTree) -> dict[str, Path]:
    if not root.is_dir():
        raise ValueError(f"{root}: manual_dir is not a folder")
    runs = {}
    for path in tree.entries(root):
        if not path.is_dir():
            continue
        if not path.name.isdigit():
            raise ValueError(f"{path}: IDSIA run folders are named by number (001, 002, ...)")
        if int(path.name) in {int(r) for r in runs}:
            raise ValueError(f"{path}: two run folders with number {int(path.name)}")
        runs[path.name] = path
    if not runs:
        raise ValueError(f"{root}: no run folders (expected {root}/001/videos/lc/...)")
    return runs


def _normalise_runs(names: Sequence[str] | None, runs: dict[str, Path], field: str) -> set[str]:
    """Maps user run names (``"10"`` or ``"010"``) to folder names; unknown ones are errors."""
    if names is None:
        return set()
    by_number = {int(r): r for r in runs}
    chosen = set()
    for name in names:
        text = str(name).strip()
        if not text.isdigit() or int(text) not in by_number:
            raise ValueError(f"{field}: no run {text!r}; runs are {sorted(runs, key=int)}")
        chosen.add(by_number[int(text)])
    return chosen


def assign_runs(run_names: Sequence[str], test_runs=None, fusion_runs=None) -> dict[str, list[str]]:
    """Splits runs into ``{split: [run, ...]}`` as the module doc describes.

    Args:
      run_names: the run folder names (digits).
      test_runs: runs for ``test``; None with ``fusion_runs`` None means the default.
      fusion_runs: runs for ``fusion`` (optional split).

    Raises:
      ValueError: a run in two splits, or a split left empty.
    """
    ordered = sorted(run_names, key=int)
    runs = {r: Path(r) for r in ordered}
    test = _normalise_runs(test_runs, runs, "test_runs")
    fusion = _normalise_runs(fusion_runs, runs, "fusion_runs")
    if test_runs is None and fusion_runs is None:
        if len(ordered) < 2:
            raise ValueError(f"need at least 2 runs to split by run, found {ordered}")
        test = set(ordered[len(ordered) - math.ceil(len(ordered) / 4):])
    both = test & fusion
    if both:
        raise ValueError(f"runs {sorted(both)} are in both test_runs and fusion_runs")
    splits = {
        "train": [r for r in ordered if r not in test and r not in fusion],
        "test": [r for r in ordered if r in test],
    }
    if fusion:
        splits["fusion"] = [r for r in ordered if r in fusion]
    for split, names in splits.items():
        if not names:
            raise ValueError(f"split {split!r} gets no run (runs {ordered}, test_runs "
                             f"{sorted(test)}, fusion_runs {sorted(fusion)})")
    return splits


def _frames(folder: Path, tree: SourceTree) -> tuple[dict[int, Path], list[Path]]:
    """``({frame number: path}, [sub-folders])`` of a camera or clip folder."""
    frames: dict[int, Path] = {}
    folders = []
    for path in tree.entries(folder):
        if path.is_dir():
            folders.append(path)
            continue
        if not is_image_file(path):
            raise ValueError(f"{path}: not a frame (.jpg, .jpeg or .png expected)")
        number = frame_number(path)
        if number in frames:
            raise ValueError(f"{path}: same frame number {number} as {frames[number].name}")
        frames[number] = path
    return frames, folders


def _scan_run(run: str, run_dir: Path, tree: SourceTree) -> list[FrameRecord]:
    videos = tree.check(run_dir / "videos")
    if not videos.is_dir():
        raise ValueError(f"{videos}: missing folder (expected {videos}/lc, sc, rc)")
    for path in tree.entries(videos):
        if path.is_dir() and path.name not in CAMERA_LABELS:
            raise ValueError(f"{path}: unknown camera folder; IDSIA cameras are lc, sc, rc")
    records = []
    for camera in CAMERAS:
        camera_dir = videos / camera
        if not camera_dir.is_dir():
            continue
        loose, clip_dirs = _frames(camera_dir, tree)
        clips = [("", loose)]  # frames directly in the camera folder: one clip, read first
        for clip_dir in sorted(clip_dirs, key=lambda p: natural_key(p.name)):
            frames, nested = _frames(clip_dir, tree)
            if nested:
                raise ValueError(f"{nested[0]}: a folder inside clip {clip_dir.name}; "
                                 f"frames go in {camera_dir}/<clip>/<frame>.jpg")
            clips.append((clip_dir.name, frames))
        for clip, frames in clips:
            records.extend(
                FrameRecord(path=frames[n], label=CAMERA_LABELS[camera], location=int(run),
                            run=run, camera=camera, clip=clip, frame=n)
                for n in sorted(frames)
            )
    if not records:
        raise ValueError(f"{videos}: run {run} has no frames")
    return records


def _check_classes(root: Path, split_records: dict[str, list[FrameRecord]]):
    """Every class somewhere, and no split of one class (see the module doc)."""
    label_of = {label: camera for camera, label in CAMERA_LABELS.items()}
    hint = "; pass allow_missing_classes=True (--allow-missing-classes) to build without it"
    present = {r.label for recs in split_records.values() for r in recs}
    missing = [label for label in range(len(CLASS_NAMES)) if label not in present]
    if missing:
        named = ", ".join(f"{CLASS_NAMES[c]} (camera {label_of[c]})" for c in missing)
        raise ValueError(f"{root}: no run has frames of class {named}: expected "
                         f"<run>/videos/{label_of[missing[0]]}/<clip>/<frame>.jpg in some run{hint}")
    for split, recs in split_records.items():
        labels = {r.label for r in recs}
        if len(labels) == 1:
            only = next(iter(labels))
            others = [f"{CLASS_NAMES[c]} ({label_of[c]})" for c in range(len(CLASS_NAMES)) if c != only]
            runs = sorted({r.run for r in recs}, key=int)
            raise ValueError(f"{root}: split {split!r} (runs {runs}) has frames of class "
                             f"{CLASS_NAMES[only]} only; missing {', '.join(others)}{hint}")


def scan_idsia(root: str | Path, test_runs=None, fusion_runs=None, *,
               follow_external_links: bool = False, allow_missing_classes: bool = False,
               skipped: list[Path] | None = None) -> dict[str, list[FrameRecord]]:
    """Finds every frame under ``root`` and splits them by run.

    Args:
      root: the dataset root (``--manual-dir``), holding the run folders.
      test_runs: run names for ``test`` (e.g. ``["010", "011", "012"]``), or None.
      fusion_runs: run names for the optional ``fusion`` split, or None.
      follow_external_links: read links whose target is outside ``root``.
      allow_missing_classes: accept a class with no frames, or a split of one class.
      skipped: if given, the stray entries skipped (``jaxtrail.data.tree``) are appended.

    Returns:
      ``{split: [FrameRecord, ...]}`` ordered by run, camera (lc, sc, rc), clip (frames
      directly in the camera folder first), frame number.

    Raises:
      ValueError: naming the folder or file, for a bad layout or split.
    """
    root = Path(root)
    tree = SourceTree(root, follow_external_links)
    runs = _runs(root, tree)
    assignment = assign_runs(list(runs), test_runs, fusion_runs)
    records = {
        split: [rec for run in names for rec in _scan_run(run, runs[run], tree)]
        for split, names in assignment.items()
    }
    if not allow_missing_classes:
        _check_classes(root, records)
    if skipped is not None:
        skipped.extend(tree.skipped)
    return records
