"""``jaxtrail sweep``: a grid x seeds of one fusion head on a finished run's features.

    jaxtrail sweep --run runs/quick --head svm --input decision --grid C=1,10,100,5000 gamma=0.005,0.05,0.5 --seeds 5 --out runs/sweep-svm

Every field of the fusion section is a flag (``--fusion.svm.tol``; ``--seeds`` for
``--fusion.seeds``, the seeds per grid point: one for the SVM, whose fit ignores the seed),
its default the run's own (its
``config.json``; the quick profile, ``RunConfig()``, for ``--features`` or a run without
one); the swept hyperparameters are ``--grid``'s. Parses the line and calls
:func:`jaxtrail.stages.sweep.run_sweep`.
"""

from __future__ import annotations

import dataclasses
import sys

from jaxtrail import configs
from jaxtrail.cli import flags

#: Short flags kept for the fusion section's fields, and the field each one sets.
SHORT_FLAGS = {"--seeds": "--fusion.seeds"}


@dataclasses.dataclass(frozen=True)
class SweepArgs:
    """``jaxtrail sweep``'s options."""

    head: configs.HeadName
    """The fusion head to sweep."""
    input: configs.InputKind
    """Its inputs: decision (3+3 probabilities) or feature (both vectors)."""
    out: str
    """Folder to write."""
    run: str | None = None
    """A jaxtrail reproduce folder (its stages.json and config.json)."""
    features: str | None = None
    """Or a FEATURES_DIR (fusion.npz or train.npz, and test.npz)."""
    grid: tuple[str, ...] = ()
    """Hyperparameters to sweep, NAME=V1,V2: C=1,10 gamma=0.005,0.05 (SVM), l2=1e-4,1e-3 (SOFTMAX, DNN), learning_rate=0.1,0.7 (DNN); none: seeds only."""
    seed: int | None = None
    """Root seed (None: the run's)."""
    fusion: configs.FusionConfig = configs.RunConfig().fusion
    """The head's options not swept, and fusion.seeds seeds per grid point (defaults: the run's)."""


DESCRIPTION = ("Fits every (grid point x seed) member of one fusion head on a finished run's features in one "
               "compiled call, and writes OUT/sweep.csv (member x threshold x subset), OUT/summary.json, OUT/sweep.png "
               "(best-threshold accuracy over the grid) and OUT/SWEEP.md. Head options not swept are the run's "
               "(its config.json). The SVM's fit ignores the seed: one member per grid point, whatever --seeds.")


def parse(argv: list[str]) -> tuple[SweepArgs, configs.RunConfig]:
    """The options of a ``jaxtrail sweep`` line and the run's config."""
    import tyro

    cfg = flags.run_config(flags.pre_parse(argv, "--run"))
    default = SweepArgs(head=tyro.MISSING, input=tyro.MISSING, out=tyro.MISSING, fusion=cfg.fusion)
    args = flags.parse(SweepArgs, argv, prog="jaxtrail sweep", default=default, short_flags=SHORT_FLAGS,
                       description=flags.describe(DESCRIPTION, short_flags=SHORT_FLAGS))
    return args, cfg


def main(argv: list[str]) -> int:
    """``jaxtrail sweep``: parse, fit the grid, write the sweep."""
    from jaxtrail import contracts, pipeline, sweep
    from jaxtrail.stages.sweep import run_sweep

    args, cfg = parse(argv)
    pipeline.check_outside_runs(args.out, "sweep --out")
    if (args.run is None) == (args.features is None):
        raise ValueError("give --run (a reproduce folder) or --features (a FEATURES_DIR), one of them")
    features = contracts.stage_folder(args.run, "extract") if args.run is not None else args.features
    run_sweep(features, args.out, head=args.head, input_kind=args.input, grid=sweep.parse_grid(list(args.grid)),
              seeds=args.fusion.seeds, seed=cfg.seed if args.seed is None else args.seed, fusion_cfg=args.fusion)
    return 0


def register(subparsers) -> None:
    """Lists the command in ``jaxtrail --help`` (its arguments are parsed by :func:`parse`)."""
    flags.passthrough(subparsers, "sweep", "fit a grid x seeds of one head in one call, with its accuracy surface", main)


__all__ = ["SHORT_FLAGS", "SweepArgs", "main", "parse", "register"]


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
