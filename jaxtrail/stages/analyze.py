"""The analyze stage: the accuracy/threshold surface, the theorem tables, the threshold.

Run by ``jaxtrail analyze`` (:mod:`jaxtrail.cli.analyze`) and by ``jaxtrail reproduce``.
Reads a fusion stage's output (``PRED_DIR/manifest.json``, ``test.npz``, and where
present ``fusion.npz`` and ``threshold.json``, docs/CONTRACTS.md) and, optionally, the
latency stage's ``summary.json``, and writes, atomically, into ``out_dir``:

* ``surface.json``: accuracy over thresholds x limited-view locations for every combo
  and seed, and the gate's and Theorem 1's quantities (``jaxtrail.surface.Surface``);
* ``theorems.json``: the Theorem 1 table (basic set and all locations), its condition
  checked at the run's threshold, ``analysis.theorem1_thresholds`` and 1, Theorem 1 as a
  prediction from the fusion split, and the Theorem 2 table;
* ``threshold.json``: the run's eq. 7 threshold (chosen by ``jaxtrail fuse`` on the
  heads' training split) with its curves.

The work is ``jaxtrail.analysis.analyze_predictions``; this module does the I/O.
"""

from __future__ import annotations

import dataclasses
import logging
import os
from pathlib import Path

import numpy as np

_log = logging.getLogger(__name__)

OUTPUT_FILES = ("surface.json", "theorems.json", "threshold.json")


def load_predictions(pred_dir: str | os.PathLike) -> tuple[dict[str, np.ndarray], dict | None]:
    """Loads ``test.npz`` (no pickles) and ``manifest.json`` (None if absent)."""
    pred_dir = Path(pred_dir)
    from jaxtrail import io

    npz_path = pred_dir / "test.npz"
    if not npz_path.is_file():
        raise FileNotFoundError(f"--predictions: {npz_path} does not exist")
    arrays = io.read_npz(npz_path)
    manifest_path = pred_dir / "manifest.json"
    manifest = None
    if manifest_path.is_file():
        manifest = io.read_json(manifest_path)
        if not isinstance(manifest, dict) or not isinstance(manifest.get("combos", []), list):
            raise ValueError(f"{manifest_path}: expected an object with a 'combos' list")
    return arrays, manifest


def analysis_config(manifest: dict | None, analysis_cfg=None):
    """The analysis section to use: ``analysis_cfg``; else the one the fuse stage recorded in
    ``manifest.json`` (``analysis_config``: the run's, whose eq. 7 threshold it chose); else
    the defaults."""
    from jaxtrail import configs

    if analysis_cfg is not None:
        return analysis_cfg
    recorded = (manifest or {}).get("analysis_config")
    if recorded is None:
        return configs.AnalysisConfig()
    known = {f.name for f in dataclasses.fields(configs.AnalysisConfig)}
    return configs.replace(configs.AnalysisConfig(), {k: v for k, v in recorded.items() if k in known})


def analyze_dir(pred_dir, out_dir, *, thresholds=None, latency_summary=None, log=None, analysis_cfg=None) -> dict:
    """Analyses ``pred_dir`` and writes the three JSON files into ``out_dir``; returns them.

    ``latency_summary`` is the latency stage's ``summary.json`` path (None: Theorem 2
    with the papers' latencies). ``analysis_cfg``: the analysis section (Theorem 1's extra
    thresholds, eq. 7's least count where the threshold is chosen here); None: the one
    recorded in ``manifest.json`` by the fuse stage, else the defaults (:func:`analysis_config`).
    """
    log = log or _log.info
    from jaxtrail import analysis, io  # imported here so `jaxtrail --help` stays fast

    arrays, manifest = load_predictions(pred_dir)
    analysis_cfg = analysis_config(manifest, analysis_cfg)
    fusion_path, threshold_path = Path(pred_dir) / "fusion.npz", Path(pred_dir) / "threshold.json"
    fusion_arrays = io.read_npz(fusion_path) if fusion_path.is_file() else None
    choice = io.read_json(threshold_path, "--predictions") if threshold_path.is_file() else None
    latency = None
    if latency_summary is not None:
        path = Path(latency_summary)
        if not path.is_file():
            raise FileNotFoundError(f"--latency: {path} does not exist")
        latency = io.read_json(path, "--latency")
    result = analysis.analyze_predictions(arrays, manifest, thresholds=thresholds, fusion_arrays=fusion_arrays,
                                         threshold_choice=choice, latency=latency,
                                         theorem1_thresholds=analysis_cfg.theorem1_thresholds,
                                         eq7_min_count=analysis_cfg.eq7_min_count)
    out = Path(out_dir)
    for name, key in zip(OUTPUT_FILES, ("surface", "theorems", "threshold")):
        io.write_json(out / name, result[key], compact=True)
    combos = result["surface"]["combos"]
    n_locations = result["surface"]["n_locations"]
    log(f"analyze: {len(combos)} combos, {len(result['surface']['thresholds'])} thresholds, "
        f"{n_locations} limited-view locations -> {out}")
    for combo in combos:
        mean = np.asarray(combo["accuracy_mean"], dtype=float)
        log(f"  {combo['name']}: accuracy at the largest threshold {mean[-1, 0]:.4f} (basic), "
            f"{mean[-1, -1]:.4f} (basic + {n_locations} locations)")
    log(f"  eq. 7 threshold (chosen on {result['threshold']['split']}): {result['threshold']['threshold']:.2f}")
    return result


__all__ = ["OUTPUT_FILES", "analysis_config", "analyze_dir", "load_predictions"]
