"""Finding a run's stage outputs and loading them: RunPaths, find_run_paths, ReportInputs, load_inputs.

Needs ``jaxtrail.io`` (the npz reader) and, for one-kind latency files,
``jaxtrail.latency``; the file formats are in docs/CONTRACTS.md and the latency JSON's
in the ``jaxtrail.report`` docstring.
"""

from __future__ import annotations

import dataclasses
import json
import os
from typing import Any, Mapping, NamedTuple

import numpy as np

from jaxtrail import contracts


ANALYSIS_FILES = ("surface.json", "theorems.json", "threshold.json")


@dataclasses.dataclass(frozen=True)
class RunPaths:
    """Where a run's stage outputs are.

    Attributes:
      predictions_dir: PRED_DIR of ``jaxtrail fuse`` (``manifest.json``, ``test.npz``).
      analysis_dir: output of ``jaxtrail analyze`` (``surface.json``, ...).
      features_dir: FEATURES_DIR of ``jaxtrail extract`` (for ``meta.json``), or None.
      latency_file: the latency JSON, or None (the latency parts say it is missing).
      data_dir: the data dir of the test split (for the sample mosaic), or None
        (then ``meta.json``'s ``data_dir`` is tried).
      drive_dir: DRIVE_DIR of ``jaxtrail drive`` (``drive.json``, ``figures/``), or None
        (the closed-loop section says it was not run).
      seeds_dir: the classifier-seeds stage's folder (``seeds.json``), or None (the run
        trained one classifier per robot).
    """

    predictions_dir: str
    analysis_dir: str
    features_dir: str | None = None
    latency_file: str | None = None
    data_dir: str | None = None
    drive_dir: str | None = None
    seeds_dir: str | None = None


def _walk(root: str, max_depth: int = 4):
    root = os.path.abspath(root)
    base_depth = root.rstrip(os.sep).count(os.sep)
    for folder, subdirs, files in os.walk(root):
        subdirs[:] = sorted(d for d in subdirs if not d.startswith("."))
        if folder.count(os.sep) - base_depth >= max_depth:
            subdirs[:] = []
        yield folder, set(files)


def _from_stages_json(run_dir: str) -> RunPaths | None:
    """The stage folders ``stages.json`` records, or None without a usable one."""
    if not os.path.isfile(os.path.join(run_dir, contracts.STAGES_FILE)):
        return None
    recorded = contracts.run_stages(run_dir)
    stages = recorded["stages"]
    if not {"fuse", "analyze"} <= set(stages):
        return None
    latency = stages.get("latency")
    return RunPaths(predictions_dir=stages["fuse"], analysis_dir=stages["analyze"],
                    features_dir=stages.get("extract"),
                    latency_file=None if latency is None else os.path.join(latency, "latency.json"),
                    data_dir=recorded["data_dir"], drive_dir=stages.get("drive"), seeds_dir=stages.get("seeds"))


