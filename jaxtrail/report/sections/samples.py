"""Section ``samples``: the mosaic's pairs (the papers' Figs. 8 to 10 in kind) and how often fusion corrected.

``compute`` needs the :class:`~jaxtrail.report.context.RunData` and the ``table3`` section (its best head);
``render`` the results' ``samples`` and ``figures``.
"""

from __future__ import annotations

import numpy as np

from jaxtrail.report.context import RunData, median_seed
from jaxtrail.report.format import combo_label, figure, num, pct, table, which_fit
from jaxtrail.sample_pairs import SAMPLE_CATEGORIES, SAMPLES_PER_CATEGORY


def compute(run: RunData, table3: dict) -> dict:
    """Pairs for the mosaic (the papers' Figs. 8 to 10) and how often fusion corrected."""
    combos, label, limited_view = run.combos, run.label, run.limited_view
    ground_pred, aerial_pred, index = run.ground_pred, run.aerial_pred, np.asarray(run.inputs.predictions["index"])
    best = next(c for c in combos if c["name"] == table3["summary"]["best"])
    seed = median_seed(best["accuracy_basic"])
    fused = best["pred"][seed]
    ground_right, fused_right = ground_pred == label, fused == label
    masks = {
        "fusion_corrected": ~ground_right & fused_right & ~limited_view,
        "fusion_corrected_limited_view": ~ground_right & fused_right & limited_view,
        "both_right": ground_right & fused_right,
        "fusion_wrong": ~fused_right,
    }
    n = label.shape[0]
    categories, rows = [], []
    for key, title in SAMPLE_CATEGORIES:
        candidates = np.flatnonzero(masks[key])
        take = min(SAMPLES_PER_CATEGORY, candidates.size)
        # Evenly spaced through the test set, so the pairs come from different scenes.
        picked = candidates[np.linspace(0, candidates.size - 1, take).round().astype(int)] if take else candidates
        categories.append({"key": key, "title": title, "count": int(candidates.size),
                           "fraction": num(candidates.size / n), "shown": int(take)})
        for row in picked:
            rows.append({"category": key, "row": int(row), "index": int(index[row]), "label": int(label[row]),
                         "ground_pred": int(ground_pred[row]), "aerial_pred": int(aerial_pred[row]),
                         "fused_pred": int(fused[row]), "limited_view": bool(limited_view[row])})
    broke = ground_right & ~fused_right
    corrected = ~ground_right & fused_right
    return {
        "combo": best["name"], "label": combo_label(best), "seed": seed, "seeds": best["seeds"],
        "deterministic": best["deterministic"],
        "n_test": int(n), "categories": categories, "rows": rows, "n_shown": len(rows),
        "n_corrected": int(corrected.sum()), "fraction_corrected": num(corrected.mean()),
        "n_corrected_limited_view": int((corrected & limited_view).sum()),
        "n_broken": int(broke.sum()), "fraction_broken": num(broke.mean()),
        "images": None,
    }


def render(results) -> str:
    s = results["samples"]
    rows = [[c["title"], c["count"], pct(c["fraction"]), c["shown"]] for c in s["categories"]]
    text = [
        f"## Sample pairs (the papers' Figs. 8 to 10 in kind), {s['label']}",
        "",
        (f"Seed {s['seed']} (counting from 0) of {s['seeds']}" if s["seeds"] > 1 and not s.get("deterministic")
         else which_fit(s["seed"], s["seeds"], s.get("deterministic", False)).capitalize())
        + ", every pair fused; the ground decision is the ground robot alone.",
        "",
        table(["category", "test pairs", "share (%)", "shown"], rows),
        figure(results, "samples") if s.get("images") == "shown" else
        f"\nThe mosaic was not drawn: {s.get('images') or 'no images'}.\n",
        "**What this shows.** "
        f"Fusion corrects the ground robot on {s['n_corrected']} of {s['n_test']} test pairs "
        f"({pct(s['fraction_corrected'])}%, {s['n_corrected_limited_view']} of them limited-view) and turns a "
        f"right ground decision wrong on {s['n_broken']} ({pct(s['fraction_broken'])}%).",
    ]
    return "\n".join(text)
