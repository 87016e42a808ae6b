"""The ``experiments/`` scripts' shared body: their arguments and ``run_experiment`` (one table and/or figures).

Needs :mod:`jaxtrail.report.build`, :mod:`jaxtrail.report.inputs` and
:mod:`jaxtrail.report.write`; imports ``jaxtrail.figures`` only when called.
"""

from __future__ import annotations

import os
from typing import Sequence

from jaxtrail.report import write
from jaxtrail.report.build import build_results, render_section
from jaxtrail.report.inputs import RunPaths, find_run_paths, load_inputs


def experiment_arguments(parser) -> None:
    """The arguments every ``experiments/`` script shares (run dir, overrides, destination)."""
    parser.add_argument("--run", required=True, metavar="RUN",
                        help="the input run: a jaxtrail reproduce folder (its --out)")
    parser.add_argument("--dest", default=None, help="where to write (default: --run; tables in "
                        "DEST/tables, figures in DEST/figures)")
    parser.add_argument("--predictions", default=None, help="PRED_DIR (default: found under --run)")
    parser.add_argument("--analysis", default=None, help="analysis dir (default: found under --run)")
    parser.add_argument("--features", default=None, help="FEATURES_DIR (default: found under --run)")
    parser.add_argument("--latency", default=None, help="latency JSON (default: found under --run)")
    parser.add_argument("--data-dir", default=None, help="data dir (default: the features' meta.json)")


def paths_from_arguments(args) -> RunPaths:
    """:class:`RunPaths` from :func:`experiment_arguments`' parsed arguments."""
    return find_run_paths(args.run, predictions_dir=args.predictions, analysis_dir=args.analysis,
                          features_dir=args.features, latency_file=args.latency, data_dir=args.data_dir)


def run_experiment(argv, *, name: str, doc: str, sections: Sequence[str] = (),
                   figure_keys: Sequence[str] = ()) -> int:
    """The body of an ``experiments/`` script: one table and/or figures of a run.

    Builds the results from the run's cached stage outputs, writes each section to
    ``DEST/tables/<name>.md`` (and prints it) and draws the figures into
    ``DEST/figures``. A figure whose input is missing (latency, images) is skipped
    with a message; its section says why.

    Args:
      argv: command-line arguments (None: ``sys.argv``).
      name: the script's name (the table file's stem).
      doc: the script's docstring (its first paragraph is the usage line).
      sections: :data:`~jaxtrail.report.build.SECTIONS` keys to render.
      figure_keys: ``jaxtrail.figures.FIGURES`` keys to draw.

    Returns:
      The exit code (0).
    """
    import argparse

    from jaxtrail import figures

    parser = argparse.ArgumentParser(prog=f"experiments/{name}.py", description=doc.strip().split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    experiment_arguments(parser)
    args = parser.parse_args(argv)
    paths = paths_from_arguments(args)
    inputs = load_inputs(paths)
    results = build_results(inputs)
    dest = args.dest or args.run
    images = None
    if "samples" in figure_keys:
        data_dir = paths.data_dir or (inputs.meta or {}).get("data_dir")
        try:
            if not data_dir:
                raise ValueError("no data dir given (--data-dir) or recorded in the features' meta.json")
            images = write.load_sample_images(write.open_test_source(data_dir), results["samples"]["rows"])
            results["samples"]["images"] = "shown"
        except (ValueError, FileNotFoundError, OSError) as err:
            results["samples"]["images"] = f"the test images could not be read ({err})"
    for key in figure_keys:
        spec = figures.FIGURES[key]
        if (spec.needs == "latency" and not results["latency"]["available"]) or (
                spec.needs == "images" and images is None):
            print(f"{name}: {spec.filename} not drawn ({spec.needs} missing)")
            continue
        path = spec.draw(results, images, os.path.join(dest, "figures", spec.filename))
        # Relative to the table file, which links it.
        results["figures"].append({"key": key, "file": os.path.relpath(path, os.path.join(dest, "tables")),
                                   "title": spec.title,
                                   "caption": spec.caption})
        print(f"{name}: wrote {path}")
    if sections:
        text = "\n".join(render_section(results, section) for section in sections)
        path = write.write_text(os.path.join(dest, "tables", f"{name}.md"), text)
        print(text)
        print(f"{name}: wrote {path}")
    return 0
