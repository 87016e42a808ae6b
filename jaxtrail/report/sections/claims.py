"""Section ``claims``: each claim of the papers, jaxtrail's number with a 95% interval, and a verdict.

``compute`` needs the :class:`~jaxtrail.report.context.RunData`, the ``threshold_choice`` section and
the ``latency`` section; ``render`` only the results' ``claims``.

Intervals (docs/METHOD.md, intervals): accuracies and their differences come from the location
bootstrap (:mod:`jaxtrail.bootstrap`: whole test locations resampled within the basic and the
limited-view strata, the same replicates for every method, so differences are paired); the
latency claim resamples the timed decisions (the gated and the always-fusing run decide on the
same frames, so their difference is paired too). Fusion heads enter with their accuracy averaged
over the fusion seeds.

The verdict rule (:func:`verdict`), applied to a claim's statistic ``d`` and its interval
``[lo, hi]``:

* a *direction* claim (the papers: ``d > 0``): reproduced if ``lo > 0``, reversed if ``hi < 0``,
  else not reproduced (the interval holds 0: the run cannot tell);
* a *holds* claim (the papers: ``d`` does not fall, within ``HOLD_MARGIN``): reproduced if
  ``lo > -HOLD_MARGIN``, reversed if ``hi < -HOLD_MARGIN``, else not reproduced;
* a *flat* claim (the papers: ``d`` about 0): reproduced if ``-HOLD_MARGIN < lo`` and
  ``hi < HOLD_MARGIN``, else not reproduced;
* not testable here: the claim is about a number of the papers' data that the synthetic world
  does not share, or the run lacks what it needs (a head, limited-view pairs, a latency run).
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from jaxtrail import bootstrap
from jaxtrail.report.context import RunData
from jaxtrail.report.intervals import LEVEL, Intervals
from jaxtrail.report.format import HEAD_LABELS, SINGLE_LABELS, combo_label, frac, ms, num, pct, table

#: How far a "holds" or "flat" claim's statistic may fall (or move) and still count: 2 points.
HOLD_MARGIN = 0.02
VERDICTS = ("reproduced", "not reproduced", "reversed", "not testable here")


def verdict(kind: str, lo: float | None, hi: float | None, margin: float = HOLD_MARGIN) -> str:
    """The verdict of a claim from its statistic's interval (module docstring).

    Args:
      kind: ``"direction"``, ``"less"`` (a direction claim that ``d < 0``), ``"holds"`` or ``"flat"``.
      lo, hi: the 95% interval of the statistic; ``None``: not testable here.
      margin: ``HOLD_MARGIN`` of the holds and flat claims.
    """
    if lo is None or hi is None:
        return "not testable here"
    if kind == "less":
        lo, hi, kind = -hi, -lo, "direction"
    if kind == "direction":
        return "reproduced" if lo > 0 else "reversed" if hi < 0 else "not reproduced"
    if kind == "holds":
        return "reproduced" if lo > -margin else "reversed" if hi < -margin else "not reproduced"
    if kind == "flat":
        return "reproduced" if -margin < lo and hi < margin else "not reproduced"
    raise ValueError(f"claims: unknown claim kind {kind!r}")


def _fused(run: RunData, threshold: float) -> np.ndarray:
    """``Bool[Array, "N"]``: the test pairs the gate sends to fusion at ``threshold``."""
    psi = np.asarray(run.inputs.predictions["ground_confidence"], np.float32)
    return (psi < np.float32(threshold)) | (threshold >= 1.0)  # jaxtrail.gate.fuse_mask


def _gated(run: RunData, combo: dict, threshold: float) -> np.ndarray:
    """``Float[Array, "N"]``: the share of the combo's seeds whose gated decision is right."""
    decision = np.where(_fused(run, threshold)[None], combo["pred"], run.ground_pred[None])
    return (decision == run.label[None]).mean(axis=0)


