"""``jaxtrail reproduce``: the papers' experiments end to end, on the synthetic world by default."""

from __future__ import annotations

import argparse


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "reproduce", help="run every stage (data, classifiers, fusion, surface, latency) and write the report",
        description="Runs every stage of the papers' experiments, each cached under --out and skipped when "
        "nothing changed, and writes OUT/REPORT.md, OUT/results.json and OUT/figures/.",
    )
    parser.add_argument("--profile", choices=("quick", "paper"), default="quick",
                        help="quick: CPU minutes (default); paper: the papers' sizes and recipe (a GPU)")
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--data-dir", default=None, help="use an existing dataset (`jaxtrail data build`)")
    source.add_argument("--manual-dir", default=None, help="build from real pairs in the paired folder layout")
    parser.add_argument("--out", default=None, help="run folder (default runs/<profile>)")
    parser.add_argument("--seed", type=int, default=None, help="root seed of classifiers and heads (default 0)")
    parser.add_argument("--world-seed", type=int, default=None, help="synthetic world seed (default 0)")
    parser.add_argument("--fusion-seeds", type=int, default=None, help="seeds per fusion head (default 5)")
    parser.add_argument("--train-epochs", type=int, default=None, help="override the profile's epochs")
    parser.add_argument("--dnn-max-epochs", type=int, default=None, help="DNN epoch cap (default 300)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from jaxtrail import pipeline

    cfg = pipeline.profile_config(
        args.profile, out=args.out, data_dir=args.data_dir, manual_dir=args.manual_dir, seed=args.seed,
        world_seed=args.world_seed, fusion_seeds=args.fusion_seeds, train_epochs=args.train_epochs,
        dnn_max_epochs=args.dnn_max_epochs, progress=not args.no_progress,
    )
    pipeline.reproduce(cfg)
    return 0
