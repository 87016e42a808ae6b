"""Section ``closed_loop``: the papers' field tests in kind, from the drive stage's ``drive.json``.

``compute`` needs the :class:`~jaxtrail.report.context.RunData` (``drive.json``, docs/CONTRACTS.md,
drive); ``render`` only the results' ``closed_loop`` and ``figures``.
"""

from __future__ import annotations

from typing import Any, Mapping

from jaxtrail.report.context import RunData
from jaxtrail.report.format import figure, frac, num, table

METRICS = ("interventions_per_100m", "mean_abs_lateral_m", "mu", "mean_latency_s", "blind_m", "metres", "finished")

#: Titles and captions of the drive stage's figures, which the report copies.
FIGURES = {
    "drive_tradeoff": ("Interventions per 100 m against mean latency over the gate's thresholds",
                       "Each curve runs from the ground robot alone (threshold 0) through the threshold grid and "
                       "the run's eq. 7 threshold to always fused; mean over episodes, bars one std."),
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
                        "oracle_recovery": _recovery((entry.get("oracle_disturbed") or {}).get("recovery"))})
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
    }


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
        lines.append(figure(results, f"trajectories_{course['name']}"))
    lines.append(figure(results, "drive_tradeoff"))
    lines.append(figure(results, "video"))
    return "\n".join(lines) + "\n"
