"""python experiments/bench_sweep.py --run runs/quick [--members 5,16] [--heads svm,softmax,dnn] [--inputs decision,feature] [--svm-lockstep] [--softmax-crossover 8,16,32,64]

One sweep call (jaxtrail.sweep: every member fitted, predicted and surfaced in one compiled
call) against the same members fitted one after another by a jitted single fit plus a
jitted predict (the loop a user would write), for each head x input kind, at K members,
on the finished run's fusion split (train) and test split. Members: K seeds at the
defaults for SOFTMAX and the DNN, a C x gamma grid of K points for the SVM (its fit
ignores the key). Also the surface kernel for all K members (every threshold and every
limited-view subset, on device arrays) against K NumPy passes of one member's sort +
cumulative sums on the basic set only (the direct baseline; it does less work).

``--features DIR`` reads the splits from an extract stage's folder (``fusion.npz``,
``test.npz``) instead of a run's ``stages.json``. ``--softmax-crossover W1,W2,...`` times
SOFTMAX's two solvers (one fit, and K members in one vmapped call) on the first W/2
feature columns of each view, to place ``softmax.NEWTON_MAX_WIDTH``.

Compilation is excluded from both sides (each is compiled ahead of time first). The
machine is shared: read the ratios, not the seconds. Prints NumPy's BLAS (threadpoolctl).
"""

from __future__ import annotations

import argparse
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxtrail import contracts, fusion, surface, sweep


