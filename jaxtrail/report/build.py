"""``build_results`` (every number of the report) and ``render_report`` / ``render_section`` (its markdown).

Needs :mod:`jaxtrail.report.context` and the section modules; writes nothing.
"""

from __future__ import annotations

from typing import Any, Callable, Mapping

from jaxtrail.report.context import prepare
from jaxtrail.report.inputs import ReportInputs
from jaxtrail.report.sections import (
    claims,
    classifier_seeds,
    closed_loop,
    confidence,
    confusion,
    deviations,
    error_overlap,
    latency,
    limited_view,
    overview,
    samples,
    table3,
    theorem1,
    theorem2,
    threshold_choice,
    threshold_surface,
)

#: The report's sections in the order ``REPORT.md`` prints them: name -> ``render(results)``.
SECTIONS: dict[str, Callable[[Mapping[str, Any]], str]] = {
    "overview": overview.render,
    "claims": claims.render,
    "classifier_seeds": classifier_seeds.render,
    "table3": table3.render,
    "error_overlap": error_overlap.render,
    "confusion": confusion.render,
    "limited_view": limited_view.render,
    "threshold_surface": threshold_surface.render,
    "threshold_choice": threshold_choice.render,
    "confidence": confidence.render,
    "theorem1": theorem1.render,
    "theorem2": theorem2.render,
    "latency": latency.render,
    "closed_loop": closed_loop.render,
    "samples": samples.render,
    "deviations": deviations.render,
}


def build_results(inputs: ReportInputs) -> dict:
    """Every number of the report, from the loaded stage outputs (pure).

    Args:
      inputs: see :class:`~jaxtrail.report.inputs.ReportInputs`.

    Returns:
      A JSON-serialisable dict (no NaN or inf; missing values are None) with the
      sections ``overview``, ``claims`` (each claim of the papers with a verdict),
      ``classifier_seeds`` (the robots' accuracies per classifier seed, where measured), ``table3``,
      ``confusion``, ``limited_view``, ``threshold_surface``, ``threshold_choice``, ``confidence``
      (DL-Cooper Fig. 5b), ``theorem1``, ``theorem2``,
      ``latency``, ``closed_loop``, ``samples`` and ``paper`` (the papers' numbers, ``jaxtrail.paper``);
      ``figures`` is filled by :func:`jaxtrail.report.write.write_report`.

    Raises:
      ValueError: a missing array or key, or files that do not belong together,
        naming the file and the field.
    """
    run = prepare(inputs)
    choice = threshold_choice.compute(run)
    table3_results = table3.compute(run, choice)
    latency_results = latency.compute(run)
    theorem2_results = theorem2.compute(run, choice)
    return {
        "overview": overview.compute(run),
        "claims": claims.compute(run, choice, latency_results),
        "classifier_seeds": classifier_seeds.compute(run),
        "table3": table3_results,
        "confusion": confusion.compute(run),
        "limited_view": limited_view.compute(run),
        "threshold_surface": threshold_surface.compute(run),
        "threshold_choice": choice,
        "confidence": confidence.compute(run),
        "theorem1": theorem1.compute(run, choice),
        "theorem2": theorem2_results,
        "latency": latency_results,
        "error_overlap": error_overlap.compute(run),
        "closed_loop": closed_loop.compute(run),
        "deviations": deviations.compute(run, choice),
        "samples": samples.compute(run, table3_results),
        "paper": run.ref,
        "figures": [],
    }


def render_section(results: Mapping[str, Any], name: str) -> str:
    """One section of the report as markdown (``name`` in :data:`SECTIONS`)."""
    if name not in SECTIONS:
        raise ValueError(f"section {name!r} is not one of {sorted(SECTIONS)}")
    return SECTIONS[name](results).rstrip() + "\n"


def render_report(results: Mapping[str, Any]) -> str:
    """The whole ``REPORT.md`` from a :func:`build_results` dict (pure formatting)."""
    return "\n".join(render_section(results, name) for name in SECTIONS)
