"""Section ``threshold_choice``: the run's one threshold by DL-Cooper's eq. 7.

``compute`` needs the :class:`~jaxtrail.report.context.RunData` (``surface.json``, ``threshold.json``);
``render`` the results' ``threshold_choice`` and ``figures``.
"""

from __future__ import annotations

import numpy as np

from jaxtrail.report.context import RunData, nearest_index
from jaxtrail.report.format import combo_label, figure, frac, num, nums, pct, table


def compute(run: RunData) -> dict:
    """DL-Cooper eq. 7: the run's one threshold, chosen on the heads' training split."""
    surface, threshold, combos, ref = run.inputs.surface, run.inputs.threshold, run.combos, run.ref
    thresholds = np.asarray(surface["thresholds"], np.float64)
    chosen = float(threshold["threshold"])
    i_chosen = nearest_index(thresholds, chosen)
    i_one = nearest_index(thresholds, 1.0)
    last = int(surface["n_locations"])
    gate_mu = np.asarray(surface["gate"]["fusion_rate"], np.float64)  # [T, L+1]
    by_name = {c["name"]: c for c in surface["combos"]}
    per_combo = []
    for combo in combos:
        accuracy = np.asarray(by_name[combo["name"]]["accuracy_mean"], np.float64)
        per_combo.append({
            "name": combo["name"], "label": combo_label(combo),
            "basic_at_chosen": num(accuracy[i_chosen, 0]), "basic_at_one": num(accuracy[i_one, 0]),
            "all_at_chosen": num(accuracy[i_chosen, last]), "all_at_one": num(accuracy[i_one, last]),
            "basic_change": num(accuracy[i_chosen, 0] - accuracy[i_one, 0]),
            "all_change": num(accuracy[i_chosen, last] - accuracy[i_one, last]),
        })
    f_exact = threshold["f_exact"]
    recommended = ref["threshold"]["sf_cooper_recommended"]
    share_one = surface["gate"].get("share_psi_one", {})
    return {
        "split": str(threshold["split"]),
        "thresholds": nums(threshold["thresholds"]),
        "f": [None if v is None else num(v) for v in threshold["f"]],
        "f_exact": [None if v is None else num(v) for v in f_exact],
        "smoothing": num(threshold.get("smoothing", 0.0)),
        "used": str(threshold.get("used", "smoothed")),
        "n_interior": threshold.get("n_interior"),
        "n_infinite": int(sum(v is None for v in f_exact)),
        "n_thresholds": int(len(threshold["thresholds"])),
        "chosen": num(thresholds[i_chosen]),
        "chosen_exact": num(threshold["threshold_exact"]),
        "exact_equals_used": bool(abs(float(threshold["threshold_exact"]) - chosen) < 1e-9),
        "one": num(thresholds[i_one]),
        "index_chosen": i_chosen,
        "index_one": i_one,
        "paper_threshold": ref["threshold"]["dl_cooper_eq7"],
        "paper_recommended": recommended,
        "in_paper_recommended": bool(recommended[0] <= thresholds[i_chosen] <= recommended[1]),
        "chosen_minus_paper": num(thresholds[i_chosen] - ref["threshold"]["dl_cooper_eq7"]),
        "fusion_rate_basic": num(gate_mu[i_chosen, 0]),
        "fusion_rate_all": num(gate_mu[i_chosen, last]),
        "fusion_rate_basic_at_one": num(gate_mu[i_one, 0]),
        "share_psi_one_test": num(share_one.get("all")),
        "share_psi_one_split": num(threshold.get("share_psi_one")),
        "combos": per_combo,
        # The least count of each of eq. 7's four counts (docs/METHOD.md, threshold choice).
        "min_count": threshold.get("min_count"),
        "min_count_used": max(int(threshold.get("min_count") or 1), 1),
        "candidate_rule": threshold.get("candidate_rule"),
        "n_candidates": threshold.get("n_candidates"),
        "chosen_interior": num(threshold.get("threshold_interior")),
        "interior_equals_used": (None if threshold.get("threshold_interior") is None
                                 else bool(abs(float(threshold["threshold_interior"]) - chosen) < 1e-9)),
        "edge": threshold.get("edge"),
        "n_wrong": threshold.get("n_wrong"),
        "wrong_kept": threshold.get("wrong_kept"),
        "neighbours": _neighbours(threshold.get("neighbours")),
    }


