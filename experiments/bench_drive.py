"""python experiments/bench_drive.py [--run runs/quick] [--course zigzag300] [--episodes 16] [--decisions 120]

Decisions per second of ``--episodes`` episodes driven as one jitted call (a ``while_loop``
over decisions, ``vmap`` over episodes: jaxtrail.drive.run_episodes) against the same
episodes stepped one decision at a time by a jitted step (policy + TrailEnv.step_env) in a
Python loop, in one run, for two policies: the geometric oracle (no rendering), and the
papers' gated policy on rendered images (both views, both CNNs, the fusion head; a finished
run's with ``--run``, else untrained tiny CNNs and no head, ground alone). Also the share of
the vmapped call's time spent rendering (the same episodes on the rendered env with the oracle
deciding: the views, no network), and the same
number of episodes driven one per jitted call (the decisions' loop on the device, no Python
per decision), which splits the ratio into what batching gains and what the Python loop's
per-decision dispatch costs. Compilation is excluded everywhere. Prints the ratios.
"""

import argparse
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxtrail import drive, models, world
from jaxtrail.drive import policies


def _image_policy(run, world_cfg):
    """(policy, policy_params, label) of the run's gated svm_decision row, or a stand-in."""
    if run is None:
        model = models.create("tiny", image_size=world_cfg.image_size)
        params = model.init(jax.random.key(0))
        lat = policies.Latencies(0.001, 0.002, {"decision": 0.006, "feature": 0.006}, "stand-in")

        def fake_head_policy(pp, key, obs, state):
            probs = model.apply(pp, models.prepare_images(obs.ground[None], model.image_size))[1]["probs"][0]
            model.apply(pp, models.prepare_images(obs.aerial[None], model.image_size))  # both views, as the papers'
            return drive.Decision(probs, jnp.float32(lat.ground), jnp.bool_(False))

        return fake_head_policy, params, "untrained tiny CNNs, ground alone"
    from jaxtrail import configs, contracts
    from jaxtrail.stages.drive import fit_combos

    stages = {n: contracts.stage_folder(run, n) for n in ("train_ground", "train_aerial", "extract", "fuse", "latency")}
    cfg = configs.load(os.path.join(run, "config.json"))
    combos, _ = fit_combos(stages["extract"], stages["fuse"], ["svm_decision"], cfg.fusion, cfg.seed, log=lambda m: None)
    (gm, gp), (am, ap) = contracts.load_classifier(stages["train_ground"]), contracts.load_classifier(stages["train_aerial"])
    threshold = float(contracts.read_threshold(contracts.stage_folder(run, "threshold"))["threshold"])
    lat = policies.latencies("measured", contracts.read_latency_summary(stages["latency"]))
    row = policies.row(policies.GATED, 0, threshold, lat, "decision")
    row = policies.PolicyRow(*(jnp.asarray(v) for v in row))
    return (policies.make_policy(gm, am, combos), policies.policy_params(gp, ap, combos, row),
            f"the run's gated svm_decision at {threshold:.2f}")


def _compare(env, params, policy, policy_params, key, episodes):
    """(decisions of the vmapped call, decisions of the stepped loop, seconds of each, decisions
    and seconds of the same number of episodes driven one per jitted call)."""
    jax.block_until_ready(drive.run_episodes(key, env, params, policy, episodes, policy_params))  # compile
    start = time.perf_counter()
    result = jax.block_until_ready(drive.run_episodes(key, env, params, policy, episodes, policy_params))
    batched = time.perf_counter() - start

    @jax.jit
    def step(state, obs, k):
        k_policy, k_env = jax.random.split(k)
        d = policy(policy_params, k_policy, obs, state)
        action = jnp.concatenate([d.probs, jnp.asarray(d.latency_s)[None]])
        obs, state, _, _, _ = env.step_env(k_env, state, action, params)
        return state, obs

    reset = jax.jit(lambda k: env.reset_env(k, params))
    keys = jax.random.split(key, episodes)
    obs, state = reset(keys[0])
    jax.block_until_ready(step(state, obs, keys[0]))  # compile
    decisions = 0
    start = time.perf_counter()
    for e in range(episodes):
        k_reset, k_loop = jax.random.split(keys[e])
        obs, state = reset(k_reset)
        i = 0
        while i < int(params.max_steps_in_episode) and not bool(state.done):
            state, obs = step(state, obs, jax.random.fold_in(k_loop, i))
            i += 1
        decisions += i
    loop = time.perf_counter() - start

    # The same number of episodes, one per jitted call (the while_loop on the device, no
    # Python per decision): splits the ratio into batching's gain and the loop's dispatch.
    jax.block_until_ready(drive.run_episodes(key, env, params, policy, 1, policy_params))  # compile
    singles = 0
    start = time.perf_counter()
    for e in range(episodes):
        one = jax.block_until_ready(drive.run_episodes(jax.random.fold_in(key, e), env, params, policy, 1,
                                                       policy_params))
        singles += int(np.sum(one.active))
    single = time.perf_counter() - start
    return int(np.sum(result.active)), decisions, batched, loop, singles, single


