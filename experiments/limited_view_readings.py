"""python experiments/limited_view_readings.py --runs runs/quick runs/quick-turned

The papers' claims on several finished runs side by side, e.g. the two readings of limited view:
``jaxtrail reproduce --out runs/quick`` (the aerial robot keeps a basic pose, as the papers collected
their set) and ``jaxtrail reproduce --world.limited-view-aerial turned --out runs/quick-turned``
(both robots turn). Reads each run's ``results.json`` and writes DEST/tables/limited_view_readings.md
(DEST = --dest, default the first run) and prints it. The work is in
jaxtrail.report.sections.claims.render_comparison.
"""

import argparse
import os
import sys

from jaxtrail import io
from jaxtrail.report.sections.claims import render_comparison


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="experiments/limited_view_readings.py",
                                     description=__doc__.strip().split("\n\n")[0])
    parser.add_argument("--runs", nargs="+", required=True, help="finished run folders (each with results.json)")
    parser.add_argument("--dest", default=None, help="where tables/ goes (default: the first run)")
    args = parser.parse_args(argv)
    runs = {}
    for run in args.runs:
        path = os.path.join(run, "results.json")
        if not os.path.isfile(path):
            parser.error(f"{path}: no such file (run jaxtrail reproduce --out {run} first)")
        runs[os.path.basename(os.path.normpath(run)) or run] = io.read_json(path, "results")
    text = render_comparison(runs)
    dest = os.path.join(args.dest or args.runs[0], "tables", "limited_view_readings.md")
    io.write_bytes(dest, (text + "\n").encode())
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