def _support(c) -> str:
    """What sets the threshold: the least count, the edge of the candidates, the decisions either side."""
    t, m = frac(c["chosen"], 2), c["min_count_used"]
    out = []
    if c["candidate_rule"] == "min_count":
        same = " (the same)" if c["interior_equals_used"] else ""
        out.append(f"With at least {m} decisions in each count eq. 7 picks t = {t}; with at least one (the interior "
                   f"rule alone) it picks t = {frac(c['chosen_interior'], 2)}{same}.")
    else:
        fallback = "the interior thresholds" if c["candidate_rule"] == "interior" else "every threshold"
        out.append(f"No threshold has {m} decisions in each count, so the candidates are {fallback}.")
    if c["edge"] == "upper":
        out.append(f"t = {t} is the largest candidate: f rises as the gate sends the last wrong decisions, so the "
                   "least count, not a maximum of f inside the candidates, sets the threshold.")
    elif c["edge"] == "lower":
        out.append(f"t = {t} is the smallest candidate: the least count, not a maximum of f inside the candidates, "
                   "sets the threshold.")
    if c["wrong_kept"] is not None:
        if c["wrong_kept"] <= 1:
            out.append(f"t = {t} keeps {c['wrong_kept']} of the {c['n_wrong']} wrong decisions: one decision sets "
                       "the threshold.")
        else:
            out.append(f"t = {t} keeps {c['wrong_kept']} of the {c['n_wrong']} wrong decisions.")
    near = c.get("neighbours") or {}
    if near.get("previous"):
        p = near["previous"]
        out.append(f"Ground decisions with psi between the previous grid value {frac(p['threshold'], 2)} and t (those "
                   f"the step to t sends to fusion): {p['n_decisions']}, {p['n_wrong']} of them wrong.")
    if near.get("next"):
        n = near["next"]
        out.append(f"Between t and the next grid value {frac(n['threshold'], 2)} (those t keeps and the next value "
                   f"sends): {n['n_decisions']}, {n['n_wrong']} of them wrong.")
    return " ".join(out)


def _neighbours(values) -> dict | None:
    if not values:
        return None
    return {side: None if v is None else {"threshold": num(v["threshold"]), "n_decisions": int(v["n_decisions"]),
                                          "n_wrong": int(v["n_wrong"])}
            for side, v in values.items()}


def render(results) -> str:
    c = results["threshold_choice"]
    rows = [[m["label"], pct(m["basic_at_chosen"]), pct(m["basic_at_one"]), pct(m["basic_change"], sign=True),
             pct(m["all_at_chosen"]), pct(m["all_at_one"]), pct(m["all_change"], sign=True)]
            for m in c["combos"]]
    t, one = frac(c["chosen"], 2), frac(c["one"], 2)
    rec = c["paper_recommended"]
    text = [
        "## The threshold by DL-Cooper's eq. 7",
        "",
        "f(t) = (1 - CL(t)) WL(t) / (CL(t) (1 - WL(t))), with CL(t) / WL(t) the fraction of correct / wrong "
        f"ground decisions the gate sends at t (psi < t), on every pair of the {c['split']} split (the split the "
        "heads train on, never the test split). "
        + (f"Candidates are the thresholds where each of eq. 7's four counts (correct decisions sent, correct "
           f"kept, wrong sent, wrong kept) holds at least {c['min_count_used']} decisions ({c['n_candidates']} of "
           f"{c['n_thresholds']}; {c['n_interior']} send some but not all of each kind, where eq. 7 is finite as "
           "written); the first maximum wins. " if c.get("min_count") is not None else
           "Candidates are the thresholds that send some but not all of "
           f"the correct and of the wrong decisions ({c['n_interior']} of {c['n_thresholds']}), where eq. 7 is "
           "finite as written; the first maximum wins. ") +
        f"The threshold used adds {c['smoothing']} to each of the four counts (the Haldane-Anscombe correction), "
        "so that a threshold sending one or two wrong decisions and no correct one does not win on a single "
        "sample. This one threshold is used everywhere below (the latency run, the theorem tables, the figures).",
    ]
    if c.get("min_count") is not None:
        text += ["", _support(c)]
    text += [
        "",
        table(["method", f"basic, t = {t} (%)", f"basic, t = {one} (%)", "change", f"all, t = {t} (%)",
                f"all, t = {one} (%)", "change"], rows),
        figure(results, "threshold"),
        "**What this shows.** "
        f"Eq. 7 with smoothing picks t = {t}; eq. 7 as written picks t = {frac(c['chosen_exact'], 2)}"
        f"{' (the same)' if c['exact_equals_used'] else ''}, and t = {t} is used. DL-Cooper found "
        f"{frac(c['paper_threshold'], 2)} ({frac(c['chosen_minus_paper'], 2, sign=True)} here) and SF-Cooper "
        f"recommends {frac(rec[0], 2)} to {frac(rec[1], 2)}, which t = {t} is "
        f"{'inside' if c['in_paper_recommended'] else 'outside'}. At t = {t} the gate sends "
        f"{pct(c['fusion_rate_basic'])}% of the basic test pairs ({pct(c['fusion_rate_all'])}% of all test "
        f"pairs) to fusion, against {pct(c['fusion_rate_basic_at_one'])}% at t = {one}. "
        f"{pct(c['share_psi_one_test'], 2)}% of the test pairs have psi = {one} exactly in float32 "
        f"({pct(c['share_psi_one_split'], 2)}% on the {c['split']} split); t = {one} fuses them too.",
    ]
    return "\n".join(text)
