"""The analyze stage: the accuracy/threshold surface, the theorem tables, the threshold.

Run by ``jaxtrail analyze`` (:mod:`jaxtrail.cli.analyze`) and by ``jaxtrail reproduce``.
Reads a fusion stage's output (``PRED_DIR/manifest.json``, ``test.npz``, and where
present ``fusion.npz``, docs/CONTRACTS.md), the threshold stage's ``threshold.json`` and,
optionally, the latency stage's ``summary.json``, and writes, atomically, into ``out_dir``:

* ``surface.json``: accuracy over thresholds x limited-view locations for every combo
  and seed, and the gate's and Theorem 1's quantities (``jaxtrail.surface.Surface``);
* ``theorems.json``: the Theorem 1 table (basic set and all locations), its condition
  checked at the run's threshold, ``analysis.theorem1_thresholds`` and 1, Theorem 1 as a
  prediction from the fusion split, and the Theorem 2 table;
* ``threshold.json``: the run's eq. 7 threshold (chosen by the threshold stage on the
  heads' training split) with its curves.

The work is ``jaxtrail.analysis.analyze_predictions``; this module does the I/O.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

_log = logging.getLogger(__name__)

OUTPUT_FILES = ("surface.json", "theorems.json", "threshold.json")


def analysis_config(analysis_cfg=None):
    """The analysis section to use: ``analysis_cfg``, else the defaults (the quick profile's)."""
    from jaxtrail import configs

    return configs.AnalysisConfig() if analysis_cfg is None else analysis_cfg


def analyze_dir(pred_dir, out_dir, *, threshold_dir=None, thresholds=None, latency_summary=None, log=None,
                analysis_cfg=None) -> dict:
    """Analyses ``pred_dir`` and writes the three JSON files into ``out_dir``; returns them.

    ``threshold_dir``: the folder of the threshold stage's ``threshold.json`` (None: the one
    in ``pred_dir`` if there is one, else eq. 7 is applied here to ``pred_dir``'s
    ``fusion.npz`` with ``analysis_cfg``'s options). ``latency_summary`` is the latency stage's
    ``summary.json`` path (None: Theorem 2 with the papers' latencies). ``analysis_cfg``: the
    analysis section (Theorem 1's extra thresholds, eq. 7's options where the threshold is
    chosen here); None: the defaults.
    """
    log = log or _log.info
    from jaxtrail import analysis, contracts, io  # imported here so `jaxtrail --help` stays fast

    arrays, manifest = contracts.read_predictions(pred_dir)
    analysis_cfg = analysis_config(analysis_cfg)
    fusion_arrays = contracts.read_fusion_split(pred_dir)
    if threshold_dir is None and (Path(pred_dir) / contracts.THRESHOLD_FILE).is_file():
        threshold_dir = pred_dir
    choice = None if threshold_dir is None else contracts.read_threshold(threshold_dir)
    latency = None if latency_summary is None else contracts.read_latency_summary(latency_summary)
    result = analysis.analyze_predictions(arrays, manifest, thresholds=thresholds, fusion_arrays=fusion_arrays,
                                         threshold_choice=choice, latency=latency,
                                         theorem1_thresholds=analysis_cfg.theorem1_thresholds,
                                         eq7_min_count=analysis_cfg.eq7_min_count,
                                         eq7_smoothing=analysis_cfg.eq7_smoothing)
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


# The analyze stage of jaxtrail reproduce (jaxtrail.pipeline.STAGES).
INPUTS = ("fuse", "threshold", "latency")
SECTIONS = ("analysis",)


def run(cfg, inputs: dict, out, ctx) -> None:
    """:func:`analyze_dir` with the run's threshold and measured latencies."""
    from jaxtrail import contracts

    analyze_dir(str(inputs["fuse"]), str(out), threshold_dir=inputs["threshold"],
                thresholds=cfg.analysis.thresholds(),
                latency_summary=str(Path(inputs["latency"]) / contracts.LATENCY_SUMMARY_FILE), log=ctx.log,
                analysis_cfg=cfg.analysis)


__all__ = ["OUTPUT_FILES", "analysis_config", "analyze_dir"]
