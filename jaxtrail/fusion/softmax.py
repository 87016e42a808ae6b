"""SOFTMAX fusion head: multinomial logistic regression on the joined views (docs/METHOD.md, the fusion heads).

SF-Cooper section 4.2 (DL-Cooper section IV.C): the per-view vectors are spliced in order and a softmax
classifier is trained on the result. The papers average over runs because the
classifier's random initialisation matters for their (not fully converged)
training; here the initial weights are drawn from ``key`` too, and the objective

    mean_i CE(softmax(x_i W + b), y_i) + l2 / 2 * |W|_F^2      (bias not penalised)

is minimised by full-batch L-BFGS (optax, zoom line search) inside
``lax.while_loop`` until the gradient norm falls below ``tol`` or ``max_steps``.
The objective is strictly convex for ``l2 > 0``, so seeds agree up to ``tol``;
with ``l2 = 0`` on separable data, or a small ``max_steps``, they differ, as in
the papers. It is scikit-learn's multinomial ``LogisticRegression`` with
``C = 1 / (l2 * n)``.

The papers give no value for the penalty; ``l2 = 1e-4`` is our choice.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from jaxtrail.fusion._common import check_inputs, check_views, first_argmax, join_views, one_hot
from jaxtrail.fusion.head import Convergence, Head, make_head
from jaxtrail.labels import NUM_CLASSES


class SoftmaxHParams(NamedTuple):
    """Hyperparameters; every field is an array leaf, so a grid can be vmapped.

    Attributes:
      l2: weight penalty ``lambda`` of ``lambda/2 |W|_F^2`` (our choice: 1e-4).
      max_steps: L-BFGS iterations allowed.
      tol: stop when the global gradient norm is below this.
      init_scale: standard deviation of the random initial weights.
    """

    l2: jax.Array
    max_steps: jax.Array
    tol: jax.Array
    init_scale: jax.Array


class SoftmaxParams(NamedTuple):
    """Attributes: ``weights`` ``Float[Array, "D 3"]``, ``bias`` ``Float[Array, "3"]``."""

    weights: jax.Array
    bias: jax.Array


class SoftmaxInfo(NamedTuple):
    """Attributes: ``steps`` L-BFGS iterations taken, ``loss`` and ``grad_norm`` at the end."""

    steps: jax.Array
    loss: jax.Array
    grad_norm: jax.Array


#: :class:`SoftmaxHParams`' defaults as plain numbers (ours; the papers give none).
DEFAULTS = {"l2": 1e-4, "max_steps": 500, "tol": 1e-5, "init_scale": 0.01}


def default_hparams() -> SoftmaxHParams:
    """Our defaults (the papers give none): l2 = 1e-4, up to 500 L-BFGS steps (:data:`DEFAULTS`)."""
    return _as_arrays(SoftmaxHParams(**DEFAULTS))


def _as_arrays(hp: SoftmaxHParams) -> SoftmaxHParams:
    return SoftmaxHParams(
        l2=jnp.asarray(hp.l2, jnp.float32),
        max_steps=jnp.asarray(hp.max_steps, jnp.int32),
        tol=jnp.asarray(hp.tol, jnp.float32),
        init_scale=jnp.asarray(hp.init_scale, jnp.float32),
    )


def init(key, input_dims, hparams: SoftmaxHParams | None = None) -> SoftmaxParams:
    """Random initial weights.

    Args:
      key: PRNG key.
      input_dims: per-view widths ``(d_ground, d_aerial, ...)``.
      hparams: uses ``init_scale``.

    Returns:
      :class:`SoftmaxParams` with ``weights ~ N(0, init_scale^2)``, ``bias = 0``.
    """
    dims = tuple(int(d) for d in input_dims)
    if not dims or min(dims) <= 0:
        raise ValueError(f"input_dims: expected positive per-view widths, got {input_dims!r}")
    hp = _as_arrays(default_hparams() if hparams is None else hparams)
    weights = hp.init_scale * jax.random.normal(key, (sum(dims), NUM_CLASSES), jnp.float32)
    return SoftmaxParams(weights=weights, bias=jnp.zeros((NUM_CLASSES,), jnp.float32))


def _logits(params: SoftmaxParams, x: jax.Array) -> jax.Array:
    return jnp.matmul(x, params.weights, precision=jax.lax.Precision.HIGHEST) + params.bias[None, :]


def loss(params: SoftmaxParams, inputs, labels, l2) -> jax.Array:
    """Mean cross-entropy plus ``l2/2 |W|_F^2`` (the objective :func:`fit` minimises).

    Args:
      params: the classifier.
      inputs: tuple of per-view ``Float[Array, "n d_v"]``.
      labels: ``Int[Array, "n"]``.
      l2: penalty weight, ``Float[Array, ""]``.

    Returns:
      ``Float[Array, ""]``.
    """
    views, labels = check_inputs(inputs, labels)
    return _objective(params, join_views(views), one_hot(jnp.asarray(labels)), l2)


def _objective(params: SoftmaxParams, x, targets, l2):
    cross_entropy = optax.softmax_cross_entropy(_logits(params, x), targets)
    return jnp.mean(cross_entropy) + 0.5 * l2 * jnp.sum(jnp.square(params.weights))


def fit_with_info(key, inputs, labels, hparams: SoftmaxHParams | None = None):
    """Fits the classifier; see :func:`fit`. Also returns ``SoftmaxInfo``."""
    views, labels = check_inputs(inputs, labels)
    hp = _as_arrays(default_hparams() if hparams is None else hparams)
    x = join_views(views)
    targets = one_hot(jnp.asarray(labels))
    params = init(key, tuple(v.shape[1] for v in views), hp)
    # Under vmap (seeds, grids) the members are solved one after another in one compiled
    # call: a batched L-BFGS runs its line search's branches for every member at every
    # step and was several times slower than a loop (docs/PERF.md, SOFTMAX).
    params, steps = jax.custom_batching.sequential_vmap(_minimize)(params, x, targets, hp)
    final_loss, final_grad = jax.value_and_grad(_objective)(params, x, targets, hp.l2)
    return params, SoftmaxInfo(steps=steps, loss=final_loss, grad_norm=optax.tree.norm(final_grad))


def _minimize(params: SoftmaxParams, x, targets, hp: SoftmaxHParams):
    """L-BFGS (optax, zoom line search) from ``params`` until the gradient norm is below
    ``tol`` or ``max_steps``; returns ``(params, steps)``."""

    def objective(p):
        return _objective(p, x, targets, hp.l2)

    solver = optax.lbfgs()
    value_and_grad = optax.value_and_grad_from_state(objective)

    def body(carry):
        p, state, step, _, _ = carry
        value, grad = value_and_grad(p, state=state)
        updates, state = solver.update(grad, state, p, value=value, grad=grad, value_fn=objective)
        p = optax.apply_updates(p, updates)
        return p, state, step + 1, value, optax.tree.norm(grad)

    def keep_going(carry):
        _, _, step, _, grad_norm = carry
        return (step < hp.max_steps) & (grad_norm >= hp.tol)

    start = (params, solver.init(params), jnp.zeros((), jnp.int32),
             jnp.asarray(jnp.inf, jnp.float32), jnp.asarray(jnp.inf, jnp.float32))
    params, _, steps, _, _ = jax.lax.while_loop(keep_going, body, start)
    return params, steps


def fit(key, inputs, labels, hparams: SoftmaxHParams | None = None) -> SoftmaxParams:
    """Fits multinomial logistic regression by L-BFGS from a random start.

    Pure and jittable; vmaps over ``key`` (seeds) and over ``hparams`` leaves.

    Args:
      key: PRNG key for the initial weights.
      inputs: tuple of per-view ``Float[Array, "n d_v"]`` (any number of views).
      labels: ``Int[Array, "n"]`` class ids 0..2.
      hparams: :class:`SoftmaxHParams`; :func:`default_hparams` when ``None``.

    Returns:
      :class:`SoftmaxParams`.

    Raises:
      ValueError: bad views or labels.
    """
    return fit_with_info(key, inputs, labels, hparams)[0]


def predict(params: SoftmaxParams, inputs) -> jax.Array:
    """Class probabilities.

    Args:
      params: from :func:`fit`.
      inputs: tuple of per-view ``Float[Array, "m d_v"]``.

    Returns:
      ``Float[Array, "m 3"]`` softmax probabilities.
    """
    x = join_views(check_views(inputs))
    if x.shape[1] != params.weights.shape[-2]:
        raise ValueError(f"inputs: joined width {x.shape[1]} differs from the fitted {params.weights.shape[-2]}")
    return jax.nn.softmax(_logits(params, x), axis=-1)


def predict_labels(params: SoftmaxParams, inputs) -> jax.Array:
    """``Int[Array, "m"]`` class ids: the first argmax of :func:`predict`."""
    return first_argmax(predict(params, inputs))


def convergence(info: SoftmaxInfo, hparams: SoftmaxHParams | None = None) -> Convergence:
    """L-BFGS iterations, the final gradient norm, and whether the stopping rule fired before
    ``max_steps`` (the loop stops once the gradient norm at an iterate is below ``tol``; the
    norm reported is the one after that iterate's last update, which may be slightly above)."""
    hp = _as_arrays(default_hparams() if hparams is None else hparams)
    return Convergence(steps=info.steps, residual=info.grad_norm,
                       converged=(info.steps < hp.max_steps) | (info.grad_norm < hp.tol))


def head() -> Head:
    """SOFTMAX as a :class:`jaxtrail.fusion.head.Head` (it has no static options)."""
    return make_head("softmax", init=init, fit_with_info=fit_with_info, predict=predict,
                     default_hparams=default_hparams, convergence=convergence, uses_key=True,
                     scores_are_probabilities=True)


__all__ = [
    "SoftmaxHParams",
    "SoftmaxInfo",
    "SoftmaxParams",
    "convergence",
    "default_hparams",
    "fit",
    "fit_with_info",
    "head",
    "init",
    "loss",
    "predict",
    "predict_labels",
]
