"""Per-episode numbers of the closed loop, and their mean and spread over episodes.

From an :class:`jaxtrail.drive.episodes.EpisodeResult` (NumPy or JAX arrays, any leading
batch axes):

* ``interventions_per_100m``: interventions per 100 m travelled; ``interventions``: their count;
* ``mean_abs_lateral_m``: mean absolute lateral offset after each decision that did not
  end in an intervention;
* ``metres``: metres travelled (a decision's cycle: its blind metres, then its metre under its
  own command, or less where the clock ended it; :func:`jaxtrail.drive.robot.advance`);
* ``mu``: the fraction of decisions fused;
* ``mean_latency_s``: mean latency per decision;
* ``blind_m``: metres travelled under a stale command (the decisions' latencies);
* ``time_s``: time to finish (or to the step cap); ``finished``: reached the end;
* ``disturbances``: disturbances met (:mod:`jaxtrail.drive.disturbances`); ``recovered``: those
  the robot got back from without an intervention; ``failed``: those that ended in an
  intervention (the rest were unresolved at the episode's end); ``recovery_m_total``: the
  metres to recover, summed over the recovered ones.

Every per-episode number is finite (an episode with no disturbance has counts 0). The recovery
rate and the mean metres to recover are pooled over episodes by :func:`recovery`:
``recovered / (recovered + failed)`` and ``recovery_m_total / recovered`` (``None`` where the
denominator is 0).
"""

from __future__ import annotations

import numpy as np

METRICS = ("interventions_per_100m", "interventions", "mean_abs_lateral_m", "metres", "mu", "mean_latency_s", "blind_m", "time_s",
           "finished", "disturbances", "recovered", "failed", "recovery_m_total")


def episode_metrics(result) -> dict:
    """``{metric: array}`` with the result's batch shape (see the module docstring)."""
    active = np.asarray(result.active, bool)
    steps = np.maximum(active.sum(axis=-1), 1)
    metres = np.asarray(result.metres, np.float64)
    kept = active & ~np.asarray(result.intervened, bool)
    lateral = np.abs(np.asarray(result.lateral, np.float64))
    return {
        "interventions_per_100m": 100.0 * np.asarray(result.interventions, np.float64) / np.maximum(metres, 1.0),
        "interventions": np.asarray(result.interventions, np.float64),
        "mean_abs_lateral_m": (lateral * kept).sum(axis=-1) / np.maximum(kept.sum(axis=-1), 1),
        "metres": metres,
        "mu": (np.asarray(result.fused, bool) & active).sum(axis=-1) / steps,
        "mean_latency_s": (np.asarray(result.latency_s, np.float64) * active).sum(axis=-1) / steps,
        "blind_m": (np.asarray(result.blind_m, np.float64) * active).sum(axis=-1),
        "time_s": np.asarray(result.time_s, np.float64),
        "finished": np.asarray(result.finished, bool).astype(np.float64),
        "disturbances": np.asarray(result.disturbances, np.float64),
        "recovered": np.asarray(result.recoveries, np.float64),
        "failed": (np.asarray(result.failed, bool) & active).sum(axis=-1).astype(np.float64),
        "recovery_m_total": (np.asarray(result.recovery_m, np.float64) * active).sum(axis=-1),
    }


def recovery(values: dict) -> dict:
    """Recovery from disturbances pooled over the last axis (the episodes) of
    :func:`episode_metrics`' values: ``{"disturbances", "recovered", "failed", "unresolved",
    "rate", "metres_mean"}`` as floats or lists (``rate``, ``metres_mean``: ``None`` where
    nothing was resolved or recovered)."""
    total = {k: np.asarray(values[k], np.float64).sum(axis=-1) for k in
             ("disturbances", "recovered", "failed", "recovery_m_total")}
    resolved = total["recovered"] + total["failed"]
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.where(resolved > 0, total["recovered"] / resolved, np.nan)
        metres = np.where(total["recovered"] > 0, total["recovery_m_total"] / total["recovered"], np.nan)
    plain = lambda a: (None if np.isnan(a) else float(a)) if np.ndim(a) == 0 else [plain(x) for x in a]
    return {"disturbances": plain(total["disturbances"]), "recovered": plain(total["recovered"]),
            "failed": plain(total["failed"]), "unresolved": plain(total["disturbances"] - resolved),
            "rate": plain(rate), "metres_mean": plain(metres)}


def summarize(values: dict) -> dict:
    """Mean and standard deviation (``ddof=0``) over the last axis (the episodes):
    ``{metric: {"mean": ..., "std": ...}}`` as floats or lists."""
    out = {}
    for name, v in values.items():
        v = np.asarray(v, np.float64)
        mean, std = v.mean(axis=-1), v.std(axis=-1)
        out[name] = {"mean": mean.tolist(), "std": std.tolist()}
    return out


__all__ = ["METRICS", "episode_metrics", "recovery", "summarize"]
