"""python experiments/fig_latency.py --run runs/quick

SF-Cooper Fig. 12 in kind: latency per decision over a run, decision/feature fusion with and
without the gate, and the Theorem 2 table. Needs the latency stage's JSON.

Reads the run's cached stage outputs under --run (with jaxtrail installed, or
PYTHONPATH=.), writes DEST/tables/fig_latency.md and DEST/figures/*.png (DEST = --dest, default
--run). The work is in jaxtrail.report and jaxtrail.figures.
"""

import sys

from jaxtrail import report


def main(argv=None) -> int:
    return report.run_experiment(
        argv, name="fig_latency", doc=__doc__, sections=("latency", "theorem2"), figure_keys=("latency",)
    )


if __name__ == "__main__":
    sys.exit(main())
