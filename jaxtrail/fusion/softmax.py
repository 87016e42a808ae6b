"""SOFTMAX fusion head: multinomial logistic regression on the joined views (docs/METHOD.md, the fusion heads).

SF-Cooper section 4.2 (DL-Cooper section IV.C): the per-view vectors are spliced in order and a softmax
classifier is trained on the result. The papers average over runs because the
classifier's random initialisation matters for their (not fully converged)
training; here the initial weights are drawn from ``key`` too, and the objective

    mean_i CE(softmax(x_i W + b), y_i) + l2 / 2 * |W|_F^2      (bias not penalised)

is minimised until the gradient norm falls below ``tol`` or ``max_steps`` iterations.
The objective is strictly convex for ``l2 > 0``, so seeds agree up to ``tol``;
with ``l2 = 0`` on separable data, or a small ``max_steps``, they differ, as in
the papers. It is scikit-learn's multinomial ``LogisticRegression`` with
``C = 1 / (l2 * n)``.

Which solver runs is fixed by the joined input width ``D`` (static), ``solver="auto"``:

* ``D <= NEWTON_MAX_WIDTH`` (64; the decision inputs, D = 6, 21 parameters): Newton's
  method with the exact Hessian, Levenberg-damped (:func:`_newton`). It converges in
  about 5-8 iterations where L-BFGS takes 15-40, and an iteration is a few small dense
  products and one ``3(D+1)``-square Cholesky factorisation with no line-search branch,
  so under ``vmap`` (seeds, grids: :mod:`jaxtrail.sweep`) the members are batched:
  every member does the same work, and one that has stopped is frozen by the
  ``while_loop``. The bias direction along the all-ones class vector, a null direction
  of the softmax, is handled in :func:`_newton`.
* wider inputs (the feature inputs, D in the hundreds to 8192): full-batch L-BFGS
  (optax, zoom line search) inside ``lax.while_loop``. It needs O(n D) per iteration
  and memory, where Newton's Hessian needs O(n D^2) (the inputs' distinct outer
  products, ``n (D+1)(D+2)/2`` floats) plus a cubic factorisation. Its line search's
  branches made a batched L-BFGS slower than a loop, so under ``vmap`` its members
  run one after another in the compiled call (``jax.custom_batching.sequential_vmap``).

The crossover was measured (``experiments/bench_sweep.py --softmax-crossover``,
docs/PERF.md, the SOFTMAX solver): on a 2-core CPU Newton was faster up to D = 64 for
one fit and for 16 vmapped seeds, and one fit 5-13x slower from D = 96.
``solver="newton"`` or ``"lbfgs"`` forces one. Both minimise the same objective to the
same optimum; their results differ only within the stopping tolerance (Newton ends far
below it: its last iterations converge quadratically).

The papers give no value for the penalty; ``l2 = 1e-4`` is our choice.
"""

from __future__ import annotations

import functools

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxtrail import specs
from jaxtrail.fusion._common import check_inputs, check_views, check_weights, first_argmax, join_views, one_hot
from jaxtrail.fusion.head import Convergence, Head, make_head
from jaxtrail.labels import NUM_CLASSES


