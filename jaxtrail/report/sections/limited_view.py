"""Section ``limited_view``: SF-Cooper Figs. 5 and 6, accuracy as limited-view locations are added.

``compute`` needs the :class:`~jaxtrail.report.context.RunData`; ``render`` the results' ``limited_view``,
``table3`` and ``figures``.
"""

from __future__ import annotations

import numpy as np

from jaxtrail.report.context import RunData
from jaxtrail.report.intervals import LEVEL, Intervals
from jaxtrail.report.format import SINGLE_LABELS, combo_label, compare, figure, frac, num, nums, pct, table


def nested_accuracy(correct: np.ndarray, limited_location: np.ndarray, n_locations: int):
    """Accuracy on the nested subsets "basic + limited-view locations 0..k-1".

    Args:
      correct: ``Bool[Array, "... N"]`` whether each decision is right.
      limited_location: ``Int[Array, "N"]`` -1 (basic) or 0..L-1.
      n_locations: L.

    Returns:
      ``(accuracy Float[Array, "... L+1"], n_samples Int[Array, "L+1"])``; an empty
      subset has accuracy 0.
    """
    groups = np.arange(n_locations + 1)
    one_hot = (limited_location[:, None] + 1 == groups[None, :]).astype(np.float64)  # [N, L+1]
    hits = np.cumsum(np.asarray(correct, np.float64) @ one_hot, axis=-1)
    n_samples = np.cumsum(one_hot.sum(axis=0))
    return hits / np.where(n_samples == 0, 1.0, n_samples), n_samples.astype(np.int64)


def compute(run: RunData) -> dict:
    """SF-Cooper Figs. 5 and 6: accuracy against limited-view locations added."""
    combos, ground_correct, aerial_correct, ref = run.combos, run.ground_correct, run.aerial_correct, run.ref
    limited_location, n_locations = run.limited_location, run.n_locations
    methods = []
    end_points = ref["limited_view_end_points"]
    series = [("ground", SINGLE_LABELS["ground"], ground_correct[None], None),
              ("aerial", SINGLE_LABELS["aerial"], aerial_correct[None], None)]
    series += [(c["name"], combo_label(c), c["correct"], c) for c in combos]
    n_samples = None
    for name, label_text, correct, combo in series:
        accuracy, n_samples = nested_accuracy(correct, limited_location, n_locations)  # [S, L+1]
        mean = accuracy.mean(axis=0)
        pap = end_points.get(name)
        methods.append({
            "name": name, "label": label_text, "kind": "single" if combo is None else "fusion",
            "input": None if combo is None else combo["input"],
            # No band for one fit (a deterministic head, or one seed): a spread needs two.
            "mean": nums(mean), "std": None if combo is None or accuracy.shape[0] < 2 else nums(accuracy.std(axis=0)),
            "start": num(mean[0]), "end": num(mean[-1]), "change": num(mean[-1] - mean[0]),
            "paper_start": pap["start"] if pap else None, "paper_end": pap["end"] if pap else None,
            "paper_change": num(pap["end"] - pap["start"]) if pap else None,
            "paper_locations": pap["locations"] if pap else None,
        })
    fusion = [m for m in methods if m["kind"] == "fusion"]
    most_robust = max(fusion, key=lambda m: m["change"])
    best_at_all = max(fusion, key=lambda m: m["end"])
    # Whether each "best" leads the next head by more than its paired location interval.
    intervals = Intervals(run) if n_locations else None
    second_robust = max((m for m in fusion if m is not most_robust), key=lambda m: m["change"], default=None)
    second_at_all = max((m for m in fusion if m is not best_at_all), key=lambda m: m["end"], default=None)
    robust_lead = (intervals.change_difference(most_robust["name"], second_robust["name"])
                   if intervals and second_robust else None)
    all_lead = (intervals.difference(best_at_all["name"], second_at_all["name"], "all")
                if intervals and second_at_all else None)
    paper_fusion = {m["name"]: m for m in fusion if m["paper_change"] is not None}
    paper_most_robust = max(paper_fusion.values(), key=lambda m: m["paper_change"]) if paper_fusion else None
    fig5 = ["ground", "aerial"] + [c["name"] for c in combos if c["input"] == "decision"]
    return {
        "locations": list(range(n_locations + 1)),
        "n_locations": n_locations,
        "n_samples": [int(v) for v in n_samples],
        "methods": methods,
        "figures": {"fig5": fig5, "fig6": [c["name"] for c in combos]},
        "summary": {
            "most_robust": most_robust["name"], "most_robust_label": most_robust["label"],
            "most_robust_change": most_robust["change"],
            "best_at_all": best_at_all["name"], "best_at_all_label": best_at_all["label"],
            "best_at_all_end": best_at_all["end"],
            "second_robust_label": second_robust["label"] if second_robust else None, "robust_lead": robust_lead,
            "second_at_all_label": second_at_all["label"] if second_at_all else None, "all_lead": all_lead,
            "level": LEVEL,
            "min_fusion_change": num(min(m["change"] for m in fusion)),
            "max_fusion_change": num(max(m["change"] for m in fusion)),
            "paper_most_robust": paper_most_robust["name"] if paper_most_robust else None,
            "paper_most_robust_label": paper_most_robust["label"] if paper_most_robust else None,
            "paper_most_robust_change": paper_most_robust["paper_change"] if paper_most_robust else None,
        },
    }


