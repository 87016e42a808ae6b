"""Training the per-robot classifiers (docs/METHOD.md, per-robot classifiers) as pure JAX functions.

The recipe is the papers' Caffe solver: SGD with momentum 0.9, weight decay
5e-4 (on weights, not biases, as the reference prototxt's ``decay_mult``),
learning rate 0.005 multiplied by 0.95 after every epoch, 90 epochs (the
"paper" profile). Augmentation (:mod:`jaxtrail.augment`, docs/METHOD.md, data) runs
inside the jitted step.

* :func:`make_train` ``(cfg) -> train(key, data, hparams) -> (params, metrics)``
  is the pure whole-run function: ``lax.scan`` over epochs of ``lax.scan`` over
  batches, with the training set held on device. It vmaps over seeds (and over
  any :class:`HParams` field) so K classifiers train in one call.
* :func:`make_trainer` exposes the same computation in resumable pieces
  (``init``, ``run_chunk``); :func:`fit` drives them with a tqdm bar, orbax
  checkpoints after every epoch, resume from the latest one and ``metrics.json``.

``data`` is a dict of arrays: ``image`` ``UInt8[Array, "N H W 3"]`` (one robot's
view) and ``label`` ``Int[Array, "N"]``. Each epoch visits a fresh permutation
of ``floor(N / batch) * batch`` examples (the last partial batch is dropped,
a different one each epoch); all randomness derives from the one run key, so a
seed fixes every number and a resumed run matches an uninterrupted one.
"""

from __future__ import annotations

import functools
import json
import logging
import os
import time
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxtrail import augment, checkpoint, io, labels, models, paper
from jaxtrail.specs import TrainConfig  # a plain dataclass, no JAX (jaxtrail.specs)

_log = logging.getLogger(__name__)
RUN_FILE = "run.json"
METRICS_FILE = "metrics.json"
PARAMS_DIR = "params"
CHECKPOINT_DIR = "checkpoints"
VIEWS = ("ground", "aerial")


class HParams(NamedTuple):
    """Swept training values, all float32 arrays (vmappable; docs/METHOD.md, per-robot classifiers)."""

    learning_rate: jax.Array
    lr_decay: jax.Array
    momentum: jax.Array
    weight_decay: jax.Array


def default_hparams(**overrides) -> HParams:
    """The papers' solver: lr 0.005, x0.95 per epoch, momentum 0.9, decay 5e-4."""
    values = {k: v for k, v in paper.SOLVER.items() if k in HParams._fields}
    unknown = set(overrides) - set(values)
    if unknown:
        raise ValueError(f"unknown hyper-parameters {sorted(unknown)}; known: {sorted(values)}")
    values.update(overrides)
    return HParams(**{k: jnp.asarray(v, jnp.float32) for k, v in values.items()})


def learning_rate(epoch, hparams: HParams) -> jax.Array:
    """Learning rate during ``epoch`` (0-based): ``lr * lr_decay ** epoch``."""
    return hparams.learning_rate * hparams.lr_decay ** jnp.asarray(epoch, jnp.float32)


class TrainState(NamedTuple):
    """Everything a run needs to continue: a pytree (checkpointed each epoch).

    Attributes:
      params: model parameters.
      opt_state: optax state (momentum, schedule count).
      step: ``Int[Array, ""]`` global SGD step done.
      rng: ``UInt32[Array, "2"]`` raw data of the run's data key.
    """

    params: Any
    opt_state: Any
    step: jax.Array
    rng: jax.Array


class Trainer(NamedTuple):
    """The pieces of one training computation for a fixed dataset size.

    Attributes:
      init: ``(key, hparams) -> TrainState``.
      run_chunk: ``(state, data, hparams) -> (state, metrics)`` runs
        ``chunk_steps`` SGD steps; ``metrics["loss"]``/``["correct"]`` are
        ``Float[Array, "chunk_steps"]``.
      run_epoch: ``(state, data, hparams) -> (state, metrics)``, one epoch.
      train: the pure whole run, see :func:`make_train`.
      steps_per_epoch, chunk_steps: static sizes.
    """

    init: Callable
    run_chunk: Callable
    run_epoch: Callable
    train: Callable
    steps_per_epoch: int
    chunk_steps: int


