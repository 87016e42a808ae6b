"""Fusion heads (docs/METHOD.md, the fusion heads): one interface, fitted over seeds in one call.

Heads share one interface, :class:`jaxtrail.fusion.head.Head` (pure ``init``,
``fit``, ``fit_with_info``, ``predict``, ``predict_proba``, ``predict_labels``,
``default_hparams``), made by each module's ``head(**static)`` factory or by
:func:`make` from a name:

* :mod:`jaxtrail.fusion.svm`      one-vs-rest RBF SVM (SMO), scores = decision values.
* :mod:`jaxtrail.fusion.softmax`  multinomial logistic regression, scores = probabilities.
* :mod:`jaxtrail.fusion.dnn`      the four-layer DNN, scores = probabilities.

The modules' own ``fit`` / ``predict`` functions stay available for direct use.

``inputs`` is a tuple of per-view arrays. :data:`INPUT_KEYS` names the arrays of a
features split (docs/CONTRACTS.md) that form each input kind: "decision" = the
two robots' probabilities (6 values joined), "feature" = their feature vectors.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Mapping
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxtrail.fusion import dnn, softmax, svm
from jaxtrail.fusion._common import check_inputs, first_argmax, join_views
from jaxtrail.fusion.head import Convergence, Head


#: Head name -> factory ``head(**static) -> Head``.
HEADS = {"svm": svm.head, "softmax": softmax.head, "dnn": dnn.head}


def make(name: str, **static) -> Head:
    """The head called ``name`` with its static options (``svm``: ``kernel``,
    ``shrinking``; ``dnn``: ``config``; ``softmax``: ``solver``).

    Raises:
      ValueError: an unknown name, or an option the head does not take.
    """
    if name not in HEADS:
        raise ValueError(f"head {name!r} is not one of {sorted(HEADS)}")
    try:
        return HEADS[name](**static)
    except TypeError as err:
        raise ValueError(f"head {name!r}: {err}") from None


def _head(head: str | Head, static: Mapping[str, Mapping] | None) -> Head:
    if isinstance(head, Head):
        return head
    return make(head, **dict((static or {}).get(head, {})))
INPUT_KEYS = {
    "decision": ("ground_probs", "aerial_probs"),
    "feature": ("ground_features", "aerial_features"),
}


class FitPrediction(NamedTuple):
    """What :func:`fit_predict` returns. ``S`` is ``num_seeds``, or 1 where ``shared_fit``: a
    head whose fit ignores the key (``Head.uses_key`` False) is one deterministic fit, which
    stands for every seed asked for."""

    scores: np.ndarray  # float32 [S, m, 3]
    fit_seconds: float
    compile_seconds: float
    shared_fit: bool  # the head ignores the key: one fit, S = 1
    convergence: Convergence  # [S] arrays: steps, residual, converged
    train_accuracy: np.ndarray  # float64 [S]: each seed's accuracy on its own training inputs
    params: object  # the first seed's fitted parameters (NumPy leaves)
    curves: np.ndarray | None = None  # float32 [S, E]: each seed's training error per epoch (the DNN; NaN after its stop)


def select_inputs(split: Mapping[str, np.ndarray], kind: str, where: str = "split") -> tuple:
    """The per-view arrays of one input kind.

    Args:
      split: a features split (``ground_probs``, ``aerial_features``, ...).
      kind: ``"decision"`` or ``"feature"``.
      where: name for error messages (e.g. the file).

    Returns:
      Tuple ``(ground, aerial)`` of float32 NumPy arrays.

    Raises:
      ValueError: unknown kind, or a missing array.
    """
    if kind not in INPUT_KEYS:
        raise ValueError(f"input kind {kind!r} is not one of {sorted(INPUT_KEYS)}")
    missing = [k for k in INPUT_KEYS[kind] if k not in split]
    if missing:
        raise ValueError(f"{where}: missing array(s) {missing} needed for {kind} fusion")
    return tuple(np.asarray(split[k], np.float32) for k in INPUT_KEYS[kind])


def fit_predict(
    key,
    head: str | Head,
    train_inputs: tuple,
    train_labels,
    test_inputs: tuple,
    *,
    num_seeds: int,
    hparams=None,
    dnn_config: dnn.DNNConfig = dnn.DNNConfig(),
    clock=time.perf_counter,
):
    """Fits one head for ``num_seeds`` seeds in one compiled call, predicts the test inputs.

    The seeds' keys are ``jax.random.split(key, num_seeds)``; the fit is
    ``jit(vmap(fit))`` over them. A head whose fit ignores the key (``uses_key`` False,
    the SVM) is fitted once, with the first key, and returned as that one fit (``S = 1``,
    ``shared_fit``): its seeds' fits would be bit-identical.

    Args:
      key: root PRNG key.
      head: a :class:`Head`, or a name (``"svm"``, ``"softmax"``, ``"dnn"``; the DNN
        then gets ``dnn_config``).
      train_inputs: tuple of per-view ``[n, d_v]``.
      train_labels: ``[n]`` class ids.
      test_inputs: tuple of per-view ``[m, d_v]``.
      num_seeds: S >= 1.
      hparams: the head's hparams (``None``: its defaults).
      dnn_config: static DNN choices (for a head given by name).
      clock: timer (seconds).

    Returns:
      A :class:`FitPrediction`: scores ``[S, m, 3]`` float32 (``S = num_seeds``, or 1 for a
      head that ignores the key), the fit's seconds and compile seconds, whether it was that
      one shared fit, each seed's convergence, its accuracy on the training inputs, the
      first seed's parameters, and each seed's training curve (the DNN's error per epoch;
      None for a head that records none).

    Raises:
      ValueError: unknown head, ``num_seeds < 1``, bad inputs.
    """
    head = _head(head, {"dnn": {"config": dnn_config}})
    if int(num_seeds) < 1:
        raise ValueError(f"num_seeds: must be >= 1, got {num_seeds}")
    check_inputs(train_inputs, train_labels, where="train inputs")
    check_inputs(test_inputs, where="test inputs")
    train_widths = [np.shape(v)[1] for v in train_inputs]
    test_widths = [np.shape(v)[1] for v in test_inputs]
    if train_widths != test_widths:
        raise ValueError(f"test inputs: view widths {test_widths} differ from the training ones {train_widths}")
    keys = jax.random.split(key, int(num_seeds))
    labels = jnp.asarray(train_labels, jnp.int32)
    shared = not head.uses_key
    fit_call, predict_call = _programs(head)["shared" if shared else "seeds"]
    args = (keys[0] if shared else keys, train_inputs, labels, hparams)
    start = clock()
    compiled = fit_call.lower(*args).compile()
    compile_seconds = clock() - start
    start = clock()
    params, convergence, curves = jax.block_until_ready(compiled(*args))
    fit_seconds = clock() - start
    scores = np.asarray(predict_call(params, test_inputs), np.float32)
    train_pred = np.asarray(first_argmax(predict_call(params, train_inputs)))
    train_accuracy = np.atleast_1d(np.mean(train_pred == np.asarray(train_labels), axis=-1, dtype=np.float64))
    convergence = Convergence(*(np.atleast_1d(np.asarray(v)) for v in convergence))
    first = jax.tree.map(np.asarray, jax.device_get(params if shared else jax.tree.map(lambda x: x[0], params)))
    curves = np.asarray(curves, np.float32)
    curves = None if curves.shape[-1] == 0 else (curves[None] if shared else curves)
    if shared:
        scores = scores[None]  # one fit: [1, m, 3]
    return FitPrediction(scores, fit_seconds, compile_seconds, shared, convergence, train_accuracy, first, curves)


@functools.lru_cache(maxsize=64)
def _programs(head: Head) -> dict:
    """A head's jitted fits and predictions, one set per head object (the built-in heads are
    one object per static options), so that every fit of one head and shapes in a process
    reuses one traced and compiled program: ``{"shared": (fit, predict), "seeds": (fit vmapped
    over keys, predict vmapped over params), "weighted": (fit with weights, predict),
    "weighted_folds": (fit vmapped over weights, predict vmapped)}``."""

    def fit(key, inputs, labels, hparams):
        params, info = head.fit_with_info(key, inputs, labels, hparams)
        # The training curve of a head that records one (the DNN's error per epoch), else none.
        curve = getattr(info, "loss_history", jnp.zeros((0,), jnp.float32))
        return params, head.convergence(info, hparams), curve

    def fit_weighted(key, inputs, labels, hparams, weights):
        return head.fit(key, inputs, labels, hparams, weights=weights)

    predict = jax.jit(head.predict)
    return {"shared": (jax.jit(fit), predict),
            "seeds": (jax.jit(jax.vmap(fit, in_axes=(0, None, None, None))),
                      jax.jit(jax.vmap(head.predict, in_axes=(0, None)))),
            "weighted": (jax.jit(fit_weighted), predict),
            "weighted_folds": (jax.jit(jax.vmap(fit_weighted, in_axes=(None, None, None, None, 0))),
                               jax.jit(jax.vmap(head.predict)))}


def fold_of_groups(groups, n_folds: int = 2) -> np.ndarray:
    """Fold id of each sample, whole groups (locations) per fold, alternating by id.

    Args:
      groups: ``Int[Array, "n"]`` group id of each sample (the location).
      n_folds: number of folds (>= 2, at most the number of groups).

    Returns:
      ``int32 [n]`` fold ids in ``0..n_folds-1``: the k-th smallest group id goes to
      fold ``k % n_folds``, so every group's samples share one fold.
    """
    groups = np.asarray(groups)
    distinct, rank = np.unique(groups, return_inverse=True)
    if int(n_folds) < 2 or distinct.size < int(n_folds):
        raise ValueError(f"n_folds must be in [2, {distinct.size}] (the number of groups), got {n_folds}")
    return (rank.reshape(groups.shape) % int(n_folds)).astype(np.int32)


def out_of_fold_predictions(key, head: str | Head, inputs: tuple, labels, groups, *, n_folds: int = 5, hparams=None,
                            dnn_config: dnn.DNNConfig = dnn.DNNConfig(), batch_folds: bool = False,
                            return_scores: bool = False):
    """Predictions for every sample by a head fitted without that sample's group.

    Used to estimate a head's accuracy on the split it is trained on without the
    optimism of in-sample predictions (Theorem 1's prediction, ``jaxtrail analyze``):
    fold ``k``'s samples are predicted by one fit (one seed: the key
    :func:`fit_predict` gives its first seed) on the other folds (:func:`fold_of_groups`).

    A head that takes per-sample weights (every built-in head, ``supports_weights``) is
    fitted on all ``n`` samples with fold ``k``'s weighted 0, which is its fit on the
    other folds (to float rounding, the heads' docs), and predicts fold ``k``'s samples
    padded to the largest fold: every fold has the same shapes, so one compiled fit and
    one compiled prediction serve them all (folds of whole locations differ in size, and a
    fit compiled per size cost the fuse stage most of its time). Another head is fitted on
    each fold's training samples, one compiled fit per size. With ``batch_folds`` the fits
    are one ``jit(vmap(fit))`` call over the folds instead (over folds of one size for a
    head without weights); on 2 CPU cores the batched call took as long as the loop (the
    quick run's fusion split, every head), so the loop is the default.

    Args:
      key: PRNG key of the fits.
      head: a head, or a head name.
      inputs: tuple of per-view ``[n, d_v]`` arrays.
      labels: ``[n]`` class ids.
      groups: ``[n]`` group ids (locations); a group never spans two folds.
      n_folds: number of folds (docs/METHOD.md, Theorem 1: 5 by default).
      hparams: the head's hparams (``None``: defaults).
      dnn_config: static DNN choices.
      batch_folds: vmap the folds' fits (default False: one fit per fold).
      return_scores: also return each sample's class scores (``head.predict``'s, from the
        fit that did not see it), e.g. to calibrate the SVM's decision values
        (:mod:`jaxtrail.fusion.calibrate`).

    Returns:
      ``int32 [n]`` fused class ids; with ``return_scores``, ``(ids, Float32[Array, "n 3"])``.
    """
    head = _head(head, {"dnn": {"config": dnn_config}})
    labels = np.asarray(labels)
    check_inputs(inputs, labels, where="out-of-fold inputs")
    inputs = tuple(np.asarray(v, np.float32) for v in inputs)
    fold = fold_of_groups(groups, n_folds)
    fit_key = jax.random.split(key, 1)[0]
    pred = np.full(labels.shape, -1, np.int32)
    all_scores = np.zeros((labels.shape[0], 3), np.float32)
    if head.supports_weights:
        _weighted_folds(head, fit_key, inputs, labels, fold, int(n_folds), hparams, batch_folds, pred, all_scores)
    else:
        _folds_by_size(head, fit_key, inputs, labels, fold, int(n_folds), hparams, batch_folds, pred, all_scores)
    return (pred, all_scores) if return_scores else pred


def _weighted_folds(head, fit_key, inputs, labels, fold, n_folds, hparams, batch_folds, pred, all_scores):
    """Every fold's fit on all samples, its own weighted 0; its samples predicted padded to the largest fold."""
    weights = np.stack([(fold != k).astype(np.float32) for k in range(n_folds)])  # [K, n]
    x, y = tuple(jnp.asarray(v) for v in inputs), jnp.asarray(labels, jnp.int32)
    held = [np.flatnonzero(fold == k) for k in range(n_folds)]
    rows = max(h.size for h in held)
    padded = np.stack([np.pad(h, (0, rows - h.size), mode="edge") for h in held])  # [K, rows]: the last repeats
    if batch_folds:
        fit_many, predict_many = _programs(head)["weighted_folds"]
        params = fit_many(fit_key, x, y, hparams, jnp.asarray(weights))
        scores = np.asarray(predict_many(params, tuple(jnp.asarray(v[padded]) for v in inputs)))
    else:
        fit_one, predict = _programs(head)["weighted"]
        scores = np.stack([np.asarray(predict(fit_one(fit_key, x, y, hparams, jnp.asarray(weights[k])),
                                              tuple(jnp.asarray(v[padded[k]]) for v in inputs)))
                           for k in range(n_folds)])
    for k, h in enumerate(held):
        s = scores[k, :h.size]
        pred[h] = np.asarray(first_argmax(s), np.int32)
        all_scores[h] = s


def _folds_by_size(head, fit_key, inputs, labels, fold, n_folds, hparams, batch_folds, pred, all_scores):
    """Each fold's fit on its training samples: one compiled fit per training-set size."""

    def fit(k, x, y):
        return head.fit(k, x, y, hparams)

    fit_one, predict_one = jax.jit(fit), jax.jit(head.predict)
    fit_many = jax.jit(jax.vmap(fit, in_axes=(None, 0, 0)))
    predict_many = jax.jit(jax.vmap(head.predict))
    sizes = np.bincount(fold, minlength=n_folds)
    for size in np.unique(sizes):
        members = np.flatnonzero(sizes == size)
        chunks = [members] if batch_folds else [members[i:i + 1] for i in range(members.size)]
        for chunk in chunks:
            held = [fold == k for k in chunk]
            train_x = [tuple(v[~h] for v in inputs) for h in held]
            test_x = [tuple(v[h] for v in inputs) for h in held]
            train_y = [jnp.asarray(labels[~h], jnp.int32) for h in held]
            if len(chunk) == 1:
                scores = [predict_one(fit_one(fit_key, train_x[0], train_y[0]), test_x[0])]
            else:
                stack = lambda parts: jax.tree.map(lambda *a: jnp.stack(a), *parts)  # noqa: E731
                params = fit_many(fit_key, stack(train_x), jnp.stack(train_y))
                scores = list(predict_many(params, stack(test_x)))
            for h, s in zip(held, scores):
                pred[h] = np.asarray(first_argmax(s), np.int32)
                all_scores[h] = np.asarray(s, np.float32)


__all__ = [
    "Convergence",
    "FitPrediction",
    "HEADS",
    "Head",
    "INPUT_KEYS",
    "dnn",
    "fit_predict",
    "fold_of_groups",
    "join_views",
    "make",
    "out_of_fold_predictions",
    "select_inputs",
    "softmax",
    "svm",
]
