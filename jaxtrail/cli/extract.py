"""``jaxtrail extract``: both classifiers over every split, the features for fusion.

    jaxtrail extract --ground runs/ground --aerial runs/aerial --data-dir DATA --out runs/features

Reads two ``jaxtrail train`` run folders and a dataset; writes FEATURES_DIR
(``<split>.npz`` and ``meta.json``, docs/CONTRACTS.md). Parses the line (tyro,
:mod:`jaxtrail.cli.flags`), opens the splits and calls :func:`jaxtrail.stages.extract.extract`.
"""

from __future__ import annotations

import dataclasses
import sys
from typing import Literal

from jaxtrail import world
from jaxtrail.cli import flags

Split = Literal[world.SPLITS]  # the dataset's splits: train, fusion, test


@dataclasses.dataclass(frozen=True)
class ExtractArgs:
    """``jaxtrail extract``'s options."""

    ground: str
    """The ground classifier's run folder (jaxtrail train --view ground)."""
    aerial: str
    """The aerial classifier's run folder (jaxtrail train --view aerial)."""
    data_dir: str
    """Folder built by jaxtrail data build."""
    out: str
    """FEATURES_DIR to write: <split>.npz and meta.json."""
    splits: tuple[Split, ...] | None = None
    """Splits to extract (None: every split of train, fusion, test the dataset has)."""
    batch_size: int | None = None
    """Examples per call (None: the extraction's default)."""
    compile_cache: str = flags.DEFAULT_CACHE
    """Persistent XLA compilation cache ('' disables)."""
    progress: bool = True
    """Progress bars."""

    def __post_init__(self):
        if self.batch_size is not None and self.batch_size < 1:
            raise ValueError(f"--batch-size: must be >= 1, got {self.batch_size}")
        if self.splits == ():
            raise ValueError("--splits: give at least one split (or leave the option out)")


DESCRIPTION = ("Runs both classifiers over every split of the dataset and writes their decisions and features, "
               "the fusion heads' inputs: OUT/<split>.npz and OUT/meta.json (the models and each split's accuracies).")


def parse(argv: list[str]) -> ExtractArgs:
    """The options of a ``jaxtrail extract`` line."""
    return flags.parse(ExtractArgs, argv, prog="jaxtrail extract", description=flags.describe(DESCRIPTION))


def main(argv: list[str]) -> int:
    """``jaxtrail extract``: parse, extract the features."""
    from jaxtrail.stages import extract

    args = parse(argv)
    flags.use_compile_cache(args.compile_cache)
    sources = extract.load_sources(args.data_dir, args.splits)
    meta = extract.extract(args.ground, args.aerial, sources, args.out, data_dir=args.data_dir,
                           progress=args.progress,
                           **({} if args.batch_size is None else {"batch_size": args.batch_size}))
    for split, stats in meta["accuracies"].items():
        line = (f"{split:<7} n={stats['num_examples']:<6} ground {stats['ground_accuracy']:.3f}  "
                f"aerial {stats['aerial_accuracy']:.3f}")
        if "ground_accuracy_basic" in stats:
            line += (f"  (basic: ground {stats['ground_accuracy_basic']:.3f} aerial "
                     f"{stats['aerial_accuracy_basic']:.3f}; limited view: ground "
                     f"{stats['ground_accuracy_limited_view']:.3f} aerial {stats['aerial_accuracy_limited_view']:.3f})")
        print(line)
    print(f"wrote {args.out}")
    return 0


def register(subparsers) -> None:
    """Lists the command in ``jaxtrail --help`` (its arguments are parsed by :func:`parse`)."""
    flags.passthrough(subparsers, "extract", "run both classifiers over every split (features for fusion)", main)


__all__ = ["ExtractArgs", "main", "parse", "register"]


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