def _newly_fused(run: RunData, combo: dict, t_from: float, t_to: float) -> dict:
    """The test pairs a threshold step from ``t_from`` to ``t_to`` sends to fusion (``psi`` in
    ``[t_from, t_to)``), and how many of them the head decides otherwise than the ground robot,
    right and wrong (means over its seeds): a step that fuses pairs where the head agrees with
    the ground robot moves no accuracy."""
    step = _fused(run, t_to) & ~_fused(run, t_from)
    changed = combo["pred"][:, step] != run.ground_pred[None, step]
    fixed = changed & (combo["pred"][:, step] == run.label[None, step])
    broken = changed & run.ground_correct[None, step]  # the ground robot was right
    return {"n_step": int(step.sum()), "changed": float(changed.sum(axis=1).mean()),
            "fixed": float(fixed.sum(axis=1).mean()), "broken": float(broken.sum(axis=1).mean())}


def _interval(replicates) -> tuple[float | None, float | None]:
    return bootstrap.interval(replicates, LEVEL)


def _row(claim_id, source, kind, point, replicates, *, unit="points", **params) -> dict:
    """A claim's row; ``params`` are the numbers (and digit-free names) its sentences print."""
    lo, hi = (None, None) if replicates is None else _interval(replicates)
    if point is None or not np.isfinite(point):
        lo = hi = None
    return {"id": claim_id, "source": source, "kind": kind, "value": num(point) if lo is not None else None,
            "lo": num(lo), "hi": num(hi), "unit": unit, "verdict": verdict(kind, lo, hi),
            "params": {k: (num(v) if isinstance(v, (float, np.floating)) else v) for k, v in params.items()}}


def _untestable(claim_id, source, kind, why, *, unit="points", **params) -> dict:
    row = _row(claim_id, source, kind, None, None, unit=unit, **params)
    row["params"]["why"] = why
    return row


def _limited_accuracy(ref, combo: str) -> float | None:
    """The papers' accuracy of a head on their limited-view pairs alone (Tables 5, 7)."""
    for entry in ref["confusion"]:
        if entry["combo"] == combo and entry["subset"] == "limited_view":
            order = entry["order"]
            right = sum(counts[order.index(true)] for true, counts in entry["rows"].items())
            return right / sum(sum(counts) for counts in entry["rows"].values())
    return None


def _accuracy_table(run: RunData, stats: Intervals) -> list[dict]:
    rows = []
    names = [("ground", SINGLE_LABELS["ground"]), ("aerial", SINGLE_LABELS["aerial"])]
    names += [(c["name"], combo_label(c)) for c in run.combos]
    for name, label_text in names:
        row = {"name": name, "label": label_text}
        for subset in ("basic", "limited", "all"):
            if not stats.masks[subset].any():
                row[subset] = None
                continue
            point, reps = stats.acc(name, subset)
            lo, hi = _interval(reps)
            row[subset] = {"mean": num(point), "lo": num(lo), "hi": num(hi)}
        rows.append(row)
    return rows


def _latency_claims(latency_results: Mapping[str, Any] | None) -> list[dict]:
    source = "SF-Cooper Theorem 2, Fig. 12; DL-Cooper Fig. 7"
    series = (latency_results or {}).get("series") or []
    by = {(s["input"], s["gated"]): np.asarray(s["latency_s"], np.float64) for s in series}
    rows = []
    for kind in ("decision", "feature"):
        gated, always = by.get((kind, True)), by.get((kind, False))
        cid = f"gate_faster_{kind}"
        if gated is None or always is None or gated.size != always.size:
            rows.append(_untestable(cid, source, "less", "no paired gated and always-fusing latency runs",
                                    unit="relative", input=kind))
            continue
        # Relative: gated / always - 1, paired by decision (the same frames), decisions resampled.
        rng = np.random.default_rng(bootstrap.SEED)
        picks = rng.integers(0, gated.size, (bootstrap.N_BOOT, gated.size))
        reps = gated[picks].mean(axis=1) / always[picks].mean(axis=1) - 1.0
        rows.append(_row(cid, source, "less", gated.mean() / always.mean() - 1.0, reps, unit="relative",
                         input=kind, gated_s=float(gated.mean()), always_s=float(always.mean()),
                         decisions=int(gated.size)))
    return rows


