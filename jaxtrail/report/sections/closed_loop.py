"""Section ``closed_loop``: the papers' field tests in kind, from the drive stage's ``drive.json``.

``compute`` needs the :class:`~jaxtrail.report.context.RunData` (``drive.json``, docs/CONTRACTS.md,
drive); ``render`` only the results' ``closed_loop`` and ``figures``.

Per course, a table of the paired comparisons (:mod:`jaxtrail.drive.compare`): ground alone,
aerial alone, always fused and gated at the main latencies, each with its recovery rate from
disturbances and interventions per 100 m (from disturbances, from other departures) and its
difference from ground alone with a 95% paired-bootstrap interval over the episodes. Then
**What this shows** (:func:`what_this_shows`), a paragraph chosen from those numbers by a rule:

* a row is *better* or *worse* than ground alone on a measure only where the interval of its
  difference lies wholly on one side of zero (recovery: above is better; interventions: below
  is better); an interval that holds zero is *no difference shown*, never a ranking;
* per course, one sentence says which rows recover from the disturbances' limited-view poses
  (ground alone's rate, the rows better or worse than it, the rows not told apart), one does
  the same for interventions per 100 m, and one says where fusion pays: a fused row (always,
  gated) *pays* where it is better on a measure and worse on none, *costs* where it is worse on
  one and better on none, is *mixed* where both, and shows *no difference* otherwise;
* a last sentence gives the latency: the fused decisions' mean latency, and the disturbed
  oracle's recovery at the main profile's fused latency and at the papers' (where the drive
  recorded it).
"""

from __future__ import annotations

from typing import Any, Mapping

from jaxtrail.report.context import RunData
from jaxtrail.drive.compare import QUANTITIES, verdict
from jaxtrail.report.format import figure, frac, num, table

METRICS = ("interventions_per_100m", "mean_abs_lateral_m", "mu", "mean_latency_s", "blind_m", "metres", "finished")

#: Titles and captions of the drive stage's figures, which the report copies.
FIGURES = {
    "drive_tradeoff": ("Interventions per 100 m against mean latency over the gate's thresholds",
                       "Each curve runs from the ground robot alone (threshold 0) through the threshold grid (where "
                       "the drive had one) and the run's eq. 7 threshold to always fused; mean over episodes, bars "
                       "one std."),
    "video": ("One gated episode", "The map, both camera views, the controller's probabilities and the gate's "
              "state at every other decision."),
}


def _trajectory_caption(course: str) -> tuple[str, str]:
    return (f"Trajectories on {course}", "Ground alone, aerial alone, and the first head always fused and gated, "
            "every episode; crosses mark interventions, triangles disturbances (where the drive had them).")


def figure_meta(key: str) -> tuple[str, str]:
    """Title and caption of one of the drive stage's figures."""
    if key.startswith("trajectories_"):
        return _trajectory_caption(key.removeprefix("trajectories_"))
    return FIGURES[key]


def _recovery(pooled: Mapping[str, Any] | None) -> dict | None:
    """A row's pooled recovery from disturbances (``jaxtrail.drive.metrics.recovery``), with
    the resolved count the text prints; ``None`` for a drive without disturbances."""
    if not pooled or not pooled.get("disturbances"):
        return None
    return {"disturbances": int(pooled["disturbances"]), "recovered": int(pooled["recovered"]),
            "failed": int(pooled["failed"]), "unresolved": int(pooled["unresolved"]),
            "resolved": int(pooled["recovered"] + pooled["failed"]), "rate": num(pooled["rate"]),
            "metres_mean": num(pooled["metres_mean"])}


def _row(row: Mapping[str, Any]) -> dict:
    out = {k: row[k] for k in ("label", "policy", "combo", "latency")}
    out["threshold"] = num(row["threshold"])
    for name in METRICS:
        out[name] = {"mean": num(row[name]["mean"]), "std": num(row[name]["std"])}
    out["recovery"] = _recovery(row.get("recovery"))
    return out


