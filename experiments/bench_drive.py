"""python experiments/bench_drive.py [--course zigzag300] [--episodes 16]

Decisions per second of ``--episodes`` episodes run as one jitted call (``lax.scan`` over
decisions, ``vmap`` over episodes: jaxtrail.drive.run_episodes) against the same episodes
stepped one decision at a time by a jitted step in a Python loop, in one run; the policy is
the geometric oracle (no rendering yet). Compilation is excluded from both. Prints the ratio.
"""

import argparse
import time

import jax
import numpy as np

from jaxtrail import drive
from jaxtrail.drive.episodes import make_step


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[2])
    parser.add_argument("--course", default="zigzag300")
    parser.add_argument("--episodes", type=int, default=16)
    args = parser.parse_args()
    course, policy = drive.course(args.course), drive.oracle()
    key = jax.random.key(0)
    jax.block_until_ready(drive.run_episodes(key, course, policy, args.episodes))  # compile
    start = time.perf_counter()
    result = jax.block_until_ready(drive.run_episodes(key, course, policy, args.episodes))
    batched = time.perf_counter() - start
    init, step, steps = make_step(course, policy)
    step = jax.jit(step)
    keys = jax.random.split(key, args.episodes)
    jax.block_until_ready(step(init, keys[0]))  # compile
    start = time.perf_counter()
    for e in range(args.episodes):
        carry = init
        for k in jax.random.split(keys[e], steps):
            carry, _ = step(carry, k)
        jax.block_until_ready(carry)
    loop = time.perf_counter() - start
    decisions = args.episodes * steps
    print(f"{args.course}: {args.episodes} episodes x {steps} decisions; interventions "
          f"{np.asarray(result.interventions).tolist()}")
    print(f"one vmapped call: {decisions / batched:,.0f} decisions/s; jitted step in a loop: "
          f"{decisions / loop:,.0f} decisions/s; ratio {loop / batched:.1f}x")


if __name__ == "__main__":
    main()
