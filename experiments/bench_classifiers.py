"""PYTHONPATH=. python experiments/bench_classifiers.py [--model small --image-size 64] [--alexnet]

Training images per second for the same CNN in Flax (jaxtrail) and PyTorch CPU,
measured interleaved in one run, and inference latency at batch 1 (the papers'
l_g, SF-Cooper Theorem 2). Flax variants:

* ``flax-naive``: the same network with ``flax.linen.Conv`` / ``nn.max_pool``
  and one jitted call per SGD step (how the first version was written);
* ``jaxtrail-step``: ``jaxtrail.models`` (canonical-layout conv gradients,
  slice/reshape pooling), one jitted call per step;
* ``jaxtrail-scan``: the same, ``lax.scan`` over ``--steps`` steps in one call
  (what ``jaxtrail train`` runs).

PyTorch (``pip install torch==2.13.0``, the CPU build) is optional: without
it the script says so and reports the Flax numbers only. All runs use float32,
batch 64, SGD momentum 0.9, weight decay 5e-4 and no augmentation.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxtrail import augment, models, train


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


def _median_rate(fn, images: int, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return images / statistics.median(times)


def flax_runners(model_name: str, size: int, batch: int, steps: int):
    """Returns {variant: callable running ``steps`` SGD steps}."""
    rng = np.random.default_rng(0)
    n = batch * steps
    data = {"image": jnp.asarray(rng.integers(0, 256, (n, size, size, 3), dtype=np.uint8)),
            "label": jnp.asarray(rng.integers(0, 3, n).astype(np.int32))}
    hparams = train.default_hparams()
    runners = {}

    cfg = train.TrainConfig(models.ModelConfig(model_name, image_size=(size, size)), epochs=1,
                            batch_size=batch, augment=augment.NO_AUGMENT)
    for variant, chunk in (("jaxtrail-step", 1), ("jaxtrail-scan", steps)):
        trainer = train.make_trainer(dataclasses.replace(cfg, chunk_steps=chunk), n)
        run_chunk = jax.jit(trainer.run_chunk, donate_argnums=0)
        state = [jax.jit(trainer.init)(jax.random.key(0), hparams)]

        def run(run_chunk=run_chunk, state=state, calls=steps // chunk):
            for _ in range(calls):
                state[0], metrics = run_chunk(state[0], data, hparams)
            jax.block_until_ready(metrics)

        runners[variant] = run

    if model_name != "alexnet":
        widths, hidden = models._SMALL_FAMILY[model_name]
        naive = NaiveSmallCNN(widths, hidden)
        params = naive.init(jax.random.key(0), jnp.zeros((1, size, size, 3)))["params"]
        tx = optax.chain(optax.add_decayed_weights(5e-4), optax.sgd(0.005, momentum=0.9))
        holder = [(params, tx.init(params))]

        @jax.jit
        def naive_step(carry, images, label):
            params, opt_state = carry

            def loss(p):
                logits = naive.apply({"params": p}, images.astype(jnp.float32) / 255.0)
                return optax.softmax_cross_entropy_with_integer_labels(logits, label).mean()

            value, grads = jax.value_and_grad(loss)(params)
            updates, opt_state = tx.update(grads, opt_state, params)
            return (optax.apply_updates(params, updates), opt_state), value

        def run_naive():
            for i in range(steps):
                rows = slice(i * batch, (i + 1) * batch)
                holder[0], value = naive_step(holder[0], data["image"][rows], data["label"][rows])
            jax.block_until_ready(value)

        runners = {"flax-naive": run_naive, **runners}
    return runners


def torch_runners(model_name: str, size: int, batch: int, steps: int):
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


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="small", choices=models.MODEL_NAMES)
    parser.add_argument("--image-size", type=int, default=64)
    parser.add_argument("--alexnet", action="store_true", help="shorthand for --model alexnet --image-size 227")
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--steps", type=int, default=4, help="SGD steps per timed repeat")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    if args.alexnet:
        args.model, args.image_size = "alexnet", 227
    size, batch, steps = args.image_size, args.batch, args.steps

    runners = flax_runners(args.model, size, batch, steps)
    torch_run, torch_infer = torch_runners(args.model, size, batch, steps)
    runners.update(torch_run)
    for name, run in runners.items():  # warm-up / compile, timed separately
        start = time.perf_counter()
        run()
        print(f"  warm-up {name:<22} {time.perf_counter() - start:6.1f} s", flush=True)
    rates = {name: [] for name in runners}
    for _ in range(args.repeats):  # interleaved, so shared-CPU noise hits all alike
        for name, run in runners.items():
            rates[name].append(_median_rate(run, batch * steps, 1))
    medians = {name: statistics.median(r) for name, r in rates.items()}
    print(f"\ntraining {args.model} at {size}x{size}, batch {batch}, {steps} steps x {args.repeats} repeats:")
    base = medians.get("pytorch")
    for name, rate in medians.items():
        ratio = f"  {rate / base:5.2f}x PyTorch" if base else ""
        print(f"  {name:<22} {rate:8.1f} images/s{ratio}")

    model = models.create(args.model, image_size=(size, size))
    params = model.init(jax.random.key(0))
    predict = jax.jit(lambda p, x: model.apply(p, x)[1]["probs"])
    one = jnp.zeros((1, size, size, 3), jnp.float32)
    jax.block_until_ready(predict(params, one))
    flax_ms, torch_ms = [], []
    for _ in range(20):
        start = time.perf_counter()
        jax.block_until_ready(predict(params, one))
        flax_ms.append(1e3 * (time.perf_counter() - start))
        if torch_infer is not None:
            start = time.perf_counter()
            torch_infer()
            torch_ms.append(1e3 * (time.perf_counter() - start))
    line = f"\ninference latency at batch 1 (l_g): jaxtrail {statistics.median(flax_ms):.2f} ms"
    if torch_ms:
        line += f", PyTorch {statistics.median(torch_ms):.2f} ms"
    print(line)


if __name__ == "__main__":
    main()