#: The paired table's policies, in order.
PAIRED_POLICIES = ("ground", "aerial", "always", "gated")


def _paired(rows: list, main: str) -> list[dict]:
    """The paired rows of the main latency profile (ground, aerial, always, gated)."""
    out = []
    for policy in PAIRED_POLICIES:
        for r in rows:
            if r["policy"] != policy or r["latency"] != main or not r.get("paired"):
                continue
            p = r["paired"]
            out.append({**{k: r[k] for k in ("policy", "combo", "threshold", "latency")},
                        "episodes": int(p["episodes"]), "recovered": int(p["recovered"]),
                        "resolved": int(p["resolved"]),
                        **{q: {k: num(p[q][k]) for k in ("value", "diff", "low", "high")} for q in QUANTITIES}})
    return out


def compute(run: RunData) -> dict:
    """Per course and policy row the episodes' mean and std, the rows' recovery from
    disturbances (pooled over episodes), and the claims the text makes."""
    drive = run.inputs.drive
    if not drive:
        return {"available": False}
    courses = []
    for name, entry in drive["courses"].items():
        rows = [_row(r) for r in entry["rows"]]
        main = drive["latencies"]["main"]["profile"]
        candidates = [r for r in rows if r["latency"] == main and r["policy"] != "grid"]
        best = min(candidates, key=lambda r: r["interventions_per_100m"]["mean"])
        ground = next(r for r in candidates if r["policy"] == "ground")
        oracle = [int(v) for v in entry["oracle"]["interventions"]]
        recovering = [r for r in candidates if r["recovery"] and r["recovery"]["rate"] is not None]
        most = max(recovering, key=lambda r: r["recovery"]["rate"]) if recovering else None
        courses.append({"name": name, "length_m": entry["length_m"], "hilly": bool(entry["hilly"]), "rows": rows,
                        "best": {k: best[k] for k in ("policy", "combo", "threshold", "latency")},
                        "best_interventions": best["interventions_per_100m"]["mean"],
                        "ground_interventions": ground["interventions_per_100m"]["mean"],
                        "oracle_interventions": oracle, "oracle_total": int(sum(oracle)),
                        "decisions": entry["decisions"], "seconds": num(entry["seconds"]),
                        # Recovery from disturbances (None without them): ground alone, the row of
                        # the main latencies that recovered most, and the disturbed oracle.
                        "ground_recovery": ground["recovery"],
                        "most_recovered": ({k: most[k] for k in ("policy", "combo", "threshold", "latency")}
                                           if most else None),
                        "most_recovered_recovery": most["recovery"] if most else None,
                        "oracle_recovery": _recovery((entry.get("oracle_disturbed") or {}).get("recovery")),
                        "oracle_latency_s": num((entry.get("oracle_disturbed") or {}).get("latency_s")),
                        "oracle_recovery_papers": _recovery((entry.get("oracle_disturbed_papers") or {}).get("recovery")),
                        "oracle_latency_papers_s": num((entry.get("oracle_disturbed_papers") or {}).get("latency_s")),
                        "paired": _paired(entry["rows"], main),
                        "fused_latency_s": num(_mean_fused_latency(rows, main))})
    return {
        "available": True,
        "episodes": drive["episodes"],
        "threshold": num(drive["threshold"]),
        "latencies": drive["latencies"],
        "head_agreement": drive["head_agreement"],
        "courses": courses,
        "config": drive["config"],
        "departure_m": num(drive["config"]["width_m"] / 2 + drive["config"]["margin_m"]),
        "heading_hold_s": num(drive["config"].get("heading_hold_s", 0.0)),
        "disturbance_rate": num(drive["config"].get("disturbance_rate", 0.0)),
        "seconds": num(drive["seconds"]),
        "level": num((drive.get("paired") or {}).get("level", 0.95)),
    }


