"""Intervals for the report's accuracies: the location bootstrap over each method's decisions.

Needs :mod:`jaxtrail.bootstrap` and the :class:`~jaxtrail.report.context.RunData`. Every section that
compares two accuracies reads its interval here, so a sentence that ranks two methods can say
whether their paired difference's interval holds zero (docs/METHOD.md, intervals).
"""

from __future__ import annotations

import numpy as np

from jaxtrail import bootstrap
from jaxtrail.report.context import RunData
from jaxtrail.report.format import num

#: The intervals' level.
LEVEL = 0.95


class Intervals:
    """Each method's per-pair correctness on the test split and the location bootstrap over it.

    Methods: ``ground``, ``aerial`` and every combo of the run (its correctness averaged over
    the fusion seeds); :meth:`add` registers more (a gated head at some threshold).
    """

    def __init__(self, run: RunData):
        location = np.asarray(run.inputs.predictions["location"]).astype(np.int64)
        limited = run.limited_view
        # The resampled unit is (location, limited flag): a real data location may hold both kinds.
        self.boot = bootstrap.location_bootstrap(location * 2 + limited, limited)
        self.masks = {"basic": run.basic, "limited": limited, "all": np.ones_like(limited)}
        self.correct = {"ground": run.ground_correct.astype(np.float64),
                        "aerial": run.aerial_correct.astype(np.float64)}
        self.correct.update({c["name"]: c["correct"].mean(axis=0) for c in run.combos})
        self._cache: dict = {}

    def has(self, *names: str) -> bool:
        return all(n in self.correct for n in names)

    def acc(self, name: str, subset: str) -> tuple[float, np.ndarray]:
        """(point accuracy, replicates [B]) of a method on a subset."""
        key = (name, subset)
        if key not in self._cache:
            mask = self.masks[subset]
            values = self.correct[name]
            point = float(values[mask].mean()) if mask.any() else float("nan")
            self._cache[key] = (point, self.boot.mean(values, mask))
        return self._cache[key]

    def add(self, name: str, values: np.ndarray) -> None:
        self.correct[name] = np.asarray(values, np.float64)

    def difference(self, a: str, b: str, subset: str) -> dict:
        """``a - b`` on a subset, with its paired interval and whether that interval holds zero."""
        (pa, ra), (pb, rb) = self.acc(a, subset), self.acc(b, subset)
        lo, hi = bootstrap.interval(ra - rb, LEVEL)
        return {"a": a, "b": b, "subset": subset, "difference": num(pa - pb), "lo": num(lo), "hi": num(hi),
                "separated": bool(lo is not None and (lo > 0 or hi < 0))}

    def change_difference(self, a: str, b: str) -> dict:
        """``(a's change) - (b's change)`` from basic to all pairs, with its paired interval."""
        (pa0, ra0), (pa1, ra1) = self.acc(a, "basic"), self.acc(a, "all")
        (pb0, rb0), (pb1, rb1) = self.acc(b, "basic"), self.acc(b, "all")
        lo, hi = bootstrap.interval((ra1 - ra0) - (rb1 - rb0), LEVEL)
        return {"a": a, "b": b, "difference": num((pa1 - pa0) - (pb1 - pb0)), "lo": num(lo), "hi": num(hi),
                "separated": bool(lo is not None and (lo > 0 or hi < 0))}
