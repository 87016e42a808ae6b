"""The report's figures, drawn from a :func:`jaxtrail.report.build_results` dict.

Every figure reads only ``results`` (and, for the mosaic, the pairs' images), so a
figure shows exactly the numbers ``results.json`` holds. Matplotlib is used through
its object API on the Agg canvas (no pyplot, no global backend switch); every PNG
is written to a temporary file and renamed into place.

Figures (:data:`FIGURES`):

* ``fig5``: accuracy against limited-view locations added, single robots and decision
  fusion (SF-Cooper Fig. 5);
* ``fig6``: the same for decision against feature fusion (SF-Cooper Fig. 6);
* ``fig7``: the SVM's accuracy over thresholds x locations, heat map and line family
  (SF-Cooper Fig. 7);
* ``threshold``: DL-Cooper's eq. 7 curve f(t) with the chosen threshold;
* ``latency``: latency per decision over a run (SF-Cooper Fig. 12), when measured;
* ``samples``: a mosaic of pairs with true and predicted labels, by category,
  including pairs where fusion corrected the ground robot (the papers' Figs. 8 to 10).
"""

from __future__ import annotations

import os
import textwrap
from typing import Any, Callable, Mapping, NamedTuple

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from matplotlib.ticker import MaxNLocator

from jaxtrail import io
from jaxtrail.sample_pairs import SAMPLES_PER_CATEGORY

__all__ = [
    "FIGURES",
    "FigureSpec",
    "plot_confidence",
    "plot_drive_course",
    "plot_drive_tradeoff",
    "plot_latency",
    "plot_limited_view",
    "plot_robustness",
    "plot_samples",
    "plot_sweep",
    "plot_threshold_choice",
    "plot_threshold_surface",
    "write_drive_figures",
    "write_figures",
]

_INPUT_STYLE = {"decision": "-", "feature": "--", None: ":"}
_HEAD_COLOUR = {"svm": "tab:blue", "softmax": "tab:orange", "dnn": "tab:green"}
_SINGLE_COLOUR = {"ground": "tab:gray", "aerial": "tab:brown"}


def _save(figure: Figure, path: str, dpi: int = 100) -> str:
    """Renders ``figure`` to a PNG at ``path`` atomically (tight box: no label is cut off)."""
    FigureCanvasAgg(figure)
    return io.write_with(path, lambda handle: figure.savefig(handle, format="png", dpi=dpi,
                                                                 bbox_inches="tight", pad_inches=0.15))


def _colour(method: Mapping[str, Any]) -> str:
    if method["kind"] == "single":
        return _SINGLE_COLOUR.get(method["name"], "black")
    return _HEAD_COLOUR.get(method["name"].split("_")[0], "tab:purple")


def _percent(values) -> np.ndarray:
    return 100.0 * np.asarray([np.nan if v is None else v for v in values], np.float64)


