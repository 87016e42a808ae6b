"""``jaxtrail fuse``: train the fusion heads on extracted features, predict the test split.

    jaxtrail fuse --features DIR --heads svm softmax dnn --inputs decision feature --seeds 5 --out DIR

Every field of the fusion and analysis sections is a flag (``--fusion.svm.C``,
``--analysis.eq7-min-count``; the short forms of :data:`SHORT_FLAGS` too), its default the
quick profile's (``RunConfig()``). Parses the line and calls
:func:`jaxtrail.stages.fuse.fuse_features`, then :func:`jaxtrail.stages.threshold.choose`,
which writes the run's eq. 7 threshold (``threshold.json``) beside the predictions (the
stages and their files: those modules' docstrings and docs/CONTRACTS.md).
"""

from __future__ import annotations

import dataclasses
import sys

from jaxtrail import configs
from jaxtrail.cli import flags

#: Short flags kept for the fusion section's fields, and the field each one sets.
SHORT_FLAGS = {
    "--heads": "--fusion.heads",
    "--inputs": "--fusion.inputs",
    "--seeds": "--fusion.seeds",
    "--dnn-max-epochs": "--fusion.dnn.max-epochs",
    "--dnn-batch-size": "--fusion.dnn.batch-size",
}
_DEFAULTS = configs.RunConfig()


@dataclasses.dataclass(frozen=True)
class FuseArgs:
    """``jaxtrail fuse``'s options."""

    features: str
    """FEATURES_DIR written by jaxtrail extract."""
    out: str
    """PRED_DIR to write: the predictions, the heads and threshold.json."""
    seed: int = _DEFAULTS.seed
    """Root seed of the fusion heads."""
    fusion: configs.FusionConfig = _DEFAULTS.fusion
    """The fusion heads, their inputs, seeds and options (defaults: the quick profile's)."""
    analysis: configs.AnalysisConfig = _DEFAULTS.analysis
    """The threshold grid and eq. 7's options, for the threshold written beside the predictions."""


DESCRIPTION = ("Trains the fusion heads on the extracted features' fusion split (else train), predicts the test "
               "split and chooses the run's eq. 7 threshold on the same split: writes OUT/test.npz, fusion.npz, "
               "heads.npz, manifest.json and threshold.json.")


def parse(argv: list[str]) -> FuseArgs:
    """The options of a ``jaxtrail fuse`` line."""
    return flags.parse(FuseArgs, argv, prog="jaxtrail fuse", short_flags=SHORT_FLAGS,
                       description=flags.describe(DESCRIPTION, short_flags=SHORT_FLAGS))


def main(argv: list[str]) -> int:
    """``jaxtrail fuse``: parse, fit and predict, choose the threshold."""
    from jaxtrail.stages import threshold
    from jaxtrail.stages.fuse import fuse_features

    args = parse(argv)
    fuse_features(args.features, args.out, args.fusion, seed=args.seed)
    threshold.choose(args.features, args.out, args.analysis)
    return 0


def register(subparsers) -> None:
    """Lists the command in ``jaxtrail --help`` (its arguments are parsed by :func:`parse`)."""
    flags.passthrough(subparsers, "fuse", "train the fusion heads, predict the test split, choose the threshold", main)


__all__ = ["FuseArgs", "SHORT_FLAGS", "main", "parse", "register"]


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
