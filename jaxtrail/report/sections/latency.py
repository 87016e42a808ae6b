"""Section ``latency``: latency per decision over a run (SF-Cooper Fig. 12), from the latency JSON.

``compute`` needs the :class:`~jaxtrail.report.context.RunData` (the latency JSON, format in the
``jaxtrail.report`` docstring); ``render`` the results' ``latency`` and ``figures``.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from jaxtrail.report.context import RunData
from jaxtrail.report.format import figure, frac, ms, num, nums, pct, table


def _name_flags(name: str) -> tuple[str | None, bool | None]:
    lowered = name.lower()
    kind = "feature" if "feature" in lowered else "decision" if "decision" in lowered else None
    if any(w in lowered for w in ("always", "no_gate", "nogate", "ungated", "without")):
        gated = False
    elif any(w in lowered for w in ("gate", "threshold", "with")):
        gated = True
    else:
        gated = None
    return kind, gated


def _latency_series(latency: Mapping[str, Any], where: str) -> list[dict]:
    runs = latency.get("runs", latency.get("series"))
    if runs is None:
        raise ValueError(f"{where}: no 'runs' (or 'series') of per-decision latencies")
    items = list(runs.items()) if isinstance(runs, Mapping) else [(r.get("name"), r) for r in runs]
    out = []
    for position, (name, run) in enumerate(items):
        if not isinstance(run, Mapping):
            run = {"latency_s": run}
        name = str(name or run.get("name") or f"run {position}")
        kind, gated = _name_flags(name)
        kind = run.get("input", kind)
        gated = run.get("gated", gated)
        values = np.asarray(run.get("latency_s", run.get("latencies_s", [])), np.float64)
        if kind not in ("decision", "feature") or gated is None:
            raise ValueError(f"{where}: run {name!r} needs 'input' (decision/feature) and 'gated' (bool)")
        if values.ndim != 1 or values.size == 0 or not np.all(np.isfinite(values)) or np.any(values < 0):
            raise ValueError(f"{where}: run {name!r} 'latency_s' must be a non-empty list of seconds >= 0")
        out.append({
            "name": name, "input": kind, "gated": bool(gated),
            "label": f"{kind} fusion, {'with' if gated else 'without'} the gate",
            "latency_s": nums(values), "n_decisions": int(values.size),
            "mean_s": num(values.mean()), "median_s": num(np.median(values)), "max_s": num(values.max()),
            "fusion_rate": num(run["fusion_rate"]) if run.get("fusion_rate") is not None else None,
        })
    return out


def compute(run: RunData) -> dict:
    """Fig. 12: the measured latency per decision of each run, their ratios and the link model."""
    latency = run.inputs.latency
    where = (run.inputs.paths or {}).get("latency_file") or "latency JSON"
    if latency is None:
        return {"available": False, "source": None, "series": [], "summary": {}, "link": None, "transfer": []}
    if not isinstance(latency, Mapping):
        raise ValueError(f"{where}: expected a JSON object")
    series = _latency_series(latency, where)
    summary = {}
    means = {(s["input"], s["gated"]): s["mean_s"] for s in series}
    if ("decision", False) in means and ("feature", False) in means and means[("decision", False)] > 0:
        summary["feature_over_decision"] = num(means[("feature", False)] / means[("decision", False)])
        gap = means[("feature", False)] - means[("decision", False)]
        transfer = latency.get("transfer_s") or {}
        if gap > 0 and "feature" in transfer and "decision" in transfer:
            summary["link_share_of_gap"] = num((transfer["feature"] - transfer["decision"]) / gap)
    for kind in ("decision", "feature"):
        if (kind, True) in means and (kind, False) in means and means[(kind, False)] > 0:
            summary[f"gated_over_always_{kind}"] = num(means[(kind, True)] / means[(kind, False)])
    transfer = [{"input": kind, "transfer_s": num(value),
                 "payload_bytes": (latency.get("payload_bytes") or {}).get(kind)}
                for kind, value in sorted((latency.get("transfer_s") or {}).items())]
    link = latency.get("link")
    timing = latency.get("timing")
    return {"available": True, "source": where, "series": series, "summary": summary, "link": link,
            "bandwidth_mbps": num(link["bandwidth_bps"] / 1e6) if link else None, "transfer": transfer,
            "timing": timing if timing in ("end_to_end", "assembled") else None}


def render(results) -> str:
    lat = results["latency"]
    head = "## Latency per decision over a run (SF-Cooper Fig. 12)"
    if not lat["available"]:
        return "\n".join([head, "", "No latency JSON was found for this run, so there is no latency figure. "
                          "Run the latency stage to measure it."])
    rows = [[s["label"], s["n_decisions"], ms(s["mean_s"]), ms(s["median_s"]), ms(s["max_s"]),
             frac(s["fusion_rate"]) if s["fusion_rate"] is not None else "n/a"] for s in lat["series"]]
    sm = lat["summary"]
    sentences = []
    if "feature_over_decision" in sm:
        sentences.append(f"Without the gate, feature fusion takes {frac(sm['feature_over_decision'], 2)} times "
                         "as long per decision as decision fusion (the paper: longer, as the feature vectors "
                         "cross the link).")
    for kind in ("decision", "feature"):
        key = f"gated_over_always_{kind}"
        if key in sm:
            sentences.append(f"With the gate, {kind} fusion takes {frac(sm[key], 2)} times its ungated time.")
    if lat.get("timing") == "end_to_end":
        sentences.append("Each decision of every run is timed end to end, the gated run through the real gate "
                         "and, where it fuses, the real fusion path, the modelled link time added to each fused "
                         "decision.")
    elif lat.get("timing") == "assembled":
        sentences.append("The runs are assembled from per-stage timings, not timed end to end.")
    link = lat.get("link")
    if link:
        transfer = ", ".join(f"{ms(t['transfer_s'])} for {t['input']} fusion ({t['payload_bytes']} bytes)"
                             for t in lat.get("transfer", []))
        sentences.append(
            f"The link is modelled, not measured: {frac(lat['bandwidth_mbps'], 1)} Mbit/s and a "
            f"{ms(link['round_trip_s'])} round trip give {transfer}."
            + (f" That model accounts for {pct(sm['link_share_of_gap'])}% of the gap between feature and "
               "decision fusion without the gate." if "link_share_of_gap" in sm else ""))
    text = [head, "", table(["run", "decisions", "mean", "median", "max", "fraction fused"], rows),
            figure(results, "latency"), "**What this shows.** " + (" ".join(sentences) or
                                                                     "The runs measured are listed above.")]
    return "\n".join(text)