def plot_limited_view(results: Mapping[str, Any], path: str, which: str = "fig5") -> str:
    """Accuracy against the number of limited-view locations added, one line per method.

    Args:
      results: a ``build_results`` dict (uses ``limited_view``).
      path: the PNG to write.
      which: ``"fig5"`` (single robots + decision fusion) or ``"fig6"`` (every head,
        decision against feature).

    Returns:
      ``path``.
    """
    lv = results["limited_view"]
    names = lv["figures"][which]
    methods = [m for m in lv["methods"] if m["name"] in names]
    if which == "fig6":  # the single robots as reference lines in Fig. 6 too
        methods = [m for m in lv["methods"] if m["kind"] == "single"] + methods
    x = np.asarray(lv["locations"])
    figure = Figure(figsize=(7.5, 4.8))
    ax = figure.add_subplot()
    for m in methods:
        mean = _percent(m["mean"])
        ax.plot(x, mean, _INPUT_STYLE[m["input"]], color=_colour(m), marker="o", markersize=3, label=m["label"])
        if m["std"] is not None:
            std = _percent(m["std"])
            ax.fill_between(x, mean - std, mean + std, color=_colour(m), alpha=0.15, linewidth=0)
        if m["paper_start"] is not None:
            ax.plot([x[0], x[-1]], [100 * m["paper_start"], 100 * m["paper_end"]], linestyle="none",
                    marker="*", markersize=11, color=_colour(m), markeredgecolor="black",
                    label=f"{m['label']}: paper, 0 and {m['paper_locations']} locations")
    title = ("Fig. 5 in kind: accuracy as limited-view locations are added" if which == "fig5"
             else "Fig. 6 in kind: decision vs feature fusion with limited-view locations")
    ax.set_title(title)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("limited-view test locations added to the basic test set")
    ax.set_ylabel("accuracy (%), fusion at threshold 1 (every pair fused)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return _save(figure, path)


def plot_threshold_surface(results: Mapping[str, Any], path: str) -> str:
    """Heat map of accuracy over thresholds x locations, with a line family beside it."""
    ts = results["threshold_surface"]
    thresholds = np.asarray(ts["thresholds"], np.float64)
    accuracy = _percent(np.asarray(ts["accuracy_mean"], dtype=object).ravel()).reshape(len(thresholds), -1)
    locations = np.asarray(ts["locations"])
    figure = Figure(figsize=(11, 4.6))
    heat, lines = figure.add_subplot(1, 2, 1), figure.add_subplot(1, 2, 2)
    step_t = (thresholds[-1] - thresholds[0]) / max(len(thresholds) - 1, 1)
    image = heat.imshow(accuracy, origin="lower", aspect="auto", cmap="viridis",
                        extent=(locations[0] - 0.5, locations[-1] + 0.5,
                                thresholds[0] - step_t / 2, thresholds[-1] + step_t / 2))
    colourbar = figure.colorbar(image, ax=heat)
    colourbar.set_label("accuracy (%)")
    heat.xaxis.set_major_locator(MaxNLocator(integer=True))
    heat.set_xlabel("limited-view test locations added")
    heat.set_ylabel("threshold t (fuse where psi < t)")
    heat.set_title(f"{ts['label']}: accuracy (%)")
    picks = sorted({int(locations[0]), int(locations[len(locations) // 2]), int(locations[-1])})
    for k in picks:
        lines.plot(thresholds, accuracy[:, k], marker=".", label=f"basic + {k} locations")
    lines.set_xlabel("threshold t")
    lines.set_ylabel("accuracy (%)")
    lines.set_title("the same, one line per subset")
    lines.grid(alpha=0.3)
    lines.legend(fontsize=8)
    figure.suptitle("Fig. 7 in kind: accuracy over thresholds and limited-view locations")
    figure.tight_layout()
    return _save(figure, path)


def plot_threshold_choice(results: Mapping[str, Any], path: str) -> str:
    """DL-Cooper's eq. 7 curve f(t) on the split it is chosen on, the chosen and the paper's t."""
    c = results["threshold_choice"]
    t = np.asarray(c["thresholds"], np.float64)
    figure = Figure(figsize=(7.5, 4.6))
    ax = figure.add_subplot()
    curves = [("f_exact", "f(t), eq. 7 as written (finite values)", "tab:blue"),
              ("f", f"f(t), counts + {c.get('smoothing', 0.0)} (the choice)", "tab:orange")]
    series = [(np.asarray([np.nan if v is None else v for v in c[key]], np.float64), label, colour)
              for key, label, colour in curves if key in c]
    # One scale for the axes: logarithmic where any curve has a positive value (each curve
    # then drawn at its positive values), else linear.
    log = any((np.isfinite(f) & (f > 0)).any() for f, _, _ in series)
    if log:
        ax.set_yscale("log")
    for f, label, colour in series:
        keep = np.isfinite(f) & ((f > 0) if log else True)
        if not keep.any():
            label += " (no value to draw on this scale)"
        ax.plot(t[keep], f[keep], marker=".", color=colour, label=label)
    ax.axvline(c["chosen"], color="tab:red", label=f"chosen t = {c['chosen']:.2f}")
    ax.axvline(c["paper_threshold"], color="black", linestyle="--",
               label=f"DL-Cooper's t = {c['paper_threshold']:.2f} (paper)")
    low, high = c["paper_recommended"]
    ax.axvspan(low, high, color="tab:green", alpha=0.12, label="SF-Cooper's recommended range (paper)")
    ax.set_title("DL-Cooper eq. 7: f(t) = (1-CL)WL / (CL(1-WL)) and the threshold it picks")
    ax.set_xlabel("threshold t (fuse where psi < t)")
    ax.set_ylabel("f(t)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    figure.tight_layout()
    return _save(figure, path)


def plot_confidence(results: Mapping[str, Any], path: str) -> str:
    """DL-Cooper Fig. 5b in kind: the ground robot's confidence psi for right and wrong decisions
    (histograms) and the curves CL(t), WL(t) eq. 7 reads from them, on the split eq. 7 uses."""
    c = results["confidence"]
    s = c["splits"][c["eq7_split"]]
    bins = np.asarray(c["bins"], np.float64)
    centres, width = 0.5 * (bins[1:] + bins[:-1]), np.diff(bins)
    figure = Figure(figsize=(11, 4.2))
    hist, curves = figure.add_subplot(1, 2, 1), figure.add_subplot(1, 2, 2)
    for name, colour in (("right", "tab:green"), ("wrong", "tab:red")):
        counts = np.asarray(s[f"hist_{name}"], np.float64)
        share = counts / max(counts.sum(), 1.0)
        hist.bar(centres, share, width=width, alpha=0.5, color=colour, label=f"{name} decisions ({int(counts.sum())})")
    hist.set_xlabel("ground confidence psi = max P")
    hist.set_ylabel("share of decisions")
    hist.set_title(f"psi on the {c['eq7_split']} split")
    hist.legend(fontsize=8)
    t = np.asarray(c["thresholds"], np.float64)
    for key, label, colour in (("CL", "CL(t): right decisions fused", "tab:green"),
                               ("WL", "WL(t): wrong decisions fused", "tab:red")):
        if s[key] is not None:
            curves.plot(t, _percent(s[key]), color=colour, label=label)
    chosen = results.get("threshold_choice", {}).get("chosen")
    if chosen is not None:
        curves.axvline(chosen, color="black", linestyle="--", label=f"eq. 7's t = {chosen:.2f}")
    curves.set_xlabel("threshold t (fuse where psi < t)")
    curves.set_ylabel("fused (%)")
    curves.set_title("CL(t) and WL(t)")
    curves.grid(alpha=0.3)
    curves.legend(fontsize=8)
    figure.suptitle("DL-Cooper Fig. 5b in kind: the ground robot's confidence, right and wrong")
    figure.tight_layout()
    return _save(figure, path)


def plot_latency(results: Mapping[str, Any], path: str) -> str:
    """Latency per decision over a run, one line per run (SF-Cooper Fig. 12).

    Raises:
      ValueError: the results hold no latency measurement.
    """
    lat = results["latency"]
    if not lat["available"] or not lat["series"]:
        raise ValueError("results: no latency runs to plot (the latency JSON was absent)")
    figure = Figure(figsize=(8, 4.6))
    ax = figure.add_subplot()
    for s in lat["series"]:
        values = 1000.0 * np.asarray(s["latency_s"], np.float64)
        ax.plot(np.arange(1, values.size + 1), values, "-" if s["gated"] else "--", linewidth=1,
                color="tab:green" if s["input"] == "feature" else "tab:blue", alpha=0.9 if s["gated"] else 0.6,
                label=s["label"])
    ax.set_title("Fig. 12 in kind: latency per decision over a run")
    ax.set_xlabel("decision (one per metre of trail in the papers)")
    ax.set_ylabel("latency (ms)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    figure.tight_layout()
    return _save(figure, path)


def plot_samples(results: Mapping[str, Any], images: Mapping[str, np.ndarray], path: str) -> str:
    """A mosaic of sample pairs, one row per category, with true and predicted labels.

    Args:
      results: a ``build_results`` dict (uses ``samples``).
      images: ``{"ground", "aerial": UInt8[Array, "n H W 3"], "alpha_deg": [n]}`` for
        ``results["samples"]["rows"]`` in order (``jaxtrail.report.load_sample_images``).
      path: the PNG to write.

    Raises:
      ValueError: the images do not match the sample rows.
    """
    from jaxtrail.world import preview

    s = results["samples"]
    rows = s["rows"]
    if not rows or images["ground"].shape[0] != len(rows) or images["aerial"].shape[0] != len(rows):
        raise ValueError(f"samples: {len(rows)} rows but {images['ground'].shape[0]} ground / "
                         f"{images['aerial'].shape[0]} aerial images")
    short = s["combo"]
    bands, centres, names, top = [], [], [], 0
    for category in s["categories"]:
        picked = [i for i, r in enumerate(rows) if r["category"] == category["key"]]
        if not picked:
            continue
        band = preview.mosaic(
            images["ground"][picked], images["aerial"][picked],
            np.asarray([rows[i]["label"] for i in picked]), images["alpha_deg"][picked],
            np.asarray([rows[i]["limited_view"] for i in picked]), columns=SAMPLES_PER_CATEGORY, cell=160,
            predicted={
                "ground": np.asarray([rows[i]["ground_pred"] for i in picked]),
                "aerial": np.asarray([rows[i]["aerial_pred"] for i in picked]),
                short: np.asarray([rows[i]["fused_pred"] for i in picked]),
            },
        )
        bands.append(band)
        centres.append(top + band.shape[0] / 2)
        names.append(textwrap.fill(category["title"], 22) + f"\n({category['count']} test pairs)")
        top += band.shape[0]
    canvas = np.concatenate(bands, axis=0)
    height, width = canvas.shape[:2]
    figure = Figure(figsize=(width / 100, height / 100))
    ax = figure.add_subplot()
    ax.imshow(canvas, interpolation="nearest")
    ax.set_yticks(centres)
    ax.set_yticklabels(names, fontsize=8)
    ax.set_xticks([])
    ax.set_xlabel("each tile: ground image (top), aerial image (bottom), true label, then predictions")
    ax.set_ylabel("category")
    ax.set_title(f"Sample pairs: true labels and predictions ({s['label']}, seed {s['seed']})")
    ax.legend(handles=[Patch(color=(0, 120 / 255, 0), label="prediction right"),
                       Patch(color=(200 / 255, 0, 0), label="prediction wrong / limited-view pair")],
              loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)
    # Drawn at 1.25x the mosaic's pixels so the captions stay sharp.
    return _save(figure, path, dpi=125)


class FigureSpec(NamedTuple):
    """One figure: its file name, title and caption (for the report), and how to draw it."""

    filename: str
    title: str
    caption: str
    draw: Callable[..., str]
    needs: str | None = None  # "latency" or "images": drawn only when that input exists


FIGURES: dict[str, FigureSpec] = {
    "fig5": FigureSpec(
        "fig5_limited_view.png", "Fig. 5 in kind: accuracy as limited-view locations are added",
        "Single robots and decision fusion; bands are ± one std over seeds, stars the paper's end points.",
        lambda r, i, p: plot_limited_view(r, p, "fig5")),
    "fig6": FigureSpec(
        "fig6_decision_vs_feature.png", "Fig. 6 in kind: decision vs feature fusion",
        "Solid lines decision fusion, dashed feature fusion; stars the paper's end points.",
        lambda r, i, p: plot_limited_view(r, p, "fig6")),
    "fig7": FigureSpec(
        "fig7_threshold_surface.png", "Fig. 7 in kind: accuracy over thresholds and locations",
        "Mean over seeds of the gated system's accuracy.", lambda r, i, p: plot_threshold_surface(r, p)),
    "fig5b": FigureSpec(
        "fig5b_confidence.png", "DL-Cooper Fig. 5b in kind: the ground robot's confidence, right and wrong",
        "Left: psi of right and wrong ground decisions; right: the shares eq. 7 reads, CL(t) and WL(t).",
        lambda r, i, p: plot_confidence(r, p)),
    "threshold": FigureSpec(
        "eq7_threshold_choice.png", "DL-Cooper's eq. 7 curve and the chosen threshold",
        "Infinite values of f(t) are left out.", lambda r, i, p: plot_threshold_choice(r, p)),
    "latency": FigureSpec(
        "fig12_latency.png", "Fig. 12 in kind: latency per decision over a run",
        "Solid lines with the gate, dashed without.", lambda r, i, p: plot_latency(r, p), needs="latency"),
    "samples": FigureSpec(
        "samples_mosaic.png", "Sample pairs with true and predicted labels",
        "Green: right, red: wrong; limited-view pairs are captioned in red.",
        lambda r, i, p: plot_samples(r, i, p), needs="images"),
}


def plot_sweep(summary: Mapping[str, Any], path: str) -> str:
    """Best-threshold accuracy of a sweep over its grid (mean over seeds), as a heat map.

    ``summary`` is a sweep's ``summary.json`` (:mod:`jaxtrail.stages.sweep`): ``names``
    (one or two swept hyperparameters; more are shown as a list of points), ``points``
    (one dict per grid point with the values, ``best_accuracy_mean``).
    """
    names, points = list(summary["names"]), summary["points"]
    accuracy = np.asarray([p["best_accuracy_mean"] for p in points], float) * 100.0
    figure = Figure(figsize=(6.4, 4.6))
    ax = figure.add_subplot()
    if len(names) == 2:
        rows = sorted({p[names[0]] for p in points})
        cols = sorted({p[names[1]] for p in points})
        grid = np.full((len(rows), len(cols)), np.nan)
        for p, a in zip(points, accuracy):
            grid[rows.index(p[names[0]]), cols.index(p[names[1]])] = a
        image = ax.imshow(grid, cmap="viridis", aspect="auto", origin="lower")
        ax.set_xticks(range(len(cols)), [f"{c:g}" for c in cols])
        ax.set_yticks(range(len(rows)), [f"{r:g}" for r in rows])
        ax.set_xlabel(names[1])
        ax.set_ylabel(names[0])
        for i in range(len(rows)):
            for j in range(len(cols)):
                if np.isfinite(grid[i, j]):
                    ax.text(j, i, f"{grid[i, j]:.1f}", ha="center", va="center", color="white", fontsize=8)
    else:
        labels = [", ".join(f"{n}={p[n]:g}" for n in names) or "defaults" for p in points]
        image = ax.imshow(accuracy[None, :], cmap="viridis", aspect="auto")
        ax.set_xticks(range(len(labels)), labels, rotation=45, ha="right")
        ax.set_yticks([])
        for j, a in enumerate(accuracy):
            ax.text(j, 0, f"{a:.1f}", ha="center", va="center", color="white", fontsize=8)
    figure.colorbar(image, ax=ax, label="accuracy at the best threshold (%)")
    per_point = "one fit (deterministic)" if summary.get("deterministic") else f"{summary['seeds']} seed(s)"
    ax.set_title(f"{summary['head']} on {summary['input']} inputs: {per_point} per point, "
                 "basic test set", fontsize=9)
    return _save(figure, path)


def plot_robustness(summary: Mapping[str, Any], path: str) -> str:
    """Accuracy of ground, aerial and the gated system over a two-knob grid (heat maps), or
    against one knob (lines); ``summary`` is :func:`jaxtrail.stages.robustness.run_robustness`'s."""
    names, rows = list(summary["knobs"]), summary["rows"]
    systems = (("ground", "ground alone"), ("aerial", "aerial alone"), ("gated", "gated fusion"))
    if len(names) == 2:
        a = sorted({r[names[0]] for r in rows})
        b = sorted({r[names[1]] for r in rows})
        figure = Figure(figsize=(12.0, 3.8), layout="constrained")
        for i, (key, title) in enumerate(systems):
            ax = figure.add_subplot(1, 3, i + 1)
            grid = np.full((len(a), len(b)), np.nan)
            for r in rows:
                grid[a.index(r[names[0]]), b.index(r[names[1]])] = r[key] * 100
            image = ax.imshow(grid, vmin=33, vmax=100, cmap="viridis", origin="lower", aspect="auto")
            ax.set_xticks(range(len(b)), [f"{v:g}" for v in b])
            ax.set_yticks(range(len(a)), [f"{v:g}" for v in a])
            ax.set_xlabel(names[1])
            if i == 0:
                ax.set_ylabel(names[0])
            ax.set_title(title, fontsize=9)
            for y in range(len(a)):
                for x in range(len(b)):
                    ax.text(x, y, f"{grid[y, x]:.0f}", ha="center", va="center", color="white", fontsize=8)
        figure.colorbar(image, ax=figure.axes, label="accuracy (%)")
    else:
        figure = Figure(figsize=(6.4, 4.2))
        ax = figure.add_subplot()
        x = [r[names[0]] if not isinstance(r[names[0]], list) else r[names[0]][1] for r in rows]
        for key, title in systems:
            ax.plot(x, [r[key] * 100 for r in rows], marker="o", label=title)
        ax.set_xlabel(names[0])
        ax.set_ylabel("accuracy (%)")
        ax.legend()
    return _save(figure, path)


_POLICY_COLOUR = {"ground": "tab:gray", "aerial": "tab:brown", "always": "tab:red", "gated": "tab:blue",
                  "grid": "tab:purple"}


def plot_drive_course(drive: Mapping[str, Any], arrays: Mapping[str, np.ndarray], course: str, path: str,
                      rows: list[int] | None = None) -> str:
    """Top-down: the course's centreline and trail, and every drawn policy row's
    trajectories (all episodes), interventions marked with crosses and disturbances (where
    ``arrays`` has ``<course>__disturbed``) with triangles.

    ``drive`` is the drive stage's ``drive.json`` payload, ``arrays`` its ``trajectories.npz``.
    """
    entry = drive["courses"][course]
    vertices = np.asarray(arrays[f"{course}__vertices"])
    position = np.asarray(arrays[f"{course}__position"])  # [R, E, T, 2]
    active = np.asarray(arrays[f"{course}__active"], bool)
    intervened = np.asarray(arrays[f"{course}__intervened"], bool)
    rows = list(range(len(entry["rows"]))) if rows is None else rows
    span = np.ptp(vertices, axis=0)
    straight = span[1] < 0.15 * span[0]
    height = 3.2 if straight else max(3.0, min(8.0, 10.0 * (span[1] + 20) / (span[0] + 20)))
    figure = Figure(figsize=(10.0, height), layout="constrained")
    ax = figure.add_subplot()
    width = float(drive["config"]["width_m"])
    tangent = np.gradient(vertices, axis=0)
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], 1) / np.maximum(np.linalg.norm(tangent, axis=1), 1e-9)[:, None]
    for side in (-1, 1):
        edge = vertices + side * (width / 2) * normal
        ax.plot(edge[:, 0], edge[:, 1], color="sienna", lw=0.8, label=f"trail edge ({width:g} m wide)" if side < 0 else None)
    ax.plot(vertices[:, 0], vertices[:, 1], color="sienna", lw=0.5, ls=":")
    handles = {}
    for r in rows:
        meta = entry["rows"][r]
        colour = _POLICY_COLOUR.get(meta["policy"], "black")
        for e in range(position.shape[1]):
            keep = active[r, e]
            line, = ax.plot(position[r, e, keep, 0], position[r, e, keep, 1], color=colour, lw=0.7, alpha=0.6)
            hits = keep & intervened[r, e]
            ax.plot(position[r, e, hits, 0], position[r, e, hits, 1], "x", color=colour, ms=5)
            if f"{course}__disturbed" in arrays:
                turned = keep & np.asarray(arrays[f"{course}__disturbed"], bool)[r, e]
                ax.plot(position[r, e, turned, 0], position[r, e, turned, 1], "^", color=colour, ms=4, mfc="none")
            handles.setdefault(meta["label"], line)
    if straight:
        ax.set_ylim(vertices[:, 1].min() - 4 * width, vertices[:, 1].max() + 4 * width)
    else:
        ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    edge_handles, edge_labels = ax.get_legend_handles_labels()
    ax.legend(edge_handles + list(handles.values()), edge_labels + list(handles), fontsize=7, loc="best", ncol=2)
    ax.set_title(f"{course}: trajectories of {len(rows)} policies x {position.shape[1]} episode(s); "
                 "x: interventions" + ("; triangles: disturbances" if f"{course}__disturbed" in arrays else ""),
                 fontsize=9)
    return _save(figure, path)


def plot_drive_tradeoff(drive: Mapping[str, Any], path: str) -> str:
    """Interventions per 100 m against mean latency per decision, for the grid combos'
    rows over thresholds (ground alone at one end, always fused at the other), per course
    and latency profile; mean over episodes with their std as error bars."""
    grid = set(drive["config"]["grid_combos"])
    figure = Figure(figsize=(7.2, 4.6), layout="constrained")
    ax = figure.add_subplot()
    markers = "osd^v<>"
    for c, (course, entry) in enumerate(drive["courses"].items()):
        groups: dict = {}
        for row in entry["rows"]:
            combo = row["combo"]
            if row["policy"] == "ground":
                targets = [(name, row["latency"]) for name in grid]
            elif combo in grid and row["policy"] in ("gated", "grid", "always"):
                targets = [(combo, row["latency"])]
            else:
                continue
            for target in targets:
                groups.setdefault(target, []).append(row)
        for (combo, profile), rows in sorted(groups.items()):
            rows = sorted(rows, key=lambda r: r["threshold"] if r["policy"] != "always" else 2.0)
            x = [r["mean_latency_s"]["mean"] for r in rows]
            y = [r["interventions_per_100m"]["mean"] for r in rows]
            yerr = [r["interventions_per_100m"]["std"] for r in rows]
            ax.errorbar(x, y, yerr=yerr, marker=markers[c % len(markers)], capsize=3,
                        ls="-" if profile == "papers" else "--", label=f"{course}, {combo}, {profile} latencies")
            for r, xi, yi in zip(rows, x, y):
                tag = "ground" if r["policy"] == "ground" else "always" if r["policy"] == "always" else f"{r['threshold']:.2f}"
                ax.annotate(tag, (xi, yi), textcoords="offset points", xytext=(4, 4), fontsize=7)
    ax.set_xlabel("mean latency per decision (s)")
    ax.set_ylabel("interventions per 100 m")
    ax.legend(fontsize=7)
    ax.set_title("The gate in the loop: thresholds from ground alone to always fused", fontsize=9)
    return _save(figure, path)


def write_drive_figures(drive: Mapping[str, Any], arrays: Mapping[str, np.ndarray], out_dir: str) -> dict:
    """The drive stage's figures: ``trajectories_<course>.png`` (the main rows: ground,
    aerial, and the first combo always fused and gated) and ``drive_tradeoff.png``."""
    written = {}
    for course, entry in drive["courses"].items():
        meta = entry["rows"]
        main = drive["latencies"]["main"]["profile"]
        first = next((r["combo"] for r in meta if r["combo"]), None)
        rows = [i for i, r in enumerate(meta) if r["latency"] == main and r["policy"] != "grid"
                and (r["combo"] in (None, first))]
        written[f"trajectories_{course}"] = plot_drive_course(
            drive, arrays, course, os.path.join(out_dir, f"trajectories_{course}.png"), rows)
    written["drive_tradeoff"] = plot_drive_tradeoff(drive, os.path.join(out_dir, "drive_tradeoff.png"))
    return written


def write_figures(results: Mapping[str, Any], images: Mapping[str, np.ndarray] | None, out_dir: str) -> dict:
    """Draws every figure the results (and images) allow.

    Args:
      results: a ``build_results`` dict.
      images: the mosaic's images (``jaxtrail.report.load_sample_images``) or None
        (no mosaic).
      out_dir: folder for the PNGs.

    Returns:
      ``{figure key: path}`` of the PNGs written, in :data:`FIGURES` order; the latency
      figure is left out without a latency measurement, the mosaic without images.
    """
    written = {}
    for key, spec in FIGURES.items():
        if spec.needs == "latency" and not results["latency"]["available"]:
            continue
        if spec.needs == "images" and (images is None or not results["samples"]["rows"]):
            continue
        written[key] = spec.draw(results, images, os.path.join(out_dir, spec.filename))
    return written
