"""The fuse stage: train the fusion heads on extracted features, predict the test split.

Run by ``jaxtrail fuse`` (:mod:`jaxtrail.cli.fuse`) and by ``jaxtrail reproduce``.
Reads ``FEATURES_DIR/<split>.npz`` (docs/CONTRACTS.md), trains on the ``fusion``
split (falls back to ``train`` when absent, and says so: :func:`jaxtrail.contracts.fit_split`),
predicts ``test`` and writes, atomically, ``PRED_DIR/test.npz``, ``PRED_DIR/manifest.json``,
``PRED_DIR/heads.npz`` (each head's first seed, for the latency stage and the closed loop),
and from the split the heads train on ``PRED_DIR/fusion.npz`` (each head's out-of-fold
predictions, for Theorem 1's prediction), and each DNN's training curve (every seed) as TensorBoard
event files in ``PRED_DIR/tb/`` (:func:`write_curves`). The work is :func:`fit_predict_all`, every (head, input)
pair through :func:`jaxtrail.fusion.fit_predict` (all seeds in one compiled call; a head whose fit
ignores the key, the SVM, is one deterministic fit, recorded as one seed).
The gate threshold is not chosen here but by the threshold stage
(:mod:`jaxtrail.stages.threshold`), so the heads never refit for an analysis option.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import time
from collections.abc import Mapping, Sequence

import jax
import numpy as np

from jaxtrail import contracts, fusion, io, labels, tracking
from jaxtrail.fusion import calibrate, dnn
from jaxtrail.fusion._common import first_argmax
from jaxtrail.configs import FusionConfig

_log = logging.getLogger(__name__)

# Copied from the features' test split into PRED_DIR/test.npz.
COPIED_KEYS = ("label", "location", "limited_view", "ground_probs", "aerial_probs", "ground_confidence", "index")


@dataclasses.dataclass(frozen=True)
class ComboResult:
    """Test-split output of one (head, input) pair over all seeds.

    Attributes:
      name: ``"<head>_<input>"``, e.g. ``"svm_decision"``.
      head: head name.
      input: input kind.
      scores: ``float32 [S, N, 3]`` scores of each seed (``S = 1`` where ``shared_fit``).
      pred: ``int32 [S, N]`` first argmax of ``scores``.
      fit_seconds: wall seconds of the one compiled fit call that fitted all seeds
        (compilation excluded).
      compile_seconds: seconds spent compiling that call.
      shared_fit: True when the head ignores the key (``Head.uses_key`` False): its fit is
        deterministic, so it was fitted once and that one fit stands for every seed.
      convergence: ``{"steps", "residual", "converged"}`` lists, one entry per seed
        (:class:`~jaxtrail.fusion.head.Convergence`).
      train_accuracy: each seed's accuracy on the split it was fitted on (in sample: did
        the head learn at all; the out-of-fold predictions estimate its accuracy).
      input_values: values per sample the head was fitted on (the views' widths summed:
        6 for decisions, 8,192 for two AlexNet FC7 features).
      params: the first seed's fitted parameters (what the closed loop drives with).
      seeds_requested: the seeds asked for (``fusion.seeds``; 0: ``S``).
      curves: ``float32 [S, E]`` each seed's training error per epoch (the DNN's; NaN after
        its stop), or None for a head that records no curve.
    """

    name: str
    head: str
    input: str
    scores: np.ndarray
    pred: np.ndarray
    fit_seconds: float
    compile_seconds: float
    shared_fit: bool
    convergence: dict = dataclasses.field(default_factory=dict)
    train_accuracy: tuple = ()
    input_values: int = 0
    params: object = None
    seeds_requested: int = 0
    curves: np.ndarray | None = None


def fit_predict_all(
    key,
    train: Mapping[str, np.ndarray],
    test: Mapping[str, np.ndarray],
    *,
    heads: Sequence[str | fusion.Head] = ("svm", "softmax", "dnn"),
    input_kinds: Sequence[str] = ("decision", "feature"),
    num_seeds: int = 5,
    hparams: Mapping[str, object] | None = None,
    dnn_config: dnn.DNNConfig = dnn.DNNConfig(),
    clock=time.perf_counter,
    log=None,
) -> list[ComboResult]:
    """Every (head, input kind) pair: fit on ``train`` for all seeds, score ``test``.

    A head whose fit ignores the key (the SVM) is fitted once: its result holds one seed
    (``shared_fit``), and a warning that it did not converge is given once, for that fit.

    Args:
      key: root PRNG key (each pair uses the same seed keys).
      train: features split the heads train on (``label`` and the input arrays).
      test: features split to predict.
      heads: heads, or head names (a name's head gets ``dnn_config`` for the DNN).
      input_kinds: ``"decision"`` and/or ``"feature"``.
      num_seeds: seeds per pair.
      hparams: optional ``{head name: hparams}`` overrides.
      dnn_config: static DNN choices.
      clock: timer.
      log: optional ``str -> None`` progress callback.

    Returns:
      One :class:`ComboResult` per pair, heads outer, input kinds inner.

    Raises:
      ValueError: unknown head or kind, missing arrays, bad values.
    """
    hparams = dict(hparams or {})
    names = [h.name if isinstance(h, fusion.Head) else h for h in heads]
    unknown = [h for h in names if h not in fusion.HEADS] + [h for h in hparams if h not in fusion.HEADS]
    if unknown:
        raise ValueError(f"unknown head(s) {unknown}; choose from {sorted(fusion.HEADS)}")
    if "label" not in train:
        raise ValueError("train split: missing array 'label'")
    results = []
    for head_name, head in zip(names, heads):
        head = fusion._head(head, {"dnn": {"config": dnn_config}})
        for kind in input_kinds:
            name = f"{head_name}_{kind}"
            train_inputs = fusion.select_inputs(train, kind, "train split")
            test_inputs = fusion.select_inputs(test, kind, "test split")
            fitted = fusion.fit_predict(key, head, train_inputs, train["label"], test_inputs,
                                 num_seeds=num_seeds, hparams=hparams.get(head_name), clock=clock)
            scores, fit_s, compile_s, shared, convergence = fitted[:5]
            pred = np.asarray(first_argmax(scores), np.int32)
            fits = (f"one fit (deterministic: the fit ignores the key, so it stands for all {num_seeds} seed(s))"
                    if shared else f"{num_seeds} seed(s)")
            if log is not None:
                log(f"{name}: fit {fit_s:.2f} s for {fits} (compile {compile_s:.1f} s), "
                    f"training accuracy {np.mean(fitted.train_accuracy):.4f}")
            stuck = np.flatnonzero(~convergence.converged)
            if stuck.size and shared:
                _log.warning(f"{name}: its one (deterministic) fit did not converge (its solver stopped at its cap: "
                             f"steps {int(convergence.steps[0])}, residual {float(convergence.residual[0]):.3g})")
            elif stuck.size:
                _log.warning(f"{name}: seed(s) {stuck.tolist()} did not converge (their solver stopped at its cap: "
                             f"steps {convergence.steps[stuck].tolist()}, residual "
                             f"{[float(f'{r:.3g}') for r in convergence.residual[stuck]]})")
            results.append(ComboResult(name, head_name, kind, scores, pred, fit_s, compile_s, shared,
                                       {k: v.tolist() for k, v in convergence._asdict().items()},
                                       tuple(float(a) for a in fitted.train_accuracy),
                                       int(sum(np.shape(v)[1] for v in train_inputs)), fitted.params,
                                       int(num_seeds), fitted.curves))
    return results


def write_curves(out_dir: str | os.PathLike, results: Sequence[ComboResult]) -> list[str]:
    """Each head's training curve (the DNN's error per epoch, every seed) as TensorBoard scalars
    ``train/loss`` in ``out_dir/tb/<combo>/seed-<s>`` (:mod:`jaxtrail.tracking`; epochs after the
    early stop left out). Returns the folders written (none for heads that record no curve)."""
    written = []
    for r in results:
        for s, curve in enumerate(() if r.curves is None else r.curves):
            written.append(tracking.write_scalars(os.path.join(out_dir, tracking.EVENTS_DIR, r.name, f"seed-{s}"),
                                                  {"train/loss": curve}))
    return written


def check_trainable(split: dict, where: str) -> None:
    """A head needs at least two classes to learn from: raises ``ValueError`` naming ``where``."""
    present = np.unique(split["label"])
    if present.size < 2:
        raise ValueError(f"{where}: every training label is {labels.CLASS_NAMES[int(present[0])]}; "
                         "the fusion heads need at least two classes")


def write_predictions(out_dir: str, results, test: dict, manifest_extra: dict,
                      calibration: dict | None = None) -> None:
    """Writes ``test.npz``, ``heads.npz`` (with ``calibration__<name>``, the SVM's probability
    slope, for each combo of ``calibration``) then ``manifest.json`` (each atomically)."""
    os.makedirs(out_dir, exist_ok=True)
    arrays = {k: test[k] for k in COPIED_KEYS}
    for r in results:
        arrays[f"scores__{r.name}"] = r.scores.astype(np.float32)
        arrays[f"pred__{r.name}"] = r.pred.astype(np.int32)
    io.write_with(os.path.join(out_dir, contracts.TEST_FILE), lambda f: np.savez(f, **arrays))
    heads = {}
    for r in results:
        if r.params is not None:
            heads.update(contracts.head_arrays(r.name, r.params))
    for name, slope in (calibration or {}).items():
        heads[f"calibration__{name}"] = np.float32(slope)
    io.write_with(os.path.join(out_dir, contracts.HEADS_FILE), lambda f: np.savez(f, **heads))
    combos = []
    for r in results:
        seeds = int(r.scores.shape[0])
        combos.append({
            "name": r.name,
            "head": r.head,
            "input": r.input,
            "input_values": r.input_values,
            "seeds": seeds,
            "seeds_requested": int(getattr(r, "seeds_requested", 0) or seeds),
            # The head ignores the key: one fit stands for every seed (recorded as one seed).
            "deterministic": bool(r.shared_fit),
            # One compiled call fits all seeds (vmapped); each seed is given its share.
            "fit_seconds": [r.fit_seconds / seeds] * seeds,
            "fit_seconds_total": r.fit_seconds,
            "compile_seconds": r.compile_seconds,
            "fit_mode": "shared" if r.shared_fit else "vmapped",
            "convergence": r.convergence,
            "train_accuracy": list(r.train_accuracy),
        })
    manifest = {"combos": combos, **manifest_extra}
    io.write_json(os.path.join(out_dir, contracts.MANIFEST_FILE), manifest)


def out_of_fold_folds(train: dict, fusion_cfg: FusionConfig, where: str, log=_log.info) -> dict:
    """The folds of the out-of-fold predictions: ``fusion.out_of_fold_folds``, or the number
    of locations of ``train`` where it has fewer (logged), and what each fold holds.

    Returns:
      ``{"folds", "requested", "locations", "limited_view_locations", "pairs"}``: the folds
      used, the folds asked for, and per fold its locations, limited-view locations and pairs
      (a fold that holds no limited-view location of a split that has some is logged: its
      pairs are then predicted by a head fitted on every limited-view location, while the
      other folds' heads see only some).

    Raises:
      ValueError: the split has fewer than two locations.
    """
    location = np.asarray(train["location"])
    limited = np.asarray(train["limited_view"], bool)
    n_locations = int(np.unique(location).size)
    folds = min(int(fusion_cfg.out_of_fold_folds), n_locations)
    if folds < 2:
        raise ValueError(f"{where}: the out-of-fold predictions need at least two locations, got {n_locations}")
    if folds < fusion_cfg.out_of_fold_folds:
        log(f"fuse: {where} has {n_locations} locations; {folds} out-of-fold folds instead of "
            f"{fusion_cfg.out_of_fold_folds}")
    fold = fusion.fold_of_groups(location, folds)
    per_fold = {"locations": [], "limited_view_locations": [], "pairs": []}
    for k in range(folds):
        held = fold == k
        per_fold["locations"].append(int(np.unique(location[held]).size))
        per_fold["limited_view_locations"].append(int(np.unique(location[held & limited]).size))
        per_fold["pairs"].append(int(held.sum()))
    empty = [k for k, n in enumerate(per_fold["limited_view_locations"]) if n == 0]
    if limited.any() and empty:
        log(f"fuse: out-of-fold fold(s) {empty} of {folds} hold no limited-view location")
    return {"folds": folds, "requested": int(fusion_cfg.out_of_fold_folds), **per_fold}


def write_fusion_split(out_dir: str, train: dict, train_split: str, fusion_cfg: FusionConfig, *, seed: int,
                       log=_log.info, folds: int | None = None, clock=time.perf_counter) -> dict:
    """Writes ``fusion.npz``: the training split's copied keys, ``oof__<name>`` [N] and the
    out-of-fold class scores ``oof_scores__<name>`` [N, 3].

    ``folds``: the number of location folds (None: ``fusion_cfg.out_of_fold_folds``).
    Returns ``{"accuracy": {combo: out-of-fold accuracy}, "seconds": {combo: seconds},
    "calibration": {combo: slope}}``, the slope of :func:`jaxtrail.fusion.calibrate.fit_slope`
    on the out-of-fold scores of each head whose scores are not probabilities (the SVM).
    """
    folds = int(fusion_cfg.out_of_fold_folds if folds is None else folds)
    arrays = {k: train[k] for k in COPIED_KEYS}
    accuracy, seconds, calibration = {}, {}, {}
    for name in fusion_cfg.heads:
        section = fusion_cfg.section(name)
        for kind in fusion_cfg.inputs:
            inputs = fusion.select_inputs(train, kind, f"{train_split} split")
            start = clock()
            head = section.head()
            arrays[f"oof__{name}_{kind}"], scores = fusion.out_of_fold_predictions(
                jax.random.key(seed), head, inputs, train["label"], train["location"],
                n_folds=folds, hparams=section.hparams(), return_scores=True)
            arrays[f"oof_scores__{name}_{kind}"] = scores
            if not head.scores_are_probabilities:
                # Probabilities for the controller (docs/METHOD.md, control): one slope on
                # decision values the heads did not train on; it keeps the head's argmax.
                calibration[f"{name}_{kind}"] = float(calibrate.fit_slope(scores, train["label"]))
            seconds[f"{name}_{kind}"] = clock() - start
            accuracy[f"{name}_{kind}"] = float(np.mean(arrays[f"oof__{name}_{kind}"] == train["label"]))
            log(f"fuse: {name}_{kind} out-of-fold accuracy on {train_split} ({folds} folds): "
                f"{accuracy[f'{name}_{kind}']:.4f} ({seconds[f'{name}_{kind}']:.1f} s)")
    io.write_with(os.path.join(out_dir, contracts.FUSION_FILE), lambda f: np.savez(f, **arrays))
    return {"accuracy": accuracy, "seconds": seconds, "calibration": calibration}


def fuse_features(features_dir: str, out_dir: str, fusion_cfg: FusionConfig = FusionConfig(), *, seed: int = 0,
                  log=_log.info, run_dir: str | None = None) -> dict:
    """Trains the heads on ``features_dir``'s fusion split, predicts its test split, writes
    ``out_dir`` (the predictions contract) and returns the manifest's extra fields.

    Args:
      features_dir: FEATURES_DIR of the extraction.
      out_dir: PRED_DIR to write.
      fusion_cfg: heads, inputs, seeds and each head's options.
      seed: root seed of the heads.
      log: progress messages.
      run_dir: the run folder when the fit is a stage of one: ``features_dir`` is recorded in
        the manifest relative to it (:func:`jaxtrail.contracts.run_relative`); None: absolute.
    """
    train_split, train = contracts.read_fit_split(features_dir)
    if train_split != "fusion":
        log(f"fuse: {features_dir}/fusion.npz not found; training the heads on the 'train' split instead")
    check_trainable(train, os.path.join(features_dir, f"{train_split}.npz"))
    test = contracts.read_features(features_dir, "test")
    heads = [fusion_cfg.section(name).head() for name in fusion_cfg.heads]
    hparams = {name: fusion_cfg.section(name).hparams() for name in fusion_cfg.heads}
    results = fit_predict_all(
        jax.random.key(seed), train, test, heads=heads, input_kinds=fusion_cfg.inputs,
        num_seeds=fusion_cfg.seeds, hparams=hparams, log=lambda m: log(f"fuse: {m}"),
    )
    extra = {
        "features_dir": (contracts.run_relative(features_dir, run_dir) if run_dir is not None
                         else os.path.abspath(features_dir)),
        "train_split": train_split,
        "test_split": "test",
        "root_seed": seed,
        "fusion_config": dataclasses.asdict(fusion_cfg),
    }
    folds = out_of_fold_folds(train, fusion_cfg, os.path.join(features_dir, f"{train_split}.npz"), log=log)
    extra["out_of_fold_folds"] = folds["folds"]
    os.makedirs(out_dir, exist_ok=True)
    written = write_fusion_split(out_dir, train, train_split, fusion_cfg, seed=seed, log=log, folds=folds["folds"])
    extra["out_of_fold"] = {**folds, **written, "seconds_total": float(sum(written["seconds"].values()))}
    write_predictions(out_dir, results, test, extra, calibration=written["calibration"])
    write_curves(out_dir, results)
    log(f"fuse: wrote {out_dir}/test.npz, fusion.npz, heads.npz, manifest.json ({len(results)} combos)")
    return extra


# The fuse stage of jaxtrail reproduce (jaxtrail.pipeline.STAGES).
INPUTS = ("extract",)
SECTIONS = ("fusion", "seed")


def run(cfg, inputs: dict, out, ctx) -> None:
    """:func:`fuse_features` on the extraction."""
    fuse_features(str(inputs["extract"]), str(out), cfg.fusion, seed=cfg.seed, log=ctx.log,
                  run_dir=os.path.dirname(os.path.abspath(out)))


__all__ = [
    "COPIED_KEYS",
    "ComboResult",
    "check_trainable",
    "fit_predict_all",
    "fuse_features",
    "out_of_fold_folds",
    "write_curves",
    "write_fusion_split",
    "write_predictions",
]