def svm_grid(k):
    cs = [1.0, 10.0, 100.0, 1000.0, 5e3]
    gammas = [0.005, 0.05, 0.5, 5.0]
    if k <= len(cs):
        return {"C": cs[:k]}, 1
    side = int(round(k ** 0.5))
    return {"C": cs[:side] if side <= len(cs) else cs, "gamma": gammas[: k // side]}, 1


def numpy_surface(confidence, ground_correct, fused_correct, thresholds):
    """One member's gated accuracy over thresholds by sort + cumulative sums (basic set)."""
    order = np.argsort(confidence, kind="stable")
    gain = np.concatenate([[0.0], np.cumsum((fused_correct - ground_correct)[order])])
    fused = np.searchsorted(confidence[order], thresholds, side="left")
    return (ground_correct.sum() + gain[fused]) / confidence.shape[0]


def dnn_flops(config, widths, n, epochs):
    """Matmul FLOPs of a DNN fit: SGD steps (forward + backward ~ 3x forward) and the
    per-epoch error on the whole split (forward)."""
    t, f = config.transform_units, config.fusion_units
    per_sample = sum(2 * d * t for d in widths) + 2 * len(widths) * t * f + 2 * f * 3
    batch = min(config.batch_size, n)
    steps = n // batch
    return float(np.sum(epochs)) * (3 * per_sample * batch * steps + per_sample * n)


def matmul_rate(config, widths, batch, repeats=200):
    """GFLOP/s of the DNN's largest matmul shape ([batch, views x T] @ [views x T, F]) alone."""
    k = len(widths) * config.transform_units
    a = jnp.ones((batch, k), jnp.float32) * 0.01
    w = jnp.ones((k, config.fusion_units), jnp.float32) * 0.01

    @jax.jit
    def many(a, w):  # each step depends on the last: nothing to hoist out of the loop
        return jax.lax.fori_loop(0, repeats, lambda i, acc: acc + 1e-6 * ((acc @ w) @ w.T), a)

    jax.block_until_ready(many(a, w))
    seconds = best_of(lambda: jax.block_until_ready(many(a, w)), 3)
    return 4.0 * batch * k * config.fusion_units * repeats / seconds / 1e9


def best_of(fn, repeats):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def svm_lockstep(train, k):
    """The SVM's K members solved in lockstep (plain vmap of the working-set loop: every member
    steps until the slowest converges, each masked once done) against one after another
    (the path a sweep takes), with and without shrinking; prints the ratios."""
    import functools

    from jaxtrail.fusion import svm

    x = jnp.concatenate([jnp.asarray(train["ground_probs"]), jnp.asarray(train["aerial_probs"])], 1)
    y = jnp.asarray(train["label"], jnp.int32)
    grid, _ = svm_grid(k)
    group = sweep.members(fusion.make("svm"), jax.random.key(0), grid, 1)
    for shrinking in (True, False):
        solve = functools.partial(svm._solve_ovr, precomputed=True, shrinking=shrinking)
        sequential = jax.jit(lambda x, y, hp: jax.lax.map(lambda h: solve(x, y, h), hp))
        lockstep = jax.jit(jax.vmap(solve, in_axes=(None, None, 0)))
        seconds = {}
        for name, f in (("sequential", sequential), ("lockstep", lockstep)):
            out = jax.block_until_ready(f(x, y, group.hparams))
            seconds[name] = best_of(lambda: jax.block_until_ready(f(x, y, group.hparams)), 1)
        steps = np.asarray(out[2].iterations).sum(1)
        print(f"svm {group.size} members, shrinking={shrinking}: lockstep {seconds['lockstep']:.2f} s, one after "
              f"another {seconds['sequential']:.2f} s (lockstep/sequential {seconds['lockstep'] / seconds['sequential']:.1f}x); "
              f"SMO steps per member {steps.min()}..{steps.max()}")


def softmax_crossover(train, widths, k, repeats):
    """SOFTMAX's Newton against L-BFGS at joined widths ``widths`` (the first W/2 feature
    columns of each view; 6 = the decision inputs): one fit, and K seeds in one vmapped
    call (Newton batched, L-BFGS one after another), compiled beforehand; prints the times."""
    from jaxtrail.fusion import softmax

    y = jnp.asarray(train["label"], jnp.int32)
    hp = softmax.default_hparams()
    keys = jax.random.split(jax.random.key(0), k)
    hps = jax.tree.map(lambda a: jnp.broadcast_to(a, (k,)), hp)
    print(f"softmax solvers by joined width (one fit; {k} seeds vmapped), best of {repeats}:")
    for width in widths:
        if width == 6:
            xs = fusion.select_inputs(train, "decision")
        else:
            xs = tuple(v[:, : width // 2] for v in fusion.select_inputs(train, "feature"))
        row = []
        for solver in ("newton", "lbfgs"):
            fit = partial_solver(softmax.fit_with_info, solver)
            one = jax.jit(fit).lower(keys[0], xs, y, hp).compile()
            many = jax.jit(jax.vmap(fit, in_axes=(0, None, None, 0))).lower(keys, xs, y, hps).compile()
            _, info = jax.block_until_ready(one(keys[0], xs, y, hp))
            jax.block_until_ready(many(keys, xs, y, hps))
            one_s = best_of(lambda: jax.block_until_ready(one(keys[0], xs, y, hp)), repeats)
            many_s = best_of(lambda: jax.block_until_ready(many(keys, xs, y, hps)), repeats)
            row.append(f"{solver} {1e3 * one_s:8.2f} ms ({int(info.steps)} steps) / {1e3 * many_s:8.2f} ms")
        print(f"  width {sum(v.shape[1] for v in xs):4}: " + "   ".join(row))


def partial_solver(fit_with_info, solver):
    return lambda key, xs, y, hp: fit_with_info(key, xs, y, hp, solver=solver)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", default="runs/quick", help="a finished jaxtrail reproduce folder")
    parser.add_argument("--features", default=None,
                        help="an extract stage's folder (fusion.npz, test.npz); replaces --run")
    parser.add_argument("--members", default="5,16")
    parser.add_argument("--heads", default="svm,softmax,dnn")
    parser.add_argument("--inputs", default="decision,feature")
    parser.add_argument("--repeats", type=int, default=2, help="best of this many timings per side")
    parser.add_argument("--svm-lockstep", action="store_true",
                        help="also: the SVM's members in lockstep (batched SMO) against one after another")
    parser.add_argument("--softmax-crossover", default="",
                        help="also: SOFTMAX's Newton against L-BFGS at these joined widths (e.g. 6,16,32,64)")
    args = parser.parse_args()
    try:
        from threadpoolctl import threadpool_info

        print("NumPy BLAS:", [(i.get("internal_api"), i.get("num_threads")) for i in threadpool_info()])
    except ImportError:
        print("NumPy BLAS: threadpoolctl not installed")
    print(f"JAX {jax.__version__} on {jax.devices()[0].platform}; OPENBLAS_CORETYPE={os.environ.get('OPENBLAS_CORETYPE')}")

    features = args.features or contracts.stage_folder(args.run, "extract")
    train, test = contracts.read_features(features, "fusion"), contracts.read_features(features, "test")
    limited, n_locations = surface.limited_location_index(test["location"], test["limited_view"])
    confidence = test["ground_probs"].max(1)
    ground_correct = (test["ground_probs"].argmax(1) == test["label"]).astype(np.float64)
    thresholds = np.round(np.linspace(0, 1, 101), 6)
    print(f"n = {len(train['label'])} training pairs, m = {len(test['label'])} test pairs, "
          f"feature width {train['ground_features'].shape[1]} + {train['aerial_features'].shape[1]}")
    if args.svm_lockstep:
        svm_lockstep(train, max(int(v) for v in args.members.split(",")))
    if args.softmax_crossover:
        softmax_crossover(train, [int(v) for v in args.softmax_crossover.split(",")],
                          max(int(v) for v in args.members.split(",")), args.repeats)
    print(f"{'head':8} {'input':9} {'K':>3} {'sweep s':>8} {'loop s':>8} {'loop/sweep':>10} "
          f"{'surface K x NumPy / sweep surface':>34} {'one fit s':>10}")
    for head_name in args.heads.split(","):
        head = fusion.make(head_name)
        for kind in args.inputs.split(","):
            xs, xt = fusion.select_inputs(train, kind), fusion.select_inputs(test, kind)
            ys = jnp.asarray(train["label"], jnp.int32)
            for k in (int(v) for v in args.members.split(",")):
                grid, seeds = svm_grid(k) if head_name == "svm" else (None, k)
                call = lambda: sweep.sweep(head, jax.random.key(0), xs, train["label"], xt, test["label"],
                                           ground_probs=test["ground_probs"], grid=grid, seeds=seeds,
                                           thresholds=thresholds, limited_location=limited,
                                           n_locations=n_locations)
                result = call()  # compiles; the timed calls reuse the compiled program
                sweep_s = min([result.seconds] + [call().seconds for _ in range(args.repeats - 1)])
                group = result.members
                fit = jax.jit(head.fit).lower(group.keys[0], xs, ys, jax.tree.map(lambda a: a[0], group.hparams))
                fit = fit.compile()
                predict = jax.jit(head.predict)

                def loop():
                    for i in range(group.size):
                        params = fit(group.keys[i], xs, ys, jax.tree.map(lambda a: a[i], group.hparams))
                        np.asarray(predict(params, xt))

                loop()  # compiles predict
                loop_s = best_of(loop, args.repeats)
                one_fit_s = best_of(lambda: jax.block_until_ready(
                    fit(group.keys[0], xs, ys, jax.tree.map(lambda a: a[0], group.hparams))), max(args.repeats, 3))
                fused_correct = (result.pred == test["label"][None]).astype(np.float64)
                numpy_s = best_of(lambda: [numpy_surface(confidence, ground_correct, fused_correct[i], thresholds)
                                           for i in range(group.size)], args.repeats)
                # The surface kernel as the sweep runs it: on device arrays, inputs checked once.
                prepared, lead, _, _ = surface._prepare(
                    confidence, test["ground_probs"].argmax(1).astype(np.int32), result.pred, test["label"],
                    limited, thresholds, n_locations, False)
                kernel = lambda: jax.block_until_ready(surface._accuracy_pass(*prepared, n_locations=n_locations,
                                                                              lead=lead))
                kernel()
                surface_s = best_of(kernel, max(args.repeats, 5))
                rate = ""
                if head_name == "dnn":
                    config = fusion.dnn.DNNConfig()
                    widths = [v.shape[1] for v in xs]
                    achieved = dnn_flops(config, widths, len(train["label"]), result.convergence.steps) / sweep_s / 1e9
                    alone = matmul_rate(config, widths, min(config.batch_size, len(train["label"])))
                    rate = f"   fit {achieved:.1f} GFLOP/s = {achieved / alone:.2f} x its matmul alone ({alone:.1f})"
                print(f"{head_name:8} {kind:9} {group.size:>3} {sweep_s:8.3f} {loop_s:8.3f} {loop_s / sweep_s:10.2f}x "
                      f"{numpy_s / surface_s:33.2f}x {one_fit_s:10.4f}  surface {surface_s:.4f} s   "
                      f"converged {int(np.sum(result.convergence.converged))}/{group.size}"
                      + rate)


if __name__ == "__main__":
    main()
