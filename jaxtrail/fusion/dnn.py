"""Four-layer DNN fusion head (SF-Cooper section 4.2, eqs. 1-2; docs/METHOD.md, the fusion heads).

Layers: the input layer (one vector per view); a transformation layer of 256
sigmoid units per view, ``Z_v = sigmoid(W_v x_v + b_v)``; a fusion layer of 256
units, ``Z_F = sigmoid(sum_v W_F,v Z_v + b_F)`` (eq. 1 with views l = ground,
h = aerial; any number of views); an output layer of 3 logits.

Loss: eq. 2 with its sum over samples replaced by a mean: mean cross-entropy +
``lambda/2 * sum`` of the squared Frobenius norms of every weight matrix (biases
not penalised), ``lambda = 3e-5`` (against eq. 2's sum the effective lambda is
``lambda * n``). Training: SGD with learning rate 0.7 on shuffled mini-batches,
at most 300 epochs, stopping when the training error "stops to decrease (with
difference less than 1e-5) in the last ten epochs" (SF-Cooper section 5.2).

Choices the papers leave open (documented here, used everywhere):

* "Training error" is the training objective (the loss above on the whole
  training set), recorded before training (epoch 0) and after every epoch:
  ``E_0, E_1, ...``. After epoch ``e >= window`` training stops when the last
  ``window + 1`` values ``E_{e - window} .. E_e`` lie within ``tol`` of each other
  (max - min < tol). Comparing only the two ends would stop by chance on a
  fluctuating plateau, where two noisy SGD losses ten epochs apart happen to meet.
  The classification error rate is not used: it moves in steps of 1/n and would
  stop on a plateau.
* The epoch cap is part of the papers' rule ("at most 300 epochs"), and with SGD at
  their step of 0.7 it is what ends training: the epoch errors jitter by about 1e-2
  for good (the step never shrinks), far above ``tol``. Measured on the quick profile's
  fusion split (``experiments/dnn_stopping.py --run runs/quick --epochs 3000``,
  2026-12-22; docs/METHOD.md): the rule above fired in none of five seeds within 3,000
  epochs on the decision inputs and in one (at epoch 2,873) on the feature inputs,
  while the test accuracy was as flat from epoch 50 to 300 as across seeds. Rules that
  do fire within 300 epochs there (one-sided: the mean error of the last ten epochs not
  ``tol`` below the ten before) fire on the jitter, and stopped the papers' DNN on a
  small nonlinear problem (tests/test_fusion_dnn.py) before it had learned it (a chance
  plateau at the start; a spike of the error). So :func:`convergence` counts a fit that
  the cap ended as converged when its training error had settled:
  ``|mean(E_{e-w+1}..E_e) - mean(E_{e-2w+1}..E_{e-w})| < TAIL_FRACTION * (E_0 - mean(E_{e-w+1}..E_e))``
  (``w = window``): the last ten epochs moved the mean error by less than 1% of its
  fall since training began. On the quick inputs that share is 0.04% to 0.43% at
  epoch 300 and 2% to 84% at epochs 20 to 30; a cap below ``2 * window``, an error
  that did not fall, a NaN or a last block on a spike of the error is not converged.
* The transformation layer uses the sigmoid too (the papers name only the
  fusion layer's nonlinearity).
* Each input feature is standardised with the training mean and standard
  deviation (stored in the params), so the sigmoid units start unsaturated on
  raw FC7 activations; ``DNNConfig(standardize=False)`` turns it off.
* Glorot-uniform initial weights from the key, zero biases; mini-batches of 128,
  a new permutation per epoch (the samples sorted by fresh random 32-bit keys drawn
  from the epoch's key, ties by index); the ``n mod 128`` samples left over change
  from epoch to epoch (fixed shapes, no padding).
* Per-sample weights (``weights``): the cross-entropy of the objective and of each
  mini-batch is the weighted mean ``sum w_i CE_i / sum w_i``, the standardisation uses
  weighted moments, and samples of weight 0 are sorted after every other sample, so that
  the mini-batches are drawn from the samples that count (``n_w // 128`` of them per
  epoch, ``n_w`` samples of positive weight; one batch of all of them when fewer). The
  ``r``-th sample that counts, in index order, gets the epoch's ``r``-th random key, and
  the first ``r`` keys do not depend on how many are drawn (JAX's default
  ``jax_threefry_partitionable``): a fit with zero-weight rows anywhere draws the same
  batches as the fit of the other rows alone with unit weights, so it is that fit to
  float rounding (which the papers' 0.7 step over 300 epochs can amplify, like a seed).

The epoch loop is a ``lax.while_loop`` so that ``fit`` vmaps over keys and over
the hyperparameters (``learning_rate``, ``l2``, ``tol``); a vmapped member that
has stopped is frozen while the others train.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from jaxtrail import specs
from jaxtrail.fusion._common import check_inputs, check_views, check_weights, first_argmax, one_hot, weighted_mean
from jaxtrail.fusion.head import Convergence, Head, make_head
from jaxtrail.labels import NUM_CLASSES


@dataclasses.dataclass(frozen=True)
class DNNConfig:
    """Static choices (shapes and loop lengths), hashable for ``jit``'s static args.

    Attributes:
      transform_units: units of each view's transformation layer (256).
      fusion_units: units of the fusion layer (256).
      max_epochs: epochs allowed (300).
      window: epochs over which the change of the training error is measured (10).
      batch_size: SGD mini-batch size; clipped to n.
      standardize: standardise every input feature with the training statistics.
    """

    transform_units: int = specs.DNN_STATIC_DEFAULTS["transform_units"]
    fusion_units: int = specs.DNN_STATIC_DEFAULTS["fusion_units"]
    max_epochs: int = specs.DNN_STATIC_DEFAULTS["max_epochs"]
    window: int = specs.DNN_STATIC_DEFAULTS["window"]
    batch_size: int = specs.DNN_STATIC_DEFAULTS["batch_size"]
    standardize: bool = specs.DNN_STATIC_DEFAULTS["standardize"]

    def __post_init__(self):
        for name in ("transform_units", "fusion_units", "max_epochs", "window", "batch_size"):
            value = getattr(self, name)
            if not isinstance(value, int) or value <= 0:
                raise ValueError(f"DNNConfig.{name}: expected a positive int, got {value!r}")


class DNNHParams(NamedTuple):
    """Swept hyperparameters; every field is an array leaf (vmappable).

    Attributes:
      learning_rate: SGD step size (0.7).
      l2: ``lambda`` of the weight penalty (3e-5).
      tol: early-stop threshold on the change of the training error (1e-5).
    """

    learning_rate: jax.Array
    l2: jax.Array
    tol: jax.Array


class DNNParams(NamedTuple):
    """Parameters; per-view entries are tuples in view order.

    Attributes:
      input_mean: per view ``Float[Array, "d_v"]`` standardisation offsets.
      input_scale: per view ``Float[Array, "d_v"]`` standardisation divisors.
      transform_w: per view ``Float[Array, "d_v T"]``.
      transform_b: per view ``Float[Array, "T"]``.
      fusion_w: per view ``Float[Array, "T F"]`` (eq. 1's ``W_E^l``, ``W_E^h``).
      fusion_b: ``Float[Array, "F"]``.
      output_w: ``Float[Array, "F 3"]``.
      output_b: ``Float[Array, "3"]``.
    """

    input_mean: tuple
    input_scale: tuple
    transform_w: tuple
    transform_b: tuple
    fusion_w: tuple
    fusion_b: jax.Array
    output_w: jax.Array
    output_b: jax.Array


class DNNInfo(NamedTuple):
    """Attributes:
    epochs: ``Int[Array, ""]`` epochs trained.
    loss_history: ``Float[Array, "max_epochs+1"]`` ``E_0..E_epochs``, NaN after.
    stopped_early: ``Bool[Array, ""]`` the change rule fired (not the epoch cap).
    """

    epochs: jax.Array
    loss_history: jax.Array
    stopped_early: jax.Array


#: A fit the epoch cap ended counts as converged when its last ``window`` epochs moved the
#: mean training error by less than this share of its fall since epoch 0 (module docstring).
TAIL_FRACTION = 0.01

#: :class:`DNNHParams`' defaults as plain numbers (SF-Cooper's: docs/METHOD.md, the fusion heads;
#: their one home: :data:`jaxtrail.specs.DNN_DEFAULTS`).
DEFAULTS = specs.DNN_DEFAULTS


def default_hparams() -> DNNHParams:
    """SF-Cooper's learning rate 0.7, lambda = 3e-5, change tolerance 1e-5 (:data:`DEFAULTS`)."""
    return _as_arrays(DNNHParams(**DEFAULTS))


def _as_arrays(hp: DNNHParams) -> DNNHParams:
    return DNNHParams(*(jnp.asarray(v, jnp.float32) for v in hp))


def init(key, input_dims, hparams: DNNHParams | None = None, *, config: DNNConfig = DNNConfig()):
    """Random initial parameters (Glorot uniform weights, zero biases, identity scaling).

    Args:
      key: PRNG key.
      input_dims: per-view widths ``(d_ground, d_aerial, ...)``.
      hparams: unused (kept for the heads' common signature).
      config: layer sizes.

    Returns:
      :class:`DNNParams`.
    """
    del hparams
    dims = tuple(int(d) for d in input_dims)
    if not dims or min(dims) <= 0:
        raise ValueError(f"input_dims: expected positive per-view widths, got {input_dims!r}")
    glorot = jax.nn.initializers.glorot_uniform()
    keys = jax.random.split(key, 2 * len(dims) + 1)
    t_units, f_units = config.transform_units, config.fusion_units
    return DNNParams(
        input_mean=tuple(jnp.zeros((d,), jnp.float32) for d in dims),
        input_scale=tuple(jnp.ones((d,), jnp.float32) for d in dims),
        transform_w=tuple(glorot(keys[v], (d, t_units), jnp.float32) for v, d in enumerate(dims)),
        transform_b=tuple(jnp.zeros((t_units,), jnp.float32) for _ in dims),
        fusion_w=tuple(glorot(keys[len(dims) + v], (t_units, f_units), jnp.float32) for v in range(len(dims))),
        fusion_b=jnp.zeros((f_units,), jnp.float32),
        output_w=glorot(keys[-1], (f_units, NUM_CLASSES), jnp.float32),
        output_b=jnp.zeros((NUM_CLASSES,), jnp.float32),
    )


def _logits(params: DNNParams, views) -> jax.Array:
    fused = params.fusion_b[None, :]
    for v, x in enumerate(views):
        x = (x - params.input_mean[v][None, :]) / params.input_scale[v][None, :]
        # Transformation layer of view v.
        z_v = jax.nn.sigmoid(x @ params.transform_w[v] + params.transform_b[v][None, :])
        fused = fused + z_v @ params.fusion_w[v]
    # Fusion layer, eq. 1: Z_F = sigmoid(W_l Z_l + W_h Z_h + b).
    z_f = jax.nn.sigmoid(fused)
    return z_f @ params.output_w + params.output_b[None, :]


def penalty(params: DNNParams, l2) -> jax.Array:
    """``l2/2 * sum`` of the squared Frobenius norms of every weight matrix (eq. 2)."""
    matrices = list(params.transform_w) + list(params.fusion_w) + [params.output_w]
    return 0.5 * l2 * sum(jnp.sum(jnp.square(w)) for w in matrices)


def _objective(params: DNNParams, views, targets, l2, share=None) -> jax.Array:
    cross_entropy = optax.softmax_cross_entropy(_logits(params, views), targets)
    data = jnp.mean(cross_entropy) if share is None else jnp.sum(share * cross_entropy)
    return data + penalty(params, l2)


def stopped_decreasing(recent_errors, tol) -> jax.Array:
    """The early-stop rule: the training errors of the last ``window`` epochs lie within ``tol``.

    Args:
      recent_errors: ``Float[Array, "window+1"]`` ``E_{e - window} .. E_e``.
      tol: the tolerance (the papers' 1e-5).

    Returns:
      ``Bool[Array, ""]``: ``max - min < tol``. Two equal ends of a window that moved
      in between do not stop training.
    """
    return jnp.max(recent_errors) - jnp.min(recent_errors) < tol


def loss(params: DNNParams, inputs, labels, l2) -> jax.Array:
    """The training objective: eq. 2 with a mean over samples, cross-entropy + :func:`penalty`.

    Args:
      params: the network.
      inputs: tuple of per-view ``Float[Array, "n d_v"]``.
      labels: ``Int[Array, "n"]``.
      l2: ``lambda``.

    Returns:
      ``Float[Array, ""]``.
    """
    views, labels = check_inputs(inputs, labels)
    views = tuple(jnp.asarray(v, jnp.float32) for v in views)
    return _objective(params, views, one_hot(jnp.asarray(labels)), l2)


class _TrainState(NamedTuple):
    params: DNNParams
    epoch: jax.Array
    history: jax.Array
    stopped: jax.Array


def fit_with_info(key, inputs, labels, hparams: DNNHParams | None = None, *, weights=None,
                  config: DNNConfig = DNNConfig()):
    """Trains the network; see :func:`fit`. Also returns :class:`DNNInfo`."""
    views, labels = check_inputs(inputs, labels)
    views = tuple(jnp.asarray(v, jnp.float32) for v in views)
    weights = check_weights(weights, views[0].shape[0])
    hp = _as_arrays(default_hparams() if hparams is None else hparams)
    targets = one_hot(jnp.asarray(labels))
    init_key, shuffle_key = jax.random.split(key)
    params = init(init_key, tuple(v.shape[1] for v in views), config=config)
    if config.standardize:
        means = tuple(weighted_mean(v, weights) for v in views)
        if weights is None:
            spreads = tuple(jnp.std(v, axis=0) for v in views)
        else:
            spreads = tuple(jnp.sqrt(weighted_mean(jnp.square(v - m[None, :]), weights)) for v, m in zip(views, means))
        # The floor keeps constant features (std 0) finite: they become 0.
        params = params._replace(input_mean=means, input_scale=tuple(jnp.maximum(s, 1e-6) for s in spreads))
    # Under vmap (seeds, grids) the members train one after another in one compiled call:
    # the fit is matmul-bound, so batching members gains no arithmetic, and a batched
    # epoch loop ran every member until the slowest stopped (docs/PERF.md, the DNN).
    train = jax.custom_batching.sequential_vmap(functools.partial(_train, config=config))
    final_params, epochs, history, stopped = train(jax.random.key_data(shuffle_key), params, views, targets, weights,
                                                   hp)
    info = DNNInfo(epochs=epochs, loss_history=history, stopped_early=stopped)
    return final_params, info


def _train(shuffle_key_data, params: DNNParams, views, targets, weights, hp: DNNHParams, *, config: DNNConfig):
    """The SGD epochs with the early stop; ``(params, epochs, loss history, stopped early)``."""
    shuffle_key = jax.random.wrap_key_data(shuffle_key_data)
    n = views[0].shape[0]
    batch = min(config.batch_size, n)
    steps_per_epoch = n // batch  # static: the most batches an epoch can hold
    grad_fn = jax.grad(_objective)
    if weights is None:
        counts, share = None, None
    else:
        counts = weights > 0
        share = weights / jnp.sum(weights)
        # The batches of the samples that count; at least one (of every one of them).
        steps = jnp.maximum(jnp.sum(counts, dtype=jnp.int32) // batch, 1)

    def sgd_update(p, batch_index):
        batch_views = tuple(v[batch_index] for v in views)
        batch_share = None if weights is None else weights[batch_index] / jnp.sum(weights[batch_index])
        g = grad_fn(p, batch_views, targets[batch_index], hp.l2, batch_share)
        updated = jax.tree.map(lambda w, dw: w - hp.learning_rate * dw, p, g)
        # The standardisation statistics are data, not trained weights.
        return updated._replace(input_mean=p.input_mean, input_scale=p.input_scale)

    def sgd_step(p, step_and_batch):
        k, batch_index = step_and_batch
        if weights is None:
            return sgd_update(p, batch_index), None
        return jax.lax.cond(k < steps, sgd_update, lambda p, _: p, p, batch_index), None

    def shuffled(epoch):
        """This epoch's order: by fresh random keys, ties by index, samples of weight 0 last."""
        bits = jax.random.bits(jax.random.fold_in(shuffle_key, epoch), (n,), jnp.uint32)
        if counts is None:
            last = jnp.zeros((n,), jnp.uint32)
        else:  # the r-th sample that counts (in index order) gets the r-th key, wherever it sits
            bits = bits[jnp.maximum(jnp.cumsum(counts, dtype=jnp.int32) - 1, 0)]
            last = (~counts).astype(jnp.uint32)
        return jax.lax.sort((last, bits, jnp.arange(n, dtype=jnp.int32)), num_keys=2)[2]

    def train_epoch(state: _TrainState) -> _TrainState:
        order = shuffled(state.epoch)
        batches = order[: steps_per_epoch * batch].reshape(steps_per_epoch, batch)
        p, _ = jax.lax.scan(sgd_step, state.params, (jnp.arange(steps_per_epoch), batches))
        epoch = state.epoch + 1
        error = _objective(p, views, targets, hp.l2, share)
        history = state.history.at[epoch].set(error)
        # SF-Cooper 5.2: stop when the training error stayed within tol over the last `window` epochs.
        recent = jax.lax.dynamic_slice(history, (jnp.maximum(epoch - config.window, 0),), (span,))
        stopped = (epoch >= config.window) & stopped_decreasing(recent, hp.tol)
        return _TrainState(p, epoch, history, stopped)

    def keep_going(state: _TrainState):
        return (~state.stopped) & (state.epoch < config.max_epochs)

    span = min(config.window, config.max_epochs) + 1  # static: E_{e - window} .. E_e
    history = jnp.full((config.max_epochs + 1,), jnp.nan, jnp.float32)
    history = history.at[0].set(_objective(params, views, targets, hp.l2, share))
    start = _TrainState(params, jnp.zeros((), jnp.int32), history, jnp.zeros((), bool))
    final = jax.lax.while_loop(keep_going, train_epoch, start)
    return final.params, final.epoch, final.history, final.stopped


def fit(key, inputs, labels, hparams: DNNHParams | None = None, *, weights=None,
        config: DNNConfig = DNNConfig()) -> DNNParams:
    """Trains the four-layer DNN by SGD with the early-stop rule in ``lax.while_loop``.

    Pure and jittable (``config`` static); vmaps over ``key`` and ``hparams`` leaves.

    Args:
      key: PRNG key (initial weights and the per-epoch shuffles).
      inputs: tuple of per-view ``Float[Array, "n d_v"]`` (any number of views).
      labels: ``Int[Array, "n"]`` class ids 0..2.
      hparams: :class:`DNNHParams`; :func:`default_hparams` when ``None``.
      weights: ``Float[Array, "n"]`` per-sample weights >= 0 (``None``: all alike; see the
        module docstring: weighted means, zero-weight samples never drawn).
      config: :class:`DNNConfig` (sizes, epochs, batch size).

    Returns:
      :class:`DNNParams`.

    Raises:
      ValueError: bad views or labels.
    """
    return fit_with_info(key, inputs, labels, hparams, weights=weights, config=config)[0]


def predict(params: DNNParams, inputs) -> jax.Array:
    """Class probabilities ``Float[Array, "m 3"]`` for per-view inputs ``[m, d_v]``."""
    views = check_views(inputs)
    if len(views) != len(params.transform_w):
        raise ValueError(f"inputs: {len(views)} views, the network was fitted on {len(params.transform_w)}")
    for v, (x, w) in enumerate(zip(views, params.transform_w)):
        if x.shape[1] != w.shape[-2]:
            raise ValueError(f"inputs[{v}]: width {x.shape[1]} differs from the fitted {w.shape[-2]}")
    views = tuple(jnp.asarray(v, jnp.float32) for v in views)
    return jax.nn.softmax(_logits(params, views), axis=-1)


def predict_labels(params: DNNParams, inputs) -> jax.Array:
    """``Int[Array, "m"]`` class ids: the first argmax of :func:`predict`."""
    return first_argmax(predict(params, inputs))


def convergence(info: DNNInfo, hparams: DNNHParams | None = None, *, config: DNNConfig = DNNConfig()) -> Convergence:
    """Epochs, the spread of the training error over the last ``window`` epochs (the early
    stop's measure), and whether the fit converged: the early stop fired, or the epoch cap
    (the papers' "at most 300 epochs") ended it with the training error settled, the mean
    of its last ``window`` epochs within ``TAIL_FRACTION`` of its fall since epoch 0 of the
    mean of the ``window`` before (:func:`settled`; module docstring)."""
    window = min(config.window, config.max_epochs)
    span = window + 1
    start = jnp.maximum(info.epochs - window, 0)
    recent = jax.lax.dynamic_slice(info.loss_history, (start,), (span,))
    recent = jnp.where(jnp.arange(span) + start <= info.epochs, recent, recent[0])
    return Convergence(steps=info.epochs, residual=jnp.max(recent) - jnp.min(recent),
                       converged=info.stopped_early | settled(info, config=config))


def settled(info: DNNInfo, *, config: DNNConfig = DNNConfig()) -> jax.Array:
    """Whether a fit's training error had settled at its last epoch ``e``: with ``w = window``,
    ``e >= 2 w`` and ``|mean(E_{e-2w+1}..E_{e-w}) - mean(E_{e-w+1}..E_e)| < TAIL_FRACTION *
    (E_0 - mean(E_{e-w+1}..E_e))``, the last ``w`` epochs moved the mean error by less than
    1% of its fall since training began. False for a fit shorter than ``2 w`` epochs, an
    error that did not fall, or a NaN. ``Bool[Array, ""]``."""
    w = config.window
    if 2 * w > config.max_epochs:  # static: no fit has two blocks of w epochs
        return jnp.zeros(jnp.shape(info.epochs), bool)
    start = jnp.maximum(info.epochs - 2 * w + 1, 0)
    recent = jax.lax.dynamic_slice(info.loss_history, (start,), (2 * w,))
    before, last = jnp.mean(recent[:w]), jnp.mean(recent[w:])
    fall = info.loss_history[0] - last
    return (info.epochs >= 2 * w) & (fall > 0) & (jnp.abs(before - last) < TAIL_FRACTION * fall)


def head(config: DNNConfig = DNNConfig()) -> Head:
    """The DNN as a :class:`jaxtrail.fusion.head.Head` with its static ``config`` bound:
    one object per config, so that jitted callers taking the head as a static argument
    trace it once."""
    if not isinstance(config, DNNConfig):
        raise ValueError(f"config must be a DNNConfig, got {type(config).__name__}")
    return _head(config)


@functools.lru_cache(maxsize=32)
def _head(config: DNNConfig) -> Head:
    return make_head("dnn", init=functools.partial(init, config=config),
                     fit_with_info=functools.partial(fit_with_info, config=config), predict=predict,
                     default_hparams=default_hparams, convergence=functools.partial(convergence, config=config),
                     uses_key=True, scores_are_probabilities=True, supports_weights=True)


__all__ = [
    "DNNConfig",
    "DNNHParams",
    "DNNInfo",
    "DNNParams",
    "convergence",
    "default_hparams",
    "fit",
    "fit_with_info",
    "head",
    "init",
    "loss",
    "penalty",
    "predict",
    "predict_labels",
    "settled",
    "stopped_decreasing",
    "TAIL_FRACTION",
]
