"""``jaxtrail drive``: a finished run's classifiers and heads follow the papers' courses.

    jaxtrail drive --run runs/quick --course zigzag300 --policies ground gated always --episodes 4 --out runs/drive

Every field of the drive section is a flag (``--drive.episodes``; the short forms of
:data:`SHORT_FLAGS` too), its default the run's own (its ``config.json``; the quick profile,
``RunConfig()``, for a run without one). Parses the line and calls
:func:`jaxtrail.stages.drive.run_drive`.
"""

from __future__ import annotations

import dataclasses
import sys

from jaxtrail import configs
from jaxtrail.cli import flags

#: Short flags kept for the drive section's fields, and the field each one sets.
SHORT_FLAGS = {
    "--course": "--drive.courses",
    "--policies": "--drive.policies",
    "--episodes": "--drive.episodes",
    "--combos": "--drive.combos",
    "--latency": "--drive.latency",
    "--thresholds": "--drive.threshold-grid",
    "--grid-combos": "--drive.grid-combos",
    "--grid-latency": "--drive.grid-latency",
    "--disturbances": "--drive.disturbance-rate",
    "--disturbance-deg": "--drive.disturbance-deg",
    "--disturbance-min-gap": "--drive.disturbance-min-gap-m",
    "--max-heading-error": "--drive.max-heading-error-deg",
    "--heading-hold": "--drive.heading-hold-s",
    "--recovery-heading": "--drive.recovery-heading-deg",
    "--recovery-lateral": "--drive.recovery-lateral-m",
    "--turn-slowdown": "--drive.turn-slowdown",
    "--max-cycle": "--drive.max-cycle-s",
    "--same-command": "--drive.same-command",
    "--no-video": "--drive.no-video",
}
DESCRIPTION = ("The run's classifiers and fusion heads drive the papers' courses: every policy row x episode of "
               "a course in one vmapped call. Writes OUT/drive.json, OUT/metrics.csv (course x policy x episode), "
               "OUT/trajectories.npz and OUT/figures/ (trajectories, interventions against latency over the gate's "
               "thresholds, a GIF of one gated episode). Settings not given are the run's (its config.json).")


@dataclasses.dataclass(frozen=True)
class DriveArgs:
    """``jaxtrail drive``'s options."""

    run: str
    """A finished jaxtrail reproduce folder (its stages.json and config.json)."""
    out: str
    """Folder to write."""
    seed: int | None = None
    """Scenery and episode seed (None: the run's)."""
    drive: configs.DriveConfig = configs.DriveConfig()
    """The closed loop's settings (defaults: the run's)."""


def parse(argv: list[str]) -> tuple[DriveArgs, configs.RunConfig]:
    """The options of a ``jaxtrail drive`` line and the run's config."""
    cfg = flags.run_config(flags.pre_parse(argv, "--run"))
    import tyro

    default = DriveArgs(run=tyro.MISSING, out=tyro.MISSING, drive=cfg.drive)
    args = flags.parse(DriveArgs, argv, prog="jaxtrail drive", default=default, short_flags=SHORT_FLAGS,
                       description=flags.describe(DESCRIPTION, short_flags=SHORT_FLAGS))
    return args, cfg


def main(argv: list[str]) -> int:
    """``jaxtrail drive``: check the folders, drive, write OUT as a unit (a failed or killed
    drive leaves the previous drive's files there, never a mix: :func:`jaxtrail.io.output_unit`)."""
    import logging

    from jaxtrail import contracts, io, pipeline
    from jaxtrail.stages.drive import OUTPUT_FILES, run_drive

    args, cfg = parse(argv)
    pipeline.check_outside_runs(args.out, "drive --out")
    stages = {name: contracts.stage_folder(args.run, name)
              for name in ("train_ground", "train_aerial", "extract", "threshold", "fuse", "latency")}
    log = logging.getLogger("jaxtrail.stages.drive")  # run_drive's own
    with io.output_unit(args.out, OUTPUT_FILES, "drive --out") as scratch:
        run_drive(str(scratch), features_dir=stages["extract"], predictions_dir=stages["fuse"],
                  latency_dir=stages["latency"], ground_run=stages["train_ground"], aerial_run=stages["train_aerial"],
                  fusion_cfg=cfg.fusion, world_cfg=cfg.world, drive_cfg=args.drive, latency_cfg=cfg.latency,
                  seed=cfg.seed if args.seed is None else args.seed, threshold_dir=stages["threshold"],
                  log=lambda message: log.info(message.replace(str(scratch), str(args.out))))
    return 0


def register(subparsers) -> None:
    """Lists the command in ``jaxtrail --help`` (its arguments are parsed by :func:`parse`)."""
    flags.passthrough(subparsers, "drive", "drive a finished run's policies on the papers' courses (closed loop)", main)


__all__ = ["DriveArgs", "SHORT_FLAGS", "main", "parse", "register"]


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
