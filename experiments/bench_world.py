"""python experiments/bench_world.py [--sizes 64 224] [--pairs 64] [--repeats 3]

Pairs rendered per second by the jitted, vmapped JAX renderer against the NumPy rendering
of the same scenes and poses (the same shading code run eagerly with NumPy, one pair at a
time), measured in one run. Prints the ratio; the goal is at least 5x.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxtrail import world
from jaxtrail.world import pairs, reference


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[64, 224])
    parser.add_argument("--pairs", type=int, default=64, help="pairs per JAX batch")
    parser.add_argument("--numpy-pairs", type=int, default=8, help="pairs rendered by the NumPy baseline")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    print(f"devices: {jax.devices()}")
    for size in args.sizes:
        config = dataclasses.replace(world.default_config(), image_size=(size, size))
        batch = args.pairs if size <= 96 else max(8, args.pairs // 4)
        key = jax.random.PRNGKey(size)
        scenes = pairs._sample_scenes(jax.random.split(key, batch), config)
        poses, _ = pairs._sample_poses(jax.random.split(key, batch), scenes, False, jnp.ones(batch), config)
        noise_keys = jax.random.split(key, batch)
        t0 = time.perf_counter()
        jax.block_until_ready(world.render_pairs(scenes, poses, noise_keys, config))
        compile_s = time.perf_counter() - t0

        host_scenes, host_poses = jax.device_get((scenes, poses))
        noises = [np.asarray(jax.random.normal(noise_keys[i], (2, size, size, 3))) for i in range(args.numpy_pairs)]
        jax_rates, numpy_rates = [], []
        for _ in range(args.repeats):  # interleaved, so both see the same machine load
            t0 = time.perf_counter()
            jax.block_until_ready(world.render_pairs(scenes, poses, noise_keys, config))
            jax_rates.append(batch / (time.perf_counter() - t0))
            t0 = time.perf_counter()
            for i in range(args.numpy_pairs):
                take = lambda tree: jax.tree.map(lambda x: np.asarray(x[i]), tree)
                reference.render_pair_numpy(take(host_scenes), take(host_poses), noises[i], config)
            numpy_rates.append(args.numpy_pairs / (time.perf_counter() - t0))
        jax_rate, numpy_rate = np.median(jax_rates), np.median(numpy_rates)
        print(f"{size}x{size}: JAX jit+vmap {jax_rate:8.1f} pairs/s (batch {batch}, first call {compile_s:.1f} s) | "
              f"NumPy per pair {numpy_rate:7.1f} pairs/s | ratio {jax_rate / numpy_rate:5.1f}x")


if __name__ == "__main__":
    main()
