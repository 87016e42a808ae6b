"""The sweep stage: a grid x seeds of one head on a finished run's features.

Run by ``jaxtrail sweep`` (:mod:`jaxtrail.cli.sweep`). Reads ``FEATURES_DIR/fusion.npz``
(the split the heads train on; ``train.npz`` when absent) and ``test.npz``
(docs/CONTRACTS.md), runs :func:`jaxtrail.sweep.sweep` and writes, atomically, into
``out_dir``:

* ``sweep.csv``: one row per member x threshold x limited-view subset
  (:meth:`jaxtrail.sweep.SweepResult.rows`);
* ``summary.json``: per grid point the best-threshold accuracy (mean and std over
  seeds, on the basic test set; std null for one fit), that threshold, each member's
  convergence, and the call's seconds; ``seeds`` the seeds per grid point fitted,
  ``seeds_requested`` those asked for and ``deterministic`` whether the head's fit ignores
  the seed (the SVM: one fit per grid point, ``seeds`` 1);
* ``sweep.png``: the best-threshold accuracy over the grid (:func:`jaxtrail.figures.plot_sweep`);
* ``SWEEP.md``: a short summary;
* ``tb/``: the grid as TensorBoard's HParams table (:func:`jaxtrail.tracking.write_table`): one
  run per member, its swept values and seed, its best-threshold accuracy on the basic test set,
  that threshold and whether it converged (``tensorboard --logdir SWEEP_DIR/tb``).
"""

from __future__ import annotations

import csv
import io as _stdio
import logging
import os

import jax
import numpy as np

from jaxtrail import contracts, fusion, io, surface, sweep, tracking
from jaxtrail.configs import FusionConfig

_log = logging.getLogger(__name__)
OUTPUT_FILES = ("sweep.csv", "summary.json", "sweep.png", "SWEEP.md", tracking.EVENTS_DIR)


def summarize(result: sweep.SweepResult, input_kind: str, train_split: str) -> dict:
    """The ``summary.json`` dict of a sweep."""
    group = result.members
    accuracy = np.asarray(result.surface.accuracy)[:, :, 0]  # [K, T], basic test set
    best_index = accuracy.argmax(axis=1)
    best = accuracy.max(axis=1)
    n_points = group.size // int(group.seed.max() + 1)
    seeds = group.size // n_points
    points = []
    for p in range(n_points):
        rows = slice(p * seeds, (p + 1) * seeds)
        points.append({
            **{n: float(group.values[n][p * seeds]) for n in group.names},
            "best_accuracy_mean": float(best[rows].mean()),
            "best_accuracy_std": float(best[rows].std()) if seeds > 1 else None,
            "best_threshold": [float(result.thresholds[i]) for i in best_index[rows]],
            "accuracy_at_1_mean": float(accuracy[rows, -1].mean()) if result.thresholds[-1] >= 1 else None,
            "steps": [int(s) for s in np.asarray(result.convergence.steps)[rows]],
            "residual": [float(r) for r in np.asarray(result.convergence.residual)[rows]],
            "converged": [bool(c) for c in np.asarray(result.convergence.converged)[rows]],
        })
    return {"head": result.head, "input": input_kind, "train_split": train_split, "names": list(group.names),
            "seeds": seeds, "seeds_requested": int(group.seeds_requested), "deterministic": bool(group.deterministic),
            "members": group.size, "points": points, "not_converged": result.not_converged(),
            "ground_accuracy": float(np.asarray(result.surface.ground_accuracy)[0]),
            "seconds": result.seconds, "compile_seconds": result.compile_seconds}