def compute(run: RunData, choice: Mapping[str, Any], latency_results: Mapping[str, Any] | None = None) -> dict:
    """Every claim's statistic, interval and verdict, and the accuracy table with intervals."""
    stats = Intervals(run)
    ref = run.ref
    t3 = ref["table3"]
    ends = ref["limited_view_end_points"]
    heads = [c["name"] for c in run.combos]
    has_limited = bool(run.limited_view.any())
    rows: list[dict] = []

    def diff(subset_or_name, a: str, b: str, *, over: str = "name"):
        """(point, replicates) of a - b: methods on one subset, or one method on two subsets."""
        if over == "name":
            (pa, ra), (pb, rb) = stats.acc(a, subset_or_name), stats.acc(b, subset_or_name)
        else:
            (pa, ra), (pb, rb) = stats.acc(subset_or_name, a), stats.acc(subset_or_name, b)
        return pa - pb, ra - rb

    # Fusion beats the ground robot on basic pairs (every head: the smallest gain).
    fused_t3 = {h: v["mean"] for h, v in t3.items() if h not in ("ground", "aerial")}
    paper_worst = min(fused_t3, key=fused_t3.get)
    paper = dict(paper_gain=fused_t3[paper_worst] - t3["ground"]["mean"], paper_worst=paper_worst,
                 paper_head=fused_t3[paper_worst], paper_ground=t3["ground"]["mean"])
    if heads:
        gains = [diff("basic", h, "ground") for h in heads]
        worst = int(np.argmin([g[0] for g in gains]))
        rows.append(_row("fusion_beats_ground_basic", "SF-Cooper Table 3", "direction", gains[worst][0],
                         np.min(np.stack([g[1] for g in gains]), axis=0), worst=heads[worst], **paper))
    else:
        rows.append(_untestable("fusion_beats_ground_basic", "SF-Cooper Table 3", "direction", "no fusion head",
                                **paper))
    # As limited-view locations are added: the ground robot falls, SVM decision fusion holds.
    for cid, name, kind in (("ground_falls_with_limited_view", "ground", "less"),
                            ("svm_decision_holds", "svm_decision", "holds")):
        end = ends.get(name)
        paper = dict(paper_change=end["end"] - end["start"], paper_start=end["start"], paper_end=end["end"],
                     paper_locations=end["locations"], margin=HOLD_MARGIN) if end else {"margin": HOLD_MARGIN}
        if not has_limited or not stats.has(name):
            rows.append(_untestable(cid, "SF-Cooper Fig. 5", kind,
                                    "no limited-view test pairs" if not has_limited else f"no {name} head", **paper))
            continue
        point, reps = diff(name, "all", "basic", over="subset")
        rows.append(_row(cid, "SF-Cooper Fig. 5", kind, point, reps, start=stats.acc(name, "basic")[0],
                         end=stats.acc(name, "all")[0], **paper))
    # Feature fusion is better on basic pairs, decision fusion on limited-view pairs.
    for cid, a, b, subset, source, paper_a, paper_b in (
            ("feature_better_on_basic", "dnn_feature", "svm_decision", "basic", "SF-Cooper Table 3",
             t3["dnn_feature"]["mean"], t3["svm_decision"]["mean"]),
            ("decision_better_on_limited_view", "svm_decision", "dnn_feature", "limited", "SF-Cooper Tables 5, 7",
             _limited_accuracy(ref, "svm_decision"), _limited_accuracy(ref, "dnn_feature"))):
        paper = dict(paper_a=paper_a, paper_b=paper_b, paper_gain=paper_a - paper_b)
        if not stats.has(a, b) or not stats.masks[subset].any():
            rows.append(_untestable(cid, source, "direction", f"needs {a}, {b}"
                                    + (" and limited-view pairs" if subset == "limited" else ""), **paper))
            continue
        rows.append(_row(cid, source, "direction", *diff(subset, a, b), a_value=stats.acc(a, subset)[0],
                         b_value=stats.acc(b, subset)[0], **paper))
    # The aerial robot is more stable than the ground robot as locations are added.
    if has_limited:
        (pa, ra), (pg, rg) = (diff(n, "all", "basic", over="subset") for n in ("aerial", "ground"))
        rows.append(_row("aerial_more_stable", "SF-Cooper Fig. 5", "direction", pa - pg, ra - rg,
                         aerial_change=pa, ground_change=pg))
    else:
        rows.append(_untestable("aerial_more_stable", "SF-Cooper Fig. 5", "direction", "no limited-view test pairs"))
    # Feature fusion corrects pairs where both robots are wrong.
    both_wrong = ~run.ground_correct & ~run.aerial_correct
    feature_heads = [c for c in run.combos if c["input"] == "feature"]
    if feature_heads and both_wrong.any():
        shares = [(c["name"], float(c["correct"].mean(axis=0)[both_wrong].mean()),
                   stats.boot.ratio(c["correct"].mean(axis=0) * both_wrong, both_wrong)) for c in feature_heads]
        name, share, reps = max(shares, key=lambda s: s[1])
        rows.append(_row("fusion_corrects_both_wrong", "SF-Cooper section 5.3", "direction", share, reps,
                         unit="share", head=name, corrected=float(share * both_wrong.sum()),
                         both_wrong=int(both_wrong.sum())))
    else:
        rows.append(_untestable("fusion_corrects_both_wrong", "SF-Cooper section 5.3", "direction",
                                "no feature head or no pair where both robots are wrong", unit="share"))
    # Fig. 7 (flat from 0.70 to 0.85, a rise from 0.85 to 0.90), DL-Cooper's 0.75 and eq. 7's gate.
    chosen = float(choice["chosen"])
    flat_lo, flat_hi = ref["fig7"]["flat_range"]
    rise_hi = ref["fig7"]["rise_range"][1]
    dl_t = float(ref["threshold"]["dl_cooper_eq7"])
    dl = ref["dl_cooper"]["simulation"]
    svm = next((c for c in run.combos if c["name"] == "svm_decision"), None)
    specs = [("fig7_flat", "SF-Cooper Fig. 7", "flat", flat_hi, flat_lo, "all",
              dict(t_from=flat_lo, t_to=flat_hi, margin=HOLD_MARGIN)),
             ("fig7_rise", "SF-Cooper Fig. 7", "direction", rise_hi, flat_hi, "all",
              dict(t_from=flat_hi, t_to=rise_hi)),
             ("dl_cooper_threshold", "DL-Cooper Fig. 8", "direction", dl_t, None, "basic",
              dict(t=dl_t, paper_gain=dl["svm"] - dl["ground"], paper_ground=dl["ground"], paper_svm=dl["svm"])),
             ("gate_keeps_accuracy", "DL-Cooper eq. 7", "holds", chosen, 1.0, "all",
              dict(t=chosen, margin=HOLD_MARGIN))]
    for cid, source, kind, t_a, t_b, subset, params in specs:
        if svm is None:
            rows.append(_untestable(cid, source, kind, "no svm_decision head", **params))
            continue
        for t in (t_a, t_b):
            if t is not None and f"svm@{t}" not in stats.correct:
                stats.add(f"svm@{t}", _gated(run, svm, t))
        point, reps = diff(subset, f"svm@{t_a}", "ground" if t_b is None else f"svm@{t_b}")
        if cid.startswith("fig7_"):
            params = {**params, **_newly_fused(run, svm, params["t_from"], params["t_to"])}
        rows.append(_row(cid, source, kind, point, reps, **params))
    rows.append(_untestable("eq7_threshold", "DL-Cooper section V.C", "direction",
                            "eq. 7's threshold is a property of the ground classifier's confidences on the papers' "
                            "data, which the synthetic world does not share", unit="threshold", t=chosen,
                            paper_t=dl_t))
    # Theorem 2: the gate is faster than always fusing.
    rows += _latency_claims(latency_results)
    # The best head: DNN feature on basic pairs, SVM decision with every limited-view location.
    others = [h for h in heads if h != "dnn_feature"]
    paper = dict(paper_a=t3["dnn_feature"]["mean"], paper_b=t3["svm_decision"]["mean"],
                 paper_gain=t3["dnn_feature"]["mean"] - t3["svm_decision"]["mean"])
    if stats.has("dnn_feature") and others:
        point_d, reps_d = stats.acc("dnn_feature", "basic")
        other = [stats.acc(h, "basic") for h in others]
        best = int(np.argmax([o[0] for o in other]))
        rows.append(_row("best_head_basic", "SF-Cooper Table 3", "direction", point_d - other[best][0],
                         reps_d - np.max(np.stack([o[1] for o in other]), axis=0), other=others[best], **paper))
    else:
        rows.append(_untestable("best_head_basic", "SF-Cooper Table 3", "direction",
                                "needs dnn_feature and another head", **paper))
    paper = dict(paper_a=ends["svm_decision"]["end"], paper_b=ends["dnn_feature"]["end"],
                 paper_gain=ends["svm_decision"]["end"] - ends["dnn_feature"]["end"])
    if stats.has("svm_decision", "dnn_feature") and has_limited:
        rows.append(_row("best_head_all", "SF-Cooper Figs. 5, 6", "direction",
                         *diff("all", "svm_decision", "dnn_feature"), **paper))
    else:
        rows.append(_untestable("best_head_all", "SF-Cooper Figs. 5, 6", "direction",
                                "needs svm_decision, dnn_feature and limited-view pairs", **paper))
    counts = {v: sum(r["verdict"] == v for r in rows) for v in VERDICTS}
    return {"rows": rows, "counts": counts, "hold_margin": HOLD_MARGIN, "hold_floor": -HOLD_MARGIN, "level": LEVEL,
            "n_claims": len(rows), "n_boot": bootstrap.N_BOOT,
            "n_units": int(stats.boot.locations.size), "accuracy": _accuracy_table(run, stats)}