def _lead(lead, other_label, level) -> str:
    """``; the lead over X is ... [lo, hi], (not) a ranking`` for a best-of sentence."""
    if not lead:
        return ""
    verdict = "a ranking" if lead["separated"] else "the interval holds zero: not a ranking"
    return (f"; {pct(lead['difference'], sign=True)} points ahead of {other_label}, {pct(level, 0)}% location "
            f"interval [{pct(lead['lo'], sign=True)}, {pct(lead['hi'], sign=True)}], {verdict}")


def render(results) -> str:
    lv = results["limited_view"]
    s = lv["summary"]
    rows = []
    for m in lv["methods"]:
        paper_cell = (f"{pct(m['paper_start'])} → {pct(m['paper_end'])} ({pct(m['paper_change'], sign=True)})"
                      if m["paper_start"] is not None else "n/a")
        rows.append([m["label"], pct(m["start"]), pct(m["end"]), pct(m["change"], sign=True), paper_cell])
    ground = next(m for m in lv["methods"] if m["name"] == "ground")
    paper_locations = next((m["paper_locations"] for m in lv["methods"] if m["paper_locations"]), None)
    text = [
        "## Accuracy as limited-view locations are added (SF-Cooper Figs. 5 and 6)",
        "",
        f"Column k adds the limited-view pairs of the first k of {lv['n_locations']} limited-view test "
        f"locations to the basic test set ({lv['n_samples'][0]} pairs at k = {lv['locations'][0]}, "
        f"{lv['n_samples'][-1]} at k = {lv['locations'][-1]}); fusion heads at threshold "
        f"{frac(results['table3']['threshold'], 0)} (every pair fused).",
        "",
        table(["method", f"k = {lv['locations'][0]} (%)", f"k = {lv['locations'][-1]} (%)", "change (points)",
                f"paper, {paper_locations} locations (%)"], rows),
        figure(results, "fig5"),
        figure(results, "fig6"),
        "**What this shows.** "
        f"Adding all {lv['n_locations']} limited-view "
        f"locations {compare(ground['change'], 'raises', 'lowers', 'leaves unchanged')} the ground robot's "
        f"accuracy ({pct(ground['change'], sign=True)} points, {pct(ground['start'])}% → {pct(ground['end'])}%)"
        + (f"; in the paper, with {ground['paper_locations']} locations, {pct(ground['paper_start'])}% → "
           f"{pct(ground['paper_end'])}% ({pct(ground['paper_change'], sign=True)} points)"
           if ground["paper_start"] is not None else "")
        + f". The fusion heads change by {pct(s['min_fusion_change'], sign=True)} to "
        f"{pct(s['max_fusion_change'], sign=True)} points; the one that holds up best is "
        f"{s['most_robust_label']} ({pct(s['most_robust_change'], sign=True)}"
        + _lead(s.get("robust_lead"), s.get("second_robust_label"), s.get("level"))
        + f"), and the most accurate with every location added is {s['best_at_all_label']} "
        f"({pct(s['best_at_all_end'])}%" + _lead(s.get("all_lead"), s.get("second_at_all_label"), s.get("level"))
        + ")."
        + (f" Of the heads the paper gives end points for, {s['paper_most_robust_label']} holds up best there "
           f"({pct(s['paper_most_robust_change'], sign=True)} points)." if s["paper_most_robust"] else ""),
    ]
    return "\n".join(text)