def _mean_fused_latency(rows: list, main: str) -> float | None:
    """The always-fused rows' mean latency per decision (the fused path's), main profile."""
    values = [r["mean_latency_s"]["mean"] for r in rows if r["policy"] == "always" and r["latency"] == main]
    values = [v for v in values if v is not None]
    return sum(values) / len(values) if values else None


def _label(row: Mapping[str, Any]) -> str:
    """A policy row's name from its fields (no number but its threshold's)."""
    combo = f" {row['combo']}" if row["combo"] else ""
    tau = f" @{frac(row['threshold'], 2)}" if row["policy"] in ("gated", "grid") else ""
    return f"{row['policy']}{combo}{tau} ({row['latency']})"


def _share(rec) -> str:
    """``recovered/resolved (rate%)``, or n/a."""
    if not rec or rec["rate"] is None:
        return "n/a"
    return f"{rec['recovered']}/{rec['resolved']} ({100 * rec['rate']:.0f}%)"


def _pm(stat, digits: int = 2) -> str:
    mean, std = stat["mean"], stat["std"]
    if mean is None:
        return "n/a"
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


def _rate(q: Mapping[str, Any]) -> str:
    return "n/a" if q["value"] is None else f"{100 * q['value']:.0f}%"


def _diff(q: Mapping[str, Any], percent: bool) -> str:
    """``+d [lo, hi]`` (percentage points for a rate), or n/a."""
    if q["diff"] is None or q["low"] is None:
        return "n/a"
    scale, digits, unit = (100.0, 0, " pts") if percent else (1.0, 2, "")
    return (f"{scale * q['diff']:+.{digits}f}{unit} [{scale * q['low']:+.{digits}f}, "
            f"{scale * q['high']:+.{digits}f}]")


def _value(q: Mapping[str, Any]) -> str:
    return "n/a" if q["value"] is None else f"{q['value']:.2f}"


def _disturbed(course: Mapping[str, Any]) -> bool:
    """The course was driven with disturbances (a course without its rows: assumed so)."""
    return "rows" not in course or any(r.get("recovery") for r in course["rows"])


def paired_table(course: Mapping[str, Any], level: float) -> str:
    """The course's paired table (module docstring); without disturbances, interventions only."""
    vs = f"vs ground [{100 * level:.0f}%]"
    disturbed = _disturbed(course)
    header = ["policy"] + (["recovered / resolved", "recovery rate", vs] if disturbed else [])
    header += ["interventions / 100 m", vs]
    header += ["from disturbances / 100 m", vs, "other departures / 100 m", vs] if disturbed else []
    body = []
    for r in course["paired"]:
        cells = [_label(r)]
        if disturbed:
            cells += [f"{r['recovered']}/{r['resolved']}", _rate(r["recovery_rate"]), _diff(r["recovery_rate"], True)]
        quantities = ("interventions_per_100m", "disturbance_interventions_per_100m",
                      "other_interventions_per_100m") if disturbed else ("interventions_per_100m",)
        for q in quantities:
            cells += [_value(r[q]), _diff(r[q], False)]
        body.append(cells)
    return table(header, body)


#: What "What this shows" says of the fused rows of each kind (``{}``: the rows' names), in its order.
_FUSION_VERDICTS = {
    "pays": "fusion pays for {} (better than ground alone on a measure, worse on none)",
    "costs": "fusion does not pay for {}: worse than ground alone on a measure and better on none",
    "mixed": "fusion is mixed for {}: better than ground alone on one measure and worse on the other",
    "none": "fusion shows no gain for {}: neither measure differs from ground alone by an interval clear of zero",
}


def _names(rows) -> str:
    names = [_label(r) for r in rows]
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


def _sorted_by_verdict(rows, quantity: str, better: str) -> dict:
    out = {"better": [], "worse": [], "same": [], None: []}
    for r in rows:
        out[verdict(r[quantity], better)].append(r)
    return out