def _value(row) -> str:
    if row["value"] is None:
        return "n/a"
    if row["unit"] == "points":
        return f"{pct(row['value'], sign=True)} [{pct(row['lo'], sign=True)}, {pct(row['hi'], sign=True)}]"
    if row["unit"] == "relative":
        return f"{pct(row['value'], sign=True)}% [{pct(row['lo'], sign=True)}, {pct(row['hi'], sign=True)}]"
    if row["unit"] == "share":
        return f"{pct(row['value'])}% [{pct(row['lo'])}, {pct(row['hi'])}]"
    return frac(row["value"], 2)


def _cell(entry) -> str:
    if entry is None:
        return "n/a"
    return f"{pct(entry['mean'])} [{pct(entry['lo'])}, {pct(entry['hi'])}]"


def _method(name: str | None) -> str:
    if name is None:
        return "n/a"
    if name in SINGLE_LABELS:
        return SINGLE_LABELS[name]
    head, _, kind = name.partition("_")
    return f"{HEAD_LABELS.get(head, head)} {kind}"


def _step_note(p) -> str:
    """What a Fig. 7 threshold step does to the pairs it newly fuses (:func:`_newly_fused`)."""
    if p.get("n_step") is None:
        return ""
    return (f"{p['n_step']} test pairs have psi in [{frac(p['t_from'], 2)}, {frac(p['t_to'], 2)}); fusion changes "
            f"{frac(p['changed'], 1)} of their decisions ({frac(p['fixed'], 1)} to right, {frac(p['broken'], 1)} "
            "from right; seed means)")


