"""python experiments/fig_limited_view.py --run runs/quick

SF-Cooper Figs. 5 and 6 in kind: accuracy as the limited-view test locations are added, for
every method (single robots, decision and feature fusion).

Reads the run's cached stage outputs under --run (with jaxtrail installed, or
PYTHONPATH=.), writes DEST/tables/fig_limited_view.md and DEST/figures/*.png (DEST = --dest, default
--run). The work is in jaxtrail.report and jaxtrail.figures.
"""

import sys

from jaxtrail import report


def main(argv=None) -> int:
    return report.run_experiment(
        argv, name="fig_limited_view", doc=__doc__, sections=("limited_view",), figure_keys=("fig5", "fig6")
    )


if __name__ == "__main__":
    sys.exit(main())