def render(summary: dict) -> str:
    """``SWEEP.md``: the grid's table and what did not converge."""
    names = summary["names"]
    if summary.get("deterministic"):
        per_point = (f"one fit each: the {summary['head']} fit is deterministic, it ignores the seed, so the "
                     f"{summary.get('seeds_requested', 1)} seed(s) asked for would be one fit")
    else:
        per_point = f"{summary['seeds']} seed(s)"
    lines = [f"# Sweep: {summary['head']} on {summary['input']} inputs",
             "",
             f"{summary['members']} members ({len(summary['points'])} grid point(s) x {per_point}), "
             f"trained on the {summary['train_split']} split, scored on the basic test set; fitted, predicted "
             f"and surfaced in one compiled call of {summary['seconds']:.2f} s (compile "
             f"{summary['compile_seconds']:.1f} s). The ground robot alone: {summary['ground_accuracy'] * 100:.1f}%.",
             "",
             "| " + " | ".join(names + ["best-threshold accuracy (%)", "best threshold", "converged"]) + " |",
             "|" + "---|" * (len(names) + 3)]
    for p in summary["points"]:
        thresholds = sorted(set(p["best_threshold"]))
        lines.append("| " + " | ".join([f"{p[n]:g}" for n in names] + [
            f"{p['best_accuracy_mean'] * 100:.2f}" + ("" if p.get("best_accuracy_std") is None
                                                      else f" +- {p['best_accuracy_std'] * 100:.2f}"),
            ", ".join(f"{t:.2f}" for t in thresholds),
            f"{sum(p['converged'])}/{len(p['converged'])}"]) + " |")
    best = max(summary["points"], key=lambda p: p["best_accuracy_mean"])
    point = ", ".join(f"{n} = {best[n]:g}" for n in names) or "the defaults"
    lines += ["", f"Highest mean best-threshold accuracy: {best['best_accuracy_mean'] * 100:.2f}% at {point}. "
              "The best threshold is picked on the test split itself, so these accuracies are an optimistic "
              "ceiling for comparing grid points, not a held-out estimate (a run's own threshold is chosen "
              "on the fusion split: docs/METHOD.md, threshold choice)."]
    if summary["not_converged"]:
        lines.append(f"{len(summary['not_converged'])} member(s) did not converge "
                     f"(members {summary['not_converged'][:20]}); their numbers are those of an unfinished fit.")
    else:
        lines.append("Every member's solver converged.")
    return "\n".join(lines) + "\n"


def write_table(result: sweep.SweepResult, log_dir: str) -> str:
    """The sweep's members as TensorBoard's HParams table (module docstring)."""
    best = result.best(0)
    thresholds = np.asarray(result.thresholds)[np.asarray(result.surface.accuracy)[:, :, 0].argmax(axis=1)]
    converged = np.asarray(result.convergence.converged)
    names = list(result.members.names)
    rows = [{**{n: float(result.members.values[n][i]) for n in names}, "seed": int(result.members.seed[i]),
             "best_accuracy": float(best[i]), "best_threshold": float(thresholds[i]),
             "converged": float(converged[i])} for i in range(result.members.size)]
    return tracking.write_table(log_dir, rows, params=[*names, "seed"],
                                metrics=["best_accuracy", "best_threshold", "converged"])


def run_sweep(features_dir: str, out_dir: str, *, head: str, input_kind: str, grid: dict, seeds: int = 5,
              seed: int = 0, fusion_cfg: FusionConfig = FusionConfig(), thresholds=None, log=_log.info) -> dict:
    """Runs the sweep on ``features_dir`` and writes :data:`OUTPUT_FILES` into ``out_dir``, as a
    unit (:func:`jaxtrail.io.output_unit`: a failed or killed sweep leaves the previous sweep's
    files, never a mix); ``out_dir`` must be new, empty or a previous sweep's (checked first)."""
    from jaxtrail import figures

    if head not in fusion.HEADS:
        raise ValueError(f"--head: {head!r} is not one of {sorted(fusion.HEADS)}")
    io.check_output_folder(out_dir, OUTPUT_FILES, "sweep --out")  # check first: nothing fitted for a bad folder
    train_split, train = contracts.read_fit_split(features_dir)
    test = contracts.read_features(features_dir, "test")
    limited, n_locations = surface.limited_location_index(test["location"], test["limited_view"])
    result = sweep.sweep(fusion_cfg.section(head).head(), jax.random.key(seed),
                         fusion.select_inputs(train, input_kind, f"{train_split} split"), train["label"],
                         fusion.select_inputs(test, input_kind, "test split"), test["label"],
                         ground_probs=test["ground_probs"], grid=grid, seeds=seeds, thresholds=thresholds,
                         limited_location=limited, n_locations=n_locations)
    summary = summarize(result, input_kind, train_split)
    rows = result.rows()
    text = _stdio.StringIO()
    writer = csv.DictWriter(text, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    with io.output_unit(out_dir, OUTPUT_FILES, "sweep --out") as scratch:  # the four files as a unit
        io.write_bytes(os.path.join(scratch, "sweep.csv"), text.getvalue().encode())
        io.write_json(os.path.join(scratch, "summary.json"), summary)
        figures.plot_sweep(summary, os.path.join(scratch, "sweep.png"))
        io.write_bytes(os.path.join(scratch, "SWEEP.md"), render(summary).encode())
        write_table(result, os.path.join(scratch, tracking.EVENTS_DIR))
    log(f"sweep: {summary['members']} {head} members on {input_kind} inputs in {result.seconds:.2f} s "
        f"(compile {result.compile_seconds:.1f} s); wrote {out_dir}/{', '.join(OUTPUT_FILES)}")
    return summary


__all__ = ["OUTPUT_FILES", "render", "run_sweep", "summarize", "write_table"]
