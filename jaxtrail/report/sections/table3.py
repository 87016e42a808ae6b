"""Section ``table3``: SF-Cooper Table 3 in kind (basic test set, every pair fused).

``compute`` needs the :class:`~jaxtrail.report.context.RunData` and the ``threshold_choice`` section
(the surface's t = 1 column); ``render`` only the results.
"""

from __future__ import annotations

import numpy as np

from jaxtrail.report.context import RunData
from jaxtrail.report.intervals import LEVEL, Intervals
from jaxtrail.report.format import HEAD_LABELS, SINGLE_LABELS, combo_label, frac, num, nums, pct, pm, table


def compute(run: RunData, choice: dict) -> dict:
    """SF-Cooper Table 3 in kind: basic test set, every sample fused (threshold 1).

    ``choice`` is the ``threshold_choice`` section (its ``index_one``: the surface's t = 1 column).
    """
    combos, basic, ref = run.combos, run.basic, run.ref
    rows = []
    for name, correct in (("ground", run.ground_correct), ("aerial", run.aerial_correct)):
        mean = float(correct[basic].mean())
        pap = ref["table3"][name]
        rows.append({"name": name, "label": SINGLE_LABELS[name], "kind": "single", "input": None,
                     "mean": num(mean), "std": None, "runs": 1, "per_seed": [num(mean)],
                     "deterministic": True, "paper_mean": pap["mean"], "paper_std": pap["std"],
                     "paper_runs": pap["runs"], "difference": num(mean - pap["mean"])})
    for combo in combos:
        per_seed = combo["accuracy_basic"]
        pap = ref["table3"].get(combo["name"])
        # A spread needs two fits: none for a deterministic head (its one fit stands for every
        # seed) or a run of one seed.
        std = num(per_seed.std()) if per_seed.size > 1 else None
        rows.append({
            "name": combo["name"], "label": combo_label(combo), "kind": "fusion", "head": combo["head"],
            "input": combo["input"], "mean": num(per_seed.mean()), "std": std,
            "runs": combo["seeds"], "per_seed": nums(per_seed), "deterministic": combo["deterministic"],
            "paper_mean": pap["mean"] if pap else None, "paper_std": pap["std"] if pap else None,
            "paper_runs": pap["runs"] if pap else None,
            "difference": num(per_seed.mean() - pap["mean"]) if pap else None,
        })
    by_name = {r["name"]: r for r in rows}
    fusion_rows = [r for r in rows if r["kind"] == "fusion"]
    best = max(fusion_rows, key=lambda r: r["mean"])
    runner_up = max((r for r in fusion_rows if r is not best), key=lambda r: r["mean"], default=None)
    lead = (Intervals(run).difference(best["name"], runner_up["name"], "basic") if runner_up is not None else None)
    paper_fusion = {k: v for k, v in ref["table3"].items() if k not in SINGLE_LABELS}
    paper_best = max(paper_fusion, key=lambda k: paper_fusion[k]["mean"])
    heads = [h for h in dict.fromkeys(c["head"] for c in combos)
             if f"{h}_decision" in by_name and f"{h}_feature" in by_name]
    feature_vs_decision = []
    for head in heads:
        ours = by_name[f"{head}_feature"]["mean"] - by_name[f"{head}_decision"]["mean"]
        theirs = None
        if f"{head}_feature" in paper_fusion and f"{head}_decision" in paper_fusion:
            theirs = paper_fusion[f"{head}_feature"]["mean"] - paper_fusion[f"{head}_decision"]["mean"]
        feature_vs_decision.append({
            "head": head, "label": HEAD_LABELS.get(head, head), "difference": num(ours),
            "paper_difference": num(theirs),
            "same_sign": None if theirs is None else bool(np.sign(ours) == np.sign(theirs)),
        })
    ground = by_name["ground"]["mean"]
    surface = {c["name"]: c for c in run.inputs.surface["combos"]}
    compared = [f for f in feature_vs_decision if f["same_sign"] is not None]
    return {
        "subset": "basic",
        "threshold": 1.0,
        "rows": rows,
        "summary": {
            "n_fusion": len(fusion_rows),
            "n_beat_ground": sum(r["mean"] > ground for r in fusion_rows),
            "best": best["name"], "best_label": best["label"], "best_mean": best["mean"],
            "best_gain_over_ground": num(best["mean"] - ground),
            "runner_up": runner_up["name"] if runner_up else None,
            "runner_up_label": runner_up["label"] if runner_up else None,
            "lead": lead, "level": LEVEL,
            "aerial_minus_ground": num(by_name["aerial"]["mean"] - ground),
            "paper_best": paper_best,
            "paper_best_label": f"{HEAD_LABELS[paper_best.split('_')[0]]} {paper_best.split('_')[1]} fusion",
            "paper_best_mean": paper_fusion[paper_best]["mean"],
            "paper_best_gain_over_ground": num(paper_fusion[paper_best]["mean"] - ref["table3"]["ground"]["mean"]),
            "feature_vs_decision": feature_vs_decision,
            "n_heads_compared": len(compared),
            "n_feature_wins": sum(f["difference"] > 0 for f in compared),
            "paper_n_feature_wins": sum(f["paper_difference"] > 0 for f in compared),
            "n_same_sign": sum(bool(f["same_sign"]) for f in compared),
            # Table 3 ("threshold 1": every pair fused) is the surface's t = 1 column, seed by seed.
            "surface_at_one_max_difference": num(max(
                float(np.max(np.abs(np.asarray(surface[c["name"]]["accuracy"], np.float64)[:, choice["index_one"], 0]
                                    - c["accuracy_basic"]))) for c in combos)),
            "share_psi_one": num(float(np.mean(np.asarray(run.inputs.predictions["ground_confidence"])[basic]
                                               >= 1.0))),
        },
    }


