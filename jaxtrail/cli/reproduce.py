"""``jaxtrail reproduce``: the papers' experiments end to end, on the synthetic world by default.

    jaxtrail reproduce --config quick --fusion.svm.C 100 --classifier.train.epochs 3
    jaxtrail reproduce --config paper --estimate      # the projected time here, nothing trained

Every field of :class:`jaxtrail.configs.RunConfig` is a flag (by its dotted path;
``jaxtrail reproduce --help`` lists them all, with the chosen profile's defaults);
``--config`` picks the defaults: a profile name or a run's ``config.json`` (which runs into the
run folder that holds it, wherever it was first written, unless ``--out`` names another).
``--estimate`` (and ``--estimate-epoch``) measure instead of running: :mod:`jaxtrail.estimate`.
"""

from __future__ import annotations

import argparse
import os
import sys

from jaxtrail.cli import flags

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
#: Flags that measure instead of running, and what each adds.
ESTIMATE_FLAGS = {
    "--estimate": "measure a few training and extraction steps at the config's sizes and print the projected "
                  "time of the whole run on this machine (on the GPU too where there is one); nothing is trained",
    "--estimate-epoch": "the same, then train one whole epoch of the ground classifier on random images of the "
                        "train split's size and print its images per second and the projected time of all epochs",
}

DESCRIPTION = flags.describe(
    "Runs every stage of the papers' experiments (data, classifiers, extraction, threshold, fusion heads, latency, "
    "surface and theorems, report), each cached under OUT and skipped when nothing it depends on changed, "
    "and writes OUT/config.json, OUT/REPORT.md, OUT/results.json and OUT/figures/.",
    "--config NAME|FILE picks the defaults: a profile (quick: CPU minutes; paper: the papers' sizes, a GPU; "
    "paper-smoke: the paper profile on a few locations, one epoch, CPU minutes) or a run's config.json, to run "
    "it again (into the run folder that holds it, unless --out names another). Every field below overrides "
    "them.",
    " ".join(f"{flag}: {what}." for flag, what in ESTIMATE_FLAGS.items()),
    short_flags=SHORT_FLAGS)


def parse(argv: list[str]):
    """The :class:`jaxtrail.configs.RunConfig` of a ``jaxtrail reproduce`` command line."""
    from jaxtrail import configs

    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--config", "--profile", default="quick")
    known, rest = pre.parse_known_args(argv)
    if known.config in configs.PROFILES:
        base = configs.profile(known.config)
    elif known.config.endswith(".json") or os.path.exists(known.config):
        base = configs.load(known.config)
        base = configs.replace(base, out=run_folder_of(known.config) or base.out)
    else:
        raise ValueError(f"--config: {known.config!r} is neither a profile ({', '.join(configs.PROFILES)}) "
                         "nor a config.json")
    return flags.parse(configs.RunConfig, rest, prog="jaxtrail reproduce", default=base, short_flags=SHORT_FLAGS,
                       description=DESCRIPTION + f"\n\nDefaults shown: --config {known.config}.")


def run_folder_of(config: str) -> str | None:
    """The run folder that holds the config file ``config`` (``RUN/config.json``), or None where
    its folder is no run folder (a config file of one's own: its ``out`` stands).

    A run's ``config.json`` records the ``out`` the run was written to; a copied or moved run's
    names the old place, so the run continues where its config file is, not there.
    """
    from jaxtrail import pipeline

    folder = os.path.dirname(config) or os.curdir
    if os.path.basename(config) != pipeline.CONFIG_FILE or not pipeline.is_run_folder(folder):
        return None
    return folder


def main(argv: list[str]) -> int:
    measure = [a for a in argv if a in ESTIMATE_FLAGS]
    cfg = parse([a for a in argv if a not in ESTIMATE_FLAGS])
    if measure:
        import logging

        from jaxtrail import estimate

        log = logging.getLogger("jaxtrail.estimate").info
        print(estimate.format_estimate(estimate.estimate(cfg, log=log)), flush=True)
        if "--estimate-epoch" in measure:
            print(estimate.format_epoch(estimate.time_epoch(cfg, progress=cfg.progress)))
        return 0
    from jaxtrail import pipeline

    pipeline.reproduce(cfg)
    return 0


def register(subparsers) -> None:
    """Lists the command in ``jaxtrail --help`` (its arguments are parsed by :func:`parse`)."""
    flags.passthrough(subparsers, "reproduce", "run every stage and write the report", main)


__all__ = ["ESTIMATE_FLAGS", "SHORT_FLAGS", "main", "parse", "register", "run_folder_of"]


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
