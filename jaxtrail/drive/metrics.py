"""Per-episode numbers of the closed loop, and their mean and spread over episodes.

From an :class:`jaxtrail.drive.episodes.EpisodeResult` (NumPy or JAX arrays, any leading
batch axes):

* ``interventions_per_100m``: interventions per 100 m travelled;
* ``mean_abs_lateral_m``: mean absolute lateral offset after each decision that did not
  end in an intervention;
* ``metres``: metres travelled (a decision's cycle: its blind metres, then one under its own
  command; :func:`jaxtrail.drive.robot.advance`);
* ``mu``: the fraction of decisions fused;
* ``mean_latency_s``: mean latency per decision;
* ``blind_m``: metres travelled under a stale command (the decisions' latencies);
* ``time_s``: time to finish (or to the step cap); ``finished``: reached the end.
"""

from __future__ import annotations

import numpy as np

METRICS = ("interventions_per_100m", "mean_abs_lateral_m", "metres", "mu", "mean_latency_s", "blind_m", "time_s",
           "finished")


def episode_metrics(result) -> dict:
    """``{metric: array}`` with the result's batch shape (see the module docstring)."""
    active = np.asarray(result.active, bool)
    steps = np.maximum(active.sum(axis=-1), 1)
    metres = np.asarray(result.metres, np.float64)
    kept = active & ~np.asarray(result.intervened, bool)
    lateral = np.abs(np.asarray(result.lateral, np.float64))
    return {
        "interventions_per_100m": 100.0 * np.asarray(result.interventions, np.float64) / np.maximum(metres, 1.0),
        "mean_abs_lateral_m": (lateral * kept).sum(axis=-1) / np.maximum(kept.sum(axis=-1), 1),
        "metres": metres,
        "mu": (np.asarray(result.fused, bool) & active).sum(axis=-1) / steps,
        "mean_latency_s": (np.asarray(result.latency_s, np.float64) * active).sum(axis=-1) / steps,
        "blind_m": (np.asarray(result.blind_m, np.float64) * active).sum(axis=-1),
        "time_s": np.asarray(result.time_s, np.float64),
        "finished": np.asarray(result.finished, bool).astype(np.float64),
    }


def summarize(values: dict) -> dict:
    """Mean and standard deviation (``ddof=0``) over the last axis (the episodes):
    ``{metric: {"mean": ..., "std": ...}}`` as floats or lists."""
    out = {}
    for name, v in values.items():
        v = np.asarray(v, np.float64)
        mean, std = v.mean(axis=-1), v.std(axis=-1)
        out[name] = {"mean": mean.tolist(), "std": std.tolist()}
    return out


__all__ = ["METRICS", "episode_metrics", "summarize"]