def _texts(row) -> tuple[str, str, str]:
    """(claim, the papers' number, note) of a row, from its params."""
    p, cid = row["params"], row["id"]
    g = lambda key: p.get(key)  # noqa: E731
    margin = pct(g("margin"), 0) if g("margin") is not None else "n/a"
    texts = {
        "fusion_beats_ground_basic": (
            "Every fusion head beats the ground robot alone on basic pairs (the smallest gain)",
            f"{pct(g('paper_gain'), sign=True)} ({_method(g('paper_worst'))} {pct(g('paper_head'))} vs "
            f"{pct(g('paper_ground'))})", f"smallest gain here: {_method(g('worst'))}"),
        "ground_falls_with_limited_view": (
            "The ground robot's accuracy falls as limited-view locations are added",
            f"{pct(g('paper_change'), sign=True)} ({pct(g('paper_start'))} → {pct(g('paper_end'))})",
            f"{pct(g('start'))} → {pct(g('end'))}"),
        "svm_decision_holds": (
            f"SVM decision fusion holds as limited-view locations are added (falls less than {margin} points)",
            f"{pct(g('paper_change'), sign=True)} ({pct(g('paper_start'))} → {pct(g('paper_end'))})",
            f"{pct(g('start'))} → {pct(g('end'))}"),
        "feature_better_on_basic": (
            "Feature fusion beats decision fusion on basic pairs (DNN feature vs SVM decision)",
            f"{pct(g('paper_gain'), sign=True)} ({pct(g('paper_a'))} vs {pct(g('paper_b'))})",
            f"{pct(g('a_value'))} vs {pct(g('b_value'))}"),
        "decision_better_on_limited_view": (
            "Decision fusion beats feature fusion on limited-view pairs (SVM decision vs DNN feature)",
            f"{pct(g('paper_gain'), sign=True)} ({pct(g('paper_a'))} vs {pct(g('paper_b'))})",
            f"{pct(g('a_value'))} vs {pct(g('b_value'))}"),
        "aerial_more_stable": (
            "The aerial robot is more stable than the ground robot as limited-view locations are added "
            "(aerial change minus ground change)", "steadier (no end points printed)",
            f"aerial {pct(g('aerial_change'), sign=True)}, ground {pct(g('ground_change'), sign=True)} points"),
        "fusion_corrects_both_wrong": (
            "Feature fusion gets right pairs where both robots are wrong (the best feature head's share)",
            "\"can even recognize and rectify\" them (no number)",
            f"{_method(g('head'))}: {frac(g('corrected'), 1)} of {g('both_wrong')} both-wrong pairs (seed mean)"),
        "fig7_flat": (
            f"SVM decision accuracy is flat from threshold {frac(g('t_from'), 2)} to {frac(g('t_to'), 2)} "
            f"(within ±{margin} points, every test pair)", "\"barely rises\"", _step_note(p)),
        "fig7_rise": (
            f"SVM decision accuracy rises from threshold {frac(g('t_from'), 2)} to {frac(g('t_to'), 2)} "
            "(every test pair)", "\"rises sharply\"", _step_note(p)),
        "dl_cooper_threshold": (
            f"At threshold {frac(g('t'), 2)}, SVM decision fusion beats the ground robot alone (basic pairs)",
            f"{pct(g('paper_gain'), sign=True)} ({pct(g('paper_ground'))} → {pct(g('paper_svm'))}, simulation)",
            ""),
        "gate_keeps_accuracy": (
            f"The gate at eq. 7's threshold keeps the accuracy of always fusing (SVM decision, every test pair, "
            f"within {margin} points)", "the threshold costs no accuracy", f"t = {frac(g('t'), 2)}"),
        "eq7_threshold": (
            f"DL-Cooper's eq. 7 picks threshold {frac(g('paper_t'), 2)}", frac(g("paper_t"), 2),
            f"this run's eq. 7 picks {frac(g('t'), 2)}"),
        "gate_faster_decision": (
            "The gate is faster than always fusing, decision fusion (relative change of the mean latency)", "l_s < l_f",
            f"{ms(g('gated_s'))} gated vs {ms(g('always_s'))} always fusing, {g('decisions')} decisions"
            if g("gated_s") is not None else ""),
        "gate_faster_feature": (
            "The gate is faster than always fusing, feature fusion (relative change of the mean latency)", "l_s < l_f",
            f"{ms(g('gated_s'))} gated vs {ms(g('always_s'))} always fusing, {g('decisions')} decisions"
            if g("gated_s") is not None else ""),
        "best_head_basic": (
            "DNN feature fusion is the best head on basic pairs (against the best other head)",
            f"{pct(g('paper_gain'), sign=True)} ({pct(g('paper_a'))} vs SVM decision {pct(g('paper_b'))})",
            f"best other head here: {_method(g('other'))}"),
        "best_head_all": (
            "SVM decision fusion beats DNN feature fusion with every limited-view location added",
            f"{pct(g('paper_gain'), sign=True)} ({pct(g('paper_a'))} vs {pct(g('paper_b'))})", ""),
    }
    claim, paper_text, note = texts[cid]
    if g("why"):
        note = (note + "; " if note else "") + g("why")
    return claim, paper_text, note