def _course_sentences(course: Mapping[str, Any], level: float) -> list[str]:
    rows = course["paired"]
    ground = next((r for r in rows if r["policy"] == "ground"), None)
    if ground is None:
        return [f"On {course['name']} no ground-alone row was driven, so nothing is compared."]
    others = [r for r in rows if r is not ground]
    lvl = f"{100 * level:.0f}%"
    out = []
    if _disturbed(course):
        out.append(_recovery_sentence(course, ground, others, lvl))
    out += _intervention_and_fusion_sentences(course, ground, others)
    return out


def _recovery_sentence(course, ground, others, lvl: str) -> str:
    """Which rows recover from the disturbances' limited-view poses (module docstring)."""
    g = ground["recovery_rate"]
    if ground["resolved"] == 0:
        start = f"On {course['name']} no disturbance was resolved under ground alone"
    else:
        start = (f"On {course['name']} ground alone recovered from {ground['recovered']} of {ground['resolved']} "
                 f"disturbances ({_rate(g)})")
    by = _sorted_by_verdict(others, "recovery_rate", "higher")
    parts = [f"{_label(r)} recovered more ({_rate(r['recovery_rate'])}, {_diff(r['recovery_rate'], True)})"
             for r in by["better"]]
    parts += [f"{_label(r)} recovered less ({_rate(r['recovery_rate'])}, {_diff(r['recovery_rate'], True)})"
              for r in by["worse"]]
    if by["same"]:
        parts.append(f"{_names(by['same'])} cannot be told from it (the {lvl} intervals of the differences hold "
                     "zero: not a ranking)")
    if by[None]:
        parts.append(f"{_names(by[None])} give no interval")
    if not by["better"] and others:
        parts.append("no row recovers more than ground alone by an interval clear of zero")
    return start + ("; " + "; ".join(parts) if parts else "") + "."


def _intervention_and_fusion_sentences(course, ground, others) -> list[str]:
    """Interventions per 100 m against ground alone, and where fusion pays (module docstring)."""
    out = []
    by = _sorted_by_verdict(others, "interventions_per_100m", "lower")
    parts = [f"{_label(r)} fewer ({_value(r['interventions_per_100m'])}, "
             f"{_diff(r['interventions_per_100m'], False)})" for r in by["better"]]
    parts += [f"{_label(r)} more ({_value(r['interventions_per_100m'])}, "
              f"{_diff(r['interventions_per_100m'], False)})" for r in by["worse"]]
    if by["same"]:
        parts.append(f"{_names(by['same'])} no difference shown (the intervals hold zero)")
    if by[None]:
        parts.append(f"{_names(by[None])} no interval")
    out.append(f"Interventions per 100 m (pooled) against ground alone's {_value(ground['interventions_per_100m'])}: "
               + ("; ".join(parts) if parts else "no other row") + ".")
    # Where fusion pays.
    fused = [r for r in others if r["policy"] in ("always", "gated")]
    if fused:
        kinds = {kind: [] for kind in _FUSION_VERDICTS}
        for r in fused:
            v = {verdict(r["recovery_rate"], "higher"), verdict(r["interventions_per_100m"], "lower")}
            kinds["mixed" if {"better", "worse"} <= v else "pays" if "better" in v else
                  "costs" if "worse" in v else "none"].append(r)
        parts = [text.format(_names(kinds[kind])) for kind, text in _FUSION_VERDICTS.items() if kinds[kind]]
        out.append(f"On {course['name']} " + "; ".join(parts) + ".")
    return out


