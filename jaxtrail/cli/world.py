"""``jaxtrail world preview``: a PNG mosaic of rendered pairs.

    jaxtrail world preview --out preview.png --n 16 --world.trail-contrast 0.5

Every field of the world section is a flag (``--world.beta-deg``; the short form
``--image-size`` too), its default the quick profile's (``RunConfig().world``). Parses the
line and calls :func:`jaxtrail.world.preview.write_preview`.
"""

from __future__ import annotations

import dataclasses
import sys

from jaxtrail import configs, world
from jaxtrail.cli import flags

#: Short flags kept for the world section's fields, and the field each one sets.
SHORT_FLAGS = {"--image-size": "--world.image-size"}
_DEFAULTS = configs.RunConfig()


@dataclasses.dataclass(frozen=True)
class PreviewArgs:
    """Writes a PNG mosaic of sampled pairs, each ground image above its aerial partner."""

    out: str
    """Output PNG file."""
    n: int = 16
    """Number of pairs."""
    seed: int = _DEFAULTS.data.seed
    """Seed of the sampled pairs (default: the data section's world seed)."""
    limited_view_fraction: float = 0.25
    """Share of the pairs drawn as limited-view poses."""
    world: world.WorldConfig = _DEFAULTS.world
    """The world's knobs (defaults: the quick profile's)."""

    def __post_init__(self):
        if self.n < 1:
            raise ValueError(f"--n: must be >= 1, got {self.n}")
        if not 0.0 <= self.limited_view_fraction <= 1.0:
            raise ValueError(f"--limited-view-fraction: must be in [0, 1], got {self.limited_view_fraction}")


ACTIONS = {"preview": PreviewArgs}
DESCRIPTION = "The synthetic paired ground/aerial world (docs/METHOD.md, Data)."


def parse(argv: list[str]) -> PreviewArgs:
    """The action and options of a ``jaxtrail world`` line."""
    return flags.parse_action(ACTIONS, argv, prog="jaxtrail world", short_flags=SHORT_FLAGS,
                              description=flags.describe(DESCRIPTION, short_flags=SHORT_FLAGS))


def main(argv: list[str]) -> int:
    """``jaxtrail world preview``: parse, render and write the mosaic."""
    from jaxtrail.world.preview import write_preview

    args = parse(argv)
    done = write_preview(args.out, args.n, args.world, seed=args.seed, limited_view_fraction=args.limited_view_fraction)
    (h, w), counts = done["image_size"], done["label_counts"]
    print(f"wrote {args.out}: {args.n} pairs at {h}x{w} (ML {counts[0]}, GS {counts[1]}, MR {counts[2]}; "
          f"limited view {done['limited_view']})")
    return 0


def register(subparsers) -> None:
    """Lists the command in ``jaxtrail --help`` (its arguments are parsed by :func:`parse`)."""
    flags.passthrough(subparsers, "world", "the synthetic paired ground/aerial world (preview)", main)


__all__ = ["ACTIONS", "PreviewArgs", "SHORT_FLAGS", "main", "parse", "register"]


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
