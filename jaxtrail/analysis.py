"""The analysis kernels: the threshold grid, eq. 7's choice, Theorem 1's condition, Theorem 2's table.

The small functions the analyze stage (:mod:`jaxtrail.stages.analyze`, which reads a fusion
stage's predictions and writes the surface and theorem files) and the threshold stage build
on: :func:`threshold_grid` (the run's thresholds), :func:`choose_threshold` (DL-Cooper eq. 7
on a split, :func:`jaxtrail.theory.eq7_choice`), :func:`theorem1_condition` (Theorem 1's
condition against the measured gain, row by row) and :func:`theorem2_table` (Theorem 2 beside
the reuse decomposition; docs/METHOD.md, Theorem 2). Each takes arrays or numbers and returns
JSON-ready values; none reads a file.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from jaxtrail import theory

__all__ = [
    "DEFAULT_THRESHOLDS",
    "THEOREM1_THRESHOLDS",
    "choose_threshold",
    "theorem1_condition",
    "theorem2_table",
    "threshold_grid",
]


def threshold_grid(steps: int = 101) -> np.ndarray:
    """``steps`` evenly spaced thresholds from 0 to 1, rounded to 6 decimals (101: a step of 0.01)."""
    if int(steps) != steps or steps < 2:
        raise ValueError(f"threshold steps: must be an integer >= 2, got {steps!r}")
    return np.round(np.linspace(0.0, 1.0, int(steps)), 6)


#: The run's threshold grid: 0, 0.01, ..., 1.
DEFAULT_THRESHOLDS = threshold_grid(101)


def choose_threshold(split: Mapping[str, np.ndarray], split_name: str, thresholds=None, *,
                     smoothing: float = theory.EQ7_SMOOTHING, min_count: int = theory.EQ7_MIN_COUNT) -> dict:
    """The run's gate threshold: :func:`jaxtrail.theory.eq7_choice` on every pair of a split.

    Args:
      split: arrays with ``ground_probs`` ``[n, 3]``, ``ground_confidence`` ``[n]``, ``label`` ``[n]``.
      split_name: recorded as ``"split"`` in the result.
      thresholds: candidate thresholds (``None``: :data:`DEFAULT_THRESHOLDS`).
      smoothing: eq. 7's smoothing (docs/METHOD.md, threshold choice).
      min_count: the least count of each of eq. 7's four counts at a candidate threshold
        (docs/METHOD.md, threshold choice; 0 or 1: the interior rule alone).

    Returns:
      The JSON-ready choice (``threshold.json``).
    """
    thresholds = DEFAULT_THRESHOLDS if thresholds is None else np.asarray(thresholds, np.float64)
    correct = first_argmax(np.asarray(split["ground_probs"])) == np.asarray(split["label"])
    choice = theory.eq7_choice(split["ground_confidence"], correct, thresholds, smoothing=smoothing,
                               min_count=min_count)
    choice["split"] = split_name
    return choice


#: Thresholds of the Theorem 1 table beside the run's threshold and 1, by default (the nearest
#: value of the surface's grid is used): at the eq. 7 threshold and at 1 the gate sends (nearly)
#: every wrong ground decision, p_w = 0, and the theorem's condition holds trivially.
THEOREM1_THRESHOLDS = (0.75, 0.85)


def theorem1_condition(theorem1_rows: Sequence[Mapping[str, Any]], chosen: float,
                       extra: Sequence[float] = THEOREM1_THRESHOLDS) -> dict:
    """Theorem 1's condition ``p_w <= p_max`` against the measured ``H >= G``, row by row.

    One row per Theorem 1 row (combo x subset) and threshold: the run's threshold
    (``"chosen"``), each of ``extra`` at the nearest value of the row's thresholds
    (``"extra"``; skipped where that is the chosen threshold or 1) and 1 (``"one"``).
    A row is *trivial* where ``p_w = 0``: the gate sends every wrong ground decision, so
    ``p_w <= p_max`` holds whatever the heads do and the condition predicts ``H >= G``
    without testing anything. The condition is counted right or wrong only in the
    other rows (docs/METHOD.md, Theorem 1).

    Args:
      theorem1_rows: ``theorems.json``'s ``theorem1`` rows (lists over ``threshold``).
      chosen: the run's threshold (a value of the rows' thresholds).
      extra: further thresholds.

    Returns:
      ``{"thresholds": {"chosen", "extra" (grid values used), "requested", "one"},
      "rows": [...], "summary": {"n_rows", "n_trivial", "n_nontrivial", "n_right",
      "n_wrong", "n_measured_gain", "n_measured_gain_nontrivial"}}``; each row has
      ``combo``, ``locations``, ``which``, ``threshold``, ``G``, ``F``, ``p_w``,
      ``p_c``, ``mu``, ``p_max``, ``H_measured``, ``H_papers``, ``H_two_rate``,
      ``predicted_gain`` (``p_w <= p_max``), ``measured_gain`` (``H >= G``),
      ``trivial`` and ``right`` (None where trivial).
    """
    rows, used = [], []
    for row in theorem1_rows:
        grid = np.asarray(row["threshold"], np.float64)
        i_chosen = int(np.argmin(np.abs(grid - chosen)))
        i_one = int(np.argmin(np.abs(grid - 1.0)))
        picks = [("chosen", i_chosen)]
        for t in extra:
            i = int(np.argmin(np.abs(grid - float(t))))
            if i not in (i_chosen, i_one) and i not in [j for _, j in picks]:
                picks.append(("extra", i))
        picks.append(("one", i_one))
        if not used:
            used = [float(grid[i]) for which, i in picks if which == "extra"]
        for which, i in picks:
            def at(key, i=i):
                value = row[key][i]
                return float("nan") if value is None else float(value)

            G, F, p_w, p_max, H = (float(row["G"]), float(row["F"]), at("p_w"),
                                   float(row["max_false_positive_rate"]), at("H_measured"))
            trivial = bool(p_w == 0.0)
            predicted, measured = bool(p_w <= p_max), bool(H >= G)
            rows.append({
                "combo": row["combo"], "locations": int(row["locations"]), "which": which,
                "threshold": float(grid[i]), "G": G, "F": F, "p_w": p_w, "p_c": at("p_c"), "mu": at("mu"),
                "p_max": p_max, "H_measured": H, "H_papers": at("H_papers"), "H_two_rate": at("H_two_rate"),
                "predicted_gain": predicted, "measured_gain": measured, "trivial": trivial,
                "right": None if trivial else bool(predicted == measured),
            })
    nontrivial = [r for r in rows if not r["trivial"]]
    return {
        "thresholds": {"chosen": float(chosen), "extra": used, "requested": [float(t) for t in extra], "one": 1.0},
        "rows": rows,
        "summary": {
            "n_rows": len(rows),
            "n_trivial": len(rows) - len(nontrivial),
            "n_nontrivial": len(nontrivial),
            "n_right": sum(bool(r["right"]) for r in nontrivial),
            "n_wrong": sum(not r["right"] for r in nontrivial),
            "n_measured_gain": sum(r["measured_gain"] for r in rows),
            "n_measured_gain_nontrivial": sum(r["measured_gain"] for r in nontrivial),
        },
    }

def first_argmax(probs: np.ndarray) -> np.ndarray:
    """The class of each row of ``probs`` (the first of tied maxima), as int32."""
    return np.argmax(probs, axis=-1).astype(np.int32)


def theorem2_table(l_g: float, l_f: float, mu: float, *, l_extra: float | None = None,
                   measured_s: float | None = None) -> dict:
    """Theorem 2 in the papers' terms beside the reuse decomposition, as a JSON dict.

    Args:
      l_g: ground classifier latency (s).
      l_f: latency per decision of the system that always fuses (s): the papers' l_f.
      mu: fraction of decisions fused.
      l_extra: the fusion path alone (aerial classifier, link, head), or None.
      measured_s: measured mean latency per decision of the gated run, or None.

    Returns:
      ``papers_s`` (l_g + mu l_f), ``bound`` (1 - l_g / l_f), ``condition_holds``
      (mu < bound), ``predicted_faster`` (papers_s < l_f), ``reuse_s`` (l_g + mu
      l_extra), the errors against ``measured_s``, ``measured_faster`` and
      ``follows`` (``"reuse"`` or ``"papers"``: the model nearer the measurement).
    """
    papers = float(theory.theorem2_latency(l_g, mu, l_f))
    bound = float(theory.theorem2_max_fusion_rate(l_g, l_f))
    out = {"l_g": float(l_g), "l_f": float(l_f), "mu": float(mu), "papers_s": papers, "bound": bound,
           "condition_holds": bool(mu < bound), "predicted_faster": bool(papers < l_f),
           "l_extra": None if l_extra is None else float(l_extra), "reuse_s": None, "measured_s": None,
           "papers_error_s": None, "reuse_error_s": None, "measured_faster": None, "follows": None,
           "double_counted_s": float(mu * l_g)}
    if l_extra is not None:
        out["reuse_s"] = float(theory.theorem2_reuse_latency(l_g, mu, l_extra))
    if measured_s is not None:
        out["measured_s"] = float(measured_s)
        out["measured_faster"] = bool(measured_s < l_f)
        out["papers_error_s"] = papers - float(measured_s)
        if out["reuse_s"] is not None:
            out["reuse_error_s"] = out["reuse_s"] - float(measured_s)
            out["follows"] = "reuse" if abs(out["reuse_error_s"]) <= abs(out["papers_error_s"]) else "papers"
    return out
