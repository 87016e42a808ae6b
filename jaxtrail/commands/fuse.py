"""``jaxtrail fuse``: train the fusion heads on extracted features, predict the test split.

    jaxtrail fuse --features DIR --heads svm,softmax,dnn --inputs decision,feature --seeds 5 --out DIR

Parses the arguments and calls :func:`jaxtrail.stages.fuse.fuse_features` (the stage and
its files: that module's docstring and docs/CONTRACTS.md).
"""

from __future__ import annotations

import argparse

from jaxtrail import fusion
from jaxtrail.fusion import dnn
from jaxtrail.stages.fuse import (  # noqa: F401  (re-exported for callers of the CLI module)
    COPIED_KEYS,
    SPLIT_KEYS,
    fuse_features,
    load_split,
    write_predictions,
)


def _names(text: str, allowed, what: str) -> list[str]:
    names = [t.strip() for t in text.split(",") if t.strip()]
    bad = [t for t in names if t not in allowed]
    if not names or bad:
        raise ValueError(f"--{what}: {bad or text!r} not in {sorted(allowed)}")
    return names


def run(args: argparse.Namespace) -> int:
    heads = _names(args.heads, fusion.HEADS, "heads")
    kinds = _names(args.inputs, fusion.INPUT_KEYS, "inputs")
    if args.seeds < 1:
        raise ValueError(f"--seeds: must be >= 1, got {args.seeds}")
    config = dnn.DNNConfig(max_epochs=args.dnn_max_epochs, batch_size=args.dnn_batch_size)
    fuse_features(args.features, args.out, heads=heads, kinds=kinds, seeds=args.seeds, seed=args.seed,
                  dnn_config=config)
    return 0


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "fuse", help="train the fusion heads and predict the test split",
        description="Train the fusion heads on extracted features, predict the test split.",
    )
    parser.add_argument("--features", required=True, help="FEATURES_DIR written by `jaxtrail extract`")
    parser.add_argument("--out", required=True, help="PRED_DIR to write")
    parser.add_argument("--heads", default="svm,softmax,dnn", help="comma list of svm,softmax,dnn")
    parser.add_argument("--inputs", default="decision,feature", help="comma list of decision,feature")
    parser.add_argument("--seeds", type=int, default=5, help="seeds per head (default 5)")
    parser.add_argument("--seed", type=int, default=0, help="root seed (default 0)")
    parser.add_argument("--dnn-max-epochs", type=int, default=300, help="DNN epoch cap (paper: 300)")
    parser.add_argument("--dnn-batch-size", type=int, default=128, help="DNN mini-batch size")
    parser.set_defaults(func=run)


__all__ = ["COPIED_KEYS", "SPLIT_KEYS", "fuse_features", "load_split", "register", "run", "write_predictions"]
