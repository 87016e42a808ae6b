"""``jaxtrail fuse``: train the fusion heads on extracted features, predict the test split.

    jaxtrail fuse --features DIR --heads svm softmax dnn --inputs decision feature --seeds 5 --out DIR

Parses the arguments and calls :func:`jaxtrail.stages.fuse.fuse_features` (the stage and
its files: that module's docstring and docs/CONTRACTS.md).
"""

from __future__ import annotations

import argparse

from jaxtrail import configs
from jaxtrail.stages.fuse import fuse_features


def run(args: argparse.Namespace) -> int:
    defaults = configs.FusionConfig()
    fusion_cfg = configs.FusionConfig(
        heads=tuple(args.heads), inputs=tuple(args.inputs), seeds=args.seeds,
        dnn=configs.DNNSection(max_epochs=args.dnn_max_epochs, batch_size=args.dnn_batch_size),
        svm=defaults.svm, softmax=defaults.softmax)
    fuse_features(args.features, args.out, fusion_cfg, seed=args.seed)
    return 0


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "fuse", help="train the fusion heads and predict the test split",
        description="Train the fusion heads on extracted features, predict the test split. "
        "For every head option, run jaxtrail reproduce (its --fusion.* flags).",
    )
    defaults = configs.FusionConfig()
    parser.add_argument("--features", required=True, help="FEATURES_DIR written by jaxtrail train extract")
    parser.add_argument("--out", required=True, help="PRED_DIR to write")
    parser.add_argument("--heads", nargs="+", choices=("svm", "softmax", "dnn"), default=list(defaults.heads),
                        help="heads to fit (default: svm softmax dnn)")
    parser.add_argument("--inputs", nargs="+", choices=("decision", "feature"), default=list(defaults.inputs),
                        help="input kinds (default: decision feature)")
    parser.add_argument("--seeds", type=int, default=defaults.seeds, help="seeds per head (default 5)")
    parser.add_argument("--seed", type=int, default=0, help="root seed (default 0)")
    parser.add_argument("--dnn-max-epochs", type=int, default=defaults.dnn.max_epochs,
                        help="DNN epoch cap (paper: 300)")
    parser.add_argument("--dnn-batch-size", type=int, default=defaults.dnn.batch_size, help="DNN mini-batch size")
    parser.set_defaults(func=run)


__all__ = ["register", "run"]
