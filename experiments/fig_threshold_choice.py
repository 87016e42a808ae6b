"""python experiments/fig_threshold_choice.py --run runs/quick

DL-Cooper eq. 7: the curve f(t) with the threshold it picks, what that threshold gives, and
the Theorem 1 table there and at 1.

Reads the run's cached stage outputs under --run (with jaxtrail installed, or
PYTHONPATH=.), writes DEST/tables/fig_threshold_choice.md and DEST/figures/*.png (DEST = --dest, default
--run). The work is in jaxtrail.report and jaxtrail.figures.
"""

import sys

from jaxtrail import report


def main(argv=None) -> int:
    return report.run_experiment(
        argv, name="fig_threshold_choice", doc=__doc__, sections=("threshold_choice", "theorem1"),
        figure_keys=("threshold",),
    )


if __name__ == "__main__":
    sys.exit(main())
