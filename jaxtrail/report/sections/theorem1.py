"""Section ``theorem1``: the papers' Theorem 1 on the test split, and as a prediction.

``compute`` needs the :class:`~jaxtrail.report.context.RunData` (``theorems.json``) and the
``threshold_choice`` section; ``render`` the results' ``theorem1`` and ``overview``.
"""

from __future__ import annotations

import numpy as np

from jaxtrail.report.context import RunData
from jaxtrail.report.format import combo_label, frac, num, table


def compute(run: RunData, choice: dict) -> dict:
    """Theorem 1 with the papers' p = p_w on the test split, and as a prediction."""
    theorems, combos, ref = run.inputs.theorems, run.combos, run.ref
    rows = []
    wanted = {c["name"]: c for c in combos}
    for row in theorems["theorem1"]:
        if row["combo"] not in wanted:
            continue
        subset = "basic" if int(row["locations"]) == 0 else "all"
        for which, index in (("chosen", choice["index_chosen"]), ("one", choice["index_one"])):
            def at(key):
                return float(row[key][index]) if row[key][index] is not None else float("nan")
            G, F = float(row["G"]), float(row["F"])
            p, p_max = at("p_w"), float(row["max_false_positive_rate"])
            H = at("H_measured")
            rows.append({
                "combo": row["combo"], "label": combo_label(wanted[row["combo"]]), "subset": subset,
                "locations": int(row["locations"]), "which": which, "threshold": num(at("threshold")),
                "G": num(G), "F": num(F), "p": num(p), "p_c": num(at("p_c")), "p_w": num(p),
                "mu": num(at("mu")), "H_measured": num(H), "H_papers": num(at("H_papers")),
                "H_two_rate": num(at("H_two_rate")), "max_false_positive_rate": num(p_max),
                "papers_error": num(at("H_papers") - H), "two_rate_error": num(at("H_two_rate") - H),
                "predicted_gain": bool(p <= p_max), "measured_gain": bool(H >= G),
            })
    if not rows:
        raise ValueError("theorems.json: no Theorem 1 row for any combo of the predictions")
    prediction = []
    for row in theorems.get("theorem1_prediction", []):
        if row["combo"] not in wanted:
            continue
        prediction.append({
            "combo": row["combo"], "label": combo_label(wanted[row["combo"]]), "subset": row["subset"],
            "threshold": num(row["threshold"]), "n_fusion": int(row["n_fusion"]), "n_test": int(row["n_test"]),
            **{k: num(row[k]) for k in ("G", "G_fusion", "mu", "p_c", "p_w", "F", "F_c", "F_w", "H_predicted",
                                          "H_papers",
                                          "H_measured", "se_measured", "se_predicted", "error", "papers_error")},
            "z": num(row["z"]) if row.get("z") is not None else None,
            "within_2se": bool(row.get("z") is not None and abs(row["z"]) <= 2.0),
        })
    check = theorems["theorem1_paper_check"]
    papers = [abs(r["papers_error"]) for r in rows if r["papers_error"] is not None]
    two = [abs(r["two_rate_error"]) for r in rows if r["two_rate_error"] is not None]
    errors = [abs(r["error"]) for r in prediction if r["error"] is not None]
    papers_pred = [abs(r["papers_error"]) for r in prediction if r["papers_error"] is not None]
    return {
        "rows": rows,
        "prediction": prediction,
        "summary": {
            "n_rows": len(rows),
            "n_agree": sum(r["predicted_gain"] == r["measured_gain"] for r in rows),
            "n_measured_gain": sum(r["measured_gain"] for r in rows),
            "max_papers_error": num(max(papers)) if papers else None,
            "max_two_rate_error": num(max(two)) if two else None,
            "n_predicted": len(prediction),
            "n_within_2se": sum(r["within_2se"] for r in prediction),
            "n_below": sum(r["error"] is not None and r["error"] < 0 for r in prediction),
            "max_prediction_error": num(max(errors)) if errors else None,
            "mean_prediction_error": num(np.mean(errors)) if errors else None,
            "mean_papers_prediction_error": num(np.mean(papers_pred)) if papers_pred else None,
        },
        "paper_check": {
            "G": num(check["G"]), "F": num(check["F"]),
            "max_false_positive_rate": num(check["max_false_positive_rate"]),
            "paper_max_false_positive_rate": ref["theorem1_example"]["max_false_positive_rate"],
        },
    }


