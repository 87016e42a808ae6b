"""PYTHONPATH=. python experiments/bench_surface.py [--n 5000 --thresholds 1001 --locations 16 --heads 100]

Times the jitted surface pass (``jaxtrail.surface``) against two NumPy baselines on
the same random data in one run, interleaved, and prints medians and ratios:
a per-cell loop (one masked mean per threshold x subset) and a NumPy sort +
cumulative-sum version. Then times all ``--heads`` rows in one JAX call against the
NumPy sort + cumsum version looped over the heads. Timings on a shared machine are
noisy: read the ratios.
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np

from jaxtrail import surface


def per_cell_loop(confidence, ground_pred, fused_pred, label, limited_location, thresholds, n_locations):
    """Baseline 1: every (threshold, subset) cell on its own (``[T, L+1]``)."""
    out = np.empty((thresholds.size, n_locations + 1))
    for i, t in enumerate(thresholds):
        final_right = np.where(confidence < t, fused_pred, ground_pred) == label
        for k in range(n_locations + 1):
            out[i, k] = final_right[limited_location < k].mean()
    return out


def numpy_sort_cumsum(confidence, ground_pred, fused_pred, label, limited_location, thresholds, n_locations):
    """Baseline 2: sort the confidences once, cumulative sums, searchsorted (``[T, L+1]``)."""
    n = confidence.size
    ground_right = ground_pred == label
    gain = (fused_pred == label).astype(np.int64) - ground_right  # what fusing a sample changes
    order = np.argsort(confidence, kind="stable")
    one_hot = np.zeros((n, n_locations + 1), np.int64)
    one_hot[np.arange(n), limited_location + 1] = 1
    gain_below = np.zeros((n + 1, n_locations + 1), np.int64)
    gain_below[1:] = np.cumsum(np.cumsum(one_hot[order] * gain[order, None], axis=0), axis=1)
    fused_count = np.searchsorted(confidence[order], thresholds, side="left")  # psi < t
    n_subset = np.cumsum(one_hot.sum(0))
    ground_hits = np.cumsum((one_hot * ground_right[:, None]).sum(0))
    return (ground_hits[None] + gain_below[fused_count]) / n_subset[None]


def median_ms(fn, repeats):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[1])
    parser.add_argument("--n", type=int, default=5000)
    parser.add_argument("--thresholds", type=int, default=1001)
    parser.add_argument("--locations", type=int, default=16)
    parser.add_argument("--heads", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=21)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    rng = np.random.default_rng(args.seed)
    n, L = args.n, args.locations
    label = rng.integers(0, 3, n).astype(np.int32)
    ground_pred = np.where(rng.random(n) < 0.78, label, rng.integers(0, 3, n)).astype(np.int32)
    fused_pred = np.where(rng.random((args.heads, n)) < 0.9, label, rng.integers(0, 3, (args.heads, n)))
    fused_pred = fused_pred.astype(np.int32)
    confidence = rng.uniform(1 / 3, 1.0, n).astype(np.float32)
    limited_location = rng.integers(-1, L, n).astype(np.int32)
    thresholds = np.linspace(0.0, 1.0, args.thresholds).astype(np.float32)
    one = (confidence, ground_pred, fused_pred[0], label, limited_location, thresholds, L)
    every = (confidence, ground_pred, fused_pred, label, limited_location, thresholds, L)

    # Warm up (compile) and check that all three agree before timing anything.
    start = time.perf_counter()
    jax_one = np.asarray(surface.accuracy_surface(*one))
    compile_s = time.perf_counter() - start
    np.testing.assert_allclose(jax_one, numpy_sort_cumsum(*one), atol=1e-6)
    np.testing.assert_allclose(jax_one, per_cell_loop(*one), atol=1e-6)
    jax.block_until_ready(surface.accuracy_surface(*every))
    jax.block_until_ready(surface.gated_surface(*one))
    jax.block_until_ready(surface.gated_surface(*every))

    print(f"N = {n}, T = {args.thresholds}, L = {L}, heads = {args.heads}, devices = {jax.device_count()}, "
          f"first call (compile) {compile_s:.2f} s")
    loop_ms = median_ms(lambda: per_cell_loop(*one), max(3, args.repeats // 5))
    cells = {"numpy_sort_cumsum": [], "jax_accuracy": [], "jax_all_fields": []}
    for _ in range(3):  # interleave the fast ones so machine load hits them alike
        cells["numpy_sort_cumsum"].append(median_ms(lambda: numpy_sort_cumsum(*one), args.repeats))
        cells["jax_accuracy"].append(median_ms(lambda: surface.accuracy_surface(*one), args.repeats))
        cells["jax_all_fields"].append(median_ms(lambda: surface.gated_surface(*one), args.repeats))
    numpy_ms = float(np.median(cells["numpy_sort_cumsum"]))
    print("one head:")
    print(f"  per-cell loop (NumPy)        {loop_ms:9.2f} ms")
    print(f"  sort + cumsum (NumPy)        {numpy_ms:9.2f} ms")
    for name in ("jax_accuracy", "jax_all_fields"):
        ms = float(np.median(cells[name]))
        print(f"  {name:<28} {ms:9.2f} ms   x{loop_ms / ms:7.1f} vs loop, x{numpy_ms / ms:5.2f} vs NumPy sort+cumsum")

    numpy_heads = median_ms(lambda: [numpy_sort_cumsum(confidence, ground_pred, f, label, limited_location,
                                                       thresholds, L) for f in fused_pred], 3)
    jax_heads = median_ms(lambda: surface.accuracy_surface(*every), args.repeats)
    jax_heads_all = median_ms(lambda: surface.gated_surface(*every), args.repeats)
    print(f"{args.heads} heads:")
    print(f"  NumPy sort + cumsum, looped  {numpy_heads:9.2f} ms")
    print(f"  jax_accuracy, one call       {jax_heads:9.2f} ms   x{numpy_heads / jax_heads:5.2f}")
    print(f"  jax_all_fields, one call     {jax_heads_all:9.2f} ms   x{numpy_heads / jax_heads_all:5.2f}")


if __name__ == "__main__":
    main()
