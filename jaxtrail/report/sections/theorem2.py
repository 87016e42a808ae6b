"""Section ``theorem2``: the papers' Theorem 2 (latency of the gated system) beside the reuse decomposition.

``compute`` needs the :class:`~jaxtrail.report.context.RunData` (``theorems.json``, which the analysis
computes from the latency stage, and the latency JSON, which says which statistic every term is and how
the gated and ungated runs were timed: docs/METHOD.md, Theorem 2) and the ``threshold_choice`` section;
``render`` only the results.
"""

from __future__ import annotations

from typing import Any, Mapping

from jaxtrail.report.context import RunData
from jaxtrail.report.format import frac, ms, num, table

#: The statistics and timings a latency JSON may record (``jaxtrail.latency``: ``"mean"``, ``"end_to_end"``).
STATISTICS = ("mean", "median")
TIMINGS = ("end_to_end", "assembled")


def _recorded(latency: Any, rows: list[dict]) -> tuple[str | None, str | None]:
    """``(statistic, timing)`` from the latency JSON, if it belongs to the rows (their l_f agree)."""
    if not isinstance(latency, Mapping) or not rows:
        return None, None
    fusion = latency.get("fusion_latency_s") or {}
    for row in rows:
        if row["input"] not in fusion or abs(float(fusion[row["input"]]) - float(row["l_f"])) > 1e-9:
            return None, None  # another run's latency JSON: it says nothing about these numbers
    statistic, timing = latency.get("statistic"), latency.get("timing")
    return (statistic if statistic in STATISTICS else None, timing if timing in TIMINGS else None)


def compute(run: RunData, choice: dict) -> dict:
    """Theorem 2 as the analysis computed it (``theorems.json``), at the run's threshold."""
    t2 = run.inputs.theorems["theorem2"]
    rows = []
    for row in t2["rows"]:
        rows.append({k: (num(v) if isinstance(v, float) else v) for k, v in row.items()})
    statistic, timing = (None, None)
    if t2.get("source") == "measured":
        statistic, timing = _recorded(run.inputs.latency, t2["rows"])
    return {"threshold": num(t2.get("threshold", choice["chosen"])), "source": t2.get("source"), "rows": rows,
            "statistic": statistic, "timing": timing}


def _method(statistic: str | None, timing: str | None) -> str:
    """What the measured terms are: their statistic and how the two runs were timed."""
    if statistic is not None:
        text = (f"Every term is the {statistic} over the timed run's decisions (one per test pair): l_g and "
                f"l_extra of the stage-by-stage calls, l_f of the ungated run and the measured l_s of the gated "
                "run, so the formulas compare like with like.")
    else:
        text = ("The latency files do not record which statistic the terms are (before it was recorded, l_g "
                "and l_extra were medians and l_f and l_s means), so the comparison may mix statistics.")
    if timing == "end_to_end":
        text += (" The gated and the ungated run are timed end to end, each decision as one call (the gated one "
                 "through the real gate and, where it fuses, the real fusion path), apart from the stage-by-stage "
                 "calls that give l_g and l_extra; the modelled link time is added to each fused decision. So "
                 "which formula the measurement follows is a measured result, not an identity.")
    elif timing == "assembled":
        text += (" The gated and the ungated series are assembled from the per-stage timings (each decision's "
                 "ground time, plus its fusion path where it is fused), so l_s = l_g + mu l_extra holds by "
                 "construction up to which decisions are fused: that the measurement follows the reuse "
                 "decomposition is close to trivial.")
    else:
        text += (" The latency files do not say whether the gated and ungated series were timed end to end or "
                 "assembled from the per-stage timings; if assembled, agreement with l_g + mu l_extra is "
                 "close to an identity.")
    return text


def render(results) -> str:
    t2 = results["theorem2"]
    statistic, timing = t2.get("statistic"), t2.get("timing")
    rows = [[f"{r['input']} fusion", ms(r["l_g"]), ms(r["l_extra"]) if r["l_extra"] is not None else "n/a",
             ms(r["l_f"]), frac(r["mu"]), frac(r["bound"]), ms(r["papers_s"]),
             ms(r["reuse_s"]) if r["reuse_s"] is not None else "n/a",
             ms(r["measured_s"]) if r["measured_s"] is not None else "n/a"] for r in t2["rows"]]
    sentences = []
    for r in t2["rows"]:
        sentence = (f"For {r['input']} fusion, mu = {frac(r['mu'])} is "
                    f"{'below' if r['condition_holds'] else 'not below'} 1 - l_g/l_f = {frac(r['bound'])}, so the "
                    f"papers' Theorem 2 predicts the gate {'is' if r['predicted_faster'] else 'is not'} faster than "
                    f"always fusing ({ms(r['papers_s'])} against {ms(r['l_f'])} per decision)")
        if r["measured_s"] is not None:
            sentence += (f"; measured, the gated run took {ms(r['measured_s'])} per decision, "
                         f"{'faster' if r['measured_faster'] else 'not faster'} than always fusing")
            if r["follows"] == "reuse":
                sentence += (f". The measurement follows the reuse decomposition l_g + mu l_extra = "
                             f"{ms(r['reuse_s'])} (error {ms(r['reuse_error_s'])}, against "
                             f"{ms(r['papers_error_s'])} for the papers' formula): a fused decision here reuses "
                             "the ground robot's output and costs l_g + l_extra once, while the papers' formula "
                             f"counts l_g again for each fused decision ({ms(r['double_counted_s'])} per "
                             "decision on average)")
                if timing == "assembled":
                    sentence += ", as it must, the series being assembled from the stage timings"
            elif r["follows"] == "papers":
                sentence += (f". The measurement is nearer the papers' formula (error {ms(r['papers_error_s'])}) "
                             f"than the reuse decomposition {ms(r['reuse_s'])} (error {ms(r['reuse_error_s'])})")
        sentences.append(sentence + ".")
    if t2["source"] != "measured":
        sentences.append("No latency was measured in this run, so l_g and l_f are the papers' values and only "
                         "mu comes from this run.")
    intro = (f"As the papers state it: l_s = l_g + mu l_f, with l_f the latency per decision of the system that "
             f"always fuses, and the gate beats always fusing iff mu < 1 - l_g / l_f. Beside it, the "
             f"decomposition this pipeline implements: a fused decision reuses the ground output and adds the "
             f"fusion path l_extra (aerial classifier, link, head), so l_s = l_g + mu l_extra. mu is the fraction "
             f"fused in the timed run, at the run's eq. 7 threshold t = {frac(t2['threshold'], 2)}.")
    if t2["source"] == "measured":
        intro += " " + _method(statistic, timing)
    text = [
        "## Theorem 2: latency of the gated system",
        "",
        intro,
        "",
        table(["input", "l_g", "l_extra", "l_f (always fusing)", "mu", "1 - l_g/l_f", "l_g + mu l_f",
                "l_g + mu l_extra", "l_s measured"], rows),
        "",
        "**What this shows.** " + " ".join(sentences),
    ]
    return "\n".join(text)
