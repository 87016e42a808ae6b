"""Section ``classifier_seeds``: how much each robot's accuracy moves with its classifier's seed.

``compute`` needs the :class:`~jaxtrail.report.context.RunData` (its inputs' ``seeds``, the
classifier-seeds stage's ``seeds.json``, or None); ``render`` the results' ``classifier_seeds``.

The report's intervals resample test locations for one trained classifier per robot; a
classifier trained from another seed makes other mistakes. Where the run trains more than one
(``classifier.seeds`` > 1, :mod:`jaxtrail.stages.seeds`), this section gives each robot's
accuracy on all, basic and limited-view test pairs per seed, and the spread of the ground
and aerial robots' fall from basic to limited-view pairs, the claims' "the ground robot
falls" and "the aerial robot is more stable" measured once per seed.
"""

from __future__ import annotations

from typing import Any, Mapping

from jaxtrail.report.context import RunData
from jaxtrail.report.format import pct, table

VIEWS = ("ground", "aerial")
SUBSETS = ("all", "basic", "limited_view")
#: The count of seeds the section suggests where the run trained one.
SUGGESTED = 3
SUBSET_LABELS = {"all": "all pairs", "basic": "basic pairs", "limited_view": "limited-view pairs"}


def summarize(seeds: Mapping[str, Any] | None) -> dict:
    """The section's numbers from a ``seeds.json`` payload (None: not measured).

    Raises:
      ValueError: a payload without ``per_seed`` rows or with a row lacking an accuracy the
        others have, naming the field.
    """
    if seeds is None:
        return {"available": False, "n_seeds": 1, "suggested": SUGGESTED}
    rows = seeds.get("per_seed")
    if not isinstance(rows, list) or not rows:
        raise ValueError("seeds.json: 'per_seed' must be a non-empty list of rows")
    out = {"available": True, "seeds": [int(r["seed"]) for r in rows], "n_seeds": len(rows), "accuracy": {},
           "drop": {}}
    for view in VIEWS:
        for subset in SUBSETS:
            name = f"{view}_accuracy" + ("" if subset == "all" else f"_{subset}")
            have = [name in r for r in rows]
            if any(have) and not all(have):
                raise ValueError(f"seeds.json: per_seed rows disagree on '{name}' (seeds {out['seeds']})")
            if all(have):
                out["accuracy"].setdefault(view, {})[subset] = [float(r[name]) for r in rows]
        acc = out["accuracy"].get(view, {})
        if "basic" in acc and "limited_view" in acc:
            out["drop"][view] = [b - lim for b, lim in zip(acc["basic"], acc["limited_view"])]
    if "ground" in out["drop"] and "aerial" in out["drop"]:
        out["ground_falls_further"] = sum(g > a for g, a in zip(out["drop"]["ground"], out["drop"]["aerial"]))
    return out


def compute(run: RunData) -> dict:
    return summarize(run.inputs.seeds)


def _span(values) -> str:
    return f"{pct(min(values))} to {pct(max(values))}" if len(values) > 1 else pct(values[0])


def render(results) -> str:
    c = results["classifier_seeds"]
    text = ["## Classifier seeds", ""]
    if not c["available"]:
        text.append(
            f"This run trains one classifier per robot (`classifier.seeds` = {c['n_seeds']}, the quick profile's "
            "setting: each more seed costs a training per robot): the spread over classifier seeds is not measured, "
            "and every interval in this report covers test locations for that one classifier. "
            f"`jaxtrail reproduce --classifier.seeds {c['suggested']}` trains more per robot and reports their "
            "spread here.")
        return "\n".join(text)
    seeds = c["seeds"]
    text.append(
        f"Each robot's classifier trained with {c['n_seeds']} seeds ({', '.join(map(str, seeds))}; the first is the "
        "run's own, which every other section uses), each measured on the test split (accuracy, %):")
    text.append("")
    rows = []
    for view in VIEWS:
        for subset, values in c["accuracy"].get(view, {}).items():
            rows.append([view, SUBSET_LABELS[subset], " / ".join(pct(v) for v in values), _span(values)])
    text.append(table(["robot", "pairs", "per seed", "range"], rows))
    drops = c["drop"]
    if drops:
        text.append("")
        parts = [f"the {view} robot's fall from basic to limited-view pairs is {_span(drops[view])} "
                 "points" for view in VIEWS if view in drops]
        line = "Over the seeds, " + " and ".join(parts) + "."
        if c.get("ground_falls_further") is not None:
            line += (f" The ground robot falls further than the aerial robot for {c['ground_falls_further']} of "
                     f"{c['n_seeds']} seeds.")
        text.append(line)
    return "\n".join(text)
