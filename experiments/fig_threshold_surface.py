"""python experiments/fig_threshold_surface.py --run runs/quick

SF-Cooper Fig. 7 in kind: the SVM's accuracy over thresholds x limited-view locations, as a
heat map and a line family.

Reads the run's cached stage outputs under --run (with jaxtrail installed, or
PYTHONPATH=.), writes DEST/tables/fig_threshold_surface.md and DEST/figures/*.png (DEST = --dest, default
--run). The work is in jaxtrail.report and jaxtrail.figures.
"""

import sys

from jaxtrail import report


def main(argv=None) -> int:
    return report.run_experiment(
        argv, name="fig_threshold_surface", doc=__doc__, sections=("threshold_surface",), figure_keys=("fig7",)
    )


if __name__ == "__main__":
    sys.exit(main())
