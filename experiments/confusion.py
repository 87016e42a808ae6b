"""python experiments/confusion.py --run runs/quick

Confusion matrices like SF-Cooper Tables 4 to 7 (SVM decision and DNN feature fusion, basic
and limited-view test pairs), beside the paper's counts.

Reads the run's cached stage outputs under --run (with jaxtrail installed, or
PYTHONPATH=.), writes DEST/tables/confusion.md (DEST = --dest, default
--run). The work is in jaxtrail.report and jaxtrail.figures.
"""

import sys

from jaxtrail import report


def main(argv=None) -> int:
    return report.run_experiment(
        argv, name="confusion", doc=__doc__, sections=("confusion",), figure_keys=()
    )


if __name__ == "__main__":
    sys.exit(main())
