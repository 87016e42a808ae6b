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
  (``init``, ``run_chunk``); the classifier stage's :func:`jaxtrail.stages.classifier.fit`
  drives them with a tqdm bar, orbax checkpoints after every epoch, resume from the
  latest one and ``metrics.json`` (the run folder: docs/CONTRACTS.md).

``data`` is a dict of arrays: ``image`` ``UInt8[Array, "N H W 3"]`` (one robot's
view) and ``label`` ``Int[Array, "N"]``. Each epoch visits a fresh permutation
of ``floor(N / batch) * batch`` examples (the last partial batch is dropped,
a different one each epoch); all randomness derives from the one run key, so a
seed fixes every number and a resumed run matches an uninterrupted one.
"""

from __future__ import annotations

import functools
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxtrail import augment, labels, models, paper
from jaxtrail.specs import TrainConfig  # a plain dataclass, no JAX (jaxtrail.specs)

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


def check_data(data: dict) -> int:
    """The number of examples of a ``{"image", "label"}`` dict; raises ``ValueError`` naming a bad key."""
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
        check_data(data)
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
        check_data(data)
        state = init(key, hparams)

        def body(state, epoch):
            state, metrics = run_epoch(state, data, hparams)
            return state, epoch_summary(metrics, epoch, hparams, batch_size)

        state, metrics = jax.lax.scan(body, state, jnp.arange(cfg.epochs))
        return state.params, metrics

    return Trainer(init, run_chunk, run_epoch, train, steps_per_epoch, chunk_steps)


@functools.lru_cache(maxsize=16)
def jitted_trainer(cfg: TrainConfig, num_examples: int):
    """Jitted ``init`` and ``run_chunk`` of :func:`make_trainer`, kept (per config and size) so later
    runs skip compilation; the classifier stage's resumable loop calls them."""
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
        return make_trainer(cfg, check_data(data)).train(key, data, hparams)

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
