"""``jaxtrail train`` and ``jaxtrail extract``: the per-robot classifiers (docs/METHOD.md, per-robot classifiers).

    jaxtrail train --view ground --profile quick --data-dir DATA --out runs/ground
    jaxtrail train --view aerial --profile quick --data-dir DATA --out runs/aerial
    jaxtrail extract --ground runs/ground --aerial runs/aerial --data-dir DATA --out runs/features

``train`` resumes from the latest checkpoint in ``--out`` when there is one. Its options are
the classifier section's fields (tyro, :mod:`jaxtrail.cli.flags`: ``--classifier.train.epochs``,
short forms ``--epochs``, ``--model``, ...), their defaults the ``--profile``'s (any of
:data:`jaxtrail.configs.PROFILES`); ``extract`` still parses with argparse.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from typing import Literal

from jaxtrail import configs
from jaxtrail.cli import flags

DEFAULT_CACHE = os.path.join(os.path.expanduser("~"), ".cache", "jaxtrail", "xla")


#: Short flags kept for the classifier section's fields, and the field each one sets.
SHORT_FLAGS = {
    "--model": "--classifier.train.model.name",
    "--epochs": "--classifier.train.epochs",
    "--batch-size": "--classifier.train.batch-size",
    "--learning-rate": "--classifier.learning-rate",
    "--image-size": "--classifier.train.model.image-size",
}


@dataclasses.dataclass(frozen=True)
class TrainArgs:
    """``jaxtrail train``'s options."""

    view: Literal["ground", "aerial"]
    """Which robot's images."""
    data_dir: str
    """Folder built by jaxtrail data build."""
    out: str
    """Run folder (checkpoints, metrics.json, params); training resumes from its latest checkpoint."""
    profile: str = "quick"
    """The profile whose classifier section gives the defaults (jaxtrail.configs.PROFILES)."""
    seed: int = 0
    """Seed of the classifier's initialisation and data order."""
    compile_cache: str = DEFAULT_CACHE
    """Persistent XLA compilation cache ('' disables)."""
    progress: bool = True
    """Progress bars."""
    classifier: configs.ClassifierConfig = configs.ClassifierConfig()
    """The classifier and its solver (defaults: the profile's)."""


def parse_train(argv: list[str]) -> TrainArgs:
    """The options of a ``jaxtrail train`` line."""
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--profile", default="quick")
    known, _ = pre.parse_known_args(argv)
    base = configs.profile(known.profile)
    import tyro

    default = TrainArgs(view=tyro.MISSING, data_dir=tyro.MISSING, out=tyro.MISSING, profile=known.profile,
                        classifier=base.classifier)
    description = flags.describe("Trains one robot's classifier (checkpoints after every epoch, resumes from the "
                                 f"latest in --out). --profile ({', '.join(configs.PROFILES)}) picks the "
                                 "classifier section's defaults; every field below overrides them.",
                                 short_flags=SHORT_FLAGS)
    return flags.parse(TrainArgs, argv, prog="jaxtrail train", default=default, short_flags=SHORT_FLAGS,
                       description=description + f"\n\nDefaults shown: --profile {known.profile}.")


def main(argv: list[str]) -> int:
    """``jaxtrail train``: parse, train one classifier."""
    from jaxtrail.stages.classifier import train_classifier  # lazily: data pulls in tensorflow-datasets

    args = parse_train(argv)
    _use_cache(args.compile_cache)
    _, metrics = train_classifier(args.data_dir, args.out, args.view, args.classifier, seed=args.seed,
                                  progress=args.progress)
    if metrics:
        last = metrics[-1]
        print(f"{args.view}: {len(metrics)} epochs, last loss {last['loss']:.4f}, "
              f"train accuracy {last['accuracy']:.3f}; wrote {args.out}")
    return 0


def register(subparsers) -> None:
    flags.passthrough(subparsers, "train", "train one robot's classifier (checkpoints, resume)", main)

    e = subparsers.add_parser("extract", help="run both classifiers over every split (features for fusion)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    e.add_argument("--ground", required=True, help="the ground classifier's run folder")
    e.add_argument("--aerial", required=True, help="the aerial classifier's run folder")
    e.add_argument("--data-dir", required=True, help="folder built by jaxtrail data build")
    e.add_argument("--out", required=True, help="FEATURES_DIR: <split>.npz and meta.json")
    e.add_argument("--splits", nargs="+", help="default: every split of train, fusion, test present")
    e.add_argument("--batch-size", type=int, default=64)
    e.add_argument("--compile-cache", default=DEFAULT_CACHE, help="persistent XLA compilation cache")
    e.add_argument("--no-progress", action="store_true", help="no progress bars")
    e.set_defaults(func=run_extract)


def _use_cache(directory: str) -> None:
    if not directory:
        return
    import jax

    os.makedirs(directory, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", directory)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def run_extract(args) -> int:
    from jaxtrail import data
    from jaxtrail.stages import extract

    _use_cache(args.compile_cache)
    if args.batch_size < 1:
        raise ValueError(f"--batch-size must be >= 1, got {args.batch_size}")
    requested = args.splits or list(extract.SPLITS)
    sources = {}
    for split in requested:
        try:
            sources[split] = data.load(args.data_dir, split)
        except ValueError:
            if args.splits:  # asked for explicitly: say what is wrong
                raise
    if not sources:
        raise ValueError(f"{args.data_dir}: none of the splits {requested} is present")
    meta = extract.extract(args.ground, args.aerial, sources, args.out, batch_size=args.batch_size,
                           data_dir=args.data_dir, progress=not args.no_progress)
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


__all__ = ["SHORT_FLAGS", "TrainArgs", "main", "parse_train", "register", "run_extract"]


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
