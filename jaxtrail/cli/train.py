"""``jaxtrail train``: one per-robot classifier (docs/METHOD.md, per-robot classifiers).

    jaxtrail train --view ground --profile quick --data-dir DATA --out runs/ground
    jaxtrail train --view aerial --profile quick --data-dir DATA --out runs/aerial

It resumes from the latest checkpoint in ``--out`` when there is one. Its options are the
classifier section's fields (tyro, :mod:`jaxtrail.cli.flags`: ``--classifier.train.epochs``,
short forms ``--epochs``, ``--model``, ...), their defaults the ``--profile``'s (any of
:data:`jaxtrail.configs.PROFILES`). Parses the line and calls
:func:`jaxtrail.stages.classifier.train_classifier`. The features of two trained
classifiers: ``jaxtrail extract`` (:mod:`jaxtrail.cli.extract`).
"""

from __future__ import annotations

import dataclasses
import sys
from typing import Literal

from jaxtrail import configs
from jaxtrail.cli import flags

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
    seed: int = configs.RunConfig().seed
    """Seed of the classifier's initialisation and data order."""
    compile_cache: str = flags.DEFAULT_CACHE
    """Persistent XLA compilation cache ('' disables)."""
    progress: bool = True
    """Progress bars."""
    classifier: configs.ClassifierConfig = configs.ClassifierConfig()
    """The classifier and its solver (defaults: the profile's)."""


def parse_train(argv: list[str]) -> TrainArgs:
    """The options of a ``jaxtrail train`` line."""
    profile = flags.pre_parse(argv, "--profile", default="quick")
    base = configs.profile(profile)
    import tyro

    default = TrainArgs(view=tyro.MISSING, data_dir=tyro.MISSING, out=tyro.MISSING, profile=profile,
                        classifier=base.classifier)
    description = flags.describe("Trains one robot's classifier (checkpoints after every epoch, resumes from the "
                                 f"latest in --out). --profile ({', '.join(configs.PROFILES)}) picks the "
                                 "classifier section's defaults; every field below overrides them.",
                                 short_flags=SHORT_FLAGS)
    return flags.parse(TrainArgs, argv, prog="jaxtrail train", default=default, short_flags=SHORT_FLAGS,
                       description=description + f"\n\nDefaults shown: --profile {profile}.")


def main(argv: list[str]) -> int:
    """``jaxtrail train``: parse, train one classifier."""
    from jaxtrail.stages.classifier import train_classifier  # lazily: data pulls in tensorflow-datasets

    args = parse_train(argv)
    flags.use_compile_cache(args.compile_cache)
    _, metrics = train_classifier(args.data_dir, args.out, args.view, args.classifier, seed=args.seed,
                                  progress=args.progress)
    if metrics:
        last = metrics[-1]
        print(f"{args.view}: {len(metrics)} epochs, last loss {last['loss']:.4f}, "
              f"train accuracy {last['accuracy']:.3f}; wrote {args.out}")
    return 0


def register(subparsers) -> None:
    """Lists the command in ``jaxtrail --help`` (its arguments are parsed by :func:`parse_train`)."""
    flags.passthrough(subparsers, "train", "train one robot's classifier (checkpoints, resume)", main)


__all__ = ["SHORT_FLAGS", "TrainArgs", "main", "parse_train", "register"]


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
