"""PYTHONPATH=. python experiments/bench_data.py [--data-dir DIR] [--batch-size 64] [--sizes 48 224]

Data pipeline throughput, each number printed against a baseline measured in the same
run (the machine is shared: trust the ratios, not the absolute rates).

1. Reading: examples/s from ``jaxtrail.data.load(...)`` through ``jaxtrail.data.batches``
   (shuffled, streamed from array_record), against fancy-indexing the same split
   already in memory (``load_arrays``, the upper bound).
2. Augmentation (docs/METHOD.md, data: mirror with label swap, affine, Gaussian noise):
   ``jax.jit(jaxtrail.augment.augment_batch)`` on a batch of ground+aerial pairs,
   against the same augmentation per image with OpenCV (``cv2.flip``,
   ``cv2.warpAffine`` bilinear with replicated border, NumPy noise), per image size.

Without ``--data-dir`` it builds the synthetic ``--preset`` (default quick) into a
temporary folder first. Timings are medians of interleaved repeats.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import cv2
import jax
import jax.numpy as jnp
import numpy as np

from jaxtrail import augment, data
from jaxtrail.labels import mirror_label


def _median_seconds(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def bench_reading(data_dir: str, split: str, batch_size: int, repeats: int) -> None:
    source = data.load(data_dir, split)
    arrays = data.load_arrays(data_dir, split)
    n_batches = len(source) // batch_size
    key = jax.random.key(0)

    def streamed():
        for batch in data.batches(source, batch_size, key=key):
            batch["ground"].sum()

    order = np.asarray(jax.random.permutation(key, len(source)))

    def in_memory():
        for b in range(n_batches):
            rows = order[b * batch_size:(b + 1) * batch_size]
            {k: v[rows] for k, v in arrays.items()}["ground"].sum()

    stream_s, memory_s = [], []
    for _ in range(repeats):  # interleaved
        stream_s.append(_median_seconds(streamed, 1))
        memory_s.append(_median_seconds(in_memory, 1))
    examples = n_batches * batch_size
    stream_rate = examples / float(np.median(stream_s))
    memory_rate = examples / float(np.median(memory_s))
    shape = "x".join(map(str, source[0]["ground"].shape))
    print(f"reading split {split!r} ({len(source)} examples, images {shape}, batch {batch_size}):")
    print(f"  batches() from array_record : {stream_rate:10.0f} examples/s")
    print(f"  NumPy in memory (baseline)  : {memory_rate:10.0f} examples/s")
    print(f"  ratio streamed / in-memory  : {stream_rate / memory_rate:10.3f}")


def _opencv_augment(rng: np.random.Generator, ground, aerial, label, config: augment.AugmentConfig):
    """The same augmentation as jaxtrail.augment, one image at a time with OpenCV."""
    out_g, out_a, out_l = np.empty_like(ground), np.empty_like(aerial), np.empty_like(label)
    height, width = ground.shape[1:3]
    for i in range(ground.shape[0]):
        g, a, lab = ground[i], aerial[i], label[i]
        if rng.random() < config.mirror_prob:  # one coin per pair, label swapped
            g, a, lab = cv2.flip(g, 1), cv2.flip(a, 1), mirror_label(lab)
        images = []
        for image in (g, a):
            angle = rng.uniform(-config.max_rotate_deg, config.max_rotate_deg)
            scale = 1.0 + rng.uniform(-config.max_scale, config.max_scale)
            matrix = cv2.getRotationMatrix2D(((width - 1) / 2, (height - 1) / 2), angle, scale)
            matrix[:, 2] += rng.uniform(-config.max_translate, config.max_translate, 2) * (width, height)
            image = cv2.warpAffine(image, matrix, (width, height), flags=cv2.INTER_LINEAR,
                                   borderMode=cv2.BORDER_REPLICATE)
            noise = rng.normal(0.0, np.sqrt(config.noise_variance), image.shape).astype(np.float32)
            images.append(np.clip(image + noise, 0.0, 1.0))
        out_g[i], out_a[i], out_l[i] = images[0], images[1], lab
    return out_g, out_a, out_l


def bench_augment(batch: dict, repeats: int) -> None:
    config = augment.AugmentConfig()
    ground = batch["ground"].astype(np.float32) / 255.0
    aerial = batch["aerial"].astype(np.float32) / 255.0
    label = batch["label"].astype(np.int32)
    device_batch = {"ground": jnp.asarray(ground), "aerial": jnp.asarray(aerial),
                    "label": jnp.asarray(label)}
    step = jax.jit(lambda key, b: augment.augment_batch(key, b, config))
    start = time.perf_counter()
    jax.block_until_ready(step(jax.random.key(0), device_batch))
    compile_s = time.perf_counter() - start
    rng = np.random.default_rng(0)
    counter = iter(range(10**9))

    def jax_run():
        jax.block_until_ready(step(jax.random.key(next(counter)), device_batch))

    def opencv_run():
        _opencv_augment(rng, ground, aerial, label, config)

    jax_s, cv_s = [], []
    for _ in range(repeats):  # interleaved
        jax_s.append(_median_seconds(jax_run, 1))
        cv_s.append(_median_seconds(opencv_run, 1))
    pairs = ground.shape[0]
    jax_rate, cv_rate = pairs / float(np.median(jax_s)), pairs / float(np.median(cv_s))
    size = "x".join(map(str, ground.shape[1:3]))
    print(f"augmentation, batch of {pairs} pairs at {size} (mirror + affine + noise):")
    print(f"  jit(augment_batch)          : {jax_rate:10.0f} pairs/s  (first call {compile_s:.2f} s)")
    print(f"  OpenCV per image (baseline) : {cv_rate:10.0f} pairs/s")
    print(f"  ratio JAX / OpenCV          : {jax_rate / cv_rate:10.3f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data-dir", default=None, help="a built dataset (else build --preset)")
    parser.add_argument("--preset", default="quick")
    parser.add_argument("--split", default="train")
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--sizes", type=int, nargs="*", default=[48, 224],
                        help="extra square image sizes for the augmentation benchmark")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as scratch:
        data_dir = args.data_dir
        if data_dir is None:
            start = time.perf_counter()
            data.build("synthetic", scratch, preset=args.preset, seed=0)
            print(f"built synthetic {args.preset!r} in {time.perf_counter() - start:.1f} s")
            data_dir = scratch
        print(f"devices: {jax.devices()}")
        bench_reading(data_dir, args.split, args.batch_size, args.repeats)
        source = data.load(data_dir, args.split)
        first = next(data.batches(source, args.batch_size))
        if "aerial" not in first:  # ground-only data: augment two ground views
            first["aerial"] = first["ground"][::-1].copy()
        bench_augment(first, args.repeats)
    rng = np.random.default_rng(1)
    for size in args.sizes:
        if size == first["ground"].shape[1]:
            continue
        shape = (args.batch_size, size, size, 3)
        bench_augment({"ground": rng.integers(0, 256, shape, dtype=np.uint8),
                       "aerial": rng.integers(0, 256, shape, dtype=np.uint8),
                       "label": rng.integers(0, 3, args.batch_size)}, args.repeats)


if __name__ == "__main__":
    main()
