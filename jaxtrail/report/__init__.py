"""The report of a run: ``results.json`` from the stage outputs, ``REPORT.md`` from it.

Three layers, each testable alone:

* :func:`load_inputs` reads the cached stage outputs (docs/CONTRACTS.md): the
  features' ``meta.json``, the predictions' ``manifest.json`` + ``test.npz``, the
  analysis' ``surface.json``, ``theorems.json``, ``threshold.json``
  (``jaxtrail analyze``), when present the predictions' ``fusion.npz`` (the heads'
  training split) and the latency JSON. :func:`find_run_paths`
  finds them under a run directory by their contents.
* :func:`build_results` (pure) turns those into one JSON-ready dict. Every number the
  report prints is computed here, including every difference and count a sentence
  states, and the papers' numbers (``jaxtrail.paper``) are copied in, so the markdown
  needs no arithmetic beyond a change of unit.
* :func:`render_report` (pure) formats that dict as markdown; :func:`render_section`
  formats one table. A "what this shows" paragraph follows each table; its wording
  is chosen from the numbers (signs, counts), never typed-in claims.

:func:`write_report` does all of it and writes ``REPORT.md``, ``results.json`` and the
figures (``jaxtrail.figures``) atomically.

The package, in layers that only import downwards (``tests/test_imports.py`` checks it):

* :mod:`~jaxtrail.report.format` (JSON-ready numbers, markdown helpers) and
  :mod:`~jaxtrail.report.inputs` (finding and loading the stage outputs);
* :mod:`~jaxtrail.report.context` (the loaded inputs checked against each other, and
  the arrays every section shares);
* :mod:`jaxtrail.report.sections`: one module per section, each with ``compute`` (its part
  of ``results.json``) and ``render`` (its markdown);
* :mod:`~jaxtrail.report.build` (:func:`build_results`, :data:`SECTIONS`,
  :func:`render_report`, :func:`render_section`);
* :mod:`~jaxtrail.report.write` (:func:`write_report`; it alone draws the figures) and
  :mod:`~jaxtrail.report.experiment` (the ``experiments/`` scripts' shared body).

``jaxtrail.figures`` reads only a results dict and imports nothing of this package.

Conventions. Accuracies and rates are fractions in [0, 1] in ``results.json`` and
percent (or 3-decimal fractions for the theorems' rates) in the markdown; latencies
are seconds in JSON and milliseconds in the markdown. "Mean +- std" is over the fusion
seeds, std the population std (divisor S); a head whose fit ignores the seed (the SVM,
the manifest's ``deterministic``) is one fit, shown as such with no std. Table 3 is taken "at threshold 1", which the
papers use to mean every test sample fused: it is the head's own accuracy on the basic
test set. Column ``k`` of a limited-view curve is the basic test set plus the
limited-view samples of the first ``k`` limited-view locations (SF-Cooper Fig. 5).

Latency JSON read (optional; ``jaxtrail.latency`` writes it)::

    {"ground_latency_s": l_g, "fusion_latency_s": {"decision": l_f, "feature": l_f},
     "transfer_s": {kind: modelled link seconds} (optional), "payload_bytes": {kind: bytes}
     (optional), "link": {"bandwidth_bps", "round_trip_s", "value_bytes"} (optional),
     "runs": [{"name": .., "input": "decision"|"feature", "gated": bool,
               "latency_s": [seconds per decision, ...], "fusion_rate": mu (optional)}]}

Theorem 2's numbers come from ``theorems.json`` (the analysis reads the latency stage's
``summary.json``); the latency JSON gives Fig. 12 and the link model.

``runs`` may also be a mapping name -> that object or name -> list of seconds (then
the input and the gate are read from the name: "decision"/"feature", and "gated" /
"gate" / "threshold" versus "always" / "no_gate" / "ungated"); ``series`` is accepted
for ``runs`` and ``l_g`` / ``l_f`` for the two latencies.
"""

from jaxtrail.report.inputs import ANALYSIS_FILES, ReportInputs, RunPaths, find_run_paths, load_inputs
from jaxtrail.report.format import HEAD_LABELS, SINGLE_LABELS
from jaxtrail.report.context import PREDICTION_KEYS
from jaxtrail.report.sections.confusion import CONFUSION_COMBOS, PAPER_ORDER_IDS
from jaxtrail.report.sections.limited_view import nested_accuracy
from jaxtrail.report.sections.overview import SCHEMA
from jaxtrail.report.build import SECTIONS, build_results, render_report, render_section
from jaxtrail.report.write import load_sample_images, open_test_source, write_json, write_report, write_text
from jaxtrail.report.experiment import experiment_arguments, paths_from_arguments, run_experiment
from jaxtrail.sample_pairs import SAMPLE_CATEGORIES, SAMPLES_PER_CATEGORY

__all__ = [
    "ANALYSIS_FILES",
    "CONFUSION_COMBOS",
    "HEAD_LABELS",
    "PAPER_ORDER_IDS",
    "PREDICTION_KEYS",
    "ReportInputs",
    "RunPaths",
    "SAMPLES_PER_CATEGORY",
    "SAMPLE_CATEGORIES",
    "SCHEMA",
    "SECTIONS",
    "SINGLE_LABELS",
    "build_results",
    "experiment_arguments",
    "find_run_paths",
    "load_inputs",
    "load_sample_images",
    "nested_accuracy",
    "open_test_source",
    "paths_from_arguments",
    "render_report",
    "render_section",
    "run_experiment",
    "write_json",
    "write_report",
    "write_text",
]