def render(results) -> str:
    t1 = results["theorem1"]
    s, chk = t1["summary"], t1["paper_check"]
    rows = [[r["label"], f"basic + {r['locations']}", frac(r["threshold"], 2), frac(r["G"]), frac(r["F"]),
             frac(r["p_w"]), frac(r["p_c"]), frac(r["H_measured"]), frac(r["H_papers"]),
             frac(r["max_false_positive_rate"])] for r in t1["rows"]]
    text = [
        "## Theorem 1: accuracy of the gated system",
        "",
        "G ground accuracy, F fusion accuracy (every pair fused), p_w = wrong ground decisions not sent to "
        "fusion / wrong ground decisions (the papers' p), p_c = correct ground decisions sent / correct ones "
        "(for which the papers reuse the same p). H by the papers' Theorem 1 uses p = p_w for both; "
        "p_max: H ≥ G iff p ≤ p_max. Test split, means over seeds, at the eq. 7 threshold and at "
        f"{frac(results['overview']['table3_threshold'], 0)}.",
        "",
        table(["method", "subset", "t", "G", "F", "p_w (papers' p)", "p_c", "H measured", "H Theorem 1",
                "p_max"], rows),
        "",
        "**What this shows.** "
        f"With the papers' p, Theorem 1 is off the measured H by up to {frac(s['max_papers_error'], 4)}, "
        f"because the gate's two errors are not one rate (p_c ≠ p_w). Its condition p ≤ p_max says correctly "
        f"whether H ≥ G in {s['n_agree']} of {s['n_rows']} rows (H ≥ G holds in {s['n_measured_gain']}). Keeping "
        f"the two rates and the fusion accuracies on the two subsets sent apart gives H exactly (largest "
        f"difference {frac(s['max_two_rate_error'], 4)}, rounding). The papers' example G = {frac(chk['G'])}, "
        f"F = {frac(chk['F'])} gives p ≤ {frac(chk['max_false_positive_rate'])} with jaxtrail's formula, "
        f"{frac(chk['paper_max_false_positive_rate'])} in the paper.",
    ]
    if t1["prediction"]:
        prows = [[r["label"], r["subset"], frac(r["G"]), frac(r["G_fusion"]), frac(r["p_c"]), frac(r["p_w"]),
                  frac(r["F_c"]),
                  frac(r["F_w"]), frac(r["H_predicted"]), frac(r["H_papers"]), frac(r["H_measured"]),
                  frac(r["se_measured"]), frac(r["error"], 4, sign=True),
                  frac(r["z"], 2, sign=True) if r["z"] is not None else "n/a"] for r in t1["prediction"]]
        text += [
            "",
            "### Theorem 1 as a prediction",
            "",
            "The gate's rates p_c, p_w and the fusion accuracies F_c, F_w (and F for the papers' form) are "
            f"estimated on the split the heads train on ({max(r['n_fusion'] for r in t1['prediction'])} pairs in "
            "all; the heads' decisions there are out-of-fold: each location's pairs are predicted by a head "
            "fitted on the other half of the locations, one seed). With the ground accuracy G measured on the "
            "test split, Theorem 1 then predicts H on the test split at the same threshold, compared with the H "
            "measured there (mean over seeds). G on the fusion split is shown for comparison. se: the binomial "
            "standard error of the measured H; z: the error over the combined binomial standard error of both "
            "(pairs of one location are alike, so binomial errors understate the spread between splits).",
            "",
            table(["method", "subset", "G (test)", "G (fusion)", "p_c", "p_w", "F_c", "F_w", "H predicted (two rates)",
                    "H predicted (Theorem 1)", "H measured", "se", "error", "z"], prows),
            "",
            "**What this shows.** "
            f"The two-rate prediction is within two standard errors of the measured H in "
            f"{s['n_within_2se']} of {s['n_predicted']} rows (mean absolute error "
            f"{frac(s['mean_prediction_error'], 4)}, largest {frac(s['max_prediction_error'], 4)}) and below it "
            f"in {s['n_below']} of {s['n_predicted']}; the "
            f"papers' single-rate formula with the same estimates is off by {frac(s['mean_papers_prediction_error'], 4)} "
            "on average.",
        ]
    return "\n".join(text)
