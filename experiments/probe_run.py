"""python experiments/probe_run.py --run runs/quick [--splits train fusion test] [--folds 5]

The label-leak probe (jaxtrail.world.probe.side_probe: a linear classifier on 8x8 thumbnails,
cross-validated with folds disjoint by location) on a finished run's own limited-view pairs:
can the ground images tell ML from MR? Chance is the majority share printed beside it; the same
probe on the same pairs' aerial images (which show the trail) shows the probe has power. The
splits' limited-view pairs are pooled (a location of one split is never in a fold with itself in
another: locations are told apart by split). Reads the dataset the run's stages.json names;
writes nothing.
"""

import argparse
import sys

import numpy as np

from jaxtrail import contracts, data
from jaxtrail.world import probe


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="experiments/probe_run.py", description=__doc__.strip().split("\n\n")[0])
    parser.add_argument("--run", required=True, help="a finished jaxtrail reproduce folder (with stages.json)")
    parser.add_argument("--splits", nargs="+", default=["train", "fusion", "test"],
                        help="the splits whose limited-view pairs are probed, pooled")
    parser.add_argument("--folds", type=int, default=5, help="location-disjoint folds")
    args = parser.parse_args(argv)
    data_dir = contracts.run_stages(args.run)["data_dir"]
    pooled = {key: [] for key in ("ground", "aerial", "label", "location")}
    for i, split in enumerate(args.splits):
        arrays = data.load_arrays(data_dir, split)
        limited = np.asarray(arrays["limited_view"], bool)
        for key in ("ground", "aerial", "label"):
            pooled[key].append(np.asarray(arrays[key])[limited])
        pooled["location"].append(i * 1_000_000 + np.asarray(arrays["location"])[limited])
    pooled = {key: np.concatenate(values) for key, values in pooled.items()}
    label, location = pooled["label"], pooled["location"]
    if not label.size:
        parser.error(f"{data_dir} {' '.join(args.splits)}: no limited-view pairs to probe")
    locations = np.unique(location).size
    if locations < args.folds:
        parser.error(f"--folds: {args.folds} folds need as many locations; the split has {locations}")
    chance = np.bincount(label).max() / label.size
    print(f"{data_dir} {'+'.join(args.splits)}: {label.size} limited-view pairs at {locations} locations; "
          f"majority share {100 * chance:.1f}%")
    for view in ("ground", "aerial"):
        accuracy, folds = probe.side_probe(pooled[view], label, location, folds=args.folds)
        print(f"{view} images: probe accuracy {100 * accuracy:.1f}% (folds {', '.join(f'{100 * f:.1f}' for f in folds)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