def _print(label, n_batched, n_loop, batched, loop, n_single, single, digits):
    rate_b, rate_l, rate_s = n_batched / batched, n_loop / loop, n_single / single
    print(f"{label}: one vmapped call {rate_b:,.{digits}f} decisions/s; jitted step in a loop {rate_l:,.{digits}f} "
          f"decisions/s; ratio {rate_b / rate_l:.2f}x")
    print(f"  one episode per jitted call {rate_s:,.{digits}f} decisions/s: batching {rate_b / rate_s:.2f}x "
          f"x the loop's per-decision dispatch {rate_s / rate_l:.2f}x")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[2])
    parser.add_argument("--run", default=None, help="a finished jaxtrail reproduce folder (its classifiers, head)")
    parser.add_argument("--course", default="zigzag300")
    parser.add_argument("--episodes", type=int, default=16)
    parser.add_argument("--decisions", type=int, default=120, help="decisions per episode (a prefix of the course)")
    args = parser.parse_args()
    world_cfg = world.PRESETS["quick"].world
    course = drive.course(args.course)
    key = jax.random.key(0)

    geometric = drive.TrailEnv(world_cfg, render=False)
    params = geometric.params(course, jax.random.key(0), max_steps_in_episode=args.decisions)
    print(f"{args.course}, {args.episodes} episodes x {args.decisions} decisions")
    _print("oracle, no rendering", *_compare(geometric, params, drive.oracle(), None, key, args.episodes), 0)

    env = drive.TrailEnv(world_cfg, render=True, flat=not course.hills.shape[0])
    params = env.params(course, jax.random.key(0), max_steps_in_episode=args.decisions)
    policy, policy_params, label = _image_policy(args.run, world_cfg)
    n_batched, n_loop, batched, loop, n_single, single = _compare(env, params, policy, policy_params, key,
                                                                  args.episodes)
    _print(f"{label}, rendered", n_batched, n_loop, batched, loop, n_single, single, 1)

    # Rendering's share: the same episodes with the oracle deciding on the rendered env (the
    # views rendered every decision, no network): what is left of the image policy's time is
    # the two CNNs and the head.
    def oracle(pp, k, obs, state, geometric=drive.oracle()):  # reads both views, or XLA drops their rendering
        d = geometric(pp, k, obs, state)
        return d._replace(probs=d.probs + 0.0 * (jnp.mean(obs.ground) + jnp.mean(obs.aerial)))

    jax.block_until_ready(drive.run_episodes(key, env, params, oracle, args.episodes))  # compile
    start = time.perf_counter()
    rendered = jax.block_until_ready(drive.run_episodes(key, env, params, oracle, args.episodes))
    seconds = time.perf_counter() - start
    rate_rendered = int(np.sum(rendered.active)) / seconds
    print(f"rendering (and the env), the oracle deciding: one vmapped call {rate_rendered:,.1f} decisions/s, "
          f"about {100 * (n_batched / batched) / rate_rendered:.0f}% of the image policy's vmapped call")


if __name__ == "__main__":
    main()
