"""The ``jaxtrail`` command line: one subcommand per stage.

Each stage lives in ``jaxtrail/commands/<name>.py`` and exposes
``register(subparsers)``, which adds its parser and sets ``func`` (called with the
parsed ``argparse.Namespace``; its return value is the exit code).
"""

from __future__ import annotations

import argparse
import importlib
import sys

# Order is the order shown in ``jaxtrail --help``.
COMMAND_MODULES = (
    "jaxtrail.commands.reproduce",
    "jaxtrail.commands.world",
    "jaxtrail.commands.data",
    "jaxtrail.commands.train",
    "jaxtrail.commands.fuse",
    "jaxtrail.commands.analyze",
)


def build_parser() -> argparse.ArgumentParser:
    from jaxtrail import __version__

    parser = argparse.ArgumentParser(
        prog="jaxtrail",
        description="Cooperative ground/aerial trail following (DL-Cooper, SF-Cooper) in JAX.",
    )
    parser.add_argument("--version", action="version", version=f"jaxtrail {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    subparsers.required = True
    for module_name in COMMAND_MODULES:
        importlib.import_module(module_name).register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, FileExistsError) as err:
        print(f"jaxtrail {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