def render(results) -> str:
    c = results["claims"]
    rows = []
    for r in c["rows"]:
        claim, paper_text, note = _texts(r)
        rows.append([claim, r["source"], paper_text, _value(r), f"**{r['verdict']}**", note])
    acc = [[r["label"], _cell(r["basic"]), _cell(r["limited"]), _cell(r["all"])] for r in c["accuracy"]]
    counts = c["counts"]
    failed = [r for r in c["rows"] if r["verdict"] in ("not reproduced", "reversed")]
    summary = (f"Of {c['n_claims']} claims, {counts['reproduced']} are reproduced, {counts['not reproduced']} "
               f"not reproduced, {counts['reversed']} reversed and {counts['not testable here']} not testable here.")
    if failed:
        summary += " Not reproduced or reversed: " + "; ".join(f"{_texts(r)[0]} ({r['verdict']})" for r in failed) + "."
    margin, level = pct(c["hold_margin"], 0), pct(c["level"], 0)
    return "\n".join([
        "## The papers' claims, tested",
        "",
        f"One row per claim. *jaxtrail* is the claim's statistic on this run's test split (points of accuracy "
        f"unless marked) with its {level}% interval from resampling whole test locations within the basic and the "
        f"limited-view strata ({c['n_boot']} replicates over {c['n_units']} locations; pairs of one location are "
        "alike, so a binomial interval would be too narrow). Differences are paired on the same replicates, fusion "
        "heads enter with their mean over the fusion seeds, and the latency rows resample the timed decisions (the "
        "spread over classifier seeds is not in these intervals: they are those of the run's own classifiers, and "
        "the section \"Classifier seeds\" gives the spread where the run trains more). The "
        "verdict follows from the interval alone: a claim that a difference is positive is **reproduced** if the "
        "whole interval lies above zero, **reversed** if it lies below, and **not reproduced** if it holds zero "
        f"(the run cannot tell); a claim that an accuracy holds is reproduced if the interval lies above "
        f"{pct(c['hold_floor'], 0)} "
        f"points, reversed if it lies below, else not reproduced; a flat claim needs the interval inside ±{margin} "
        "points; **not testable here** marks a number of the papers' data that the synthetic world does not share, "
        "or a run that lacks the pairs, heads or timings a claim needs.",
        "",
        table(["claim", "paper", "paper's number", f"jaxtrail [{level}% interval]", "verdict", "note"], rows),
        "",
        summary,
        "",
        f"Accuracy with {level}% location intervals (fusion heads at threshold one, every pair fused; mean over seeds):",
        "",
        table(["method", "basic (%)", "limited view (%)", "all (%)"], acc),
    ])


