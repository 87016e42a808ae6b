"""The one interface of every fusion head: a ``Head`` of pure functions.

In the shape of optax's ``GradientTransformation``: a NamedTuple of pure functions
made by a factory that closes over the head's static options, so that
``jax.jit(head.fit)`` and ``jax.jit(jax.vmap(head.fit, (0, None, None)))`` work for
every head the same way, with no branch on the head's name. Each head module
(:mod:`jaxtrail.fusion.svm`, :mod:`~jaxtrail.fusion.softmax`, :mod:`~jaxtrail.fusion.dnn`)
exports ``head(**static) -> Head``; :func:`jaxtrail.fusion.make` looks one up by name.

``inputs`` is always a tuple of per-view arrays ``Float[Array, "n d_v"]`` (any number
of views), checked the same way by every head (``jaxtrail.fusion._common``).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax

from jaxtrail.fusion._common import first_argmax


class Convergence(NamedTuple):
    """How a fit ended, the same three numbers for every head (per member under ``vmap``).

    Attributes:
      steps: ``Int[Array, ""]`` solver steps: SMO steps of the three problems (SVM),
        L-BFGS iterations (SOFTMAX), epochs (DNN).
      residual: ``Float[Array, ""]`` what the stopping rule compares with its ``tol``:
        the largest KKT gap (SVM), the gradient norm (SOFTMAX), the spread of the
        training error over the last window of epochs (DNN).
      converged: ``Bool[Array, ""]`` the stopping rule fired (not the step cap); for the
        DNN, whose epoch cap is part of the papers' rule ("at most 300 epochs"), also a fit
        that the cap ended with its training error settled (:func:`jaxtrail.fusion.dnn.convergence`).
    """

    steps: jax.Array
    residual: jax.Array
    converged: jax.Array


class Head(NamedTuple):
    """A fusion head as pure functions (static options already bound).

    Attributes:
      name: ``"svm"``, ``"softmax"`` or ``"dnn"``.
      init: ``(key, input_dims, hparams=None) -> params``: an untrained head for views
        of widths ``input_dims`` (for the SVM: no support vectors, every score 0).
      fit: ``(key, inputs, labels, hparams=None, weights=None) -> params``.
      fit_with_info: ``(key, inputs, labels, hparams=None, weights=None) -> (params, info)``
        with the solver's diagnostics (steps, final gap or loss). ``weights``:
        ``Float[Array, "n"]`` per-sample weights >= 0 (``None``: all alike), for a head
        whose ``supports_weights``; a sample of weight 0 takes no part in the fit, so a
        fit padded with zero-weight rows is the fit of the rows that count (to float
        rounding), in a compiled program of the padded shape.
      predict: ``(params, inputs) -> Float[Array, "m 3"]`` class scores whose first
        argmax is the decision: probabilities for SOFTMAX and the DNN, one-vs-rest
        decision values for the SVM (see ``scores_are_probabilities``).
      predict_proba: ``(params, inputs) -> Float[Array, "m 3"]`` probabilities; for the
        SVM the softmax of its decision values (same argmax, not calibrated).
      predict_labels: ``(params, inputs) -> Int[Array, "m"]`` the first argmax.
      default_hparams: ``() -> hparams``, the papers' values (a NamedTuple of arrays).
      convergence: ``(info, hparams) -> Convergence`` from ``fit_with_info``'s info.
      uses_key: whether ``fit`` depends on its key. False (the SVM: a deterministic solver
        that never reads the key) declares that two keys give bit-identical params, so one
        fit stands for every seed: :func:`jaxtrail.fusion.fit_predict`, the fuse stage and
        :mod:`jaxtrail.sweep` fit such a head once and record it as one deterministic fit.
        True for SOFTMAX (random initial weights: converged seeds agree only to its
        tolerance) and the DNN (initial weights and batch order). Checked against the heads
        by ``tests/test_fusion_head.py``.
      scores_are_probabilities: whether ``predict`` returns probabilities.
      supports_weights: whether ``fit`` takes per-sample ``weights`` (every built-in head;
        a head made by :func:`make_head` without it refuses them).
    """

    name: str
    init: Callable
    fit: Callable
    fit_with_info: Callable
    predict: Callable
    predict_proba: Callable
    predict_labels: Callable
    default_hparams: Callable
    convergence: Callable
    uses_key: bool
    scores_are_probabilities: bool
    supports_weights: bool = False


def make_head(name: str, *, init, fit_with_info, predict, default_hparams, convergence, uses_key: bool,
              scores_are_probabilities: bool, supports_weights: bool = False) -> Head:
    """Builds a :class:`Head` from a module's functions (static options already bound).

    ``supports_weights``: ``fit_with_info`` takes a ``weights`` keyword (per-sample
    weights, ``None`` for none); without it the head's ``fit_with_info`` is called without
    one and a fit given weights is refused.
    """
    if supports_weights:
        fit_with_info_ = fit_with_info
    else:
        def fit_with_info_(key, inputs, labels, hparams=None, weights=None):
            if weights is not None:
                raise ValueError(f"head {name!r} takes no per-sample weights (supports_weights=False)")
            return fit_with_info(key, inputs, labels, hparams)

    def fit(key, inputs, labels, hparams=None, weights=None):
        return fit_with_info_(key, inputs, labels, hparams, weights=weights)[0]

    def predict_proba(params, inputs):
        scores = predict(params, inputs)
        return scores if scores_are_probabilities else jax.nn.softmax(scores, axis=-1)

    def predict_labels(params, inputs):
        return first_argmax(predict(params, inputs))

    return Head(name=name, init=init, fit=fit, fit_with_info=fit_with_info_, predict=predict,
                predict_proba=predict_proba, predict_labels=predict_labels, default_hparams=default_hparams,
                convergence=convergence, uses_key=uses_key, scores_are_probabilities=scores_are_probabilities,
                supports_weights=bool(supports_weights))


__all__ = ["Convergence", "Head", "make_head"]