def find_run_paths(run_dir: str, *, predictions_dir: str | None = None, analysis_dir: str | None = None,
                   features_dir: str | None = None, latency_file: str | None = None,
                   data_dir: str | None = None, drive_dir: str | None = None,
                   seeds_dir: str | None = None) -> RunPaths:
    """Finds the stage outputs of a run; arguments override.

    A ``jaxtrail reproduce`` run is located from its ``stages.json`` (the folder of each
    stage of the latest reproduction). A folder without one (stages run by hand, e.g.
    ``jaxtrail fuse`` and ``jaxtrail analyze``) is searched by files: a predictions dir holds ``manifest.json`` and ``test.npz``; an analysis dir the
    three ``jaxtrail analyze`` files; a features dir ``meta.json`` and ``test.npz``;
    the latency file is a ``latency*.json`` or ``fig12*.json`` (a file with every input
    kind before one kind's ``latency_<kind>.json``). Hidden folders (a stage's temporary
    output) are skipped; with several candidates the most recently written wins.

    Raises:
      ValueError: ``run_dir`` is not a folder, or no predictions / analysis dir.
    """
    if not os.path.isdir(run_dir):
        raise ValueError(f"run dir {run_dir!r} is not a folder")
    recorded = _from_stages_json(run_dir)
    if recorded is not None:
        return RunPaths(predictions_dir=predictions_dir or recorded.predictions_dir,
                        analysis_dir=analysis_dir or recorded.analysis_dir,
                        features_dir=features_dir or recorded.features_dir,
                        latency_file=latency_file or recorded.latency_file,
                        data_dir=data_dir or recorded.data_dir, drive_dir=drive_dir or recorded.drive_dir,
                        seeds_dir=seeds_dir or recorded.seeds_dir)
    found: dict[str, list[tuple[float, str]]] = {"predictions": [], "analysis": [], "features": [], "latency": [],
                                                 "drive": [], "seeds": []}
    for folder, files in _walk(run_dir):
        if {"manifest.json", "test.npz"} <= files:
            found["predictions"].append((os.path.getmtime(os.path.join(folder, "manifest.json")), folder))
        if set(ANALYSIS_FILES) <= files:
            found["analysis"].append((os.path.getmtime(os.path.join(folder, "surface.json")), folder))
        if "drive.json" in files:
            found["drive"].append((os.path.getmtime(os.path.join(folder, "drive.json")), folder))
        if "seeds.json" in files:
            found["seeds"].append((os.path.getmtime(os.path.join(folder, "seeds.json")), folder))
        if {"meta.json", "test.npz"} <= files and "manifest.json" not in files:
            found["features"].append((os.path.getmtime(os.path.join(folder, "meta.json")), folder))
        for name in sorted(files):
            if name.startswith(("latency", "fig12")) and name.endswith(".json"):
                path = os.path.join(folder, name)
                # A combined file (every input kind) wins over one kind's report.
                combined = not name.startswith("latency_")
                found["latency"].append((combined, os.path.getmtime(path), path))

    def newest(kind):
        return max(found[kind])[-1] if found[kind] else None

    predictions_dir = predictions_dir or newest("predictions")
    analysis_dir = analysis_dir or newest("analysis")
    if predictions_dir is None:
        raise ValueError(f"{run_dir}: no predictions dir (manifest.json + test.npz from `jaxtrail fuse`) found; "
                         "pass it explicitly")
    if analysis_dir is None:
        raise ValueError(f"{run_dir}: no analysis dir ({', '.join(ANALYSIS_FILES)} from `jaxtrail analyze`) "
                         "found; pass it explicitly")
    return RunPaths(predictions_dir=predictions_dir, analysis_dir=analysis_dir,
                    features_dir=features_dir or newest("features"),
                    latency_file=latency_file or newest("latency"), data_dir=data_dir,
                    drive_dir=drive_dir or newest("drive"), seeds_dir=seeds_dir or newest("seeds"))


class ReportInputs(NamedTuple):
    """Everything :func:`build_results` reads, already loaded.

    Attributes:
      predictions: arrays of ``PRED_DIR/test.npz``: ``pred__<name>`` int [S, N],
        ``scores__<name>`` [S, N, 3], ``label`` [N], ``location`` [N],
        ``limited_view`` [N], ``ground_probs`` / ``aerial_probs`` [N, 3],
        ``ground_confidence`` [N], ``index`` [N].
      manifest: ``PRED_DIR/manifest.json`` or None (combos are then found from keys).
      surface: ``surface.json``. theorems: ``theorems.json``. threshold: ``threshold.json``.
      meta: the features' ``meta.json`` or None (the paths it records as paths to open: a
        relative one is under the run folder, FEATURES_DIR's parent).
      latency: the latency JSON or None.
      paths: where each came from (strings or None), recorded in the results.
      fusion_split: arrays of ``PRED_DIR/fusion.npz`` (the heads' training split:
        ``label``, ``limited_view``, ``ground_probs``, ``aerial_probs``, ...) or None.
      drive: the drive stage's ``drive.json`` or None.
      world: the synthetic world's knobs the run's data was rendered with
        (``dataclasses.asdict`` of its ``WorldConfig``), or None (real data, or no data dir).
      seeds: the classifier-seeds stage's ``seeds.json`` (:mod:`jaxtrail.stages.seeds`), or
        None (one classifier per robot).
    """

    predictions: Mapping[str, np.ndarray]
    manifest: Mapping[str, Any] | None
    surface: Mapping[str, Any]
    theorems: Mapping[str, Any]
    threshold: Mapping[str, Any]
    meta: Mapping[str, Any] | None = None
    latency: Mapping[str, Any] | None = None
    paths: Mapping[str, str | None] | None = None
    fusion_split: Mapping[str, np.ndarray] | None = None
    drive: Mapping[str, Any] | None = None
    world: Mapping[str, Any] | None = None
    seeds: Mapping[str, Any] | None = None


