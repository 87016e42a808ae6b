"""PYTHONPATH=. python experiments/bench_classifiers.py [--only small|alexnet] [--levers]

Training images per second of the same CNN in jaxtrail (JAX) and PyTorch CPU,
both networks in one run, measured interleaved, with ratios against PyTorch's
NCHW default and against its best variant (NCHW or channels-last); then the
inference latency at batch 1 (the papers' l_g, SF-Cooper Theorem 2).

Networks: the small CNN at 64x64 and the Caffe AlexNet at 227x227, batch 64,
float32, SGD momentum 0.9, weight decay 5e-4, no augmentation. Variants:

* ``flax-naive`` (small CNN only): ``flax.linen.Conv`` / ``nn.max_pool``, one
  jitted call per SGD step, how the first version was written;
* ``jaxtrail-step``: ``jaxtrail.models``, one jitted call per step;
* ``jaxtrail-scan``: the same, ``lax.scan`` over ``--steps`` steps in one call
  (what ``jaxtrail train`` runs);
* ``pytorch`` / ``pytorch-channels-last``: the same network in ``torch.nn``.

``--levers`` then measures each speed lever on its own, each in a fresh process
(XLA reads its flags once per process) that also times PyTorch's best variant,
so every ratio is against a baseline of the same process:

* ``xla-flags-off``: ``JAXTRAIL_XLA_FLAGS=0`` (YNNPACK convolutions, jaxlib's default);
* ``autodiff-pool-lrn``: pooling and LRN by autodiff instead of jaxtrail's written-out gradients;
* ``lax-conv-grad`` (small CNN): ``lax.conv_general_dilated``'s own gradients inside
  the scan, instead of :func:`jaxtrail.models.conv2d` (1 step, 1 repeat: it is slow);
* ``nchw`` (small CNN): one jitted step of a plain-``lax`` network in NHWC against
  the same in NCHW (layout alone);
* ``augment``: the default augmentation fused into the scanned step, against the same
  augmentation as a separate jitted call before each step;
* ``batch-32`` / ``batch-128``: other batch sizes, PyTorch at the same batch.

PyTorch (``pip install torch==2.13.0``, the CPU build; the ``bench`` extra) is
optional: without it the script says so and reports the JAX numbers only.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

import jaxtrail.runtime as runtime  # first: its XLA:CPU flags must be set before JAX starts
import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxtrail import augment, models, train

NETWORKS = {"small": 64, "alexnet": 227}
LEVERS = ("xla-flags-off", "autodiff-pool-lrn", "lax-conv-grad", "nchw", "augment", "batch-32", "batch-128")
SMALL_ONLY = ("lax-conv-grad", "nchw")


class NaiveSmallCNN(nn.Module):
    """``jaxtrail.models.SmallCNN`` written with the stock Linen layers."""

    widths: tuple[int, ...]
    hidden: int

    @nn.compact
    def __call__(self, x):
        x = x - 0.5
        for width in self.widths:
            x = nn.max_pool(nn.relu(nn.Conv(width, (3, 3), padding="SAME")(x)), (2, 2), strides=(2, 2))
        x = nn.relu(nn.Dense(self.hidden)(x.reshape((x.shape[0], -1))))
        return nn.Dense(3)(x)


def _data(size: int, n: int):
    rng = np.random.default_rng(0)
    return {"image": jnp.asarray(rng.integers(0, 256, (n, size, size, 3), dtype=np.uint8)),
            "label": jnp.asarray(rng.integers(0, 3, n).astype(np.int32))}


def _sgd():
    return optax.chain(optax.add_decayed_weights(5e-4), optax.sgd(0.005, momentum=0.9))


def _stepper(loss, params, data, batch, steps):
    """A runner of ``steps`` jitted SGD steps of ``loss(params, images, label)`` (one call per step)."""
    tx = _sgd()
    holder = [(params, tx.init(params))]

    @jax.jit
    def sgd_step(carry, images, label):
        params, opt_state = carry
        value, grads = jax.value_and_grad(loss)(params, images, label)
        updates, opt_state = tx.update(grads, opt_state, params)
        return (optax.apply_updates(params, updates), opt_state), value

    def run():
        for i in range(steps):
            rows = slice(i * batch, (i + 1) * batch)
            holder[0], value = sgd_step(holder[0], data["image"][rows], data["label"][rows])
        jax.block_until_ready(value)

    return run


def jaxtrail_runner(model_name, size, batch, steps, *, chunk, augment_cfg=augment.NO_AUGMENT, separate_augment=False):
    """``jaxtrail.train``'s trainer, ``steps`` steps in calls of ``chunk`` steps."""
    n = batch * steps
    data = _data(size, n)
    cfg = train.TrainConfig(models.ModelConfig(model_name, image_size=(size, size)), epochs=1, batch_size=batch,
                            augment=augment.NO_AUGMENT if separate_augment else augment_cfg, chunk_steps=chunk)
    trainer = train.make_trainer(cfg, batch if separate_augment else n)  # separate: fed one batch per call
    run_chunk = jax.jit(trainer.run_chunk, donate_argnums=0)
    hparams = train.default_hparams()
    state = [jax.jit(trainer.init)(jax.random.key(0), hparams)]
    augment_call = jax.jit(lambda key, images, label: augment.augment_batch(
        key, {"image": models.prepare_images(images, (size, size)), "label": label}, augment_cfg))

    def run():
        for call in range(steps // chunk):
            batch_data = data
            if separate_augment:  # the same augmentation, as its own call before the step
                rows = slice(call * batch, (call + 1) * batch)
                out = augment_call(jax.random.key(call), data["image"][rows], data["label"][rows])
                batch_data = {"image": out["image"], "label": out["label"]}
            state[0], metrics = run_chunk(state[0], batch_data, hparams)
        jax.block_until_ready(metrics)

    return run


def flax_naive_runner(model_name, size, batch, steps):
    widths, hidden = models._SMALL_FAMILY[model_name]
    naive = NaiveSmallCNN(widths, hidden)
    params = naive.init(jax.random.key(0), jnp.zeros((1, size, size, 3)))["params"]

    def loss(p, images, label):
        logits = naive.apply({"params": p}, images.astype(jnp.float32) / 255.0)
        return optax.softmax_cross_entropy_with_integer_labels(logits, label).mean()

    return _stepper(loss, params, _data(size, batch * steps), batch, steps)


def lax_runner(model_name, size, batch, steps, layout):
    """One jitted step of the small CNN in plain ``lax`` (stock gradients), NHWC or NCHW throughout."""
    widths, hidden = models._SMALL_FAMILY[model_name]
    rng = np.random.default_rng(1)
    channels, params = 3, {}
    for i, width in enumerate(widths):
        shape = (3, 3, channels, width) if layout == "NHWC" else (width, channels, 3, 3)
        params[f"conv{i}"] = jnp.asarray(rng.normal(0, 0.05, shape).astype(np.float32))
        channels = width
    final = size // 2 ** len(widths)
    params["fc1"] = jnp.asarray(rng.normal(0, 0.02, (channels * final * final, hidden)).astype(np.float32))
    params["fc2"] = jnp.asarray(rng.normal(0, 0.02, (hidden, 3)).astype(np.float32))
    dims = ("NHWC", "HWIO", "NHWC") if layout == "NHWC" else ("NCHW", "OIHW", "NCHW")
    pool = (1, 2, 2, 1) if layout == "NHWC" else (1, 1, 2, 2)

    def loss(p, images, label):
        x = images.astype(jnp.float32) / 255.0 - 0.5
        if layout == "NCHW":
            x = x.transpose(0, 3, 1, 2)
        for i in range(len(widths)):
            x = jax.nn.relu(jax.lax.conv_general_dilated(x, p[f"conv{i}"], (1, 1), "SAME", dimension_numbers=dims))
            x = jax.lax.reduce_window(x, -jnp.inf, jax.lax.max, pool, pool, "VALID")
        x = jax.nn.relu(x.reshape((x.shape[0], -1)) @ p["fc1"])
        return optax.softmax_cross_entropy_with_integer_labels(x @ p["fc2"], label).mean()

    return _stepper(loss, params, _data(size, batch * steps), batch, steps)


def torch_runners(model_name, size, batch, steps):
    """{variant: runner} for PyTorch NCHW and channels-last, and a batch-1 inference call."""
    try:
        import torch
    except ImportError:
        print("PyTorch is not installed: skipping it (pip install torch==2.13.0, the CPU build).")
        return {}, None
    torch.manual_seed(0)

    def build():
        if model_name == "alexnet":
            conv = torch.nn.Conv2d
            return torch.nn.Sequential(
                conv(3, 96, 11, 4), torch.nn.ReLU(), torch.nn.LocalResponseNorm(5, 1e-4, 0.75, 1.0),
                torch.nn.MaxPool2d(3, 2, ceil_mode=True),
                conv(96, 256, 5, padding=2, groups=2), torch.nn.ReLU(), torch.nn.LocalResponseNorm(5, 1e-4, 0.75, 1.0),
                torch.nn.MaxPool2d(3, 2, ceil_mode=True),
                conv(256, 384, 3, padding=1), torch.nn.ReLU(),
                conv(384, 384, 3, padding=1, groups=2), torch.nn.ReLU(),
                conv(384, 256, 3, padding=1, groups=2), torch.nn.ReLU(), torch.nn.MaxPool2d(3, 2, ceil_mode=True),
                torch.nn.Flatten(), torch.nn.Linear(256 * 6 * 6, 4096), torch.nn.ReLU(), torch.nn.Dropout(0.5),
                torch.nn.Linear(4096, 4096), torch.nn.ReLU(), torch.nn.Dropout(0.5), torch.nn.Linear(4096, 3))
        widths, hidden = models._SMALL_FAMILY[model_name]
        layers, channels = [], 3
        for width in widths:
            layers += [torch.nn.Conv2d(channels, width, 3, padding=1), torch.nn.ReLU(), torch.nn.MaxPool2d(2)]
            channels = width
        final = size // 2 ** len(widths)
        layers += [torch.nn.Flatten(), torch.nn.Linear(channels * final * final, hidden), torch.nn.ReLU(),
                   torch.nn.Linear(hidden, 3)]
        return torch.nn.Sequential(*layers)

    images = torch.rand(batch, 3, size, size)
    label = torch.randint(0, 3, (batch,))
    runners = {}
    for variant, memory_format in (("pytorch", torch.contiguous_format), ("pytorch-channels-last", torch.channels_last)):
        net = build().to(memory_format=memory_format)
        opt = torch.optim.SGD(net.parameters(), lr=0.005, momentum=0.9, weight_decay=5e-4)
        x = images.contiguous(memory_format=memory_format)

        def run(net=net, opt=opt, x=x):
            for _ in range(steps):
                opt.zero_grad()
                torch.nn.functional.cross_entropy(net(x), label).backward()
                opt.step()

        runners[variant] = run
    eval_net = build().eval()
    one = torch.rand(1, 3, size, size)

    def infer():
        with torch.no_grad():
            eval_net(one)

    return runners, infer


def steps_for(model_name: str, steps: int) -> int:
    """SGD steps per timed repeat: ``--steps`` for the small CNN, half of it for AlexNet."""
    return steps if model_name == "small" else max(1, steps // 2)


def measure(runners: dict, images: int, repeats: int) -> dict:
    """Median images/s of each runner, repeats interleaved so shared-CPU noise hits all alike."""
    for name, run in runners.items():  # warm-up / compile, timed separately
        start = time.perf_counter()
        run()
        print(f"  warm-up {name:<24} {time.perf_counter() - start:6.1f} s", flush=True)
    times = {name: [] for name in runners}
    for _ in range(repeats):
        for name, run in runners.items():
            start = time.perf_counter()
            run()
            times[name].append(time.perf_counter() - start)
    return {name: images / statistics.median(t) for name, t in times.items()}


def best_torch(rates: dict) -> tuple[str, float] | None:
    torch_rates = {k: v for k, v in rates.items() if k.startswith("pytorch")}
    return max(torch_rates.items(), key=lambda kv: kv[1]) if torch_rates else None


def print_table(title: str, rates: dict):
    print(f"\n{title}:")
    base, best = rates.get("pytorch"), best_torch(rates)
    for name, rate in rates.items():
        line = f"  {name:<24} {rate:8.1f} images/s"
        if base:
            line += f"  {rate / base:5.2f}x PyTorch  {rate / best[1]:5.2f}x best PyTorch ({best[0]})"
        print(line)


def inference_ms(model_name, size, torch_infer) -> tuple[float, float | None]:
    model = models.create(model_name, image_size=(size, size))
    params = model.init(jax.random.key(0))
    predict = jax.jit(lambda p, x: model.apply(p, x)[1]["probs"])
    one = jnp.zeros((1, size, size, 3), jnp.float32)
    jax.block_until_ready(predict(params, one))
    if torch_infer is not None:
        torch_infer()
    flax_ms, torch_ms = [], []
    for _ in range(20):
        start = time.perf_counter()
        jax.block_until_ready(predict(params, one))
        flax_ms.append(1e3 * (time.perf_counter() - start))
        if torch_infer is not None:
            start = time.perf_counter()
            torch_infer()
            torch_ms.append(1e3 * (time.perf_counter() - start))
    return statistics.median(flax_ms), (statistics.median(torch_ms) if torch_ms else None)


def _autodiff_pool_lrn():
    """Swaps in pooling and LRN written as plain array code, differentiated by JAX."""

    def lrn(x):  # the same maths as models.local_response_norm, differentiated by JAX
        return x * models._pow_minus_beta(models._lrn_scale(x))

    def pool(x, window, stride, ceil, relu):  # the maximum of the window's strided slices
        if relu:
            x = jax.nn.relu(x)
        (out_h, pad_h), (out_w, pad_w) = (models._pool_geometry(n, window, stride, ceil) for n in x.shape[1:3])
        padded = jnp.pad(x, ((0, 0), (0, max(pad_h, 0)), (0, max(pad_w, 0)), (0, 0)), constant_values=-jnp.inf)
        result = None
        for dy in range(window):
            for dx in range(window):
                view = jax.lax.slice(padded, (0, dy, dx, 0), (x.shape[0], dy + (out_h - 1) * stride + 1,
                                                             dx + (out_w - 1) * stride + 1, x.shape[3]),
                                     (1, stride, stride, 1))
                result = view if result is None else jnp.maximum(result, view)
        return result

    models.local_response_norm = lrn
    models.caffe_max_pool = lambda x, window=3, stride=2, *, relu=False: pool(x, window, stride, True, relu)
    models.max_pool_2x2 = lambda x, *, relu=False: pool(x, 2, 2, False, relu)


def child(lever: str, model_name: str, size: int, batch: int, steps: int, repeats: int) -> dict:
    """Measures one lever in this (fresh) process; returns {variant: images/s}."""
    runners = {}
    if lever == "autodiff-pool-lrn":
        _autodiff_pool_lrn()
    if lever == "lax-conv-grad":
        models.conv2d = lambda x, k, stride, padding: jax.lax.conv_general_dilated(
            x, k, stride, padding, dimension_numbers=("NHWC", "HWIO", "NHWC"))
        steps, repeats = 1, 1
    if lever.startswith("batch-"):
        batch = int(lever.split("-")[1])
    if lever == "nchw":
        runners["lax-NHWC"] = lax_runner(model_name, size, batch, steps, "NHWC")
        runners["lax-NCHW"] = lax_runner(model_name, size, batch, steps, "NCHW")
    elif lever == "augment":
        runners["jaxtrail-scan"] = jaxtrail_runner(model_name, size, batch, steps, chunk=steps)
        runners["augment-fused"] = jaxtrail_runner(model_name, size, batch, steps, chunk=steps,
                                                   augment_cfg=augment.AugmentConfig())
        runners["augment-separate"] = jaxtrail_runner(model_name, size, batch, steps, chunk=1,
                                                      augment_cfg=augment.AugmentConfig(), separate_augment=True)
        runners["no-augment-step"] = jaxtrail_runner(model_name, size, batch, steps, chunk=1)
    else:
        runners["jaxtrail-scan"] = jaxtrail_runner(model_name, size, batch, steps, chunk=steps)
    torch_run, _ = torch_runners(model_name, size, batch, steps)
    runners.update(torch_run)
    return measure(runners, batch * steps, repeats)


def run_levers(only, args):
    print("\n== levers, each in a fresh process against PyTorch's best variant in that process ==")
    script = os.path.abspath(__file__)
    for model_name in only:
        steps = steps_for(model_name, args.steps)
        for lever in ("default", *LEVERS):
            if lever in SMALL_ONLY and model_name != "small":
                continue
            env = dict(os.environ)
            if lever == "xla-flags-off":  # this process's XLA_FLAGS already carry them: take them out
                env[runtime.OPT_OUT] = "0"
                env["XLA_FLAGS"] = " ".join(f for f in env.get("XLA_FLAGS", "").split() if f not in runtime.CPU_FLAGS)
            cmd = [sys.executable, script, "--child", lever, "--only", model_name, "--batch", str(args.batch),
                   "--steps", str(steps), "--repeats", str(args.repeats)]
            out = subprocess.run(cmd, env=env, capture_output=True, text=True)
            lines = [line for line in out.stdout.splitlines() if line.startswith("{")]
            if out.returncode != 0 or not lines:
                print(f"  {model_name} {lever}: failed ({out.returncode}): {out.stderr.strip()[-300:]}")
                continue
            rates = json.loads(lines[-1])
            best = best_torch(rates)
            shown = ", ".join(f"{k} {v:.1f}" + (f" ({v / best[1]:.2f}x)" if best else "")
                              for k, v in rates.items() if not k.startswith("pytorch"))
            tail = f"; best PyTorch {best[0]} {best[1]:.1f}" if best else ""
            print(f"  {model_name:<8} {lever:<18} {shown}{tail}  [images/s]", flush=True)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", choices=tuple(NETWORKS), action="append",
                        help="measure only this network (repeatable; default: both)")
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--steps", type=int, default=4, help="SGD steps per timed repeat (AlexNet: half)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--levers", action="store_true", help="then measure each lever in its own process")
    parser.add_argument("--child", choices=("default", *LEVERS), help=argparse.SUPPRESS)
    args = parser.parse_args()
    only = tuple(args.only or NETWORKS)
    if args.child:
        print(f"XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r}", file=sys.stderr)
        rates = child(args.child, only[0], NETWORKS[only[0]], args.batch, args.steps, args.repeats)
        print(json.dumps(rates))
        return

    print(f"JAX {jax.__version__}, jaxlib {runtime.jaxlib_version()}, {jax.devices()[0].platform}; "
          f"jaxtrail XLA:CPU flags {'active' if runtime.active() else 'NOT active'}: {os.environ.get('XLA_FLAGS', '')}")
    try:
        import torch
        from threadpoolctl import threadpool_info

        print(f"PyTorch {torch.__version__}, {torch.get_num_threads()} threads, oneDNN "
              f"{torch.backends.mkldnn.is_available()}; NumPy BLAS: "
              + ", ".join(f"{i['internal_api']} {i.get('architecture', '')} ({i['num_threads']} threads)"
                          for i in threadpool_info()))
    except ImportError as err:
        print(f"({err.name} not installed)")
    summary = []
    for model_name in only:
        size = NETWORKS[model_name]
        steps = steps_for(model_name, args.steps)
        runners = {}
        if model_name != "alexnet":
            runners["flax-naive"] = flax_naive_runner(model_name, size, args.batch, steps)
        runners["jaxtrail-step"] = jaxtrail_runner(model_name, size, args.batch, steps, chunk=1)
        runners["jaxtrail-scan"] = jaxtrail_runner(model_name, size, args.batch, steps, chunk=steps)
        torch_run, torch_infer = torch_runners(model_name, size, args.batch, steps)
        runners.update(torch_run)
        rates = measure(runners, args.batch * steps, args.repeats)
        print_table(f"training {model_name} at {size}x{size}, batch {args.batch}, {steps} steps x {args.repeats} "
                    "repeats", rates)
        flax_ms, torch_ms = inference_ms(model_name, size, torch_infer)
        print(f"  inference at batch 1 (l_g): jaxtrail {flax_ms:.2f} ms"
              + (f", PyTorch {torch_ms:.2f} ms" if torch_ms else ""))
        best = best_torch(rates)
        if best:
            summary.append(f"  {model_name} at {size}: jaxtrail-scan {rates['jaxtrail-scan'] / best[1]:.2f}x "
                           f"PyTorch's best ({best[0]}, {best[1]:.1f} images/s)")
    if summary:
        print("\nsummary (training step, images/s ratio):\n" + "\n".join(summary))
    if args.levers:
        run_levers(only, args)


if __name__ == "__main__":
    main()