class SoftmaxHParams(NamedTuple):
    """Hyperparameters; every field is an array leaf, so a grid can be vmapped.

    Attributes:
      l2: weight penalty ``lambda`` of ``lambda/2 |W|_F^2`` (our choice: 1e-4).
      max_steps: solver iterations allowed (Newton or L-BFGS, see the module docstring).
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
    """Attributes: ``steps`` solver iterations taken (Newton's, rejected steps included, or L-BFGS'),
    ``loss`` and ``grad_norm`` at the returned parameters, ``converged`` whether the
    stopping rule fired (see :func:`convergence`)."""

    steps: jax.Array
    loss: jax.Array
    grad_norm: jax.Array
    converged: jax.Array


#: ``solver`` values of :func:`fit_with_info` and :func:`head`.
SOLVERS = ("auto", "newton", "lbfgs")

#: ``solver="auto"`` runs Newton up to this joined input width and L-BFGS above it
#: (measured crossover, docs/PERF.md, SOFTMAX).
NEWTON_MAX_WIDTH = 64

#: :class:`SoftmaxHParams`' defaults as plain numbers (ours; the papers give none; their one
#: home: :data:`jaxtrail.specs.SOFTMAX_DEFAULTS`).
DEFAULTS = specs.SOFTMAX_DEFAULTS


def default_hparams() -> SoftmaxHParams:
    """Our defaults (the papers give none): l2 = 1e-4, up to 500 solver iterations (:data:`DEFAULTS`)."""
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


def _objective(params: SoftmaxParams, x, targets, l2, share=None):
    cross_entropy = optax.softmax_cross_entropy(_logits(params, x), targets)
    data = jnp.mean(cross_entropy) if share is None else jnp.sum(share * cross_entropy)
    return data + 0.5 * l2 * jnp.sum(jnp.square(params.weights))


def fit_with_info(key, inputs, labels, hparams: SoftmaxHParams | None = None, *, weights=None,
                  solver: str = "auto"):
    """Fits the classifier; see :func:`fit`. Also returns ``SoftmaxInfo``.

    ``solver`` (static): ``"auto"`` (Newton for a joined width of at most
    :data:`NEWTON_MAX_WIDTH`, else L-BFGS), ``"newton"`` or ``"lbfgs"``.
    """
    views, labels = check_inputs(inputs, labels)
    hp = _as_arrays(default_hparams() if hparams is None else hparams)
    x = join_views(views)
    weights = check_weights(weights, x.shape[0])
    # Each sample's share of the data term (w_i / sum w); None: the plain mean (its own bits).
    share = None if weights is None else weights / jnp.sum(weights)
    targets = one_hot(jnp.asarray(labels))
    params = init(key, tuple(v.shape[1] for v in views), hp)
    if _solver(solver, x.shape[1]) == "newton":
        # Plain code under vmap: every member runs the same small dense ops, and the
        # while_loop's batching rule freezes a member once it has stopped.
        params, steps, final_loss, grad_norm = _newton(params, x, targets, hp, share)
        return params, SoftmaxInfo(steps=steps, loss=final_loss, grad_norm=grad_norm,
                                   converged=grad_norm < hp.tol)
    # Under vmap (seeds, grids) the members are solved one after another in one compiled
    # call: a batched L-BFGS runs its line search's branches for every member at every
    # step and was several times slower than a loop (docs/PERF.md, SOFTMAX).
    params, steps = jax.custom_batching.sequential_vmap(_minimize)(params, x, targets, hp, share)
    final_loss, final_grad = jax.value_and_grad(_objective)(params, x, targets, hp.l2, share)
    grad_norm = optax.tree.norm(final_grad)
    # The loop stops once the gradient norm at an iterate is below tol; the norm reported
    # is the one after that iterate's last update, which may be slightly above.
    return params, SoftmaxInfo(steps=steps, loss=final_loss, grad_norm=grad_norm,
                               converged=(steps < hp.max_steps) | (grad_norm < hp.tol))


def _solver(solver: str, width: int) -> str:
    if solver not in SOLVERS:
        raise ValueError(f"solver: expected one of {SOLVERS}, got {solver!r}")
    if solver == "auto":
        return "newton" if width <= NEWTON_MAX_WIDTH else "lbfgs"
    return solver


def _newton(params: SoftmaxParams, x, targets, hp: SoftmaxHParams, share=None):
    """Levenberg-damped Newton with the exact Hessian from ``params``, until the gradient
    norm is below ``tol``, ``max_steps`` iterations, or the damping runs away (stalled).

    Class-major layout: ``theta = [W; b]^T``, ``[3, D+1]``, on the inputs ``[x, 1]``. At
    ``theta``: the gradient ``(P - Y)^T [x, 1] / n + l2 [W; 0]^T`` and the exact Hessian
    ``(1/n) sum_i (diag p_i - p_i p_i^T) kron [x_i, 1][x_i, 1]^T + l2 (I_3 kron I_D on W)``,
    its distinct entries from one product of the six distinct curvature weights ``[6, n]``
    with the precomputed distinct entries of the inputs' outer products, ``[n, (D+1)(D+2)/2]``.

    Positive definite: the unpenalised bias along the all-ones class vector ``u`` is a
    null direction of the softmax (``H u = 0``) and the gradient is orthogonal to it, so
    ``u u^T`` is added: ``u`` is then an eigenvector (eigenvalue 1), every other direction
    and so the step are unchanged, and the bias sum stays at its start (0). Any other
    direction has positive curvature: one that moves ``W`` at least ``l2 |dW|^2``, one
    that moves only the bias, not along ``u``, changes the probabilities. A
    Levenberg term ``lam * mean(diag H)`` (``lam >= 1e-6``) keeps the Cholesky factor
    finite where ``l2 = 0`` leaves ``H`` singular (the decision inputs' probability
    columns sum to 1, like the bias column); with ``l2 > 0`` the floor moves the step by
    at most about ``1e-6 mean(diag H) / l2`` relative (a few 1e-4 at the defaults), which
    barely slows the final quadratic convergence.

    An iteration solves ``(H + lam mean(diag H) I) d = -g`` and evaluates the objective
    at ``theta + d`` (which is also the next iteration's gradient and probabilities). It
    is accepted when it meets Armijo (``f(theta + d) <= f + 1e-4 g.d``, with ``1e-6 |f|``
    slack: near the optimum the decrease is at float32's rounding level); then
    ``lam /= 10`` (floor 1e-6), else the iterate is kept and ``lam *= 10``; past 1e10
    the member stops (stalled). So every iteration of every member does the same small
    dense work, with no inner loop and no branch, and ``vmap`` batches it; the
    ``while_loop``'s batching rule keeps a member that has stopped exactly as it was.

    With ``share`` (``Float[Array, "n"]``, each sample's ``w_i / sum w``) every mean over
    samples above is the weighted one, ``sum_i share_i (...)``.

    Returns ``(params, steps, loss, grad_norm)`` at the returned params; ``steps`` counts
    the iterations, rejected ones included.
    """
    n, d = x.shape
    width = d + 1
    size = NUM_CLASSES * width
    xt = jnp.concatenate([x, jnp.ones((n, 1), x.dtype)], axis=1)  # [n, D+1]
    xt_t = xt.T
    rows, cols = np.triu_indices(width)  # the outer products' distinct entries, a <= b
    outer = xt[:, rows] * xt[:, cols]  # [n, (D+1)(D+2)/2]
    targets_t = targets.T  # [3, n]
    penalised = jnp.concatenate([jnp.ones((d,), jnp.float32), jnp.zeros((1,), jnp.float32)])[None, :]
    diag_penalty = jnp.broadcast_to(penalised, (NUM_CLASSES, width)).reshape(size)
    bias_ones = jnp.zeros((NUM_CLASSES, width), jnp.float32).at[:, d].set(1.0).reshape(size)
    null = jnp.outer(bias_ones, bias_ones) / NUM_CLASSES
    pairs = [(c, e) for c in range(NUM_CLASSES) for e in range(c, NUM_CLASSES)]
    # Where H[(c, a), (e, b)] sits in the [6, (D+1)(D+2)/2] product (static indices).
    triangle = np.zeros((width, width), np.int32)
    triangle[rows, cols] = triangle[cols, rows] = np.arange(rows.size)
    pair = np.asarray([[pairs.index((min(c, e), max(c, e))) for e in range(NUM_CLASSES)]
                       for c in range(NUM_CLASSES)])
    where = (pair[:, None, :, None] * rows.size + triangle[None, :, None, :]).reshape(size, size)
    hi = jax.lax.Precision.HIGHEST
    l2 = hp.l2

    def sample_mean(values):  # [n] -> [] (weighted with share)
        return jnp.mean(values) if share is None else jnp.sum(share * values)

    def over_samples(rows, columns):  # rows [k, n] @ columns [n, m] / n (weighted with share)
        if share is None:
            return jnp.matmul(rows, columns, precision=hi) / n
        return jnp.matmul(rows * share[None, :], columns, precision=hi)

    def evaluate(theta):
        logits = jnp.matmul(theta, xt_t, precision=hi)  # [3, n]
        top = jnp.max(logits, axis=0)
        exp = jnp.exp(logits - top[None])
        total = jnp.sum(exp, axis=0)
        value = (sample_mean(top + jnp.log(total) - jnp.sum(targets_t * logits, axis=0))
                 + 0.5 * l2 * jnp.sum(penalised * jnp.square(theta)))
        probs = exp / total[None]
        grad = over_samples(probs - targets_t, xt) + l2 * penalised * theta
        return value, grad, probs

    def hessian(probs):
        weights = jnp.stack([(probs[c] if c == e else 0.0) - probs[c] * probs[e] for c, e in pairs])
        distinct = over_samples(weights, outer)  # [6, (D+1)(D+2)/2]
        return distinct.reshape(-1)[where] + jnp.diag(l2 * diag_penalty)

    def body(carry):
        theta, value, grad, probs, lam, step = carry
        h = hessian(probs)
        damped = h + null + (lam * jnp.mean(jnp.diag(h))) * jnp.eye(size)
        factor = jax.scipy.linalg.cho_factor(damped, lower=True)
        direction = -jax.scipy.linalg.cho_solve(factor, grad.reshape(size)).reshape(NUM_CLASSES, width)
        slope = jnp.sum(grad * direction)
        new = theta + direction
        new_value, new_grad, new_probs = evaluate(new)
        accept = (new_value <= value + 1e-4 * slope + 1e-6 * jnp.abs(value)) & jnp.isfinite(new_value)
        accept &= jnp.all(jnp.isfinite(new_grad))
        keep = lambda a, b: jnp.where(accept, a, b)
        lam = keep(jnp.maximum(lam / 10, _LAM_MIN), lam * 10)
        return (keep(new, theta), keep(new_value, value), keep(new_grad, grad), keep(new_probs, probs),
                lam, step + 1)

    def keep_going(carry):
        _, _, grad, _, lam, step = carry
        return (step < hp.max_steps) & (jnp.sqrt(jnp.sum(jnp.square(grad))) >= hp.tol) & (lam <= _LAM_MAX)

    theta = jnp.concatenate([params.weights, params.bias[None, :]], axis=0).T
    value, grad, probs = evaluate(theta)
    start = (theta, value, grad, probs, jnp.asarray(_LAM_MIN, jnp.float32), jnp.zeros((), jnp.int32))
    theta, value, grad, _, _, steps = jax.lax.while_loop(keep_going, body, start)
    params = SoftmaxParams(weights=theta[:, :d].T, bias=theta[:, d])
    return params, steps, value, jnp.sqrt(jnp.sum(jnp.square(grad)))


_LAM_MIN, _LAM_MAX = 1e-6, 1e10


def _minimize(params: SoftmaxParams, x, targets, hp: SoftmaxHParams, share=None):
    """L-BFGS (optax, zoom line search) from ``params`` until the gradient norm is below
    ``tol`` or ``max_steps``; returns ``(params, steps)``."""

    def objective(p):
        return _objective(p, x, targets, hp.l2, share)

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


def fit(key, inputs, labels, hparams: SoftmaxHParams | None = None, *, weights=None,
        solver: str = "auto") -> SoftmaxParams:
    """Fits multinomial logistic regression by Newton or L-BFGS (the module docstring) from a random start.

    Pure and jittable; vmaps over ``key`` (seeds) and over ``hparams`` leaves.

    Args:
      key: PRNG key for the initial weights.
      inputs: tuple of per-view ``Float[Array, "n d_v"]`` (any number of views).
      labels: ``Int[Array, "n"]`` class ids 0..2.
      hparams: :class:`SoftmaxHParams`; :func:`default_hparams` when ``None``.
      weights: ``Float[Array, "n"]`` per-sample weights >= 0 (``None``: all alike): the
        data term is the weighted mean ``sum_i w_i CE_i / sum_i w_i``, so a sample of
        weight 0 takes no part and zero-weight padding leaves the objective unchanged.
      solver: static; ``"auto"`` (Newton for joined widths up to
        :data:`NEWTON_MAX_WIDTH`, else L-BFGS), ``"newton"`` or ``"lbfgs"``.

    Returns:
      :class:`SoftmaxParams`.

    Raises:
      ValueError: bad views, labels or solver.
    """
    return fit_with_info(key, inputs, labels, hparams, weights=weights, solver=solver)[0]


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
    """Solver iterations, the final gradient norm, and whether the stopping rule fired.

    Newton: the gradient norm at the returned parameters is below ``tol`` (the quantity its
    loop stops on; ``max_steps`` or a damping that runs away leaves it False). L-BFGS: the loop
    stopped before ``max_steps`` (it stops once the gradient norm at an iterate is below
    ``tol``; the norm reported is the one after that iterate's last update, which may be
    slightly above) or the final norm is below ``tol``. ``hparams`` is not needed (the
    record is made by the fit); it is accepted for the :class:`Head` interface."""
    del hparams
    return Convergence(steps=info.steps, residual=info.grad_norm, converged=info.converged)


def head(solver: str = "auto") -> Head:
    """SOFTMAX as a :class:`jaxtrail.fusion.head.Head`; its one static option is ``solver``
    (see :func:`fit_with_info`). One object per solver, so that jitted callers taking the
    head as a static argument trace it once."""
    _solver(solver, 0)
    return _head(solver)


@functools.lru_cache(maxsize=32)
def _head(solver: str) -> Head:
    def fit_with_info_(key, inputs, labels, hparams=None, weights=None):
        return fit_with_info(key, inputs, labels, hparams, weights=weights, solver=solver)

    return make_head("softmax", init=init, fit_with_info=fit_with_info_, predict=predict,
                     default_hparams=default_hparams, convergence=convergence, uses_key=True,
                     scores_are_probabilities=True, supports_weights=True)


__all__ = [
    "SoftmaxHParams",
    "SoftmaxInfo",
    "SoftmaxParams",
    "NEWTON_MAX_WIDTH",
    "SOLVERS",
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
