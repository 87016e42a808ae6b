"""Writing the report: ``write_report`` (``REPORT.md``, ``results.json``, the figures) and the mosaic's images.

Needs :mod:`jaxtrail.report.build` and :mod:`jaxtrail.report.inputs`; imports
``jaxtrail.figures`` (matplotlib) and ``jaxtrail.data`` (TFDS) only when called.
"""

from __future__ import annotations

import os
from typing import Any, Mapping, Sequence

import numpy as np

from jaxtrail import contracts, io
from jaxtrail.report.build import build_results, render_report
from jaxtrail.report.inputs import RunPaths, load_inputs
from jaxtrail.report.sections import closed_loop


def write_text(path: str, text: str) -> str:
    """Writes text atomically (temporary file beside it, then ``os.replace``)."""
    return io.write_bytes(path, text.encode())


def write_json(path: str, payload) -> str:
    """Writes strict JSON (no NaN) atomically."""
    return io.write_json(path, payload)


def load_sample_images(source, rows: Sequence[Mapping[str, Any]]) -> dict[str, np.ndarray]:
    """The ground/aerial images of the mosaic's pairs, from a random-access source.

    Args:
      source: ``jaxtrail.data.load(data_dir, "test")`` or any sequence of example
        dicts (``ground``, ``aerial`` uint8 [H, W, 3], ``alpha_deg``, ``label``).
      rows: ``results["samples"]["rows"]`` (their ``index`` is the position in the split).

    Returns:
      ``{"ground", "aerial": UInt8[Array, "n H W 3"], "alpha_deg": Float[Array, "n"]}``.

    Raises:
      ValueError: an index outside the source, a label that disagrees (the data is
        not the one the predictions were made on), or an example without an aerial image.
    """
    ground, aerial, alpha = [], [], []
    for row in rows:
        if not 0 <= row["index"] < len(source):
            raise ValueError(f"sample index {row['index']} is outside the test split ({len(source)} examples)")
        example = source[row["index"]]
        if "aerial" not in example:
            raise ValueError(f"test example {row['index']} has no aerial image")
        if int(example["label"]) != row["label"]:
            raise ValueError(f"test example {row['index']} has label {int(example['label'])} but the predictions "
                             f"say {row['label']}: the data dir is not the one the run used")
        ground.append(np.asarray(example["ground"], np.uint8))
        aerial.append(np.asarray(example["aerial"], np.uint8))
        alpha.append(float(example.get("alpha_deg", np.nan)))
    return {"ground": np.stack(ground), "aerial": np.stack(aerial), "alpha_deg": np.asarray(alpha, np.float32)}


def write_report(paths: RunPaths, out_dir: str, *, source=None, figures_subdir: str = "figures",
                 run_dir: str | None = None) -> dict:
    """Loads the stage outputs, writes ``REPORT.md``, ``results.json`` and the figures.

    Args:
      paths: the stage outputs (:func:`~jaxtrail.report.inputs.find_run_paths`).
      out_dir: where the report goes (figures in ``out_dir/figures_subdir``).
      source: the test split's examples for the mosaic; None opens
        ``jaxtrail.data.load(data_dir, "test")`` with ``paths.data_dir`` or the
        features' recorded data dir. Without images the mosaic is skipped and the
        report says why.
      figures_subdir: folder of the PNGs, relative to ``out_dir``.
      run_dir: the run folder when the report is a run's (the report stage's): ``results.json``
        records the stage outputs it read relative to it where they lie inside it
        (:func:`jaxtrail.contracts.run_relative`); None: absolute.

    Returns:
      ``{"report": path, "results": path, "figures": [paths]}``.
    """
    from jaxtrail import figures  # matplotlib is imported only when drawing

    inputs = load_inputs(paths)
    results = build_results(inputs)
    if run_dir is not None:
        _relative_to_run(results, run_dir)
    images = None
    try:
        if source is None:
            data_dir = paths.data_dir or (inputs.meta or {}).get("data_dir")
            if not data_dir:
                raise ValueError("no data dir given or recorded in the features' meta.json")
            source = open_test_source(data_dir)
        if results["samples"]["rows"]:
            images = load_sample_images(source, results["samples"]["rows"])
            results["samples"]["images"] = "shown"
    except (ValueError, FileNotFoundError, OSError) as err:
        results["samples"]["images"] = f"the test images could not be read ({err})"
    figure_dir = os.path.join(out_dir, figures_subdir)
    written = figures.write_figures(results, images, figure_dir)
    results["figures"] = [
        {"key": key, "file": os.path.relpath(path, out_dir), "title": figures.FIGURES[key].title,
         "caption": figures.FIGURES[key].caption}
        for key, path in written.items()
    ]
    for key, path in _copy_drive_figures(inputs.drive, paths.drive_dir, figure_dir).items():
        title, caption = closed_loop.figure_meta(key)
        results["figures"].append({"key": key, "file": os.path.relpath(path, out_dir), "title": title,
                                   "caption": caption})
        written[key] = path
    results_path = write_json(os.path.join(out_dir, "results.json"), results)
    report_path = write_text(os.path.join(out_dir, "REPORT.md"), render_report(results))
    return {"report": report_path, "results": results_path, "figures": list(written.values())}


def _relative_to_run(results: dict, run_dir: str) -> None:
    """The stage outputs ``results`` names (``overview.inputs``, ``latency.source``) relative to
    the run folder where they lie inside it, in place."""
    overview = results.get("overview") or {}
    if isinstance(overview.get("inputs"), dict):
        overview["inputs"] = {k: contracts.run_relative(v, run_dir) if isinstance(v, str) and os.path.isabs(v) else v
                              for k, v in overview["inputs"].items()}
    latency = results.get("latency") or {}
    if isinstance(latency.get("source"), str) and os.path.isabs(latency["source"]):
        latency["source"] = contracts.run_relative(latency["source"], run_dir)


def _copy_drive_figures(drive, drive_dir: str | None, figure_dir: str) -> dict:
    """The drive stage's figures copied (atomically) into the report's figure folder."""
    if not drive or not drive_dir:
        return {}
    copied = {}
    for key, rel in drive.get("figures", {}).items():
        source = os.path.join(drive_dir, rel)
        if os.path.isfile(source):
            with open(source, "rb") as handle:
                copied[key] = io.write_bytes(os.path.join(figure_dir, os.path.basename(rel)), handle.read())
    return copied


def open_test_source(data_dir: str):
    """``jaxtrail.data.load(data_dir, "test")`` (imported lazily: it pulls in TFDS)."""
    from jaxtrail import data

    return data.load(data_dir, "test")
