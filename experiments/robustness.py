"""python experiments/robustness.py --run runs/quick --sensor-noise 0.0 0.04 0.12 0.24 --shadow-density 0.0 0.2 0.5 --out runs/robustness

Accuracy of a finished run's ground and aerial classifiers and of the gated fusion (SOFTMAX
on decisions, at the run's eq. 7 threshold) over a grid of sensor noise x shadow density:
the same test pairs rendered under every grid point in one vmapped call, each classifier
over all images in one call (jaxtrail.stages.robustness). Writes OUT/robustness.json and
OUT/robustness.png and prints the table. The pairs are world.sample_pairs' (every pose,
including those near a class boundary that the dataset splits leave out), so the accuracies
run below the run's test split; compare grid points with each other.
"""

import argparse

from jaxtrail.cli import setup_logging
from jaxtrail.stages.robustness import run_robustness


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[2])
    parser.add_argument("--run", default="runs/quick")
    parser.add_argument("--sensor-noise", nargs="+", type=float, default=[0.0, 0.04, 0.12, 0.24])
    parser.add_argument("--shadow-density", nargs="+", type=float, default=[0.0, 0.2, 0.5])
    parser.add_argument("--pairs", type=int, default=400, help="test pairs per grid point")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="runs/robustness")
    args = parser.parse_args()
    setup_logging()
    summary = run_robustness(args.run, args.out, pairs=args.pairs, seed=args.seed,
                             knobs={"sensor_noise": args.sensor_noise, "shadow_density": args.shadow_density})
    print(f"{'noise':>6} {'shadow':>6} {'ground':>7} {'aerial':>7} {'gated':>7} {'fused':>7} {'mu':>5}")
    for r in summary["rows"]:
        print(f"{r['sensor_noise']:6.2f} {r['shadow_density']:6.2f} {r['ground'] * 100:6.1f}% {r['aerial'] * 100:6.1f}% "
              f"{r['gated'] * 100:6.1f}% {r['fused_always'] * 100:6.1f}% {r['fusion_rate']:5.2f}")


if __name__ == "__main__":
    main()
