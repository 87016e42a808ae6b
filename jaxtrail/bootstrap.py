"""Intervals from resampling test locations (docs/METHOD.md, intervals).

Pairs of one location share a scene (its trail, forest, light), so their decisions are
alike: a binomial interval that treats every pair as independent is too narrow. The
location bootstrap resamples whole locations instead. Each replicate draws, within each
stratum (basic locations, limited-view locations), as many locations as the stratum has,
uniformly with replacement, and weighs every location by how often it was drawn; a
statistic that is a ratio of sums over pairs (an accuracy, a share of both-wrong pairs a
head corrects) is then the ratio of the weighted location sums. Stratifying keeps every
replicate's mix of basic and limited-view pairs the test set's own, so "basic + every
limited-view location" means the same in every replicate.

The interval is the percentile interval of the replicates (2.5% and 97.5% for 95%).
Differences between two methods are resampled on the same replicates (paired), so their
interval accounts for the methods' shared locations.

Pure NumPy: the report's statistics are a few thousand numbers.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["LocationBootstrap", "interval", "location_bootstrap"]

#: Replicates and seed the report uses.
N_BOOT = 2000
SEED = 0


class LocationBootstrap(NamedTuple):
    """Replicate weights of the locations of one test set.

    Attributes:
      locations: ``Int[Array, "L"]`` the distinct location ids, sorted.
      index: ``Int[Array, "N"]`` each pair's column in ``locations``.
      weights: ``Float[Array, "B L"]`` how often replicate ``b`` drew location ``l``.
      draws: ``Int[Array, "B L"]`` the locations replicate ``b`` drew, as columns of
        ``locations`` in draw order (what a brute-force resample concatenates).
    """

    locations: np.ndarray
    index: np.ndarray
    weights: np.ndarray
    draws: np.ndarray

    def sums(self, values) -> np.ndarray:
        """``values [..., N]`` summed per location: ``[..., L]``."""
        values = np.asarray(values, np.float64)
        one_hot = np.zeros((values.shape[-1], self.locations.size))
        one_hot[np.arange(values.shape[-1]), self.index] = 1.0
        return values @ one_hot

    def ratio(self, numerator, denominator) -> np.ndarray:
        """Replicates of ``sum(numerator) / sum(denominator)``, both ``[..., N]``
        (broadcast against each other): ``[B, ...]``. An empty replicate gives NaN."""
        num, den = np.broadcast_arrays(np.asarray(numerator, np.float64), np.asarray(denominator, np.float64))
        top = np.einsum("bl,...l->b...", self.weights, self.sums(num))
        bottom = np.einsum("bl,...l->b...", self.weights, self.sums(den))
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(bottom > 0, top / np.where(bottom > 0, bottom, 1.0), np.nan)

    def mean(self, values, mask=None) -> np.ndarray:
        """Replicates of the mean of ``values [..., N]`` over the pairs where ``mask [N]``
        (default all): ``[B, ...]``."""
        values = np.asarray(values, np.float64)
        mask = np.ones(values.shape[-1], bool) if mask is None else np.asarray(mask, bool)
        return self.ratio(values * mask, np.broadcast_to(mask.astype(np.float64), values.shape))


def location_bootstrap(location, stratum=None, *, n_boot: int = N_BOOT, seed: int = SEED) -> LocationBootstrap:
    """Replicate weights that resample whole locations within strata.

    Args:
      location: ``Int[Array, "N"]`` each pair's location id.
      stratum: ``[N]`` each pair's stratum (e.g. its limited-view flag); every pair of a
        location must share one. ``None``: one stratum.
      n_boot: replicates (>= 1).
      seed: NumPy generator seed (the same seed gives the same replicates).

    Returns:
      A :class:`LocationBootstrap`.

    Raises:
      ValueError: an empty test set, a location in two strata, or ``n_boot < 1``.
    """
    location = np.asarray(location)
    if location.ndim != 1 or location.size == 0:
        raise ValueError(f"location_bootstrap: location must be a non-empty 1-D array, got shape {location.shape}")
    if int(n_boot) != n_boot or n_boot < 1:
        raise ValueError(f"location_bootstrap: n_boot must be an integer >= 1, got {n_boot!r}")
    stratum = np.zeros(location.size, np.int64) if stratum is None else np.asarray(stratum)
    if stratum.shape != location.shape:
        raise ValueError(f"location_bootstrap: stratum has shape {stratum.shape}, location {location.shape}")
    locations, index = np.unique(location, return_inverse=True)
    of_location = np.zeros(locations.size, stratum.dtype)
    of_location[index] = stratum
    if np.any(of_location[index] != stratum):
        bad = locations[np.unique(index[of_location[index] != stratum])]
        raise ValueError(f"location_bootstrap: location(s) {bad[:5].tolist()} lie in two strata")
    rng = np.random.default_rng(seed)
    draws = np.empty((int(n_boot), locations.size), np.int64)
    start = 0
    for value in np.unique(of_location):
        members = np.flatnonzero(of_location == value)
        draws[:, start:start + members.size] = members[rng.integers(0, members.size, (int(n_boot), members.size))]
        start += members.size
    weights = np.zeros((int(n_boot), locations.size))
    np.add.at(weights, (np.arange(int(n_boot))[:, None], draws), 1.0)
    return LocationBootstrap(locations, index.astype(np.int64), weights, draws)


def interval(replicates, level: float = 0.95) -> tuple[float | None, float | None]:
    """The percentile interval of ``replicates [B]`` (NaN replicates dropped; None if all are)."""
    values = np.asarray(replicates, np.float64).reshape(-1)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return None, None
    tail = (1.0 - float(level)) / 2.0
    lo, hi = np.quantile(values, [tail, 1.0 - tail])
    return float(lo), float(hi)
