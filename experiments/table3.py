"""python experiments/table3.py --run runs/quick

SF-Cooper Table 3 in kind: ground, aerial and every fusion head x input, mean +- std over
the seeds, on the basic test set at threshold 1 (every pair fused), beside the paper's numbers.

Reads the run's cached stage outputs under --run (with jaxtrail installed, or
PYTHONPATH=.), writes DEST/tables/table3.md (DEST = --dest, default
--run). The work is in jaxtrail.report and jaxtrail.figures.
"""

import sys

from jaxtrail import report


def main(argv=None) -> int:
    return report.run_experiment(
        argv, name="table3", doc=__doc__, sections=("table3",), figure_keys=()
    )


if __name__ == "__main__":
    sys.exit(main())