def what_this_shows(section: Mapping[str, Any]) -> str:
    """The section's **What this shows** paragraph, chosen from its numbers by the module
    docstring's rule (empty where no course has paired rows)."""
    courses = [c for c in section["courses"] if c.get("paired")]
    if not courses:
        return ""
    level = section.get("level") or 0.95
    sentences = [s for c in courses for s in _course_sentences(c, level)]
    lat, slower = [], False
    fused = [c["fused_latency_s"] for c in courses if c.get("fused_latency_s") is not None]
    if fused:
        lat.append(f"the policy rows drove at the {section['latencies']['main']['profile']} latencies (fused "
                   f"decisions {1000 * max(fused):.2f} ms at most on average)")
    for c in courses:
        main, papers = c.get("oracle_recovery"), c.get("oracle_recovery_papers")
        if _disturbed(c) and main and main["rate"] is not None and c.get("oracle_latency_s") is not None:
            text = (f"the disturbed oracle recovered {_share(main)} on {c['name']} at "
                    f"{1000 * c['oracle_latency_s']:.2f} ms")
            if (papers and papers["rate"] is not None and c.get("oracle_latency_papers_s") is not None
                    and c["oracle_latency_papers_s"] != c["oracle_latency_s"]):
                text += f" and {_share(papers)} at the papers' {c['oracle_latency_papers_s']:.2f} s"
                slower = slower or papers["rate"] < main["rate"]
            lat.append(text)
    if lat:
        sentences.append("Latency: " + "; ".join(lat) + "."
                         + (" At the papers' latency fewer recover even with a perfect classifier: the robot drives "
                            "on blind under its old command, off the trail, before the first turn acts." if slower
                            else ""))

    return "**What this shows.** " + " ".join(sentences)


