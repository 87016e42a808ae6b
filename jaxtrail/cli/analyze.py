"""``jaxtrail analyze``: the accuracy/threshold surface, the theorem tables, the threshold.

Parses the arguments and calls :func:`jaxtrail.stages.analyze.analyze_dir` (the stage and
its files: that module's docstring and docs/CONTRACTS.md).
"""

from __future__ import annotations

import argparse

import numpy as np

from jaxtrail.stages.analyze import analyze_dir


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


def run(args: argparse.Namespace) -> int:
    thresholds = parse_thresholds(args.thresholds) if args.thresholds else None
    analyze_dir(args.predictions, args.out, thresholds=thresholds, latency_summary=args.latency)
    return 0


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "analyze",
        help="accuracy/threshold surface, Theorems 1 and 2, eq. 7 threshold, as JSON",
        description="The accuracy/threshold surface, the Theorem 1 and 2 tables and DL-Cooper's eq. 7 "
        "curve of a fusion stage's test predictions, written as JSON.",
    )
    parser.add_argument("--predictions", required=True, metavar="PRED_DIR",
                        help="output folder of jaxtrail fuse (manifest.json, test.npz)")
    parser.add_argument("--out", required=True, metavar="DIR", help="folder for the JSON files")
    parser.add_argument("--thresholds", nargs="+", default=None, metavar="T",
                        help="START:STOP:STEP (STOP included) or numbers T T ...; default 0:1:0.01")
    parser.add_argument("--latency", default=None, metavar="SUMMARY_JSON",
                        help="the latency stage's summary.json for Theorem 2 (default: the papers' "
                        "l_g = 0.18 s, l_f = 1.92 s)")
    parser.set_defaults(func=run)


__all__ = ["parse_thresholds", "register", "run"]
