"""Section ``theorem1``: the papers' Theorem 1 on the test split, and as a prediction.

``compute`` needs the :class:`~jaxtrail.report.context.RunData` (``theorems.json``) and the
``threshold_choice`` section; ``render`` the results' ``theorem1`` and ``overview``.
"""

from __future__ import annotations

import numpy as np

from jaxtrail.report.context import RunData
from jaxtrail.report.format import combo_label, frac, num, nums, table


def compute(run: RunData, choice: dict) -> dict:
    """Theorem 1 with the papers' p = p_w on the test split, and as a prediction.

    The rows are ``theorems.json``'s ``theorem1_condition`` (``jaxtrail.analysis.theorem1_condition``):
    at the run's threshold, at ``analysis.theorem1_thresholds`` and at 1. Rows with p_w = 0
    are trivial for the condition and counted apart (docs/METHOD.md, Theorem 1).
    """
    theorems, combos, ref = run.inputs.theorems, run.combos, run.ref
    if "theorem1_condition" not in theorems:
        raise ValueError("theorems.json: no 'theorem1_condition' (written by an older jaxtrail analyze; rerun it)")
    condition = theorems["theorem1_condition"]
    rows = []
    wanted = {c["name"]: c for c in combos}
    for row in condition["rows"]:
        if row["combo"] not in wanted:
            continue
        H, G = row["H_measured"], row["G"]
        rows.append({
            "combo": row["combo"], "label": combo_label(wanted[row["combo"]]),
            "subset": "basic" if int(row["locations"]) == 0 else "all", "locations": int(row["locations"]),
            "which": row["which"], "threshold": num(row["threshold"]), "G": num(G), "F": num(row["F"]),
            "p": num(row["p_w"]), "p_c": num(row["p_c"]), "p_w": num(row["p_w"]), "mu": num(row["mu"]),
            "H_measured": num(H), "H_papers": num(row["H_papers"]), "H_two_rate": num(row["H_two_rate"]),
            "max_false_positive_rate": num(row["p_max"]),
            "papers_error": num(row["H_papers"] - H), "two_rate_error": num(row["H_two_rate"] - H),
            "predicted_gain": bool(row["predicted_gain"]), "measured_gain": bool(row["measured_gain"]),
            "trivial": bool(row["trivial"]), "right": row["right"],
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
            "n_folds": row.get("n_folds"), "F_test": num(row.get("F_test")),
            "train_accuracy": num(row.get("train_accuracy")),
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
    nontrivial = [r for r in rows if not r["trivial"]]
    folds = sorted({r["n_folds"] for r in prediction if r["n_folds"] is not None})
    oof_gap = [r["F_test"] - r["F"] for r in prediction if r["F_test"] is not None and r["F"] is not None]
    return {
        "rows": rows,
        "prediction": prediction,
        "thresholds": {key: (nums(value) if isinstance(value, list) else num(value))
                       for key, value in condition["thresholds"].items()},
        "summary": {
            "n_rows": len(rows),
            "n_trivial": len(rows) - len(nontrivial),
            "n_nontrivial": len(nontrivial),
            "n_right": sum(bool(r["right"]) for r in nontrivial),
            "n_wrong": sum(not r["right"] for r in nontrivial),
            "n_measured_gain": sum(r["measured_gain"] for r in rows),
            "n_measured_gain_nontrivial": sum(r["measured_gain"] for r in nontrivial),
            "n_folds": folds[0] if len(folds) == 1 else None,
            "n_folds_fitted": folds[0] - 1 if len(folds) == 1 else None,
            "mean_oof_gap": num(np.mean(oof_gap)) if oof_gap else None,
            "n_oof_below_test": sum(g > 0 for g in oof_gap),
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


def _fold_size_verdict(s) -> str:
    """Whether the out-of-fold heads' smaller training sets can explain the prediction's error."""
    gap = s["mean_oof_gap"]
    if gap is None:
        return ""
    if gap > 0:
        return ("Less accurate heads lower the predicted F_c and F_w and so the predicted H: the out-of-fold heads' "
                "smaller training sets can explain a prediction below the measured H by about that much (the two "
                "splits differ too).")
    return ("The out-of-fold heads are not less accurate on average, so their smaller training sets do not explain "
            "the prediction's error here; the two splits differ.")


def _condition(row) -> str:
    if row["trivial"]:
        return "trivial (p_w zero)"
    said = "gain" if row["predicted_gain"] else "no gain"
    return f"{'right' if row['right'] else 'wrong'} (says {said})"


def _which(row) -> str:
    return {"chosen": "eq. 7", "one": "every pair"}.get(row["which"], "fixed")


def render(results) -> str:
    t1 = results["theorem1"]
    s, chk, th = t1["summary"], t1["paper_check"], t1["thresholds"]
    one = results["overview"]["table3_threshold"]
    rows = [[r["label"], f"basic + {r['locations']}", f"{frac(r['threshold'], 2)} ({_which(r)})", frac(r["G"]),
             frac(r["F"]), frac(r["p_w"]), frac(r["p_c"]), frac(r["H_measured"]), frac(r["H_papers"]),
             frac(r["max_false_positive_rate"]), _condition(r)] for r in t1["rows"]]
    extra = ", ".join(frac(t, 2) for t in th["extra"]) or "none"
    if s["n_nontrivial"]:
        verdict = (f"Among the {s['n_nontrivial']} rows where the gate keeps some wrong ground decisions, the "
                   f"condition p_w ≤ p_max says correctly whether H ≥ G in {s['n_right']} and wrongly in "
                   f"{s['n_wrong']} (H ≥ G holds in {s['n_measured_gain_nontrivial']} of them).")
    else:
        verdict = "No row keeps a wrong ground decision, so the condition is not tested here."
    text = [
        "## Theorem 1: accuracy of the gated system",
        "",
        "G ground accuracy, F fusion accuracy (every pair fused), p_w = wrong ground decisions not sent to "
        "fusion / wrong ground decisions (the papers' p), p_c = correct ground decisions sent / correct ones "
        "(for which the papers reuse the same p). H by the papers' Theorem 1 uses p = p_w for both; "
        "p_max: H ≥ G iff p ≤ p_max. Test split, means over seeds, at the eq. 7 threshold "
        f"({frac(th['chosen'], 2)}), at fixed thresholds where the gate keeps wrong decisions ({extra}: the grid "
        f"values nearest to analysis.theorem1_thresholds) and at {frac(one, 0)}. Where p_w is zero (the gate sends "
        "every wrong decision, as at every pair fused) p_w ≤ p_max holds whatever the heads do: such a row is "
        "trivial for the condition and is counted apart.",
        "",
        table(["method", "subset", "t", "G", "F", "p_w (papers' p)", "p_c", "H measured", "H Theorem 1",
                "p_max", "condition"], rows),
        "",
        "**What this shows.** "
        f"With the papers' p, Theorem 1 is off the measured H by up to {frac(s['max_papers_error'], 4)}, "
        f"because the gate's two errors are not one rate (p_c ≠ p_w). {s['n_trivial']} of the {s['n_rows']} rows "
        f"are trivial (p_w zero). {verdict} Keeping "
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
        arows = [[r["label"], r["subset"], frac(r["F"]), frac(r["F_test"]), frac(r["train_accuracy"])]
                 for r in t1["prediction"]]
        folds = (f"fitted on the other {s['n_folds_fitted']} of {s['n_folds']} location folds" if s["n_folds"]
                 else "fitted on the other location folds")
        text += [
            "",
            "### Theorem 1 as a prediction",
            "",
            "The gate's rates p_c, p_w and the fusion accuracies F_c, F_w (and F for the papers' form) are "
            f"estimated on the split the heads train on ({max(r['n_fusion'] for r in t1['prediction'])} pairs in "
            f"all; the heads' decisions there are out-of-fold: each location's pairs are predicted by a head {folds}, "
            "one seed). With the ground accuracy G measured on the "
            "test split, Theorem 1 then predicts H on the test split at the same threshold, compared with the H "
            "measured there (mean over seeds). G on the fusion split is shown for comparison. se: the binomial "
            "standard error of the measured H; z: the error over the combined binomial standard error of both "
            "(pairs of one location are alike, so binomial errors understate the spread between splits).",
            "",
            table(["method", "subset", "G (test)", "G (fusion)", "p_c", "p_w", "F_c", "F_w",
                   "H predicted (two rates)", "H predicted (Theorem 1)", "H measured", "se", "error", "z"], prows),
            "",
            "The heads' accuracy three ways: the out-of-fold heads on the fusion split (what the prediction uses), "
            "the final heads (fitted on the whole fusion split) on the test split, and the final heads in sample "
            "on the fusion split (the manifest's training accuracy; n/a where not recorded).",
            "",
            table(["method", "subset", "F out-of-fold (fusion)", "F final heads (test)", "F in sample (fusion)"],
                  arows),
            "",
            "**What this shows.** "
            f"The two-rate prediction is within two standard errors of the measured H in "
            f"{s['n_within_2se']} of {s['n_predicted']} rows (mean absolute error "
            f"{frac(s['mean_prediction_error'], 4)}, largest {frac(s['max_prediction_error'], 4)}) and below it "
            f"in {s['n_below']} of {s['n_predicted']}; the "
            f"papers' single-rate formula with the same estimates is off by {frac(s['mean_papers_prediction_error'], 4)} "
            "on average. The out-of-fold heads are less accurate than the final heads on the test split in "
            f"{s['n_oof_below_test']} of {s['n_predicted']} rows (final minus out-of-fold: "
            f"{frac(s['mean_oof_gap'], 4, sign=True)} on average). " + _fold_size_verdict(s),
        ]
    return "\n".join(text)
