"""python experiments/ppo.py --run runs/quick --out runs/ppo [--seeds 3] [--ppo.total-timesteps 2000000] [--observation classifiers]

A learned controller (DL-Cooper's future work: deep reinforcement learning) against the
papers' controller. PPO (jaxtrail.drive.ppo: one jitted train, rollouts in lax.scan, vmapped
environments, seeds vmapped) learns on jaxtrail.drive.rl.GymnaxTrailEnv over random training
courses, never the papers' three, in the run's environment (its controller, departure rules,
disturbances, station). ``--observation geometry`` (the default): the policy sees where the
robot stands against the trail (the information a perfect classifier would have), at the run's
measured ground latency. ``--observation classifiers``: it sees the run's frozen ground and
aerial CNNs' class probabilities of the two rendered camera images (a learned fusion of the
two robots' decisions), paying the run's fused decision latency at every decision. Each seed's
greedy policy then drives the run's three courses on the
run's own episodes (the drive stage's keys: the same sceneries and disturbances), beside the
geometric oracle at the same latency, and is compared on interventions per 100 m with the
run's rows (ground alone, aerial alone, always fused, gated: the papers' controller on the
classifiers), each difference with a paired-bootstrap 95% interval over episodes
(jaxtrail.drive.compare). Without --run: the quick profile's environment, against the oracle.

Writes OUT/ppo.json (settings, timings, training curves, per course the rows and the paired
differences), OUT/training.png and the curves per seed as TensorBoard event files in OUT/tb/,
and prints the table.
"""

from __future__ import annotations

import dataclasses
import os
import time
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
import tyro

from jaxtrail import configs, contracts, drive, io, tracking
from jaxtrail.drive import compare, metrics, ppo
from jaxtrail.drive.rl import GymnaxTrailEnv, departure_bound
from jaxtrail.stages.drive import drive_course, env_fields, plan_courses

#: What the paired comparisons pool (jaxtrail.drive.compare reads these per-episode counts).
_COUNTS = ("interventions", "failed", "recovered", "metres")


@dataclasses.dataclass(frozen=True)
class Args:
    """Settings of the experiment."""

    run: str | None = "runs/quick"
    """A finished jaxtrail reproduce folder: its world, drive settings, seed, measured latency and
    drive rows (None: the quick profile's, compared with the oracle only)."""
    out: str = "runs/ppo"
    """Folder for ppo.json and training.png."""
    seeds: int = 3
    """PPO seeds, trained in one vmapped call."""
    train_courses: int = 16
    """Random courses to learn on (jaxtrail.drive.ppo.training_courses)."""
    course_length_m: int = 200
    """Length of each training course."""
    max_curvature: float = 0.15
    """Largest heading change per metre of a training course (rad)."""
    intervention_penalty: float = 10.0
    """Reward taken off per intervention (metres of progress)."""
    episodes: int = 16
    """Episodes per course without --run (with one: the run's drive.episodes, to pair with its rows)."""
    observation: Literal["geometry", "classifiers"] = "geometry"
    """What the policy sees: where the robot stands against the trail (geometry, at the run's ground
    latency), or the run's frozen ground and aerial classifiers' class probabilities of the two
    camera images (classifiers: needs --run; every decision pays the fused decision latency)."""
    ppo: ppo.PPOConfig = ppo.PPOConfig()


def _run_rows(run: str | None):
    """``(cfg, drive.json or None)`` of the run, or the quick profile's config."""
    if run is None:
        return configs.quick(), None
    cfg = configs.load(os.path.join(run, "config.json"))
    return cfg, contracts.read_drive(contracts.stage_folder(run, "drive"))