def make_optimizer(hparams: HParams, steps_per_epoch: int) -> optax.GradientTransformation:
    """Caffe's solver as optax: decay on weights, then SGD with momentum.

    Args:
      hparams: possibly traced values.
      steps_per_epoch: static; the schedule steps once per epoch.

    Returns:
      The optax transformation.
    """

    def schedule(count):
        return learning_rate(count // steps_per_epoch, hparams)

    return optax.chain(
        optax.add_decayed_weights(hparams.weight_decay, mask=models.weight_decay_mask),
        optax.sgd(schedule, momentum=hparams.momentum),
    )


def _check_data(data: dict) -> int:
    if "image" not in data or "label" not in data:
        raise ValueError(f"train data needs 'image' and 'label', got keys {sorted(data)}")
    image, label = data["image"], data["label"]
    if image.ndim != 4 or image.shape[-1] != 3:
        raise ValueError(f"train data 'image' must be [N, H, W, 3], got {tuple(image.shape)}")
    if label.shape != image.shape[:1]:
        raise ValueError(f"train data 'label' must be [{image.shape[0]}], got {tuple(label.shape)}")
    return int(image.shape[0])


@functools.lru_cache(maxsize=16)
def make_trainer(cfg: TrainConfig, num_examples: int) -> Trainer:
    """Builds the resumable training functions for a dataset of ``num_examples``.

    Cached on ``(cfg, num_examples)`` so repeated runs reuse one set of functions.
    """
    model = models.from_config(cfg.model)
    steps_per_epoch = num_examples // cfg.batch_size
    if steps_per_epoch < 1:
        raise ValueError(
            f"training set of {num_examples} examples is smaller than one batch of {cfg.batch_size}"
        )
    chunk_steps = steps_per_epoch if cfg.chunk_steps == 0 else min(cfg.chunk_steps, steps_per_epoch)
    # Whole chunks only, so every jitted call has the same shapes (no recompiles).
    steps_per_epoch = (steps_per_epoch // chunk_steps) * chunk_steps
    chunks_per_epoch = steps_per_epoch // chunk_steps
    batch_size = cfg.batch_size

    def init(key, hparams):
        init_key, data_key = jax.random.split(key)
        params = model.init(init_key)
        opt_state = make_optimizer(hparams, steps_per_epoch).init(params)
        return TrainState(params, opt_state, jnp.zeros((), jnp.int32), jax.random.key_data(data_key))

    def loss_fn(params, images, label, dropout_key):
        logits, _ = model.apply(params, images, train=True, key=dropout_key)
        losses = optax.softmax_cross_entropy_with_integer_labels(logits, label)
        correct = jnp.sum((jnp.argmax(logits, axis=-1) == label).astype(jnp.float32))
        return jnp.mean(losses), correct

    def run_chunk(state, data, hparams):
        _check_data(data)
        tx = make_optimizer(hparams, steps_per_epoch)
        data_key = jax.random.wrap_key_data(state.rng)
        epoch = state.step // steps_per_epoch
        first = state.step % steps_per_epoch
        # The epoch's order depends on (run key, epoch) only: a resumed run sees
        # exactly the batches an uninterrupted one would.
        order = jax.random.permutation(jax.random.fold_in(jax.random.fold_in(data_key, 0), epoch),
                                       data["label"].shape[0])
        rows = jax.lax.dynamic_slice_in_dim(order, first * batch_size, chunk_steps * batch_size)
        rows = rows.reshape((chunk_steps, batch_size))

        def step(carry, index_row):
            params, opt_state, step_no = carry
            step_key = jax.random.fold_in(jax.random.fold_in(data_key, 1), step_no)
            aug_key, dropout_key = jax.random.split(step_key)
            images = models.prepare_images(jnp.take(data["image"], index_row, axis=0), cfg.model.image_size)
            batch = augment.augment_batch(
                aug_key, {"image": images, "label": jnp.take(data["label"], index_row, axis=0)}, cfg.augment
            )
            (loss, correct), grads = jax.value_and_grad(loss_fn, has_aux=True)(
                params, batch["image"], batch["label"], dropout_key
            )
            updates, opt_state = tx.update(grads, opt_state, params)
            params = optax.apply_updates(params, updates)
            return (params, opt_state, step_no + 1), {"loss": loss, "correct": correct}

        (params, opt_state, step_no), metrics = jax.lax.scan(
            step, (state.params, state.opt_state, state.step), rows
        )
        return TrainState(params, opt_state, step_no, state.rng), metrics

    def run_epoch(state, data, hparams):
        def body(state, _):
            return run_chunk(state, data, hparams)

        state, metrics = jax.lax.scan(body, state, None, length=chunks_per_epoch)
        return state, jax.tree_util.tree_map(lambda m: m.reshape((steps_per_epoch,)), metrics)

    def train(key, data, hparams):
        _check_data(data)
        state = init(key, hparams)

        def body(state, epoch):
            state, metrics = run_epoch(state, data, hparams)
            return state, epoch_summary(metrics, epoch, hparams, batch_size)

        state, metrics = jax.lax.scan(body, state, jnp.arange(cfg.epochs))
        return state.params, metrics

    return Trainer(init, run_chunk, run_epoch, train, steps_per_epoch, chunk_steps)


@functools.lru_cache(maxsize=16)
def _jitted(cfg: TrainConfig, num_examples: int):
    """Jitted ``init`` and ``run_chunk``, kept so later runs skip compilation."""
    trainer = make_trainer(cfg, num_examples)
    return jax.jit(trainer.init), jax.jit(trainer.run_chunk, donate_argnums=0)


def epoch_summary(step_metrics: dict, epoch, hparams: HParams, batch_size: int) -> dict:
    """Per-epoch means from per-step metrics (``loss``, ``correct``: ``[steps]``)."""
    steps = step_metrics["loss"].shape[-1]
    return {
        "loss": jnp.mean(step_metrics["loss"], axis=-1),
        "accuracy": jnp.sum(step_metrics["correct"], axis=-1) / (steps * batch_size),
        "learning_rate": learning_rate(epoch, hparams),
    }


def make_train(cfg: TrainConfig) -> Callable:
    """The pure whole-run training function for ``cfg``.

    Returns:
      ``train(key, data, hparams) -> (params, metrics)``: ``data`` as in the
      module docstring (its size is read from the shapes), ``hparams`` an
      :class:`HParams`; ``metrics`` has ``loss``, ``accuracy`` (on the augmented
      training batches) and ``learning_rate``, each ``Float[Array, "epochs"]``.
      Jit it, or ``jax.vmap(train, (0, None, None))`` over a stack of keys.
    """

    def train(key, data, hparams):
        return make_trainer(cfg, _check_data(data)).train(key, data, hparams)

    return train


def view_data(arrays: dict, view: str) -> dict:
    """``{"image", "label"}`` of one robot's view from a ``load_arrays`` dict."""
    if view not in VIEWS:
        raise ValueError(f"view must be one of {VIEWS}, got {view!r}")
    if view not in arrays:
        raise ValueError(f"the data has no {view!r} images (keys: {sorted(arrays)})")
    image = np.asarray(arrays[view])
    if image.dtype != np.uint8 or image.ndim != 4 or image.shape[-1] != 3:
        raise ValueError(f"{view} images must be uint8 [N, H, W, 3], got {image.dtype} {image.shape}")
    label = labels.check_labels(arrays["label"], where=f"{view} labels")
    return {"image": image, "label": label}


def write_json(path: str, payload) -> None:
    """Writes JSON atomically (temporary file in the same folder, then ``os.replace``)."""
    io.write_json(path, payload)


def read_run(run_dir: str) -> dict:
    """The ``run.json`` a :func:`fit` call wrote (model and training config).

    Raises:
      FileNotFoundError: no ``run.json``. ValueError: not JSON, not an object, or no
        ``model`` object, naming the file and field.
    """
    path = os.path.join(run_dir, RUN_FILE)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path} not found: is {run_dir!r} a `jaxtrail train` output folder?")
    run = io.read_json(path, "classifier run")
    if not isinstance(run, dict):
        raise ValueError(f"{path}: expected a JSON object, got {type(run).__name__}")
    if not isinstance(run.get("model"), dict):
        raise ValueError(f"{path}: 'model' must be the model's config (an object), got {run.get('model')!r}")
    return run


def load_params(run_dir: str):
    """``(Model, params)`` of a finished run folder.

    Raises:
      FileNotFoundError: no ``run.json`` or parameters. ValueError: a bad ``run.json``
        (naming the field), parameters that do not fit its model, or a parameter holding
        NaN or inf (a corrupted or diverged run), naming the file and the parameter.
    """
    run = read_run(run_dir)
    path = os.path.join(run_dir, RUN_FILE)
    try:
        model = models.from_config(models.ModelConfig.from_dict(run["model"]))
    except (TypeError, ValueError, KeyError) as err:
        raise ValueError(f"{path}: 'model' is no model config this package builds: {err}") from err
    template = jax.eval_shape(model.init, jax.random.key(0))
    template = jax.tree_util.tree_map(lambda s: np.zeros(s.shape, s.dtype), template)
    params_path = os.path.join(run_dir, PARAMS_DIR)
    params = checkpoint.load_pytree(params_path, template)
    for leaf_path, leaf in jax.tree_util.tree_leaves_with_path(params):
        if not np.all(np.isfinite(np.asarray(leaf))):
            raise ValueError(f"{params_path}: parameter {jax.tree_util.keystr(leaf_path)} holds NaN or inf "
                             "(a corrupted or diverged run: train it again)")
    return model, params


def fit(cfg: TrainConfig, data: dict, out_dir: str, *, seed: int = 0, hparams: HParams | None = None,
        view: str = "", max_epochs_this_call: int | None = None, progress: bool = True, log=None):
    """Trains with per-epoch orbax checkpoints, resuming from the latest one.

    Writes into ``out_dir``: ``run.json`` (model and training config, seed, view),
    ``checkpoints/<epoch>``, ``metrics.json`` (one entry per epoch), and when all
    epochs are done ``params/`` (the final parameters).

    Args:
      cfg: static configuration.
      data: ``{"image": uint8 [N,H,W,3], "label": int [N]}`` (see :func:`view_data`).
      out_dir: the run folder (created; an existing run must have the same config).
      seed: root seed of the run.
      hparams: defaults to :func:`default_hparams`.
      view: recorded in ``run.json`` ("ground" or "aerial").
      max_epochs_this_call: stop after this many new epochs (a planned interruption).
      progress: show a tqdm bar per epoch.
      log: ``str -> None`` for "resumed from epoch k" (default: this module's logger).

    Returns:
      ``(params, metrics)`` where ``metrics`` is the list of per-epoch dicts.
    """
    hparams = default_hparams() if hparams is None else hparams
    num_examples = _check_data(data)
    trainer = make_trainer(cfg, num_examples)
    run = {
        "view": view,
        "seed": int(seed),
        "model": cfg.model.to_dict(),
        "train": cfg.to_dict(),
        "hparams": {k: float(v) for k, v in hparams._asdict().items()},
        "num_examples": num_examples,
        "steps_per_epoch": trainer.steps_per_epoch,
    }
    os.makedirs(out_dir, exist_ok=True)
    run_path = os.path.join(out_dir, RUN_FILE)
    if os.path.exists(run_path):
        previous = read_run(out_dir)
        if previous != run:
            changed = sorted(k for k in run if previous.get(k) != run[k])
            raise ValueError(f"{out_dir} holds a run with a different setup ({', '.join(changed)}); use a new --out")
    else:
        write_json(run_path, run)

    device_data = {"image": jnp.asarray(data["image"]), "label": jnp.asarray(data["label"], jnp.int32)}
    init, run_chunk = _jitted(cfg, num_examples)
    state = init(jax.random.key(seed), hparams)
    metrics: list[dict] = []
    done = 0
    with checkpoint.CheckpointDir(os.path.join(out_dir, CHECKPOINT_DIR)) as ckpt:
        latest = ckpt.latest_step()
        if latest is not None:
            state = ckpt.restore(latest, jax.device_get(state))
            done = latest
            (log or _log.info)(f"[train_{view or 'run'}] resumed from epoch {done} of {cfg.epochs} ({out_dir})")
            metrics_path = os.path.join(out_dir, METRICS_FILE)
            if os.path.exists(metrics_path):
                with open(metrics_path) as handle:
                    metrics = json.load(handle)["epochs"][:done]
        chunks = trainer.steps_per_epoch // trainer.chunk_steps
        images_per_chunk = trainer.chunk_steps * cfg.batch_size
        stop = cfg.epochs if max_epochs_this_call is None else min(cfg.epochs, done + max_epochs_this_call)
        for epoch in range(done, stop):
            bar = _progress(chunks, f"{view or 'train'} epoch {epoch + 1}/{cfg.epochs}", progress)
            losses, corrects, seconds = [], [], 0.0
            for _ in range(chunks):
                start = time.perf_counter()
                state, chunk_metrics = run_chunk(state, device_data, hparams)
                chunk_metrics = jax.device_get(chunk_metrics)
                seconds += time.perf_counter() - start
                losses.append(chunk_metrics["loss"])
                corrects.append(chunk_metrics["correct"])
                done_images = len(losses) * images_per_chunk
                bar.set_postfix(loss=f"{np.mean(np.concatenate(losses)):.3f}",
                                acc=f"{np.sum(np.concatenate(corrects)) / done_images:.3f}",
                                img_s=f"{done_images / seconds:.0f}")
                bar.update(1)
            bar.close()
            entry = {
                "epoch": epoch + 1,
                "loss": float(np.mean(np.concatenate(losses))),
                "accuracy": float(np.sum(np.concatenate(corrects)) / (chunks * images_per_chunk)),
                "learning_rate": float(learning_rate(epoch, hparams)),
                "seconds": seconds,
                "images_per_second": chunks * images_per_chunk / seconds,
            }
            metrics.append(entry)
            ckpt.save(epoch + 1, jax.device_get(state))
            write_json(os.path.join(out_dir, METRICS_FILE), {"epochs": metrics})
        finished = stop == cfg.epochs
    if finished:
        checkpoint.save_pytree(os.path.join(out_dir, PARAMS_DIR), jax.device_get(state.params))
    return state.params, metrics


class _NoBar:
    def set_postfix(self, **_):
        pass

    def update(self, _):
        pass

    def close(self):
        pass


def _progress(total: int, desc: str, enabled: bool):
    if not enabled:
        return _NoBar()
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="chunk", leave=True)
