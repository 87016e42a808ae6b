"""The report stage: ``REPORT.md``, ``results.json`` and the figures of a run.

Run by ``jaxtrail reproduce``. Reads the features, predictions, analysis and latency stages'
files (docs/CONTRACTS.md) through :func:`jaxtrail.report.write_report`, writes the report
into the run folder and records what it wrote in the stage folder's ``written.json``, so that
a deleted output is noticed (:func:`outputs_missing`) and written again.
"""

from __future__ import annotations

import os
from pathlib import Path

from jaxtrail import io

WRITTEN = "written.json"


def write_run_report(stage_dir, out, *, data_dir, features, predictions, analysis, latency, drive=None,
                     seeds=None) -> dict:
    """Writes the report of a run into ``out`` and ``written.json`` into ``stage_dir``."""
    from jaxtrail import report

    paths = report.RunPaths(predictions_dir=str(predictions), analysis_dir=str(analysis),
                            features_dir=str(features), latency_file=str(Path(latency) / "latency.json"),
                            data_dir=str(data_dir), drive_dir=None if drive is None else str(drive),
                            seeds_dir=None if seeds is None else str(seeds))
    written = report.write_report(paths, str(out))
    io.write_json(Path(stage_dir) / WRITTEN, written)
    return written


def outputs_missing(stage_dir, out) -> bool:
    """Whether an output the stage wrote (the report, results.json, a figure it links) is gone."""
    out = Path(out)
    try:
        written = io.read_json(Path(stage_dir) / WRITTEN)
        # Paths as written (relative to where the run started): look for them under ``out``.
        outputs = [out / "REPORT.md", out / "results.json",
                   *(out / "figures" / Path(f).name for f in written["figures"])]
    except (OSError, ValueError, KeyError, TypeError):
        return True
    return not all(os.path.isfile(p) for p in outputs)


__all__ = ["WRITTEN", "outputs_missing", "write_run_report"]
