"""``jaxtrail world preview``: a PNG mosaic of rendered pairs."""

from __future__ import annotations

import argparse
import dataclasses


def register(subparsers) -> None:
    world = subparsers.add_parser("world", help="the synthetic paired ground/aerial world")
    world_sub = world.add_subparsers(dest="world_command", metavar="ACTION")
    world_sub.required = True
    preview = world_sub.add_parser("preview", help="write a PNG mosaic of sample pairs")
    preview.add_argument("--out", required=True, help="output PNG file")
    preview.add_argument("--n", type=int, default=16, help="number of pairs (default 16)")
    preview.add_argument("--seed", type=int, default=0)
    preview.add_argument("--image-size", type=int, nargs=2, metavar=("H", "W"), default=None,
                         help="image size (default: the default world's, 48 48)")
    preview.add_argument("--limited-view-fraction", type=float, default=0.25,
                         help="fraction of pairs drawn as limited-view poses (default 0.25)")
    preview.set_defaults(func=run_preview)


def run_preview(args: argparse.Namespace) -> int:
    import jax
    import numpy as np

    from jaxtrail import world
    from jaxtrail.world.preview import mosaic, write_png

    if args.n < 1:
        raise ValueError(f"--n must be >= 1, got {args.n}")
    config = world.default_config()
    if args.image_size is not None:
        config = dataclasses.replace(config, image_size=tuple(args.image_size))
    world.validate(config)
    pairs = jax.device_get(world.sample_pairs(jax.random.PRNGKey(args.seed), args.n, config,
                                              pairs_per_location=4,
                                              limited_view_fraction=args.limited_view_fraction))
    image = mosaic(pairs["ground"], pairs["aerial"], pairs["label"], pairs["alpha_deg"],
                   pairs["limited_view"], columns=min(8, args.n))
    write_png(args.out, image)
    counts = np.bincount(pairs["label"], minlength=3)
    print(f"wrote {args.out}: {args.n} pairs at {config.image_size[0]}x{config.image_size[1]} "
          f"(ML {counts[0]}, GS {counts[1]}, MR {counts[2]}; limited view {int(pairs['limited_view'].sum())})")
    return 0
