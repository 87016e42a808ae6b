"""Section ``error_overlap``: how often both robots are wrong, against independence.

``compute`` needs the :class:`~jaxtrail.report.context.RunData`; ``render`` the results' ``error_overlap``
and ``table3``.
"""

from __future__ import annotations

import numpy as np

from jaxtrail.report.context import RunData
from jaxtrail.report.format import frac, num, pct, table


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
    return {"rows": rows}


def render(results) -> str:
    rows = [[r["split"], r["subset"], r["n"], pct(r["ground_error"]), pct(r["aerial_error"]),
             pct(r["both_wrong"]), pct(r["independent"]), frac(r["ratio"], 2) if r["ratio"] is not None else "n/a",
             pct(r["oracle_ceiling"])] for r in results["error_overlap"]["rows"]]
    text = ["## When both robots are wrong", "",
            "Fusion can only be right where at least one robot is, unless a head guesses: 1 - (both wrong) is the "
            "oracle ceiling of any head. If the two robots' errors were independent, both would be wrong on "
            "(ground error) x (aerial error) of the pairs.", "",
            table(["split", "subset", "pairs", "ground wrong (%)", "aerial wrong (%)", "both wrong (%)",
                    "if independent (%)", "both / independent", "oracle ceiling (%)"], rows)]
    test = next((r for r in results["error_overlap"]["rows"] if r["split"] == "test" and r["subset"] == "basic"),
                None)
    if test is not None:
        best = results["table3"]["summary"]
        text += ["", "**What this shows.** "
                 f"On the basic test pairs both robots are wrong on {pct(test['both_wrong'])}%, "
                 f"{frac(test['ratio'], 2)} times the {pct(test['independent'])}% of independent errors, which "
                 f"caps fusion at {pct(test['oracle_ceiling'])}%; the best head reaches {pct(best['best_mean'])}%."]
    return "\n".join(text)
