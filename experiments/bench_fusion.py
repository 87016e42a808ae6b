"""PYTHONPATH=. python experiments/bench_fusion.py [--svm-sizes 2000,6000,15000] [--wide-n 2000] [--seeds 5]
    [--ab-shrinking]

Benchmarks the fusion heads against baselines measured in the same run (the
machine is shared: read the ratios, not the absolute seconds):

* SVM fit time against scikit-learn's ``OneVsRestClassifier(SVC(rbf, C=5e3,
  gamma=0.005))`` on synthetic decision-fusion data (6 values) at each size in
  ``--svm-sizes``, and on 8,192-value feature-like data at ``--wide-n`` (there
  also against scikit-learn on a kernel precomputed by NumPy, the fair expert
  baseline); test accuracy of both and their agreement. With
  ``--ab-shrinking`` also the JAX solver without shrinking (``shrinking=False``),
  as the ratio plain/shrunk.
* K = ``--seeds`` seeds of SOFTMAX and of the DNN fitted in one vmapped call
  against K sequential jitted fits.

Compilation is excluded from every JAX time (ahead-of-time compiled first).
"""

from __future__ import annotations

import argparse
import functools
import time

import jax
import numpy as np
from sklearn.multiclass import OneVsRestClassifier
from sklearn.svm import SVC

from jaxtrail.fusion import dnn, softmax, svm


def decision_data(rng, n):
    """Two views of 3 probabilities from ~80%-accurate noisy classifiers."""
    labels = rng.integers(0, 3, n).astype(np.int32)
    views = []
    for _ in range(2):
        logits = 2.0 * np.eye(3)[labels] + 1.6 * rng.standard_normal((n, 3))
        probs = np.exp(logits)
        views.append((probs / probs.sum(1, keepdims=True)).astype(np.float32))
    return tuple(views), labels


def wide_data(rng, n, centres):
    """Two 4,096-value ReLU-like views whose class means differ slightly.

    Scaled by 0.1 so squared distances are O(100) and gamma = 0.005 gives a
    non-degenerate kernel (at unit scale exp(-gamma d^2) ~ exp(-40): identity).
    """
    labels = rng.integers(0, 3, n).astype(np.int32)
    views = tuple(
        0.1 * np.maximum(centres[v][labels] + rng.standard_normal((n, centres.shape[-1])), 0.0).astype(np.float32)
        for v in range(2)
    )
    return views, labels


def timed(fn, *args):
    start = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    return out, time.perf_counter() - start


def bench_svm(name, train, labels, test, test_labels, precomputed_baseline=False, ab_shrinking=False):
    compiled = jax.jit(svm.fit_with_info).lower(jax.random.key(0), train, labels).compile()
    (params, info), jax_s = timed(compiled, jax.random.key(0), train, labels)
    ours = np.asarray(jax.jit(svm.predict_labels)(params, test))
    x, x_test = np.concatenate(train, 1), np.concatenate(test, 1)
    start = time.perf_counter()
    reference = OneVsRestClassifier(SVC(kernel="rbf", C=5e3, gamma=0.005)).fit(x, labels)
    sk_s = time.perf_counter() - start
    theirs = reference.predict(x_test)
    line = (f"{name}: jax {jax_s:.2f} s ({int(info.iterations.sum())} SMO steps, rounds "
            f"{','.join(str(int(r)) for r in info.rounds)}), sklearn {sk_s:.2f} s, "
            f"sklearn/jax {sk_s / jax_s:.2f}x | acc jax {np.mean(ours == test_labels):.4f} "
            f"sklearn {np.mean(theirs == test_labels):.4f} agree {np.mean(ours == theirs):.4f}")
    if precomputed_baseline:
        start = time.perf_counter()
        sq = (x**2).sum(1)
        gram = np.exp(-0.005 * np.maximum(sq[:, None] + sq[None, :] - 2 * x @ x.T, 0))
        pre = OneVsRestClassifier(SVC(kernel="precomputed", C=5e3)).fit(gram, labels)
        pre_s = time.perf_counter() - start
        sq_t = (x_test**2).sum(1)
        pred = pre.predict(np.exp(-0.005 * np.maximum(sq_t[:, None] + sq[None, :] - 2 * x_test @ x.T, 0)))
        line += f" | sklearn precomputed {pre_s:.2f} s ({pre_s / jax_s:.2f}x), agree {np.mean(ours == pred):.4f}"
    if ab_shrinking:
        plain_fit = functools.partial(svm.fit_with_info, shrinking=False)
        plain = jax.jit(plain_fit).lower(jax.random.key(0), train, labels).compile()
        (plain_params, plain_info), plain_s = timed(plain, jax.random.key(0), train, labels)
        plain_pred = np.asarray(jax.jit(svm.predict_labels)(plain_params, test))
        line += (f" | no shrinking {plain_s:.2f} s ({int(plain_info.iterations.sum())} steps), "
                 f"plain/shrunk {plain_s / jax_s:.2f}x, agree {np.mean(plain_pred == ours):.4f}")
    print(line, flush=True)


def bench_seeds(name, fit, train, labels, num_seeds):
    keys = jax.random.split(jax.random.key(0), num_seeds)
    batched = jax.jit(jax.vmap(fit, in_axes=(0, None, None))).lower(keys, train, labels).compile()
    single = jax.jit(fit).lower(keys[0], train, labels).compile()
    _, vmapped_s = timed(batched, keys, train, labels)
    start = time.perf_counter()
    for k in keys:
        jax.block_until_ready(single(k, train, labels))
    sequential_s = time.perf_counter() - start
    print(f"{name}: {num_seeds} seeds vmapped {vmapped_s:.2f} s, sequential {sequential_s:.2f} s, "
          f"sequential/vmapped {sequential_s / vmapped_s:.2f}x", flush=True)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[1])
    parser.add_argument("--svm-sizes", default="2000,6000,15000")
    parser.add_argument("--wide-n", type=int, default=2000, help="0 skips the 8,192-value case")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--seed-n", type=int, default=2000, help="samples for the seed benchmarks")
    parser.add_argument("--dnn-epochs", type=int, default=300)
    parser.add_argument("--ab-shrinking", action="store_true", help="also time the SVM without shrinking")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(0)
    test, test_labels = decision_data(rng, 3000)
    for n in [int(s) for s in args.svm_sizes.split(",") if s]:
        train, labels = decision_data(rng, n)
        bench_svm(f"SVM decision n={n}", train, labels, test, test_labels, ab_shrinking=args.ab_shrinking)
    if args.wide_n:
        centres = 0.09 * rng.standard_normal((2, 3, 4096))
        train, labels = wide_data(rng, args.wide_n, centres)
        wide_test, wide_labels = wide_data(rng, 2000, centres)
        bench_svm(f"SVM feature n={args.wide_n} (8,192 values)", train, labels, wide_test, wide_labels,
                  precomputed_baseline=True, ab_shrinking=args.ab_shrinking)
    train, labels = decision_data(rng, args.seed_n)
    bench_seeds("SOFTMAX decision", softmax.fit, train, labels, args.seeds)
    config = dnn.DNNConfig(max_epochs=args.dnn_epochs)
    bench_seeds("DNN decision", functools.partial(dnn.fit, config=config), train, labels, args.seeds)


if __name__ == "__main__":
    main()
