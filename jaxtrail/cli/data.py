"""``jaxtrail data build`` and ``jaxtrail data info``: datasets on disk.

Examples::

    jaxtrail data build --source synthetic --preset quick --seed 0 --data-dir runs/data
    jaxtrail data build --source folder --manual-dir ~/pairs --data-dir runs/real
    jaxtrail data build --source idsia --manual-dir ~/idsia --data-dir runs/idsia \
        --test-runs 010 011 012
    jaxtrail data info --data-dir runs/data
"""

from __future__ import annotations

import argparse
import json


def _build(args: argparse.Namespace) -> int:
    from jaxtrail import data

    path = data.build(
        args.source, args.data_dir, preset=args.preset, seed=args.seed,
        manual_dir=args.manual_dir,
        image_size=None if args.image_size is None else tuple(args.image_size),
        test_runs=args.test_runs, fusion_runs=args.fusion_runs, compress=args.compress,
        overwrite=args.overwrite, num_workers=args.workers,
        follow_external_links=args.follow_external_links,
        allow_missing_classes=args.allow_missing_classes,
    )
    print(f"built {path}")
    print(data.format_info(data.info(path)))
    return 0


def _info(args: argparse.Namespace) -> int:
    from jaxtrail import data

    summary = data.info(args.data_dir, config=args.config)
    print(json.dumps(summary, indent=2) if args.json else data.format_info(summary))
    return 0


def register(subparsers) -> None:
    """Adds the ``data`` command (with ``build`` and ``info``) to the CLI."""
    parser = subparsers.add_parser("data", help="build and inspect datasets on disk",
                                   description=__doc__,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    actions = parser.add_subparsers(dest="data_command", metavar="ACTION")
    actions.required = True

    build = actions.add_parser("build", help="write a paired_trails dataset (TFDS array_record)")
    build.add_argument("--source", required=True, choices=("synthetic", "folder", "idsia"))
    build.add_argument("--data-dir", required=True, help="where the dataset is written")
    build.add_argument("--preset", default="quick", help="world preset (synthetic)")
    build.add_argument("--seed", type=int, default=0, help="world seed (synthetic)")
    build.add_argument("--manual-dir", default=None,
                       help="the real-data layout's root (folder, idsia); never modified")
    build.add_argument("--image-size", type=int, nargs=2, metavar=("H", "W"), default=None,
                       help="stored size of real images (default 224 224)")
    build.add_argument("--test-runs", nargs="+", metavar="RUN", default=None,
                       help="IDSIA runs for test, e.g. 010,011,012 (default: last quarter)")
    build.add_argument("--fusion-runs", nargs="+", metavar="RUN", default=None,
                       help="IDSIA runs for the fusion split (default: none)")
    build.add_argument("--compress", action="store_true", help="zlib-compress stored images")
    build.add_argument("--overwrite", action="store_true", help="replace an existing dataset")
    build.add_argument("--workers", type=int, default=None, help="image decoding threads")
    build.add_argument("--follow-external-links", action="store_true",
                       help="read symlinks in --manual-dir that point outside it (default: an error)")
    build.add_argument("--allow-missing-classes", action="store_true",
                       help="IDSIA: build even if a camera (class) has no frames in any run, "
                            "or a split has one class")
    build.set_defaults(func=_build)

    info = actions.add_parser("info", help="split sizes, class balance, locations, limited view")
    info.add_argument("--data-dir", required=True)
    info.add_argument("--config", default=None, help="which dataset, if the dir holds several")
    info.add_argument("--json", action="store_true", help="print the full summary as JSON")
    info.set_defaults(func=_info)