def main(args: Args) -> None:
    cfg, drive_json = _run_rows(args.run)
    drive_cfg, world_cfg = cfg.drive, cfg.world
    episodes = int(drive_json["episodes"]) if drive_json else int(args.episodes)
    features = None
    if args.observation == "classifiers":
        if args.run is None:
            raise SystemExit("--observation classifiers: needs --run (the run's classifiers)")
        features = ppo.classifier_features(*contracts.load_classifier(contracts.stage_folder(args.run, "train_ground")),
                                           *contracts.load_classifier(contracts.stage_folder(args.run, "train_aerial")))
        main_lat = drive_json["latencies"]["main"]
        latency = float(main_lat["ground"] + main_lat["extra"]["decision"])
    else:
        latency = float(drive_json["latencies"]["main"]["ground"]) if drive_json else 0.0
    # Training courses are random and flat (the flat renderer); the evaluation renders each course as the drive stage.
    env = GymnaxTrailEnv(world_cfg, observation="geometry" if features is None else "images", action="discrete",
                         intervention_penalty=args.intervention_penalty, flat_terrain=True,
                         same_command=drive_cfg.same_command)
    root = jax.random.key(cfg.seed)
    courses = ppo.training_courses(jax.random.fold_in(root, 0x990), args.train_courses, args.course_length_m,
                                   args.max_curvature, drive_cfg.width_m)
    train_params = env.stacked_params(courses, jax.random.fold_in(root, 0x991), latency_s=latency,
                                      **env_fields(drive_cfg))
    train = jax.jit(jax.vmap(ppo.make_train(args.ppo, env, train_params, features)))
    keys = jax.random.split(jax.random.fold_in(root, 0x992), args.seeds)
    t0 = time.perf_counter()
    compiled = train.lower(keys).compile()
    t1 = time.perf_counter()
    state, curves = jax.block_until_ready(compiled(keys))
    t2 = time.perf_counter()
    steps_done = args.seeds * args.ppo.num_updates * args.ppo.num_envs * args.ppo.num_steps
    print(f"PPO: {args.seeds} seed(s) x {args.ppo.num_updates} updates ({steps_done:,} environment steps) in "
          f"{t2 - t1:.1f} s ({steps_done / (t2 - t1):,.0f} steps/s), compiled in {t1 - t0:.1f} s")

    policy = ppo.greedy_policy(args.ppo.hidden, features)
    named = [drive.course(name, drive_cfg.width_m) for name in drive_cfg.courses]
    plans, steps = plan_courses(cfg.seed, named, world_cfg, drive_cfg, render=features is not None)
    geometric = drive.TrailEnv(world_cfg, render=False, same_command=drive_cfg.same_command)
    oracle = drive.oracle(world_cfg.beta_deg, latency)
    per_course = {}
    for plan in plans:
        bound = departure_bound(plan.params)
        pp = (state.params, jnp.full(args.seeds, bound), jnp.full(args.seeds, latency, jnp.float32))
        learned = metrics.episode_metrics(drive_course(plan, steps, policy, episodes, pp, row_axes=0))  # [S, E]
        ideal = metrics.episode_metrics(drive_course(plan, steps, oracle, episodes, env=geometric))  # [E]
        labels = [f"ppo {args.observation} seed {s}" for s in range(args.seeds)] + ["oracle"]
        values = {k: np.concatenate([learned[k], ideal[k][None]]) for k in _COUNTS}
        gated = None
        if drive_json:
            for row in drive_json["courses"][plan.course.name]["rows"]:
                if row["latency"] == drive_json["latencies"]["main"]["profile"]:
                    labels.append(row["label"])
                    values = {k: np.concatenate([values[k], np.asarray(row["episodes"][k], np.float64)[None]])
                              for k in _COUNTS}
                    gated = len(labels) - 1 if row["policy"] == "gated" and gated is None else gated
        oracle_row = args.seeds
        against = {"oracle": compare.paired(values, [oracle_row] * len(labels))}
        if gated is not None:
            against["gated"] = compare.paired(values, [gated] * len(labels))
        per_course[plan.course.name] = {
            "rows": [{"label": label, "interventions_per_100m": against["oracle"][r]["interventions_per_100m"]["value"],
                      "recovery_rate": against["oracle"][r]["recovery_rate"]["value"],
                      "episodes": {k: np.asarray(values[k][r]).tolist() for k in _COUNTS},
                      **{f"vs_{ref}": {q: pairs[r][q] for q in ("interventions_per_100m", "recovery_rate")}
                         for ref, pairs in against.items()}}
                     for r, label in enumerate(labels)],
        }

    os.makedirs(args.out, exist_ok=True)
    curves = jax.tree.map(lambda x: np.asarray(x).tolist(), curves)
    payload = {"run": args.run, "observation": args.observation, "latency_s": latency, "episodes": episodes, "courses": per_course,
               "settings": {**{k: v for k, v in dataclasses.asdict(args).items() if k != "ppo"},
                            "ppo": dataclasses.asdict(args.ppo)},
               "timings": {"compile_s": t1 - t0, "train_s": t2 - t1, "env_steps": steps_done},
               "training": curves,
               "paired": "paired bootstrap over episodes (jaxtrail.drive.compare), 95%"}
    io.write_json(os.path.join(args.out, "ppo.json"), payload)
    for seed in range(args.seeds):  # tensorboard --logdir OUT/tb
        tracking.write_scalars(os.path.join(args.out, tracking.EVENTS_DIR, f"seed-{seed}"),
                               {f"ppo/{k}": v[seed] for k, v in curves.items()})
    _plot(curves, os.path.join(args.out, "training.png"))
    print(_table(per_course))


def _fmt(diff) -> str:
    if diff["diff"] is None:
        return "-"
    return f"{diff['diff']:+.2f} [{diff['low']:+.2f}, {diff['high']:+.2f}]"


def _table(per_course: dict) -> str:
    lines = []
    for name, entry in per_course.items():
        lines += [f"\n{name}: interventions per 100 m (difference, 95% paired interval) and disturbances recovered",
                  "| row | per 100 m | vs oracle | vs gated | recovered |", "|---|---|---|---|---|"]
        for row in entry["rows"]:
            gated = _fmt(row["vs_gated"]["interventions_per_100m"]) if "vs_gated" in row else "n/a"
            rate = "n/a" if row["recovery_rate"] is None else f"{100 * row['recovery_rate']:.0f}%"
            lines.append(f"| {row['label']} | {row['interventions_per_100m']:.2f} | "
                         f"{_fmt(row['vs_oracle']['interventions_per_100m'])} | {gated} | {rate} |")
    return "\n".join(lines)


def _plot(curves: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
    for seed, (ret, per100) in enumerate(zip(curves["episode_return"], curves["interventions_per_100m"])):
        axes[0].plot(ret, label=f"seed {seed}")
        axes[1].plot(per100, label=f"seed {seed}")
    axes[0].set(xlabel="update", ylabel="episode return")
    axes[1].set(xlabel="update", ylabel="interventions per 100 m (rollouts)", yscale="log")
    axes[0].legend()
    fig.tight_layout()
    io.write_with(path, lambda f: fig.savefig(f, format="png", dpi=120))
    plt.close(fig)


if __name__ == "__main__":
    main(tyro.cli(Args))
