"""The report's opening section: the run's test set, classifiers, heads and gate.

``compute`` needs the :class:`~jaxtrail.report.context.RunData`; ``render`` only the results.
"""

from __future__ import annotations

import numpy as np

from jaxtrail import labels
from jaxtrail.report.context import RunData
from jaxtrail.report.format import combo_label, frac, num


SCHEMA = "jaxtrail-results-v1"


def compute(run: RunData) -> dict:
    """The run's test set, classifiers, fusion heads and gate, beside the papers' test set."""
    inputs, label, basic = run.inputs, run.label, run.basic
    # A deterministic head (its fit ignores the seed) is one fit, whatever fusion.seeds asked for.
    seeds = sorted({c["seeds"] for c in run.combos if not c["deterministic"]}) or [1]
    meta = inputs.meta or {}
    models = {view: {"name": str(info.get("model", {}).get("name", "?")),
                     "feature_dim": info.get("feature_dim")}
              for view, info in (meta.get("models") or {}).items()}
    return {
        "schema": SCHEMA,
        "inputs": dict(inputs.paths or {}),
        "n_test": int(label.size),
        "n_basic": int(basic.sum()),
        "n_limited_view": int(run.limited_view.sum()),
        "n_locations": run.n_locations,
        "class_counts_basic": {name: int(np.sum(label[basic] == i)) for i, name in enumerate(labels.CLASS_NAMES)},
        "n_combos": len(run.combos),
        "combos": [c["name"] for c in run.combos],
        "seeds": seeds[0] if len(seeds) == 1 else seeds,
        "deterministic": [c["name"] for c in run.combos if c["deterministic"]],
        "deterministic_labels": [combo_label(c) for c in run.combos if c["deterministic"]],
        "n_thresholds": int(len(inputs.surface["thresholds"])),
        "threshold_min": num(min(inputs.surface["thresholds"])),
        "threshold_max": num(max(inputs.surface["thresholds"])),
        "gate_rule": str(inputs.surface.get("gate_rule", "fuse where psi < threshold")),
        "table3_threshold": 1.0,
        "models": models,
        "features_meta_accuracies": (meta.get("accuracies") or {}).get("test"),
        "paper_test_set": run.ref["test_set"],
    }


def render(results) -> str:
    o = results["overview"]
    pt = o["paper_test_set"]
    models = ", ".join(f"{view}: {m['name']}" for view, m in o["models"].items()) or "not recorded"
    counts = ", ".join(f"{k} {v}" for k, v in o["class_counts_basic"].items())
    paper_counts = ", ".join(f"{k} {v}" for k, v in pt["basic"].items())
    seeds = o["seeds"] if not isinstance(o["seeds"], list) else ", ".join(str(s) for s in o["seeds"])
    fixed = o.get("deterministic_labels") or []
    heads = f"{seeds} seed(s) each"
    if fixed and len(fixed) == o["n_combos"]:
        heads = "one fit each (deterministic: the fit ignores the seed)"
    elif fixed:
        heads += f"; {', '.join(fixed)}: one fit each (deterministic: the fit ignores the seed)"
    return "\n".join([
        "# jaxtrail: the papers' experiments on the synthetic world",
        "",
        "Every number in this report is read from `results.json` beside it, which is computed from "
        "this run's cached stage outputs. Columns marked *paper* are DL-Cooper's and SF-Cooper's "
        "published numbers on their own data (`jaxtrail.paper`), shown for comparison only.",
        "",
        f"- Test set: {o['n_test']} pairs, {o['n_basic']} basic ({counts}) and {o['n_limited_view']} "
        f"limited-view pairs from {o['n_locations']} locations. Paper: basic {paper_counts}; limited view "
        f"{', '.join(f'{k} {v}' for k, v in pt['limited_view'].items())} from "
        f"{pt['limited_view_locations']} locations.",
        f"- Classifiers: {models}. Fusion heads: {o['n_combos']} (head x input), {heads}.",
        f"- Gate: {o['gate_rule']}; {o['n_thresholds']} thresholds from {frac(o['threshold_min'], 2)} to "
        f"{frac(o['threshold_max'], 2)}.",
        "- Mean ± std is over the fusion seeds (population std); accuracies in percent."
        + (" A deterministic head is one fit, with no std." if fixed else ""),
    ])
