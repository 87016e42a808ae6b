"""Section ``error_overlap``: how often both robots are wrong, against independence.

``compute`` needs the :class:`~jaxtrail.report.context.RunData`; ``render`` the results' ``error_overlap``
and ``table3``.
"""

from __future__ import annotations

import numpy as np

from jaxtrail.report.context import RunData
from jaxtrail.report.format import combo_label, frac, num, pct, table


def compute(run: RunData) -> dict:
    """How often both robots are wrong, against independence, and the oracle ceiling."""
    predictions, fusion_split = run.inputs.predictions, run.inputs.fusion_split
    rows = []
    for split, arrays in (("fusion", fusion_split), ("test", predictions)):
        if arrays is None:
            continue
        label = np.asarray(arrays["label"])
        ground_wrong = np.argmax(arrays["ground_probs"], axis=-1) != label
        aerial_wrong = np.argmax(arrays["aerial_probs"], axis=-1) != label
        limited = np.asarray(arrays["limited_view"], bool)
        for subset, mask in (("basic", ~limited), ("all", np.ones_like(limited))):
            if not mask.any():
                continue
            g, a = float(ground_wrong[mask].mean()), float(aerial_wrong[mask].mean())
            both = float((ground_wrong & aerial_wrong)[mask].mean())
            product = g * a
            rows.append({"split": split, "subset": subset, "n": int(mask.sum()),
                         "ground_error": num(g), "aerial_error": num(a), "both_wrong": num(both),
                         "independent": num(product), "ratio": num(both / product) if product > 0 else None,
                         "oracle_ceiling": num(1.0 - both)})
    # Per head: how many of the test pairs where both robots are wrong it gets right (seed mean).
    both_wrong = ~run.ground_correct & ~run.aerial_correct
    heads = []
    for subset, mask in (("basic", run.basic), ("all", np.ones_like(run.basic))):
        n_both = int((both_wrong & mask).sum())
        for combo in run.combos:
            right = combo["correct"][:, both_wrong & mask].sum(axis=1)  # [S]
            accuracy = combo["correct"][:, mask].mean(axis=1)
            heads.append({"combo": combo["name"], "label": combo_label(combo), "subset": subset,
                          "n_both_wrong": n_both, "right_mean": num(right.mean()),
                          "right_min": int(right.min()) if n_both else 0,
                          "right_max": int(right.max()) if n_both else 0,
                          "share": num(right.mean() / n_both) if n_both else None,
                          "accuracy": num(accuracy.mean()),
                          "above_ceiling": bool(accuracy.mean() > 1.0 - n_both / max(int(mask.sum()), 1))})
    return {"rows": rows, "heads": heads}


def render(results) -> str:
    rows = [[r["split"], r["subset"], r["n"], pct(r["ground_error"]), pct(r["aerial_error"]),
             pct(r["both_wrong"]), pct(r["independent"]), frac(r["ratio"], 2) if r["ratio"] is not None else "n/a",
             pct(r["oracle_ceiling"])] for r in results["error_overlap"]["rows"]]
    text = ["## When both robots are wrong", "",
            "A head that picks one robot's answer can only be right where at least one robot is: 1 - (both wrong) "
            "is the ceiling of such a head (the oracle that always picks the right robot). A head that maps the "
            "joined outputs to a class of its own is not so bound: it can be right where both robots are wrong "
            "(SF-Cooper remarks that its feature fusion does this). If the two robots' errors were independent, "
            "both would be wrong on (ground error) x (aerial error) of the pairs.", "",
            table(["split", "subset", "pairs", "ground wrong (%)", "aerial wrong (%)", "both wrong (%)",
                    "if independent (%)", "both / independent", "oracle ceiling (%)"], rows)]
    test = next((r for r in results["error_overlap"]["rows"] if r["split"] == "test" and r["subset"] == "basic"),
                None)
    heads = results["error_overlap"].get("heads") or []
    if heads:
        text += ["", "Test pairs where both robots are wrong that each head gets right (mean over seeds, with the "
                 "fewest and most of any seed):", "",
                 table(["head", "subset", "both wrong", "right (mean)", "right (min-max)", "share (%)"],
                       [[h["label"], h["subset"], h["n_both_wrong"], frac(h["right_mean"], 1),
                         f"{h['right_min']}-{h['right_max']}", pct(h["share"])] for h in heads])]
    if test is not None:
        best = results["table3"]["summary"]
        basic_heads = [h for h in heads if h["subset"] == "basic" and h["share"] is not None]
        top = max(basic_heads, key=lambda h: h["share"]) if basic_heads else None
        by_input = {}
        for h in basic_heads:
            kind = "feature" if "feature" in h["combo"] else "decision"
            by_input.setdefault(kind, []).append(h["right_mean"])
        text += ["", "**What this shows.** "
                 f"On the basic test pairs both robots are wrong on {pct(test['both_wrong'])}%, "
                 f"{frac(test['ratio'], 2)} times the {pct(test['independent'])}% of independent errors, which "
                 f"caps a head that picks one robot's answer at {pct(test['oracle_ceiling'])}%; the best head "
                 f"reaches {pct(best['best_mean'])}%."
                 + (f" Of the {top['n_both_wrong']} basic pairs where both are wrong, {top['label']} gets "
                    f"{frac(top['right_mean'], 1)} right on average ({pct(top['share'])}%)"
                    + "".join(f"; the {kind} heads {frac(min(v), 1)} to {frac(max(v), 1)}"
                              for kind, v in sorted(by_input.items()))
                    + "." if top else "")]
    return "\n".join(text)