def _load_world(data_dir: str | None) -> dict | None:
    """The world config a synthetic dataset was built with (its build summary), else None."""
    if not data_dir or not os.path.isdir(data_dir):
        return None
    from jaxtrail.data.source import read_summary  # TFDS: only when there is a dataset
    from jaxtrail.world.config import get_preset

    try:
        summary = read_summary(data_dir)
    except (OSError, ValueError):
        return None
    if summary.get("source") != "synthetic" or not summary.get("preset"):
        return None
    overrides = summary.get("world") or {}
    overrides = dict(overrides) if isinstance(overrides, Mapping) else {k: v for k, v in overrides}
    try:
        return dataclasses.asdict(get_preset(str(summary["preset"]), **overrides).world)
    except (TypeError, ValueError):
        return None


def _read_json(path: str) -> Any:
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: no such file")
    try:
        with open(path) as handle:
            return json.load(handle)
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not valid JSON ({err})") from None


def _load_latency(path: str) -> dict:
    """The latency JSON in the form the report reads (the ``jaxtrail.report`` docstring).

    ``path`` may also be one ``jaxtrail.latency.save_report`` file (one input kind):
    then every ``latency_*.json`` report beside it is read too and the set is turned
    into that form with ``jaxtrail.latency.fig12_summary``.
    """
    payload = _read_json(path)
    if not (isinstance(payload, Mapping) and "runs" not in payload and "series" not in payload
            and "input_kind" in payload):
        return payload
    from jaxtrail import latency as latency_module

    folder = os.path.dirname(os.path.abspath(path))
    reports = {}
    for name in sorted(os.listdir(folder)):
        candidate = os.path.join(folder, name)
        if not (name.startswith("latency_") and name.endswith(".json")) and candidate != os.path.abspath(path):
            continue
        sibling = _read_json(candidate)
        if isinstance(sibling, Mapping) and sibling.get("format") == payload.get("format"):
            loaded = latency_module.load_report(candidate)
            reports.setdefault(loaded.input_kind, loaded)
    return latency_module.fig12_summary(list(reports.values()))


def _resolve_meta(meta: Any, features_dir: str) -> Any:
    """``meta.json`` with the paths it records as paths to open: the extract stage of a run
    records the classifiers' folders and a dataset built in the run relative to the run folder
    (FEATURES_DIR's parent; :func:`jaxtrail.contracts.run_relative`), ``jaxtrail extract`` and
    older runs absolute ones."""
    if not isinstance(meta, dict):
        return meta
    run_dir = os.path.dirname(os.path.abspath(features_dir))
    meta = dict(meta)
    if isinstance(meta.get("data_dir"), str) and meta["data_dir"]:
        meta["data_dir"] = contracts.in_run(meta["data_dir"], run_dir)
    if isinstance(meta.get("models"), dict):
        meta["models"] = {view: ({**info, "run_dir": contracts.in_run(info["run_dir"], run_dir)}
                                 if isinstance(info, dict) and isinstance(info.get("run_dir"), str) else info)
                          for view, info in meta["models"].items()}
    return meta


def load_inputs(paths: RunPaths) -> ReportInputs:
    """Reads every stage output :func:`build_results` needs (no pickles).

    Raises:
      FileNotFoundError: a required file is missing.
      ValueError: a file cannot be read.
    """
    predictions, manifest = contracts.read_predictions(paths.predictions_dir)
    surface, theorems = (_read_json(os.path.join(paths.analysis_dir, n)) for n in ANALYSIS_FILES[:2])
    threshold = contracts.read_threshold(os.path.join(paths.analysis_dir, ANALYSIS_FILES[2]))
    meta = None
    if paths.features_dir is not None:
        meta_path = os.path.join(paths.features_dir, "meta.json")
        meta = _resolve_meta(_read_json(meta_path), paths.features_dir) if os.path.isfile(meta_path) else None
    latency = _load_latency(paths.latency_file) if paths.latency_file else None
    recorded = {k: (os.path.abspath(v) if v else None) for k, v in dataclasses.asdict(paths).items()}
    fusion_split = contracts.read_fusion_split(paths.predictions_dir)
    drive = None
    if paths.drive_dir is not None and os.path.isfile(os.path.join(paths.drive_dir, contracts.DRIVE_FILE)):
        drive = contracts.read_drive(paths.drive_dir)
    seeds = None
    if paths.seeds_dir is not None and os.path.isfile(os.path.join(paths.seeds_dir, contracts.SEEDS_FILE)):
        seeds = contracts.read_seeds(paths.seeds_dir)
    data_dir = paths.data_dir or (meta or {}).get("data_dir") or None
    return ReportInputs(predictions, manifest, surface, theorems, threshold, meta, latency, recorded, fusion_split,
                        drive, _load_world(data_dir), seeds)