def render(results) -> str:
    t = results["table3"]
    s = t["summary"]
    softmax = [r for r in t["rows"] if r.get("head") == "softmax" and r["std"] is not None]
    softmax_note = ""
    if softmax:
        spread = max(r["std"] for r in softmax)
        softmax_note = (f"SOFTMAX's spread over seeds is at most {pct(spread, 2)} points: its problem is "
                        "convex, so every initialisation reaches the same optimum (the papers average over "
                        "runs because their initialisation mattered).")
    rows = []
    for r in t["rows"]:
        if r["kind"] == "fusion" and r["deterministic"]:
            cell = f"{pct(r['mean'])} (one fit, deterministic)"
        else:
            cell = pm(r["mean"], r["std"])
        paper_cell = pm(r["paper_mean"], r["paper_std"]) if r["paper_mean"] is not None else "n/a"
        rows.append([r["label"], cell, paper_cell, pct(r["difference"], sign=True)])
    fixed = [r["label"] for r in t["rows"] if r["kind"] == "fusion" and r["deterministic"]]
    seeded = sorted({r["runs"] for r in t["rows"] if r["kind"] == "fusion" and not r["deterministic"]})
    seeds_note = ""
    if fixed:
        seeds_note = (f" {_join(fixed)} {'is' if len(fixed) == 1 else 'are'} deterministic (the fit ignores the "
                      f"seed), so {'it is' if len(fixed) == 1 else 'each is'} one fit, with no spread")
        seeds_note += (f"; the other heads are mean ± std over {_join([str(n) for n in seeded])} seeds." if seeded
                       else ".")
    fvd = s["feature_vs_decision"]
    differing = [f["label"] for f in fvd if f["same_sign"] is False]
    thr = frac(t["threshold"], 0)
    text = [
        f"## Table 3: accuracy on the basic test set at threshold {thr}",
        "",
        f"Threshold {thr} means every basic test pair is sent to fusion, so a fusion row is the head's own "
        "accuracy. The ground and aerial rows are the single classifiers (one trained model each)." + seeds_note,
        "",
        table(["method", "jaxtrail (%)", "paper (%)", "jaxtrail - paper (points)"], rows),
        "",
        "**What this shows.** "
        f"The best head here is {s['best_label']} at {pct(s['best_mean'])}%, "
        f"{pct(s['best_gain_over_ground'], sign=True)} points over the ground robot alone"
        + (f" and {pct(s['lead']['difference'], sign=True)} over the next, {s['runner_up_label']} "
           f"({pct(s['level'], 0)}% location interval of the lead [{pct(s['lead']['lo'], sign=True)}, "
           f"{pct(s['lead']['hi'], sign=True)}]: "
           + ("a ranking" if s["lead"]["separated"] else "it holds zero, so this is not a ranking") + ")"
           if s.get("lead") else "")
        + "; "
        f"{s['n_beat_ground']} of {s['n_fusion']} heads beat the ground robot. The aerial robot alone is "
        f"{pct(s['aerial_minus_ground'], sign=True)} points from the ground robot. "
        f"In the paper the best is {s['paper_best_label']} at {pct(s['paper_best_mean'])}% "
        f"({pct(s['paper_best_gain_over_ground'], sign=True)} points over its ground robot). "
        f"Feature fusion beats decision fusion for {s['n_feature_wins']} of {s['n_heads_compared']} heads "
        f"here and for {s['paper_n_feature_wins']} of {s['n_heads_compared']} in the paper"
        + (f"; the sign of that difference differs for {', '.join(differing)}." if differing
           else "; the sign agrees for every head.")
        + " The synthetic world is not the papers' data, so the difference column compares two settings, "
        "not two implementations. "
        f"These are the surface's t = {thr} column, seed by seed (largest difference "
        f"{frac(s['surface_at_one_max_difference'], 6)}); {pct(s['share_psi_one'], 2)}% of the basic test "
        f"pairs have psi = {thr} exactly in float32 and are fused at t = {thr} like every other."
        + (f" {softmax_note}" if softmax_note else ""),
    ]
    return "\n".join(text)


def _join(items) -> str:
    items = list(items)
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]
