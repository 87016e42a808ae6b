"""``jaxtrail sweep``: a grid x seeds of one fusion head on a finished run's features.

    jaxtrail sweep --run runs/quick --head svm --input decision --grid C=1,10,100,5000 gamma=0.005,0.05,0.5 --seeds 5 --out runs/sweep-svm

Parses the arguments and calls :func:`jaxtrail.stages.sweep.run_sweep`.
"""

from __future__ import annotations

import argparse
import os


def _features_and_config(run: str):
    """The run's features folder (from its stages.json) and its fusion config (config.json)."""
    from jaxtrail import configs, contracts

    features = contracts.stage_folder(run, "extract")
    config_path = os.path.join(run, "config.json")
    fusion_cfg = (configs.load(config_path) if os.path.isfile(config_path) else configs.RunConfig()).fusion
    return features, fusion_cfg


def run(args: argparse.Namespace) -> int:
    from jaxtrail import sweep
    from jaxtrail.stages.sweep import run_sweep

    if (args.run is None) == (args.features is None):
        raise ValueError("give --run (a reproduce folder) or --features (a FEATURES_DIR), one of them")
    if args.run is not None:
        features, fusion_cfg = _features_and_config(args.run)
    else:
        from jaxtrail import configs

        features, fusion_cfg = args.features, configs.RunConfig().fusion  # the quick profile's
    if args.seeds < 1:
        raise ValueError(f"--seeds: must be >= 1, got {args.seeds}")
    run_sweep(features, args.out, head=args.head, input_kind=args.input, grid=sweep.parse_grid(args.grid or []),
              seeds=args.seeds, seed=args.seed, fusion_cfg=fusion_cfg)
    return 0


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "sweep", help="fit a grid x seeds of one head in one call, with its accuracy surface",
        description="Fits every (grid point x seed) member of one fusion head on a finished run's features in one "
        "compiled call, and writes OUT/sweep.csv (member x threshold x subset), OUT/summary.json, OUT/sweep.png "
        "(best-threshold accuracy over the grid) and OUT/SWEEP.md. Head options not swept are the run's "
        "(its config.json).",
    )
    parser.add_argument("--run", default=None, help="a jaxtrail reproduce folder (its stages.json and config.json)")
    parser.add_argument("--features", default=None, help="or a FEATURES_DIR (fusion.npz or train.npz, test.npz)")
    parser.add_argument("--head", required=True, choices=("svm", "softmax", "dnn"))
    parser.add_argument("--input", required=True, choices=("decision", "feature"))
    parser.add_argument("--grid", nargs="*", metavar="NAME=V1,V2",
                        help="hyperparameters to sweep, e.g. C=1,10,100 gamma=0.005,0.05 (SVM), l2=1e-4,1e-3 "
                        "(SOFTMAX, DNN), learning_rate=0.1,0.7 (DNN); none: seeds only")
    parser.add_argument("--seeds", type=int, default=5, help="seeds per grid point (default 5)")
    parser.add_argument("--seed", type=int, default=0, help="root seed (default 0)")
    parser.add_argument("--out", required=True, help="folder to write")
    parser.set_defaults(func=run)


__all__ = ["register", "run"]
