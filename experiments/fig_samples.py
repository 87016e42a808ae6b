"""python experiments/fig_samples.py --run runs/quick

A mosaic of test pairs with their true and predicted labels, including pairs where fusion
corrected the ground robot (the papers' Figs. 8 to 10). Needs the run's data dir.

Reads the run's cached stage outputs under --run (with jaxtrail installed, or
PYTHONPATH=.), writes DEST/tables/fig_samples.md and DEST/figures/*.png (DEST = --dest, default
--run). The work is in jaxtrail.report and jaxtrail.figures.
"""

import sys

from jaxtrail import report


def main(argv=None) -> int:
    return report.run_experiment(
        argv, name="fig_samples", doc=__doc__, sections=("samples",), figure_keys=("samples",)
    )


if __name__ == "__main__":
    sys.exit(main())
