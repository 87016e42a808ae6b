"""The report stage: ``REPORT.md``, ``results.json`` and the figures of a run.

Run by ``jaxtrail reproduce``. Reads the features, predictions, analysis and latency stages'
files (docs/CONTRACTS.md) through :func:`jaxtrail.report.write_report`, writes the report
into the run folder and records what it wrote in the stage folder's ``written.json``, so that
a deleted output is noticed (:func:`outputs_missing`) and written again.
"""

from __future__ import annotations

import os
from pathlib import Path

from jaxtrail import contracts, io

WRITTEN = "written.json"


def write_run_report(stage_dir, out, *, data_dir, features, predictions, analysis, latency, drive=None,
                     seeds=None) -> dict:
    """Writes the report of a run into ``out`` and ``written.json`` into ``stage_dir`` (the
    outputs, and in ``results.json`` the stage folders read, relative to the run folder ``out``)."""
    from jaxtrail import report

    paths = report.RunPaths(predictions_dir=str(predictions), analysis_dir=str(analysis),
                            features_dir=str(features), latency_file=str(Path(latency) / "latency.json"),
                            data_dir=str(data_dir), drive_dir=None if drive is None else str(drive),
                            seeds_dir=None if seeds is None else str(seeds))
    written = report.write_report(paths, str(out), run_dir=str(out))
    # The outputs by their paths in the run folder (``REPORT.md``, ``figures/<name>``): the
    # record holds for a copied or moved run.
    written = {**written, "report": contracts.run_relative(written["report"], out),
               "results": contracts.run_relative(written["results"], out),
               "figures": [contracts.run_relative(f, out) for f in written["figures"]]}
    written["sha256"] = {name: io.sha256_file(Path(out) / name) for name in _HASHED}
    written["figures_sha256"] = {Path(f).name: io.sha256_file(Path(out) / "figures" / Path(f).name)
                                 for f in written["figures"]}
    io.write_json(Path(stage_dir) / WRITTEN, written)
    return written


#: The outputs whose content the stage checks (another config's run into the same folder
#: overwrites them).
_HASHED = ("REPORT.md", "results.json")


def outputs_missing(stage_dir, out) -> bool:
    """Whether an output the stage wrote (the report, results.json, a figure it links) is gone,
    or is no longer the one it wrote (a run of another config into the same folder, or another
    command, wrote its own; the report's figures are hashed too)."""
    out = Path(out)
    try:
        written = io.read_json(Path(stage_dir) / WRITTEN)
        # The figures by name under ``out`` (a run written by an older jaxtrail recorded them
        # as the run named them, possibly absolute).
        outputs = [out / "REPORT.md", out / "results.json",
                   *(out / "figures" / Path(f).name for f in written["figures"])]
        if not all(os.path.isfile(p) for p in outputs):
            return True
        if any(io.sha256_file(out / name) != written["sha256"][name] for name in _HASHED):
            return True
        return any(io.sha256_file(out / "figures" / name) != digest
                   for name, digest in written.get("figures_sha256", {}).items())
    except (OSError, ValueError, KeyError, TypeError):
        return True


# The report stage of jaxtrail reproduce (jaxtrail.pipeline.STAGES). Its folder holds only
# written.json; the report goes into the run folder (``cfg.out``).
INPUTS = ("data", "extract", "fuse", "analyze", "latency")
OPTIONAL_INPUTS = ("drive", "seeds")
SECTIONS = ()


def stale(cfg, folder) -> bool:
    """A completed report stage runs again where an output it wrote is gone, or REPORT.md or
    results.json is no longer the one it wrote (:func:`outputs_missing`)."""
    return outputs_missing(folder, cfg.out)


def run(cfg, inputs: dict, out, ctx) -> None:
    """:func:`write_run_report` into the run folder."""
    write_run_report(out, cfg.out, data_dir=inputs["data"], features=inputs["extract"], predictions=inputs["fuse"],
                     analysis=inputs["analyze"], latency=inputs["latency"], drive=inputs.get("drive"),
                     seeds=inputs.get("seeds"))


__all__ = ["WRITTEN", "outputs_missing", "write_run_report"]
