"""``jaxtrail train`` and ``jaxtrail extract``: the per-robot classifiers (docs/METHOD.md, per-robot classifiers).

    jaxtrail train --view ground --profile quick --data-dir DATA --out runs/ground
    jaxtrail train --view aerial --profile quick --data-dir DATA --out runs/aerial
    jaxtrail extract --ground runs/ground --aerial runs/aerial --data-dir DATA --out runs/features

``train`` resumes from the latest checkpoint in ``--out`` when there is one.
"""

from __future__ import annotations

import argparse
import os

from jaxtrail import models

DEFAULT_CACHE = os.path.join(os.path.expanduser("~"), ".cache", "jaxtrail", "xla")


def register(subparsers) -> None:
    p = subparsers.add_parser("train", help="train one robot's classifier (checkpoints, resume)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--view", required=True, choices=("ground", "aerial"), help="which robot's images")
    p.add_argument("--profile", default="quick", choices=("quick", "paper"),
                   help="quick: tiny CNN for CPU; paper: AlexNet 224, 90 epochs (default quick)")
    p.add_argument("--data-dir", required=True, help="folder built by jaxtrail data build")
    p.add_argument("--out", required=True, help="run folder (checkpoints, metrics.json, params)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--model", choices=models.MODEL_NAMES, help="override the profile's model")
    p.add_argument("--epochs", type=int, help="override the profile's epochs")
    p.add_argument("--batch-size", type=int, help="override the profile's batch size")
    p.add_argument("--learning-rate", type=float, help="override the profile's base learning rate")
    p.add_argument("--image-size", type=int, nargs=2, metavar=("H", "W"),
                   help="override the model input size (images are resized)")
    p.add_argument("--compile-cache", default=DEFAULT_CACHE,
                   help=f"persistent XLA compilation cache ('' disables; default {DEFAULT_CACHE})")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=run_train)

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


def run_train(args) -> int:
    from jaxtrail import configs
    from jaxtrail.stages.classifier import train_classifier  # lazily: data pulls in tensorflow-datasets

    _use_cache(args.compile_cache)
    changes = {}
    if args.model:
        changes["train.model.name"] = args.model
    if args.image_size:
        changes["train.model.image_size"] = tuple(args.image_size)
    if args.epochs is not None:
        changes["train.epochs"] = args.epochs
    if args.batch_size is not None:
        changes["train.batch_size"] = args.batch_size
    if args.learning_rate is not None:
        if not args.learning_rate > 0:
            raise ValueError(f"--learning-rate must be > 0, got {args.learning_rate}")
        changes["learning_rate"] = args.learning_rate
    classifier = configs.replace(configs.profile(args.profile).classifier, changes)
    _, metrics = train_classifier(args.data_dir, args.out, args.view, classifier, seed=args.seed,
                                  progress=not args.no_progress)
    if metrics:
        last = metrics[-1]
        print(f"{args.view}: {len(metrics)} epochs, last loss {last['loss']:.4f}, "
              f"train accuracy {last['accuracy']:.3f}; wrote {args.out}")
    return 0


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
