"""Section ``confusion``: SF-Cooper Tables 4 to 7 in kind, for the median seed.

``compute`` needs the :class:`~jaxtrail.report.context.RunData`; ``render`` only the results.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from jaxtrail import labels, paper
from jaxtrail.report.context import RunData, median_seed
from jaxtrail.report.format import combo_label, num, pairs, pct, table, which_fit


# The papers' confusion-matrix order (SF-Cooper Tables 4 to 7), as our class ids.
PAPER_ORDER_IDS = tuple(labels.CLASS_NAMES.index(name) for name in paper.PAPER_CLASS_ORDER)


# Which (combo, subset) confusion matrices to report: SF-Cooper Tables 4 to 7.
CONFUSION_COMBOS = ("svm_decision", "dnn_feature")


def _confusion_counts(label, pred) -> dict:
    """Counts in the papers' order (rows = true, columns = predicted ML, MR, GS)."""
    rows = {}
    for true_id in PAPER_ORDER_IDS:
        mask = label == true_id
        if mask.any():
            rows[labels.CLASS_NAMES[true_id]] = [int(np.sum(pred[mask] == p)) for p in PAPER_ORDER_IDS]
    return rows


def _most_confused(rows: Mapping[str, Sequence[int]]) -> dict:
    best = {"true": None, "predicted": None, "count": 0}
    for true, counts in rows.items():
        for predicted, count in zip(paper.PAPER_CLASS_ORDER, counts):
            if predicted != true and count > best["count"]:
                best = {"true": true, "predicted": predicted, "count": int(count)}
    return best


def _matrix_summary(rows: Mapping[str, Sequence[int]]) -> dict:
    total = sum(sum(c) for c in rows.values())
    right = sum(c[paper.PAPER_CLASS_ORDER.index(t)] for t, c in rows.items())
    gs = paper.PAPER_CLASS_ORDER.index("GS")
    return {
        "row_totals": {t: int(sum(c)) for t, c in rows.items()},
        "total": int(total),
        "accuracy": num(right / total) if total else None,
        "most_confused": _most_confused(rows),
        "predicted_gs": int(sum(c[gs] for t, c in rows.items() if t != "GS")),
    }


def compute(run: RunData) -> list[dict]:
    """SF-Cooper Tables 4 to 7 in kind, for the median seed of each combo."""
    combos, label, limited_view, ref = run.combos, run.label, run.limited_view, run.ref
    by_name = {c["name"]: c for c in combos}
    paper_tables = {(e["combo"], e["subset"]): e for e in ref["confusion"]}
    out = []
    for name in CONFUSION_COMBOS:
        if name not in by_name:
            continue
        combo = by_name[name]
        seed = median_seed(combo["accuracy_basic"])
        for subset, mask in (("basic", ~limited_view), ("limited_view", limited_view)):
            if not mask.any():
                continue
            rows = _confusion_counts(label[mask], combo["pred"][seed][mask])
            entry = {"combo": name, "label": combo_label(combo), "subset": subset, "seed": seed,
                     "seeds": combo["seeds"], "deterministic": combo["deterministic"],
                     "order": list(paper.PAPER_CLASS_ORDER), "rows": rows,
                     **_matrix_summary(rows)}
            pap = paper_tables.get((name, subset))
            if pap is not None:
                entry["paper"] = {"table": pap["table"], "rows": pap["rows"], **_matrix_summary(pap["rows"])}
            out.append(entry)
    return out


def render(results) -> str:
    parts = ["## Confusion matrices (SF-Cooper Tables 4 to 7 in kind)", ""]
    if not results["confusion"]:
        return "\n".join(parts + ["No SVM-decision or DNN-feature predictions in this run."])
    parts.append("Rows are true labels, columns predicted labels in the papers' order; counts of one seed "
                 "(the one with the median basic accuracy), the paper's counts after the slash.")
    for m in results["confusion"]:
        pap = m.get("paper")
        header = ["true \\ predicted"] + list(m["order"]) + ["total"]
        rows = []
        for true, counts in m["rows"].items():
            paper_counts = pap["rows"].get(true) if pap else None
            cells = [f"{c} / {paper_counts[j]}" if paper_counts else f"{c}" for j, c in enumerate(counts)]
            total = f"{m['row_totals'][true]}" + (f" / {pap['row_totals'][true]}" if paper_counts else "")
            rows.append([true] + cells + [total])
        subset = "basic" if m["subset"] == "basic" else "limited-view"
        title = (f"### {m['label']}, {subset} test pairs "
                 f"({which_fit(m['seed'], m['seeds'], m.get('deterministic', False))})")
        mc = m["most_confused"]
        sentence = (f"**What this shows.** {pct(m['accuracy'])}% of these pairs are right")
        if pap:
            pmc = pap["most_confused"]
            sentence += f" (paper, Table {pap['table']}: {pct(pap['accuracy'])}%)"
        sentence += "; the most frequent error is " + (
            f"true {mc['true']} predicted {mc['predicted']} ({pairs(mc['count'])})" if mc["true"] else "none")
        if pap:
            sentence += f", in the paper true {pmc['true']} predicted {pmc['predicted']} ({pairs(pmc['count'])})"
        sentence += "."
        if m["subset"] == "limited_view":
            sentence += (f" GS, a label no limited-view pair has, is predicted for {m['predicted_gs']} of "
                         f"{m['total']} pairs" + (f" (paper: {pap['predicted_gs']} of {pap['total']})" if pap else "")
                         + ".")
        parts += ["", title, "", table(header, rows), "", sentence]
    return "\n".join(parts)
