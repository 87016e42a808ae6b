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
            "every episode; crosses mark interventions.")


def figure_meta(key: str) -> tuple[str, str]:
    """Title and caption of one of the drive stage's figures."""
    if key.startswith("trajectories_"):
        return _trajectory_caption(key.removeprefix("trajectories_"))
    return FIGURES[key]


def _row(row: Mapping[str, Any]) -> dict:
    out = {k: row[k] for k in ("label", "policy", "combo", "latency")}
    out["threshold"] = num(row["threshold"])
    for name in METRICS:
        out[name] = {"mean": num(row[name]["mean"]), "std": num(row[name]["std"])}
    return out


def compute(run: RunData) -> dict:
    """Per course and policy row the episodes' mean and std, and the claims the text makes."""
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
        courses.append({"name": name, "length_m": entry["length_m"], "hilly": bool(entry["hilly"]), "rows": rows,
                        "best": {k: best[k] for k in ("policy", "combo", "threshold", "latency")},
                        "best_interventions": best["interventions_per_100m"]["mean"],
                        "ground_interventions": ground["interventions_per_100m"]["mean"],
                        "oracle_interventions": oracle, "oracle_total": int(sum(oracle)),
                        "decisions": entry["decisions"], "seconds": num(entry["seconds"])})
    return {
        "available": True,
        "episodes": drive["episodes"],
        "threshold": num(drive["threshold"]),
        "latencies": drive["latencies"],
        "head_agreement": drive["head_agreement"],
        "courses": courses,
        "config": drive["config"],
        "departure_m": num(drive["config"]["width_m"] / 2 + drive["config"]["margin_m"]),
        "seconds": num(drive["seconds"]),
    }


def _label(row: Mapping[str, Any]) -> str:
    """A policy row's name from its fields (no number but its threshold's)."""
    combo = f" {row['combo']}" if row["combo"] else ""
    tau = f" @{frac(row['threshold'], 2)}" if row["policy"] in ("gated", "grid") else ""
    return f"{row['policy']}{combo}{tau} ({row['latency']})"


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
    lines.append(
        f"The run's classifiers and fusion heads drive the papers' courses ({section['episodes']} episode(s) per "
        f"course and policy; a decision's cycle drives its latency under the previous command, then a metre under "
        f"its own; the papers' reactive controller: speed max({cfg['min_speed']}, "
        f"{cfg['speed_gain']} P(GS)) m/s, yaw rate {cfg['yaw_gain']} (P(ML) - P(MR)) rad/s). A departure "
        f"(lateral offset beyond {section['departure_m']:g} m or a heading error beyond "
        f"{cfg['max_heading_error_deg']:g} degrees) is an intervention: the robot is put back on the centreline. "
        f"The gate fuses below the run's eq. 7 threshold {frac(section['threshold'], 2)}. Latencies: "
        f"{lat['profile']} (l_g = {lat['ground'] * 1000:.2f} ms, l_extra = "
        + ", ".join(f"{k} {v * 1000:.2f} ms" for k, v in lat["extra"].items())
        + f"); the threshold grid's rows: {grid['profile']} (l_g = {grid['ground'] * 1000:.0f} ms, l_extra = "
        + ", ".join(f"{k} {v * 1000:.0f} ms" for k, v in grid["extra"].items()) + ").")
    agreement = section["head_agreement"]
    lines.append("")
    lines.append("The heads are the fuse stage's first seeds; on the test split they give the fuse stage's class on "
                 + ", ".join(f"{100 * v:.1f}% ({k})" for k, v in agreement.items()) + " of pairs.")
    for course in section["courses"]:
        lines += ["", f"### {course['name']} ({course['length_m']} m{', over two hills' if course['hilly'] else ''})",
                  ""]
        lines.append(f"The oracle (steering from the true trail direction) needed {course['oracle_total']} "
                     f"intervention(s) in {section['episodes']} episode(s). Ground alone: "
                     f"{course['ground_interventions']:.2f} interventions per 100 m; fewest: {_label(course['best'])}, "
                     f"{course['best_interventions']:.2f}.")
        lines.append("")
        header = ["policy", "interventions / 100 m", "mean abs lateral (m)", "mu (fused)", "mean latency (ms)",
                  "blind (m)", "metres", "finished"]
        body = []
        for r in course["rows"]:
            latency = {k: (None if v is None else 1000 * v) for k, v in r["mean_latency_s"].items()}
            body.append([_label(r), _pm(r["interventions_per_100m"]), _pm(r["mean_abs_lateral_m"]),
                         _pm(r["mu"]), _pm(latency), _pm(r["blind_m"], 1), _pm(r["metres"], 0),
                         _pm(r["finished"])])
        lines.append(table(header, body))
        lines.append(figure(results, f"trajectories_{course['name']}"))
    lines.append(figure(results, "drive_tradeoff"))
    lines.append(figure(results, "video"))
    return "\n".join(lines) + "\n"
