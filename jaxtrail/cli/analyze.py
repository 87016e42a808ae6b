"""``jaxtrail analyze``: the accuracy/threshold surface, the theorem tables, the threshold.

    jaxtrail analyze --predictions PRED_DIR --out DIR --thresholds 0.3:1.0:0.1 --analysis.eq7-min-count 2

Every field of the analysis section is a flag (``--analysis.theorem1-thresholds``), its
default the quick profile's (``RunConfig().analysis``). Parses the line and calls
:func:`jaxtrail.stages.analyze.analyze_dir` (the stage and its files: that module's
docstring and docs/CONTRACTS.md).
"""

from __future__ import annotations

import dataclasses
import sys

import numpy as np

from jaxtrail import configs
from jaxtrail.cli import flags

_DEFAULTS = configs.RunConfig()


def parse_thresholds(tokens) -> np.ndarray:
    """One ``START:STOP:STEP`` range (STOP included), or numbers: ``0.7 0.8 0.9``."""
    tokens = [tokens] if isinstance(tokens, str) else list(tokens)
    try:
        if len(tokens) == 1 and ":" in tokens[0]:
            start, stop, step = (float(part) for part in tokens[0].split(":"))
            if step <= 0 or stop < start:
                raise ValueError
            count = int(np.floor((stop - start) / step + 1e-9)) + 1
            return np.round(start + step * np.arange(count), 9)
        values = np.asarray([float(t) for t in tokens])
        if values.size == 0:
            raise ValueError
        return values
    except ValueError:
        raise ValueError(
            f"--thresholds: expected START:STOP:STEP with STEP > 0 and STOP >= START, or numbers "
            f"like 0.7 0.8 0.9; got {' '.join(tokens)!r}"
        ) from None


@dataclasses.dataclass(frozen=True)
class AnalyzeArgs:
    """``jaxtrail analyze``'s options."""

    predictions: str
    """PRED_DIR: the output folder of jaxtrail fuse (manifest.json, test.npz)."""
    out: str
    """Folder for the JSON files."""
    thresholds: tuple[str, ...] | None = None
    """START:STOP:STEP (STOP included) or numbers T T ... (None: the grid of analysis.threshold-steps)."""
    threshold: str | None = None
    """The folder holding threshold.json (None: the one beside the predictions, else eq. 7 chosen here)."""
    latency: str | None = None
    """The latency stage's summary.json, for Theorem 2 (None: the papers' l_g = 0.18 s, l_f = 1.92 s)."""
    analysis: configs.AnalysisConfig = _DEFAULTS.analysis
    """Theorem 1's extra rows, the threshold grid and eq. 7's options where the threshold is chosen here."""

    def __post_init__(self):
        if self.thresholds is not None:
            parse_thresholds(self.thresholds)  # a bad range is a parse error naming the flag


DESCRIPTION = ("The accuracy/threshold surface, the Theorem 1 and 2 tables and DL-Cooper's eq. 7 curve of a fusion "
               "stage's test predictions, written as OUT/surface.json, OUT/theorems.json and OUT/threshold.json.")


def parse(argv: list[str]) -> AnalyzeArgs:
    """The options of a ``jaxtrail analyze`` line."""
    return flags.parse(AnalyzeArgs, argv, prog="jaxtrail analyze", description=flags.describe(DESCRIPTION))


def main(argv: list[str]) -> int:
    """``jaxtrail analyze``: parse, analyse the predictions."""
    from jaxtrail import pipeline
    from jaxtrail.stages.analyze import analyze_dir

    args = parse(argv)
    pipeline.check_outside_runs(args.out, "analyze --out")
    thresholds = parse_thresholds(args.thresholds) if args.thresholds else args.analysis.thresholds()
    analyze_dir(args.predictions, args.out, threshold_dir=args.threshold, thresholds=thresholds,
                latency_summary=args.latency, analysis_cfg=args.analysis)
    return 0


def register(subparsers) -> None:
    """Lists the command in ``jaxtrail --help`` (its arguments are parsed by :func:`parse`)."""
    flags.passthrough(subparsers, "analyze",
                      "accuracy/threshold surface, Theorems 1 and 2, eq. 7 threshold, as JSON", main)


__all__ = ["AnalyzeArgs", "main", "parse", "parse_thresholds", "register"]


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
