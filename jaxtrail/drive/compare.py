"""Paired comparisons of policy rows: each row against ground alone on the same episodes.

Every policy row of a course drives the same episodes' keys, so the same sensor draws and the
same disturbances at the same places (:mod:`jaxtrail.drive.disturbances`): episode ``e`` of
one row and episode ``e`` of another are a pair. A row's numbers are pooled over its episodes:

* the **recovery rate**: ``sum(recovered) / sum(recovered + failed)`` (disturbances unresolved
  at an episode's end left out; ``None`` where none was resolved);
* **interventions per 100 m**: ``100 sum(interventions) / sum(metres)``, and that split into
  those **from disturbances** (a disturbance failed: the intervention came while it was
  pending) and the **other** departures (the rest), which add up to it.

The difference of a row against its reference (ground alone, of the same latency profile) is
the row's pooled number minus the reference's. Its 95% interval is a **paired bootstrap over
episodes**: each of :data:`jaxtrail.bootstrap.N_BOOT` replicates draws the course's episode
indices with replacement (seed :data:`jaxtrail.bootstrap.SEED`, one set of draws for every row
of the course, :func:`jaxtrail.bootstrap.location_bootstrap` with an episode as a location),
pools both rows over the same drawn episodes, and takes the difference; the interval is the
replicates' 2.5% and 97.5% percentiles (replicates where a ratio is undefined dropped). An
interval that holds zero does not rank the two rows. The interval treats episodes as the
independent units: the events within an episode share its scenery and its robot's history.

Pure NumPy, on :func:`jaxtrail.drive.metrics.episode_metrics`' values ``[R, E]``.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from jaxtrail import bootstrap

#: The pooled numbers of a row and what each is pooled from (numerator, denominator, scale).
QUANTITIES = {
    "recovery_rate": ("recovered", "resolved", 1.0),
    "interventions_per_100m": ("interventions", "metres", 100.0),
    "disturbance_interventions_per_100m": ("failed", "metres", 100.0),
    "other_interventions_per_100m": ("other_interventions", "metres", 100.0),
}


def _counts(values: dict) -> dict:
    """Per-episode counts ``[R, E]`` the quantities pool."""
    get = lambda k: np.asarray(values[k], np.float64)
    interventions = get("interventions")
    failed = get("failed")
    return {"recovered": get("recovered"), "resolved": get("recovered") + failed, "failed": failed,
            "interventions": interventions, "other_interventions": interventions - failed, "metres": get("metres")}


def _plain(x) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None


def paired(values: dict, references: Sequence[int], *, n_boot: int = bootstrap.N_BOOT,
           seed: int = bootstrap.SEED, level: float = 0.95) -> list[dict]:
    """Each row's pooled numbers and its paired difference against its reference row.

    Args:
      values: :func:`jaxtrail.drive.metrics.episode_metrics` of a course, ``[R, E]`` arrays
        (``interventions``, ``failed``, ``recovered``, ``metres`` are read).
      references: per row, the index of the row it is compared with (itself: no difference).
      n_boot, seed, level: the bootstrap's replicates, seed and interval level.

    Returns:
      Per row ``{"episodes", "resolved", "recovered", quantity: {"value", "diff", "low",
      "high"}}`` for every quantity of :data:`QUANTITIES` (``diff``, ``low``, ``high``:
      ``None`` for the reference itself, or where a ratio is undefined).

    Raises:
      ValueError: ``references`` not one index per row, or values not ``[R, E]``.
    """
    counts = _counts(values)
    shape = counts["metres"].shape
    if len(shape) != 2:
        raise ValueError(f"paired: values must be [rows, episodes] arrays, got shape {shape}")
    rows, episodes = shape
    references = [int(r) for r in references]
    if len(references) != rows or any(not 0 <= r < rows for r in references):
        raise ValueError(f"paired: references must give one row index in [0, {rows}) per row, got {references}")
    boot = bootstrap.location_bootstrap(np.arange(episodes), n_boot=n_boot, seed=seed)
    pooled, replicates = {}, {}
    for name, (top, bottom, scale) in QUANTITIES.items():
        num, den = counts[top].sum(axis=1), counts[bottom].sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            pooled[name] = np.where(den > 0, scale * num / np.where(den > 0, den, 1.0), np.nan)
        replicates[name] = scale * boot.ratio(counts[top], counts[bottom])  # [B, R]
    out = []
    for r, ref in enumerate(references):
        entry = {"episodes": episodes, "reference": ref, "resolved": float(counts["resolved"][r].sum()),
                 "recovered": float(counts["recovered"][r].sum())}
        for name in QUANTITIES:
            value = _plain(pooled[name][r])
            if ref == r or value is None or _plain(pooled[name][ref]) is None:
                entry[name] = {"value": value, "diff": None, "low": None, "high": None}
                continue
            low, high = bootstrap.interval(replicates[name][:, r] - replicates[name][:, ref], level)
            entry[name] = {"value": value, "diff": value - float(pooled[name][ref]), "low": low, "high": high}
        out.append(entry)
    return out


def verdict(diff: dict | None, better: str) -> str | None:
    """What a difference's interval says: ``"higher"`` (it lies above zero), ``"lower"`` (below),
    ``"same"`` (it holds zero: no ranking) or ``None`` (no interval); ``better`` (``"higher"`` or
    ``"lower"``) names which way is better and turns the first two into ``"better"`` /
    ``"worse"``."""
    if better not in ("higher", "lower"):
        raise ValueError(f"verdict: better must be 'higher' or 'lower', got {better!r}")
    if not diff or diff.get("low") is None or diff.get("high") is None:
        return None
    if diff["low"] > 0:
        side = "higher"
    elif diff["high"] < 0:
        side = "lower"
    else:
        return "same"
    return "better" if side == better else "worse"


__all__ = ["QUANTITIES", "paired", "verdict"]
