"""Section ``theorem2``: the papers' Theorem 2 (latency of the gated system) beside the reuse decomposition.

``compute`` needs the :class:`~jaxtrail.report.context.RunData` (``theorems.json``, which the analysis
computes from the latency stage) and the ``threshold_choice`` section; ``render`` only the results.
"""

from __future__ import annotations

from jaxtrail.report.context import RunData
from jaxtrail.report.format import frac, ms, num, table


def compute(run: RunData, choice: dict) -> dict:
    """Theorem 2 as the analysis computed it (``theorems.json``), at the run's threshold."""
    t2 = run.inputs.theorems["theorem2"]
    rows = []
    for row in t2["rows"]:
        rows.append({k: (num(v) if isinstance(v, float) else v) for k, v in row.items()})
    return {"threshold": num(t2.get("threshold", choice["chosen"])), "source": t2.get("source"), "rows": rows}


def render(results) -> str:
    t2 = results["theorem2"]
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
            elif r["follows"] == "papers":
                sentence += (f". The measurement is nearer the papers' formula (error {ms(r['papers_error_s'])}) "
                             f"than the reuse decomposition {ms(r['reuse_s'])} (error {ms(r['reuse_error_s'])} "
                             ")")
        sentences.append(sentence + ".")
    if t2["source"] != "measured":
        sentences.append("No latency was measured in this run, so l_g and l_f are the papers' values and only "
                         "mu comes from this run.")
    text = [
        "## Theorem 2: latency of the gated system",
        "",
        f"As the papers state it: l_s = l_g + mu l_f, with l_f the latency per decision of the system that always "
        f"fuses (here the measured mean of the ungated run), and the gate beats always fusing iff mu < 1 - l_g / "
        f"l_f. Beside it, the decomposition this pipeline implements: a fused decision reuses the ground output "
        f"and adds the fusion path l_extra (aerial classifier, link, head), so l_s = l_g + mu l_extra. mu is the "
        f"fraction fused in the timed run, at the run's eq. 7 threshold t = {frac(t2['threshold'], 2)}.",
        "",
        table(["input", "l_g", "l_extra", "l_f (always fusing)", "mu", "1 - l_g/l_f", "l_g + mu l_f",
                "l_g + mu l_extra", "l_s measured"], rows),
        "",
        "**What this shows.** " + " ".join(sentences),
    ]
    return "\n".join(text)
