"""One-vs-rest RBF SVM fusion head, dual solved by SMO in JAX (docs/METHOD.md, the fusion heads).

SF-Cooper section 4.2 and DL-Cooper sections IV.C and V.C fuse with an SVM: the per-view inputs are
joined in view order, three binary problems "class c against the rest" are
trained with an RBF kernel ``K(x, z) = exp(-gamma * |x - z|^2)``, C = 5e3 and
gamma = 0.005 (the papers' grid-search values), and the class with the largest
decision value wins, as scikit-learn's ``OneVsRestClassifier(SVC(kernel="rbf"))``.

Solver: sequential minimal optimisation with libsvm's second-order working-set
selection (Fan, Chen and Lin, JMLR 2005, "WSS 2"), the clipped two-variable step
and libsvm's bias rule, for the dual

    min_a  1/2 a^T Q a - e^T a,  0 <= a_i <= C,  y^T a = 0,  Q_ij = y_i y_j K_ij,

stopping when the maximal KKT violation ``m(a) - M(a)`` drops below ``tol``
(libsvm's ``eps``, 1e-3).

Float32 care: at C = 5e3 the gradient ``G = Q a - e`` is a sum of terms of size
``a_j ~ C`` that cancel to values of order 10, beyond float32's resolution. Because
``y^T a = 0``, ``Q a = Q' a`` for the shifted kernel ``K' = K - 1 = expm1(-gamma d^2)``
(computed without cancellation), whose entries are small where the RBF is nearly
flat (gamma = 0.005 on probabilities: ``|K'| <= 0.02``). The solver and the
decision function both use ``K'``; the intercept absorbs the constant. After the
loop the gradient is recomputed exactly from ``a``; if the exact gap is still
above ``tol`` the loop resumes, at most ``refreshes`` times. The running gradient
is Kahan-summed. Even so float32 leaves a floor near 1e-3 on the gap at C = 5e3
(the "exact" gradient itself carries ~5e-4 of rounding), so ``SVMInfo.gap`` can
end slightly above ``tol``; predictions still match scikit-learn (tests).

Performance choices (kernel columns, shrinking, the three problems one after another,
what was tried and dropped) and their measurements: docs/PERF.md, the SVM solver.

``fit`` takes a key for a uniform head interface; the SVM is deterministic and
ignores it. Under ``jax.vmap`` over keys the solver is therefore not batched at
all (its inputs are unbatched) and costs one fit. Under ``vmap`` over data or
hyperparameters (C, gamma) the solver is wrapped in
``jax.custom_batching.sequential_vmap``: the members are solved one after another
in one compiled call, each stopping when it converges and shrinking on its own,
instead of a batched working-set loop in which every member pays for the slowest.

Scores are the three decision values ``f_c(x) = sum_i a_i y_i K'(x_i, x) - rho_c``
(equal to the usual ``sum_i a_i y_i K(x_i, x) - rho_c`` since ``y^T a = 0``; not
probabilities); the prediction is their first argmax, as scikit-learn.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxtrail import specs
from jaxtrail.fusion._common import (
    check_inputs,
    check_views,
    check_weights,
    first_argmax,
    join_views,
)
from jaxtrail.fusion.head import Convergence, Head, make_head
from jaxtrail.labels import NUM_CLASSES

# libsvm's TAU: floor for the curvature a_ij of a working pair.
_TAU = 1e-12
# "auto" precomputes the kernel matrix, whatever the input width, while it stays
# below this many bytes (n <= 16,384 in float32); larger n computes columns per step.
_PRECOMPUTE_MAX_BYTES = 1 << 30
# Column source: inputs narrower than this sum their features elementwise.
_ELEMENTWISE_MAX_DIM = 32
# Working-set reductions use the tiled two-level layout up to this n (see _max_last).
_TILED_MAX_N = 4096
# Shrinking: re-check the active set every this many steps (libsvm: min(n, 1000)).
_SHRINK_EVERY = 1000
# Smallest working size the active set is gathered into (see _buckets).
_MIN_BUCKET = 64
# The first solver round stops at this many times tol, then unshrinks (libsvm).
_UNSHRINK_FACTOR = 10.0
# Test rows per block in predict (bounds the [block, n_train] kernel in memory).
_PREDICT_BLOCK = 1024


class SVMHParams(NamedTuple):
    """Hyperparameters; every field is an array leaf, so a grid can be vmapped.

    Attributes:
      C: box constraint, ``Float[Array, ""]`` (papers: 5e3).
      gamma: RBF width, ``Float[Array, ""]`` (papers: 0.005).
      tol: stopping tolerance on the maximal KKT violation (libsvm eps, 1e-3).
      max_iter: SMO steps allowed per binary problem and refresh round.
      refreshes: exact-gradient restarts allowed after the first SMO run.
    """

    C: jax.Array
    gamma: jax.Array
    tol: jax.Array
    max_iter: jax.Array
    refreshes: jax.Array


class SVMParams(NamedTuple):
    """A fitted one-vs-rest SVM.

    Attributes:
      support_inputs: ``Float[Array, "n D"]`` the joined training inputs (all of
        them, so the shape is fixed; rows with zero coefficient are not support
        vectors).
      dual_coef: ``Float[Array, "3 n"]`` ``a_i * y_i`` of each binary problem.
      intercept: ``Float[Array, "3"]`` ``-rho_c``.
      gamma: ``Float[Array, ""]`` the kernel width used.
    """

    support_inputs: jax.Array
    dual_coef: jax.Array
    intercept: jax.Array
    gamma: jax.Array


class SVMInfo(NamedTuple):
    """Solver diagnostics per binary problem (class c against the rest).

    Attributes:
      iterations: ``Int[Array, "3"]`` SMO steps taken in all rounds.
      gap: ``Float[Array, "3"]`` final maximal KKT violation (exact gradient).
      dual_objective: ``Float[Array, "3"]`` ``1/2 a^T Q a - e^T a`` at the end
        (with ``K'``; equal to the ``K`` value while ``y^T a = 0``).
      num_support: ``Int[Array, "3"]`` number of nonzero ``a_i``.
      rounds: ``Int[Array, "3"]`` solver rounds: 1 + the exact-gradient refreshes
        that restarted the (unshrunk) solver.
    """

    iterations: jax.Array
    gap: jax.Array
    dual_objective: jax.Array
    num_support: jax.Array
    rounds: jax.Array


#: :class:`SVMHParams`' defaults as plain numbers: the papers' C = 5e3 and gamma = 0.005
#: (docs/METHOD.md, the fusion heads), libsvm's tol (their one home: :data:`jaxtrail.specs.SVM_DEFAULTS`).
DEFAULTS = specs.SVM_DEFAULTS


def default_hparams() -> SVMHParams:
    """The papers' values: C = 5e3, gamma = 0.005, libsvm's tol (:data:`DEFAULTS`)."""
    return _as_arrays(SVMHParams(**DEFAULTS))


def _as_arrays(hp: SVMHParams) -> SVMHParams:
    return SVMHParams(
        C=jnp.asarray(hp.C, jnp.float32),
        gamma=jnp.asarray(hp.gamma, jnp.float32),
        tol=jnp.asarray(hp.tol, jnp.float32),
        max_iter=jnp.asarray(hp.max_iter, jnp.int32),
        refreshes=jnp.asarray(hp.refreshes, jnp.int32),
    )


def _squared_distances(a: jax.Array, b: jax.Array) -> jax.Array:
    """``Float[Array, "m D"], Float[Array, "n D"] -> Float[Array, "m n"]`` via one matmul."""
    a_sq = jnp.sum(a * a, axis=1)
    b_sq = jnp.sum(b * b, axis=1)
    cross = jnp.matmul(a, b.T, precision=jax.lax.Precision.HIGHEST)
    return jnp.maximum(a_sq[:, None] + b_sq[None, :] - 2.0 * cross, 0.0)


def _use_precomputed(n: int, dim: int, kernel: str) -> bool:
    if kernel == "precomputed":
        return True
    if kernel == "columns":
        return False
    if kernel != "auto":
        raise ValueError(f"kernel: expected 'auto', 'precomputed' or 'columns', got {kernel!r}")
    del dim  # reading a row beat computing it for 6 values too (module doc)
    return n * n * 4 <= _PRECOMPUTE_MAX_BYTES


def _make_column_source(x: jax.Array, gamma: jax.Array, precomputed: bool):
    """Builds ``columns(selection) -> (i -> K'[selection[i], selection])``.

    ``selection=None`` means all ``n`` variables in order. Precomputed: the [n, n]
    matrix ``K'`` is built once with a matrix product and a column is a (gathered)
    row of it. Otherwise each column is computed from the (gathered) inputs:
    elementwise, laid out [D, m] with the feature sum unrolled for narrow inputs
    (elementwise beat a mat-vec on CPU), by a mat-vec for wide ones; nothing of
    size n^2 is stored.

    Returns:
      ``(columns, matrix)`` with ``matrix`` the [n, n] ``K'`` or ``None``.
    """
    n, dim = x.shape
    if precomputed:
        if dim < _ELEMENTWISE_MAX_DIM:
            # Narrow inputs: one fused elementwise pass, exact zeros on the diagonal
            # (measured 0.77 s against 1.1 s for the matrix-product form at n = 15,000).
            sq_dist = jnp.zeros((n, n), jnp.float32)
            for d in range(dim):
                sq_dist = sq_dist + jnp.square(x[:, None, d] - x[None, :, d])
        else:
            sq_dist = _squared_distances(x, x) * (1.0 - jnp.eye(n, dtype=jnp.float32))
        shifted_kernel = jnp.expm1(-gamma * sq_dist)  # K' = K - 1, module doc

        def columns(selection):
            if selection is None:
                return lambda i: shifted_kernel[i]
            return lambda i: jnp.take(shifted_kernel[selection[i]], selection)

        return columns, shifted_kernel

    def columns(selection):
        points = x if selection is None else x[selection]
        m = points.shape[0]
        if dim < _ELEMENTWISE_MAX_DIM:
            features = points.T  # [D, m]

            def sq_dist_column(i):
                point = jax.lax.dynamic_index_in_dim(features, i, axis=1, keepdims=False)  # [D]
                total = jnp.zeros((m,), jnp.float32)
                for d in range(dim):
                    total = total + jnp.square(features[d] - point[d])
                return total

        else:
            sq_norms = jnp.sum(points * points, axis=1)

            def sq_dist_column(i):
                cross = jnp.matmul(points, points[i], precision=jax.lax.Precision.HIGHEST)
                return jnp.maximum(sq_norms + sq_norms[i] - 2.0 * cross, 0.0).at[i].set(0.0)

        return lambda i: jnp.expm1(-gamma * sq_dist_column(i))

    return columns, None


class _SMOState(NamedTuple):
    alpha: jax.Array  # [m]
    grad: jax.Array  # [m]  f = -y G (see _smo_step)
    grad_carry: jax.Array  # [m]  Kahan compensation of the running sum
    iteration: jax.Array  # [] steps taken in this run
    gap: jax.Array  # [] m(a) - M(a) seen at the last selection


def _up_low(alpha, y, C):
    """Index sets of WSS 2: I_up (a_t may grow along y_t) and I_low (may shrink)."""
    up = jnp.where(y > 0, alpha < C, alpha > 0)
    low = jnp.where(y > 0, alpha > 0, alpha < C)
    return up, low


def _extremes(minus_yg, up, low):
    """``(m(a), M(a))``: max of ``-y G`` over ``up``, min over ``low``."""
    return jnp.max(jnp.where(up, minus_yg, -jnp.inf)), jnp.min(jnp.where(low, minus_yg, jnp.inf))


def _kkt_gap(alpha, grad, y, C):
    """Maximal KKT violation m(a) - M(a) (Fan et al. 2005, eq. 9)."""
    gmax, gmin = _extremes(-y * grad, *_up_low(alpha, y, C))
    return gmax - gmin


def _tiled(values: jax.Array, fill) -> jax.Array:
    """``Float[Array, "... n"] -> [..., R, 128]`` padded with ``fill``: a two-level
    reduction layout that XLA:CPU runs in fewer kernels than one long reduction."""
    n = values.shape[-1]
    pad = (-n) % 128
    widths = [(0, 0)] * (values.ndim - 1) + [(0, pad)]
    padded = jnp.pad(values, widths, constant_values=fill)
    return padded.reshape(values.shape[:-1] + ((n + pad) // 128, 128))


def _max_last(values: jax.Array) -> jax.Array:
    """Max over the last axis; tiled for n <= _TILED_MAX_N (measured: 1.2x per step
    at n = 2,000, 0.93x at n = 6,000, where the plain reduction is kept)."""
    if values.shape[-1] > _TILED_MAX_N:
        return jnp.max(values, axis=-1)
    return jnp.max(jnp.max(_tiled(values, -jnp.inf), axis=-1), axis=-1)


def _min_index(values: jax.Array) -> jax.Array:
    """Min over the last axis of int32 candidate indices; tiled as :func:`_max_last`."""
    if values.shape[-1] > _TILED_MAX_N:
        return jnp.min(values, axis=-1)
    big = jnp.iinfo(jnp.int32).max
    return jnp.min(jnp.min(_tiled(values, big), axis=-1), axis=-1)


def _smo_step(state: _SMOState, y, C, live, column, hp: SVMHParams) -> _SMOState:
    """One SMO step: select the pair by WSS 2, move along it, update the gradient.

    ``state.grad`` here carries ``f = -y G`` (``Float[Array, "m"]``), the quantity
    WSS 2 ranks, so no per-step multiply by ``y`` is needed before the reductions.
    Only ``live`` variables (``Bool[Array, "m"]``: not shrunk) can be selected. ``C``:
    ``Float[Array, "m"]`` each variable's upper bound (``C`` times its weight).
    """
    alpha, minus_yg = state.alpha, state.grad
    up, low = _up_low(alpha, y, C)
    up, low = up & live, low & live
    # WSS 2 (Fan et al. 2005, section 3): m(a) = max over I_up and M(a) = min over
    # I_low of -y G, in one reduction over the stacked [2, m] (one reduction chain
    # instead of two on XLA:CPU).
    up_vals = jnp.where(up, minus_yg, -jnp.inf)
    extremes = _max_last(jnp.stack([up_vals, jnp.where(low, -minus_yg, -jnp.inf)]))
    gmax, gmin = extremes[0], -extremes[1]
    gap = gmax - gmin
    # First index: the first maximal violator in I_up.
    m = alpha.shape[0]
    index = jnp.arange(m, dtype=jnp.int32)
    i = _min_index(jnp.where(up_vals == gmax, index, m))
    # Shifted kernel column K' = K - 1 (module doc, "Float32 care").
    k_i = column(i)
    # a_it = K_ii + K_tt - 2 K_it = -2 K'_it for the RBF, exact for near-duplicates.
    curvature = jnp.maximum(-2.0 * k_i, _TAU)
    b = gmax - minus_yg
    candidate = low & (minus_yg < gmax)
    # Second index: the largest guaranteed decrease b^2 / a (Fan et al., Theorem 3).
    score = jnp.where(candidate, (b * b) / curvature, -jnp.inf)
    best = _max_last(score)
    j = _min_index(jnp.where(score == best, index, m))
    k_j = column(j)
    # Move a_i += y_i t, a_j -= y_j t (keeps y^T a): the 1-D optimum t = b_ij / a_ij,
    # clipped so both stay in [0, C] (the same point as libsvm's clipped update).
    y_i, y_j, a_i, a_j = y[i], y[j], alpha[i], alpha[j]
    c_i, c_j = C[i], C[j]
    room_i = jnp.where(y_i > 0, c_i - a_i, a_i)
    room_j = jnp.where(y_j > 0, a_j, c_j - a_j)
    active = gap >= hp.tol
    step = jnp.minimum(jnp.minimum(b[j] / curvature[j], room_i), room_j)
    step = jnp.where(active, step, 0.0)
    # Land exactly on a bound when the clip binds, so the bound sets stay exact.
    new_ai = jnp.where(active & (step >= room_i), jnp.where(y_i > 0, c_i, 0.0), a_i + y_i * step)
    new_aj = jnp.where(active & (step >= room_j), jnp.where(y_j > 0, 0.0, c_j), a_j - y_j * step)
    d_i, d_j = new_ai - a_i, new_aj - a_j
    # G += Q_:i d_i + Q_:j d_j with Q_ti = y_t y_i K'_ti, so -y G moves by
    # -(K'_:i y_i d_i + K'_:j y_j d_j); summed with Kahan compensation so tens of
    # thousands of float32 updates do not drift past tol.
    increment = -(k_i * (y_i * d_i) + k_j * (y_j * d_j)) - state.grad_carry
    new_f = minus_yg + increment
    grad_carry = (new_f - minus_yg) - increment
    # Elementwise, not a scatter: it fuses into the gradient pass (a scatter in the
    # loop body cost ~35% of the step on this CPU).
    alpha = jnp.where(index == i, new_ai, jnp.where(index == j, new_aj, alpha))
    iteration = state.iteration + active.astype(jnp.int32)
    return _SMOState(alpha, new_f, grad_carry, iteration, gap)


def _run_steps(alpha, f, y, C, live, column, hp: SVMHParams, budget):
    """At most ``budget`` SMO steps on the live variables, or until their gap < tol.

    Returns ``(alpha, f, steps, gap)``; ``gap`` is the one seen at the last selection.
    """

    def keep_going(state: _SMOState):
        return (state.gap >= hp.tol) & (state.iteration < budget)

    start = _SMOState(alpha, f, jnp.zeros_like(f), jnp.zeros((), jnp.int32), jnp.asarray(jnp.inf, jnp.float32))
    state = jax.lax.while_loop(keep_going, lambda st: _smo_step(st, y, C, live, column, hp), start)
    return state.alpha, state.grad, state.iteration, state.gap


def _buckets(n: int) -> tuple[int, ...]:
    """Static working sizes for the shrunk problem: 64, 128, ... below n, then n."""
    sizes = []
    size = _MIN_BUCKET
    while size < n:
        sizes.append(size)
        size *= 2
    return tuple(sizes) + (n,)


def _shrunk_selection(active: jax.Array, size: int) -> jax.Array:
    """``Int[Array, "size"]``: the active indices in order, then inactive ones as padding.

    One scatter of a permutation (active first, each group in index order); no sort.
    """
    n = active.shape[0]
    count = jnp.sum(active, dtype=jnp.int32)
    position = jnp.where(
        active,
        jnp.cumsum(active, dtype=jnp.int32) - 1,
        count + jnp.cumsum(~active, dtype=jnp.int32) - 1,
    )
    return jnp.zeros((size,), jnp.int32).at[position].set(jnp.arange(n, dtype=jnp.int32), mode="drop")


def _solve_binary(y, C, columns, exact_grad, hp: SVMHParams, shrinking: bool = True):
    """SMO with shrinking for one binary problem, with exact-gradient refresh rounds.

    Shrinking (libsvm, Chang and Lin 2011, section 5.1): every ``_SHRINK_EVERY``
    steps a bounded variable that cannot be part of a violating pair now (in I_up
    only with ``-y G < M(a)``, or in I_low only with ``-y G > m(a)``) leaves the
    active set. The active variables are gathered into the smallest of the static
    sizes :func:`_buckets` that holds them (``lax.switch``, one compiled branch per
    size), so a step costs O(active) instead of O(n); the full-size branch works in
    place. Shrunk variables' gradients go stale; when the active problem converges,
    the gradient is recomputed exactly from ``a`` and, if the exact gap is still above
    ``tol``, a new round starts with every variable active (libsvm's unshrinking),
    at most ``refreshes`` times.

    Args:
      y: ``Float[Array, "n"]`` +1 (the class) / -1 (the rest).
      C: ``Float[Array, "n"]`` each variable's upper bound; a variable with bound 0 (a
        sample of weight 0) is never active and stays at 0.
      columns: ``selection -> (i -> K'[selection[i], selection])``, the shifted-kernel
        column source restricted to a selection (``None``: all ``n`` variables).
      exact_grad: ``alpha -> Float[Array, "n"]`` the gradient ``Q a - e`` recomputed.
      hp: hyperparameters.
      shrinking: ``False`` keeps every variable active (plain SMO with refreshes).

    Returns:
      ``(alpha, grad, iterations, rounds, gap)`` with ``grad`` exact.
    """
    n = y.shape[0]
    sizes = _buckets(n) if shrinking else (n,)

    def full_branch(alpha, f, active, budget, hp):
        return _run_steps(alpha, f, y, C, active, columns(None), hp, budget)

    def shrunk_branch(size):
        def run(alpha, f, active, budget, hp):
            selection = _shrunk_selection(active, size)
            a_s, f_s, steps, gap = _run_steps(
                alpha[selection], f[selection], y[selection], C[selection], active[selection], columns(selection),
                hp, budget
            )
            return alpha.at[selection].set(a_s), f.at[selection].set(f_s), steps, gap

        return run

    branches = [shrunk_branch(size) for size in sizes[:-1]] + [full_branch]
    bucket_limits = jnp.asarray(sizes[:-1], jnp.int32)

    def shrink_continue(carry):
        _, _, _, steps, gap, hp = carry
        return (gap >= hp.tol) & (steps < hp.max_iter)

    def shrink_round(carry):
        alpha, f, active, steps, _, hp = carry
        if shrinking:
            up, low = _up_low(alpha, y, C)
            gmax, gmin = _extremes(f, up & active, low & active)
            # libsvm's be_shrunk: bounded (in one set only) and beyond the other set's extreme.
            active = active & ~((up & ~low & (f < gmin)) | (low & ~up & (f > gmax)))
        bucket = jnp.searchsorted(bucket_limits, jnp.sum(active, dtype=jnp.int32))
        budget = jnp.minimum(_SHRINK_EVERY, hp.max_iter - steps)
        alpha, f, taken, gap = jax.lax.switch(bucket, branches, alpha, f, active, budget, hp)
        return alpha, f, active, steps + taken, gap, hp

    def smo_round(carry):
        alpha, grad, total_iter, rounds, _ = carry
        # libsvm unshrinks once the gap reaches 10 tol: the first round stops there.
        first_tol = _UNSHRINK_FACTOR * hp.tol if shrinking else hp.tol
        round_hp = hp._replace(tol=jnp.where(rounds == 0, first_tol, hp.tol))
        start = (alpha, -y * grad, C > 0, jnp.zeros((), jnp.int32), jnp.asarray(jnp.inf, jnp.float32), round_hp)
        alpha, _, _, steps, _, _ = jax.lax.while_loop(shrink_continue, shrink_round, start)
        grad = exact_grad(alpha)
        gap = _kkt_gap(alpha, grad, y, C)
        return alpha, grad, total_iter + steps, rounds + 1, gap

    def round_continue(carry):
        rounds, gap = carry[3], carry[4]
        return (gap >= hp.tol) & (rounds <= hp.refreshes)

    init = (
        jnp.zeros((n,), jnp.float32),
        -jnp.ones((n,), jnp.float32),
        jnp.zeros((), jnp.int32),
        jnp.zeros((), jnp.int32),
        jnp.asarray(jnp.inf, jnp.float32),
    )
    alpha, grad, iterations, rounds, gap = jax.lax.while_loop(round_continue, smo_round, init)
    return alpha, grad, iterations, rounds, gap


def _rho(alpha, grad, y, C):
    """libsvm's bias: mean of y_i G_i over free a_i, else the middle of the bounds
    (``C`` per variable; a variable of bound 0 takes no part)."""
    yg = y * grad
    counts = C > 0
    at_upper = alpha >= C
    at_lower = alpha <= 0
    free = ~(at_upper | at_lower) & counts
    # Bound a_i give one-sided limits on rho (libsvm Solver::calculate_rho).
    gives_ub = ((at_upper & (y < 0)) | (at_lower & (y > 0))) & counts
    gives_lb = ((at_upper & (y > 0)) | (at_lower & (y < 0))) & counts
    ub = jnp.min(jnp.where(gives_ub, yg, jnp.inf))
    lb = jnp.max(jnp.where(gives_lb, yg, -jnp.inf))
    num_free = jnp.sum(free)
    mean_free = jnp.sum(jnp.where(free, yg, 0.0)) / jnp.maximum(num_free, 1)
    return jnp.where(num_free > 0, mean_free, 0.5 * (ub + lb))


def fit_with_info(
    key,
    inputs,
    labels,
    hparams: SVMHParams | None = None,
    *,
    weights=None,
    kernel: str = "auto",
    shrinking: bool = True,
):
    """Fits the one-vs-rest RBF SVM; see :func:`fit`. Also returns solver diagnostics.

    Returns:
      ``(SVMParams, SVMInfo)``.
    """
    del key  # deterministic solver; the argument keeps the heads' interface uniform
    views, labels = check_inputs(inputs, labels)
    hp = _as_arrays(default_hparams() if hparams is None else hparams)
    x = join_views(views)
    n, dim = x.shape
    weights = check_weights(weights, n)
    scale = jnp.ones((n,), jnp.float32) if weights is None else weights
    labels = jnp.asarray(labels, jnp.int32)
    solve = jax.custom_batching.sequential_vmap(
        functools.partial(_solve_ovr, precomputed=_use_precomputed(n, dim, kernel), shrinking=bool(shrinking))
    )
    dual_coef, intercept, info = solve(x, labels, scale, hp)
    params = SVMParams(support_inputs=x, dual_coef=dual_coef, intercept=intercept, gamma=hp.gamma)
    return params, info


def _solve_ovr(x, labels, scale, hp: SVMHParams, *, precomputed: bool, shrinking: bool):
    """The three one-vs-rest duals of ``x`` [n, D] with upper bounds ``C * scale`` [n];
    ``(dual_coef, intercept, SVMInfo)``.

    Wrapped in ``jax.custom_batching.sequential_vmap`` by :func:`fit_with_info`: under
    ``vmap`` over data or hyperparameters each member is solved on its own in a
    ``lax.map`` (it stops when it converges and picks its own shrinking sizes, where a
    batched working-set loop would run every member, and every ``lax.switch``
    branch, until the slowest converges). Batching only the key leaves it unbatched.
    """
    n, dim = x.shape
    # One-vs-rest targets (docs/METHOD.md, the fusion heads): +1 for class c, -1 for the rest. [3, n]
    targets = jnp.where(labels[None, :] == jnp.arange(NUM_CLASSES)[:, None], 1.0, -1.0)
    # Each variable's upper bound: C times its sample's weight (libsvm's instance weights);
    # times 1 (the same bits) without weights.
    bounds = hp.C * scale
    # The matrix itself when precomputed (a cheap mat-vec per refresh: recomputing
    # it cost seconds per refresh for 8,192-value inputs), else None.
    columns, matrix = _make_column_source(x, hp.gamma, precomputed)

    def exact_grad_fn(y):
        def exact_grad(alpha):
            if matrix is not None:
                return y * jnp.matmul(matrix, y * alpha, precision=jax.lax.Precision.HIGHEST) - 1.0
            # Q a - e with Q_ts = y_t y_s K'_ts, blocked over rows to bound memory.
            coef = y * alpha
            padded, _ = _pad_rows(x, _PREDICT_BLOCK)
            rows = jax.lax.map(
                lambda block: jnp.matmul(
                    jnp.expm1(-hp.gamma * _squared_distances(block, x)),
                    coef,
                    precision=jax.lax.Precision.HIGHEST,
                ),
                padded.reshape(-1, _PREDICT_BLOCK, dim),
            )
            return y * rows.reshape(-1)[:n] - 1.0

        return exact_grad

    def solve_one(y):
        alpha, grad, iterations, rounds, gap = _solve_binary(y, bounds, columns, exact_grad_fn(y), hp, shrinking)
        rho = _rho(alpha, grad, y, bounds)
        # 1/2 a^T Q a - e^T a = 1/2 a^T (G + e) - e^T a = 1/2 a^T (G - e).
        objective = 0.5 * jnp.dot(alpha, grad - 1.0)
        num_sv = jnp.sum(alpha > 0).astype(jnp.int32)
        return alpha * y, -rho, iterations, gap, objective, num_sv, rounds

    # The three binary problems one after another in one compiled call (on CPU
    # this beat vmap of the working-set loop; measured again here).
    dual_coef, intercept, iterations, gap, objective, num_sv, rounds = jax.lax.map(solve_one, targets)
    info = SVMInfo(iterations=iterations, gap=gap, dual_objective=objective, num_support=num_sv, rounds=rounds)
    return dual_coef, intercept, info


def fit(
    key,
    inputs,
    labels,
    hparams: SVMHParams | None = None,
    *,
    weights=None,
    kernel: str = "auto",
    shrinking: bool = True,
) -> SVMParams:
    """Fits the one-vs-rest RBF SVM (docs/METHOD.md, the fusion heads) by SMO.

    Pure and jittable (``kernel`` and ``shrinking`` are static). Works under
    ``jax.vmap`` over keys (the key is unused, so the solver is not batched), over
    the data and over ``hparams`` leaves (members solved in sequence, module doc).

    Args:
      key: a PRNG key (unused: the solver is deterministic).
      inputs: tuple of per-view ``Float[Array, "n d_v"]`` (any number of views).
      labels: ``Int[Array, "n"]`` class ids 0..2.
      hparams: :class:`SVMHParams`; :func:`default_hparams` when ``None``.
      weights: ``Float[Array, "n"]`` per-sample weights >= 0 (``None``: all 1): sample
        ``i``'s dual variable is bounded by ``C * weights[i]``, as libsvm's instance weights
        (scikit-learn's ``sample_weight``); a sample of weight 0 is never a support vector
        and takes no part in the bias, so zero-weight padding leaves the fit unchanged.
      kernel: ``"auto"`` (precompute the kernel while it fits 1 GiB), ``"precomputed"``
        or ``"columns"`` (compute the two kernel columns of each step elementwise).
      shrinking: libsvm's shrinking heuristic (on by default, as in scikit-learn's
        ``SVC(shrinking=True)``); ``False`` runs plain SMO over all variables.

    Returns:
      :class:`SVMParams`.

    Raises:
      ValueError: bad views or labels (see ``jaxtrail.fusion._common``).
    """
    return fit_with_info(key, inputs, labels, hparams, weights=weights, kernel=kernel, shrinking=shrinking)[0]


def _pad_rows(x: jax.Array, block: int):
    pad = (-x.shape[0]) % block
    return jnp.pad(x, ((0, pad), (0, 0))), pad


def predict(params: SVMParams, inputs) -> jax.Array:
    """One-vs-rest decision values.

    Args:
      params: from :func:`fit`.
      inputs: tuple of per-view ``Float[Array, "m d_v"]``, same widths as in fit.

    Returns:
      ``Float[Array, "m 3"]`` decision values ``f_c(x)``; predict with their argmax.

    Raises:
      ValueError: bad views, or a joined width different from the training one.
    """
    views = check_views(inputs)
    x = join_views(views)
    train_dim = params.support_inputs.shape[-1]
    if x.shape[1] != train_dim:
        raise ValueError(f"inputs: joined width {x.shape[1]} differs from the fitted {train_dim}")
    m = x.shape[0]
    block = min(_PREDICT_BLOCK, m)
    padded, pad = _pad_rows(x, block)

    def block_scores(rows):
        # Shifted kernel K' = K - 1, as in the solver (module doc).
        k = jnp.expm1(-params.gamma * _squared_distances(rows, params.support_inputs))
        return jnp.matmul(k, params.dual_coef.T, precision=jax.lax.Precision.HIGHEST) + params.intercept[None, :]

    scores = jax.lax.map(block_scores, padded.reshape(-1, block, x.shape[1]))
    return scores.reshape(-1, NUM_CLASSES)[:m]


def predict_labels(params: SVMParams, inputs) -> jax.Array:
    """``Int[Array, "m"]`` class ids: the first argmax of :func:`predict`."""
    return first_argmax(predict(params, inputs))


def init(key, input_dims, hparams: SVMHParams | None = None) -> SVMParams:
    """An untrained SVM for views of widths ``input_dims``: no support vectors, scores 0.

    Args:
      key: unused (the interface of every head).
      input_dims: the width of each view.
      hparams: gives ``gamma`` (:func:`default_hparams` when ``None``).

    Returns:
      :class:`SVMParams` with ``support_inputs`` of shape ``[0, sum(input_dims)]``.
    """
    del key
    hp = _as_arrays(default_hparams() if hparams is None else hparams)
    dim = int(sum(int(d) for d in input_dims))
    return SVMParams(support_inputs=jnp.zeros((0, dim), jnp.float32),
                     dual_coef=jnp.zeros((NUM_CLASSES, 0), jnp.float32),
                     intercept=jnp.zeros((NUM_CLASSES,), jnp.float32), gamma=hp.gamma)


#: Slack on ``tol`` in :func:`convergence`: float32 leaves a floor near 1e-3 on the exact
#: KKT gap at C = 5e3 (module docstring), so a gap up to twice ``tol`` counts as converged.
GAP_SLACK = 2.0


def convergence(info: SVMInfo, hparams: SVMHParams | None = None) -> Convergence:
    """Steps of the three problems, the largest exact KKT gap, and whether it is within
    ``GAP_SLACK * tol``."""
    hp = _as_arrays(default_hparams() if hparams is None else hparams)
    residual = jnp.max(info.gap)
    return Convergence(steps=jnp.sum(info.iterations), residual=residual, converged=residual <= GAP_SLACK * hp.tol)


def head(*, kernel: str = specs.SVM_STATIC_DEFAULTS["kernel"],
         shrinking: bool = specs.SVM_STATIC_DEFAULTS["shrinking"]) -> Head:
    """The SVM as a :class:`jaxtrail.fusion.head.Head` with its static options bound (one
    object per options, so that jitted callers taking the head as a static argument trace
    it once).

    Args:
      kernel: see :func:`fit`.
      shrinking: see :func:`fit`.
    """
    if kernel not in ("auto", "precomputed", "columns"):
        raise ValueError(f"kernel must be 'auto', 'precomputed' or 'columns', got {kernel!r}")
    return _head(kernel, bool(shrinking))


@functools.lru_cache(maxsize=32)
def _head(kernel: str, shrinking: bool) -> Head:
    return make_head("svm", init=init,
                     fit_with_info=functools.partial(fit_with_info, kernel=kernel, shrinking=bool(shrinking)),
                     predict=predict, default_hparams=default_hparams, convergence=convergence, uses_key=False,
                     scores_are_probabilities=False, supports_weights=True)


__all__ = [
    "SVMHParams",
    "SVMInfo",
    "SVMParams",
    "convergence",
    "default_hparams",
    "fit",
    "fit_with_info",
    "head",
    "init",
    "predict",
    "predict_labels",
]
