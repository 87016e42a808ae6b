"""``jaxtrail drive``: a finished run's classifiers and heads follow the papers' courses.

    jaxtrail drive --run runs/quick --course zigzag300 --policies ground gated always --episodes 4 --out runs/drive

Parses the arguments and calls :func:`jaxtrail.stages.drive.run_drive` with the run's own
config (its ``config.json``), the drive section changed by the flags given.
"""

from __future__ import annotations

import argparse
import dataclasses
import os


def run(args: argparse.Namespace) -> int:
    from jaxtrail import configs, contracts
    from jaxtrail.stages.drive import run_drive

    config_path = os.path.join(args.run, "config.json")
    stages = {name: contracts.stage_folder(args.run, name)
              for name in ("train_ground", "train_aerial", "extract", "fuse", "latency")}
    cfg = configs.load(config_path) if os.path.isfile(config_path) else configs.RunConfig()
    changes = {name: value for name, value in (
        ("courses", args.course), ("policies", args.policies), ("episodes", args.episodes),
        ("combos", args.combos), ("latency", args.latency), ("threshold_grid", args.thresholds),
        ("grid_combos", args.grid_combos), ("grid_latency", args.grid_latency),
        ("disturbance_rate", args.disturbances), ("disturbance_deg", args.disturbance_deg),
        ("disturbance_min_gap_m", args.disturbance_min_gap), ("max_heading_error_deg", args.max_heading_error),
        ("heading_hold_s", args.heading_hold), ("recovery_heading_deg", args.recovery_heading),
        ("recovery_lateral_m", args.recovery_lateral), ("turn_slowdown", args.turn_slowdown),
        ("max_cycle_s", args.max_cycle)) if value is not None}
    if args.no_video:
        changes["video"] = False
    if args.same_command:
        changes["same_command"] = True
    drive_cfg = dataclasses.replace(cfg.drive, **changes)
    run_drive(args.out, features_dir=stages["extract"], predictions_dir=stages["fuse"], latency_dir=stages["latency"],
              ground_run=stages["train_ground"], aerial_run=stages["train_aerial"], fusion_cfg=cfg.fusion,
              world_cfg=cfg.world, drive_cfg=drive_cfg, latency_cfg=cfg.latency,
              seed=cfg.seed if args.seed is None else args.seed)
    return 0


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "drive", help="drive a finished run's policies on the papers' courses (closed loop)",
        description="The run's classifiers and fusion heads drive the papers' courses: every policy row x episode of "
        "a course in one vmapped call. Writes OUT/drive.json, OUT/metrics.csv (course x policy x episode), "
        "OUT/trajectories.npz and OUT/figures/ (trajectories, interventions against latency over the gate's "
        "thresholds, a GIF of one gated episode). Settings not given are the run's (its config.json).",
    )
    parser.add_argument("--run", required=True, help="a finished jaxtrail reproduce folder (its stages.json)")
    parser.add_argument("--course", nargs="+", default=None, metavar="NAME",
                        help="courses: straight100 zigzag300 zigzag500 (default: the run's, all three)")
    parser.add_argument("--policies", nargs="+", default=None, metavar="NAME",
                        help="policy rows: ground aerial always gated grid (default: the run's; the quick profile "
                        "ground aerial always gated)")
    parser.add_argument("--episodes", type=int, default=None, help="episodes per course and policy (default: the run's; the quick profile 16)")
    parser.add_argument("--combos", nargs="+", default=None, metavar="HEAD_INPUT",
                        help="heads driven always-fused and gated, e.g. svm_decision dnn_feature (default: the run's: "
                        "svm_decision in the quick profile, all the run fitted where its config names none)")
    parser.add_argument("--latency", default=None, choices=("measured", "papers"),
                        help="latencies: the run's latency stage (measured) or the papers' 0.18 s / 1.92 s")
    parser.add_argument("--thresholds", nargs="+", type=float, default=None, metavar="T",
                        help="the threshold grid driven for --grid-combos (default 0.7 0.9)")
    parser.add_argument("--grid-combos", nargs="+", default=None, metavar="HEAD_INPUT",
                        help="heads driven over the threshold grid (default svm_decision)")
    parser.add_argument("--grid-latency", default=None, choices=("measured", "papers"),
                        help="latencies of the threshold grid's rows (default papers)")
    parser.add_argument("--disturbances", type=float, default=None, metavar="RATE",
                        help="disturbances per 100 m of course, each turning the ground robot away from the trail "
                        "(0: none; default: the run's, 2)")
    parser.add_argument("--disturbance-deg", nargs=2, type=float, default=None, metavar=("LOW", "HIGH"),
                        help="how far a disturbance turns the ground robot from the trail, degrees (default 60 90)")
    parser.add_argument("--disturbance-min-gap", type=float, default=None, metavar="M",
                        help="no two disturbances closer than this, metres of course (default 20)")
    parser.add_argument("--max-heading-error", type=float, default=None, metavar="DEG",
                        help="a departure: a heading error beyond this many degrees, held --heading-hold seconds "
                        "(default 60)")
    parser.add_argument("--heading-hold", type=float, default=None, metavar="S",
                        help="seconds the heading error must stay beyond --max-heading-error to be a departure "
                        "(0: at once; default 5)")
    parser.add_argument("--recovery-heading", type=float, default=None, metavar="DEG",
                        help="a disturbance is recovered when the heading error is back within this (default 15)")
    parser.add_argument("--recovery-lateral", type=float, default=None, metavar="M",
                        help="... and the lateral offset within this many metres (default 1)")
    parser.add_argument("--turn-slowdown", type=float, default=None, metavar="K",
                        help="the speed floor falls by K x |P(MR) - P(ML)|, so a clear turn is slow (0: a fixed "
                        "floor; 1: clear turns on the spot; default 0.75)")
    parser.add_argument("--max-cycle", type=float, default=None, metavar="S",
                        help="a decision drives a metre or this many seconds under its own command, whichever "
                        "comes first (default 2.5)")
    parser.add_argument("--same-command", action="store_true",
                        help="the drone flies the ground robot's commands instead of keeping station")
    parser.add_argument("--no-video", action="store_true", help="skip the GIF")
    parser.add_argument("--seed", type=int, default=None, help="scenery and episode seed (default: the run's)")
    parser.add_argument("--out", required=True, help="folder to write")
    parser.set_defaults(func=run)


__all__ = ["register", "run"]
