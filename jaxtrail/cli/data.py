"""``jaxtrail data build`` and ``jaxtrail data info``: datasets on disk.

Examples::

    jaxtrail data build --source synthetic --preset quick --seed 0 --data-dir runs/data
    jaxtrail data build --source folder --manual-dir ~/pairs --data-dir runs/real
    jaxtrail data build --source idsia --manual-dir ~/idsia --data-dir runs/idsia \\
        --test-runs 010 011 012
    jaxtrail data info --data-dir runs/data

Each action's options are a dataclass parsed by tyro (:func:`jaxtrail.cli.flags.parse_action`),
each field's docstring its help text. A build's own options: the data section
(:class:`jaxtrail.configs.DataConfig`) says what ``jaxtrail reproduce`` reads, not what a
build writes, so its fields are not flags here; the build's world preset, seed, real-data
folder and image size take their defaults from it (``RunConfig().data``). The choices of
``--source`` are :data:`jaxtrail.specs.DataSource`. Parses the line and calls
:func:`jaxtrail.data.build` or :func:`jaxtrail.data.info`.
"""

from __future__ import annotations

import dataclasses
import json
import sys

from jaxtrail import configs, specs
from jaxtrail.cli import flags

_DATA = configs.RunConfig().data  # the data section's defaults (the quick profile's)


@dataclasses.dataclass(frozen=True)
class BuildArgs:
    """Writes a paired_trails dataset (TFDS array_record) into --data-dir."""

    source: specs.DataSource
    """Where the pairs come from: the synthetic world, a folder of pairs (docs/DATA.md) or the IDSIA trail runs."""
    data_dir: str
    """Where the dataset is written."""
    preset: str = _DATA.preset
    """World preset (synthetic): its splits' sizes and its world."""
    seed: int = _DATA.seed
    """World seed (synthetic); the same seed gives a byte-identical dataset."""
    manual_dir: str | None = _DATA.manual_dir
    """The real-data layout's root (folder, idsia); never modified."""
    image_size: tuple[int, int] | None = _DATA.image_size
    """Stored (H, W) of real images (None: 224 224)."""
    test_runs: tuple[str, ...] | None = None
    """IDSIA runs for the test split, e.g. 010 011 012 (None: the last quarter of the runs)."""
    fusion_runs: tuple[str, ...] | None = None
    """IDSIA runs for the fusion split (None: no fusion split)."""
    compress: bool = False
    """Zlib-compress the stored images (smaller files, slower reads)."""
    overwrite: bool = False
    """Replace an existing dataset of the same config."""
    workers: int | None = None
    """Image decoding threads (real data; None: the builder's choice)."""
    follow_external_links: bool = False
    """Read symlinks in --manual-dir that point outside it (default: such a link is an error)."""
    allow_missing_classes: bool = False
    """IDSIA: build even if a camera (class) has no frames in any run, or a split has one class."""

    def __post_init__(self):
        for name in ("test_runs", "fusion_runs"):
            if getattr(self, name) == ():
                raise ValueError(f"--{name.replace('_', '-')}: give at least one run (or leave the option out)")


@dataclasses.dataclass(frozen=True)
class InfoArgs:
    """Prints split sizes, class balance, locations and the limited-view share of a dataset."""

    data_dir: str
    """Folder built by jaxtrail data build."""
    config: str | None = None
    """Which dataset, where the folder holds several (None: the only one)."""
    json: bool = False
    """Print the whole summary as JSON."""


ACTIONS = {"build": BuildArgs, "info": InfoArgs}
DESCRIPTION = "Builds and inspects the paired_trails datasets the classifiers train on (docs/DATA.md)."


def parse(argv: list[str]) -> BuildArgs | InfoArgs:
    """The action and options of a ``jaxtrail data`` line."""
    return flags.parse_action(ACTIONS, argv, prog="jaxtrail data", description=flags.describe(DESCRIPTION))


def main(argv: list[str]) -> int:
    """``jaxtrail data``: parse, build or describe a dataset."""
    from jaxtrail import data  # lazily: tensorflow-datasets

    args = parse(argv)
    if isinstance(args, InfoArgs):
        summary = data.info(args.data_dir, config=args.config)
        print(json.dumps(summary, indent=2) if args.json else data.format_info(summary))
        return 0
    path = data.build(args.source, args.data_dir, preset=args.preset, seed=args.seed, manual_dir=args.manual_dir,
                      image_size=args.image_size, test_runs=args.test_runs, fusion_runs=args.fusion_runs, compress=args.compress, overwrite=args.overwrite, num_workers=args.workers,
                      follow_external_links=args.follow_external_links,
                      allow_missing_classes=args.allow_missing_classes)
    print(f"built {path}")
    print(data.format_info(data.info(path)))
    return 0


def register(subparsers) -> None:
    """Lists the command in ``jaxtrail --help`` (its arguments are parsed by :func:`parse`)."""
    flags.passthrough(subparsers, "data", "build and inspect datasets on disk", main)


__all__ = ["ACTIONS", "BuildArgs", "InfoArgs", "main", "parse", "register"]


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
