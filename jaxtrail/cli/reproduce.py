"""``jaxtrail reproduce``: the papers' experiments end to end, on the synthetic world by default.

    jaxtrail reproduce --config quick --fusion.svm.C 100 --classifier.train.epochs 3

Every field of :class:`jaxtrail.configs.RunConfig` is a flag (by its dotted path;
``jaxtrail reproduce --help`` lists them all, with the chosen profile's defaults);
``--config`` picks the defaults: a profile name or a run's ``config.json``.
"""

from __future__ import annotations

import argparse
import os
import sys
import textwrap

#: Short flags kept for the common settings, and the config field each one sets.
SHORT_FLAGS = {
    "--data-dir": "--data.data-dir",
    "--manual-dir": "--data.manual-dir",
    "--image-size": "--data.image-size",
    "--world-seed": "--data.seed",
    "--train-epochs": "--classifier.train.epochs",
    "--fusion-seeds": "--fusion.seeds",
    "--dnn-max-epochs": "--fusion.dnn.max-epochs",
}

DESCRIPTION = "\n\n".join([
    "Runs every stage of the papers' experiments (data, classifiers, extraction, fusion heads, latency, "
    "surface and theorems, report), each cached under OUT and skipped when nothing it depends on changed, "
    "and writes OUT/config.json, OUT/REPORT.md, OUT/results.json and OUT/figures/.",
    "--config NAME|FILE picks the defaults: a profile (quick: CPU minutes; paper: the papers' sizes, a GPU) "
    "or a run's config.json, to run it again. Every field below overrides them.",
    "Short forms: " + ", ".join(f"{k} = {v}" for k, v in SHORT_FLAGS.items()) + ".",
])


def _expand(argv: list[str]) -> list[str]:
    out = []
    for arg in argv:
        name, eq, value = arg.partition("=")
        out.append(SHORT_FLAGS.get(name, name) + eq + value if name in SHORT_FLAGS else arg)
    return out


def parse(argv: list[str]):
    """The :class:`jaxtrail.configs.RunConfig` of a ``jaxtrail reproduce`` command line."""
    os.environ.setdefault("PYTHON_TYRO_UTF8_BOXES", "False")  # plain help text
    os.environ.setdefault("PYTHON_TYRO_ANSI_CODES", "False")
    import tyro

    from jaxtrail import configs

    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--config", "--profile", default="quick")
    known, rest = pre.parse_known_args(argv)
    if known.config in configs.PROFILES:
        base = configs.profile(known.config)
    elif known.config.endswith(".json") or os.path.exists(known.config):
        base = configs.load(known.config)
    else:
        raise ValueError(f"--config: {known.config!r} is neither a profile ({', '.join(configs.PROFILES)}) "
                         "nor a config.json")
    description = "\n\n".join(textwrap.fill(part, 80) for part in DESCRIPTION.split("\n\n"))
    description += f"\n\nDefaults shown: --config {known.config}."
    return tyro.cli(configs.RunConfig, default=base, args=_expand(rest), prog="jaxtrail reproduce",
                    description=description)


def main(argv: list[str]) -> int:
    from jaxtrail import pipeline

    pipeline.reproduce(parse(argv))
    return 0


def register(subparsers) -> None:
    """Lists the command in ``jaxtrail --help`` (its arguments are parsed by :func:`parse`)."""
    parser = subparsers.add_parser("reproduce", add_help=False, help="run every stage and write the report",
                                   description=DESCRIPTION)
    parser.add_argument("args", nargs=argparse.REMAINDER)
    parser.set_defaults(func=lambda args: main(args.args))


__all__ = ["SHORT_FLAGS", "main", "parse", "register"]


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
