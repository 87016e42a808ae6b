"""Section ``threshold_surface``: SF-Cooper Fig. 7, the SVM's accuracy over thresholds x locations.

``compute`` needs the :class:`~jaxtrail.report.context.RunData` (the analysis' ``surface.json``);
``render`` the results' ``threshold_surface``, ``paper`` and ``figures``.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from jaxtrail.report.context import RunData, nearest_index
from jaxtrail.report.format import combo_label, figure, frac, num, nums, pct, table


def _surface_combo(surface: Mapping[str, Any]) -> Mapping[str, Any]:
    by_name = {c["name"]: c for c in surface["combos"]}
    for name in ("svm_decision", "svm_feature"):
        if name in by_name:
            return by_name[name]
    return surface["combos"][0]


def compute(run: RunData) -> dict:
    """SF-Cooper Fig. 7: the SVM's accuracy over thresholds x limited-view locations."""
    surface, ref = run.inputs.surface, run.ref
    combo = _surface_combo(surface)
    thresholds = np.asarray(surface["thresholds"], np.float64)
    accuracy = np.asarray(combo["accuracy_mean"], np.float64)  # [T, L+1]
    low, high = ref["fig7"]["threshold_range"]
    shown = np.flatnonzero((thresholds >= low - 1e-9) & (thresholds <= high + 1e-9))
    if shown.size < 2:  # the run's grid misses the paper's range: show all of it
        shown = np.arange(thresholds.size)
    shown = shown[np.argsort(thresholds[shown], kind="stable")]
    marks = {}
    for name, target in (("flat_start", ref["fig7"]["flat_range"][0]), ("flat_end", ref["fig7"]["flat_range"][1]),
                         ("rise_end", ref["fig7"]["rise_range"][1]), ("top", high)):
        marks[name] = int(shown[nearest_index(thresholds[shown], target)])
    subsets = {}
    for subset, k in (("basic", 0), ("all", accuracy.shape[1] - 1)):
        at = {name: float(accuracy[i, k]) for name, i in marks.items()}
        cell = accuracy[shown, k]
        subsets[subset] = {
            "locations": int(k),
            "accuracy": {name: num(v) for name, v in at.items()},
            "flat_change": num(at["flat_end"] - at["flat_start"]),
            "rise_change": num(at["rise_end"] - at["flat_end"]),
            "max_accuracy": num(cell.max()),
            "argmax_threshold": num(thresholds[shown][int(np.argmax(cell))]),
        }
    return {
        "combo": combo["name"],
        "label": combo_label({"head": combo.get("head", combo["name"].split("_")[0]),
                               "input": combo.get("input", combo["name"].partition("_")[2])}),
        "thresholds": nums(thresholds[shown]),
        "locations": list(range(accuracy.shape[1])),
        "accuracy_mean": nums(accuracy[shown]),
        "mark_thresholds": {name: num(thresholds[i]) for name, i in marks.items()},
        "subsets": subsets,
    }


def render(results) -> str:
    ts = results["threshold_surface"]
    marks = ts["mark_thresholds"]
    fig7 = results["paper"]["fig7"]
    rows = []
    for subset in ("basic", "all"):
        sub = ts["subsets"][subset]
        acc = sub["accuracy"]
        rows.append([f"basic + {sub['locations']} locations", pct(acc["flat_start"]), pct(acc["flat_end"]),
                     pct(acc["rise_end"]), pct(acc["top"]), pct(sub["flat_change"], sign=True),
                     pct(sub["rise_change"], sign=True)])
    header = ["subset"] + [f"t = {frac(marks[k], 2)} (%)" for k in ("flat_start", "flat_end", "rise_end", "top")]
    header += [f"{frac(marks['flat_start'], 2)} → {frac(marks['flat_end'], 2)} (points)",
               f"{frac(marks['flat_end'], 2)} → {frac(marks['rise_end'], 2)} (points)"]
    basic, every = ts["subsets"]["basic"], ts["subsets"]["all"]
    text = [
        f"## Accuracy over thresholds and limited-view locations, {ts['label']} (SF-Cooper Fig. 7)",
        "",
        "Gated system: the ground decision where psi ≥ t, the head's where psi < t; mean over seeds.",
        "",
        table(header, rows),
        figure(results, "fig7"),
        "**What this shows.** "
        f"On the basic set the accuracy changes by {pct(basic['flat_change'], sign=True)} points from "
        f"t = {frac(marks['flat_start'], 2)} to {frac(marks['flat_end'], 2)} and by "
        f"{pct(basic['rise_change'], sign=True)} from {frac(marks['flat_end'], 2)} to "
        f"{frac(marks['rise_end'], 2)} (with every location: {pct(every['flat_change'], sign=True)} and "
        f"{pct(every['rise_change'], sign=True)}); its maximum on the grid shown is "
        f"{pct(basic['max_accuracy'])}% at t = {frac(basic['argmax_threshold'], 2)}. SF-Cooper describes its "
        f"Fig. 7 as flat from {frac(fig7['flat_range'][0], 2)} to {frac(fig7['flat_range'][1], 2)} with a "
        f"sharp rise from {frac(fig7['rise_range'][0], 2)} to {frac(fig7['rise_range'][1], 2)}; where the "
        "rise here sits depends on how the synthetic classifiers' confidences are spread.",
    ]
    return "\n".join(text)