def render(results) -> str:
    section = results["closed_loop"]
    lines = ["## Closed loop: the papers' field tests in kind", ""]
    if not section["available"]:
        lines.append("The drive stage was not run (`drive.enabled` is off), so this run has no closed-loop numbers.")
        return "\n".join(lines) + "\n"
    lat = section["latencies"]["main"]
    grid = section["latencies"]["grid"]
    cfg = section["config"]
    hold = section.get("heading_hold_s") or 0.0
    held = f" held for {hold:g} s" if hold else ""
    lines.append(
        f"The run's classifiers and fusion heads drive the papers' courses ({section['episodes']} episode(s) per "
        f"course and policy; a decision's cycle drives its latency under the previous command, then a metre under "
        + (f"its own, or {cfg['max_cycle_s']:g} s of it if that comes first" if cfg.get("max_cycle_s") else "its own")
        + f"; the papers' reactive controller: speed max({cfg['min_speed']}, {cfg['speed_gain']} P(GS)) m/s"
        + (f", the floor less {cfg['turn_slowdown']:g} of itself per unit of |P(MR) - P(ML)| (a clear turn is slow)"
           if cfg.get("turn_slowdown") else "")
        + f", yaw rate {cfg['yaw_gain']} (P(ML) - P(MR)) rad/s). A departure "
        f"(lateral offset beyond {section['departure_m']:g} m or a heading error beyond "
        f"{cfg['max_heading_error_deg']:g} degrees{held}) is an intervention: the robot is put back on the centreline. "
        f"The gate fuses below the run's eq. 7 threshold {frac(section['threshold'], 2)}. Latencies: "
        f"{lat['profile']} (l_g = {lat['ground'] * 1000:.2f} ms, l_extra = "
        + ", ".join(f"{k} {v * 1000:.2f} ms" for k, v in lat["extra"].items())
        + f"); the threshold grid's rows: {grid['profile']} (l_g = {grid['ground'] * 1000:.0f} ms, l_extra = "
        + ", ".join(f"{k} {v * 1000:.0f} ms" for k, v in grid["extra"].items()) + ").")
    if section.get("disturbance_rate"):
        lines.append("")
        lines.append(
            f"Disturbances: {section['disturbance_rate']:g} per 100 m of course on average (at least "
            f"{cfg['disturbance_min_gap_m']:g} m apart), each a slip or an obstacle that turns the ground robot "
            f"{cfg['disturbance_deg'][0]:g} to {cfg['disturbance_deg'][1]:g} degrees away from the trail, as the "
            "limited-view data turn it; its drone keeps the station it had and catches up by its own station "
            "keeping. The events are drawn from each episode's key, so every policy row of a course meets the same "
            "ones at the same places. A disturbance is recovered when the heading error is back within "
            f"{cfg['recovery_heading_deg']:g} degrees and the lateral offset within {cfg['recovery_lateral_m']:g} m "
            "with no intervention first; it failed when an intervention came first (the rest were unresolved at "
            "the episode's end). The oracle, disturbed the same way, shows what the controller allows.")
    agreement = section["head_agreement"]
    lines.append("")
    lines.append("The heads are the fuse stage's first seeds; on the test split they give the fuse stage's class on "
                 + ", ".join(f"{100 * v:.1f}% ({k})" for k, v in agreement.items()) + " of pairs.")
    for course in section["courses"]:
        lines += ["", f"### {course['name']} ({course['length_m']} m{', over two hills' if course['hilly'] else ''})",
                  ""]
        undisturbed = " on the course without disturbances" if section.get("disturbance_rate") else ""
        lines.append(f"The oracle (steering from the true trail direction){undisturbed} needed "
                     f"{course['oracle_total']} "
                     f"intervention(s) in {section['episodes']} episode(s). Ground alone: "
                     f"{course['ground_interventions']:.2f} interventions per 100 m; fewest: {_label(course['best'])}, "
                     f"{course['best_interventions']:.2f}.")
        disturbed = any(r["recovery"] for r in course["rows"])
        if disturbed:
            lines.append("")
            oracle = course["oracle_recovery"]
            if not course["most_recovered"]:
                most = "no policy row resolved a disturbance"
            elif not course["most_recovered_recovery"]["rate"]:
                most = "no policy row recovered from one"
            else:
                most = f"most recovered: {_label(course['most_recovered'])}, {_share(course['most_recovered_recovery'])}"
            lines.append(f"Recovered from disturbances (recovered / resolved): ground alone "
                         f"{_share(course['ground_recovery'])}; {most}; the oracle {_share(oracle)}.")
        lines.append("")
        header = ["policy", "interventions / 100 m", "mean abs lateral (m)", "mu (fused)", "mean latency (ms)",
                  "blind (m)", "metres", "finished"]
        if disturbed:
            header += ["disturbances", "recovered", "metres to recover"]
        body = []
        for r in course["rows"]:
            latency = {k: (None if v is None else 1000 * v) for k, v in r["mean_latency_s"].items()}
            cells = [_label(r), _pm(r["interventions_per_100m"]), _pm(r["mean_abs_lateral_m"]),
                     _pm(r["mu"]), _pm(latency), _pm(r["blind_m"], 1), _pm(r["metres"], 0),
                     _pm(r["finished"])]
            if disturbed:
                rec = r["recovery"]
                cells += [str(rec["disturbances"]) if rec else "0", _share(rec),
                          "n/a" if not rec or rec["metres_mean"] is None else f"{rec['metres_mean']:.1f}"]
            body.append(cells)
        lines.append(table(header, body))
        if course.get("paired"):
            level = section.get("level") or 0.95
            lines += ["", f"Paired against ground alone ({course['paired'][0]['episodes']} episodes, the same keys and "
                      f"disturbances for every row): pooled over the episodes, each difference with its "
                      f"{100 * level:.0f}% interval from a paired bootstrap over the episodes (recovery in percentage "
                      "points; interventions per 100 m of the row's own metres, split into those that ended a "
                      "disturbance and the other departures).", "", paired_table(course, level)]
        lines.append(figure(results, f"trajectories_{course['name']}"))
    paragraph = what_this_shows(section)
    if paragraph:
        lines += ["", paragraph, ""]
    lines.append(figure(results, "drive_tradeoff"))
    lines.append(figure(results, "video"))
    return "\n".join(lines) + "\n"