def render_comparison(runs: Mapping[str, Mapping[str, Any]]) -> str:
    """Several finished runs' claims side by side: accuracy with intervals, then every verdict.

    Args:
      runs: ``{name: results}`` (each a run's ``results.json``), e.g. the two readings of
        limited view (``WorldConfig.limited_view_aerial``).

    Returns:
      Markdown: one table of accuracies (basic / limited view / all, with intervals) with a
      column group per run, and one table of each claim's statistic and verdict per run.

    Raises:
      ValueError: a run without a ``claims`` section (an older jaxtrail report).
    """
    missing = [name for name, r in runs.items() if "claims" not in r]
    if missing:
        raise ValueError(f"results of {missing}: no 'claims' section (written by an older jaxtrail; rerun the report)")
    names = list(runs)
    readings = {n: ((runs[n].get("deviations") or {}).get("world") or {}).get("limited_view_aerial") for n in names}
    label = {n: f"{n} ({readings[n]})" if readings[n] else n for n in names}
    methods = list(dict.fromkeys(r["label"] for n in names for r in runs[n]["claims"]["accuracy"]))
    by_run = {n: {r["label"]: r for r in runs[n]["claims"]["accuracy"]} for n in names}
    acc_rows = []
    for m in methods:
        row = [m]
        for n in names:
            entry = by_run[n].get(m)
            row += [_cell(entry[s]) if entry else "n/a" for s in ("basic", "limited", "all")]
        acc_rows.append(row)
    acc_header = ["method"] + [f"{label[n]}: {s}" for n in names for s in ("basic", "limited view", "all")]
    ids = list(dict.fromkeys(r["id"] for n in names for r in runs[n]["claims"]["rows"]))
    rows_by = {n: {r["id"]: r for r in runs[n]["claims"]["rows"]} for n in names}
    claim_rows = []
    for cid in ids:
        first = next(rows_by[n][cid] for n in names if cid in rows_by[n])
        row = [_texts(first)[0]]
        for n in names:
            r = rows_by[n].get(cid)
            row += [_value(r), r["verdict"]] if r else ["n/a", "n/a"]
        claim_rows.append(row)
    claim_header = ["claim"] + [f"{label[n]}: {s}" for n in names for s in ("jaxtrail", "verdict")]
    return "\n".join(["## The papers' claims across runs", "",
                      "Accuracy (%) with 95% location intervals, fusion heads at threshold one:", "",
                      table(acc_header, acc_rows), "", "Each claim's statistic [interval] and verdict:", "",
                      table(claim_header, claim_rows)])
