"""The analyze stage: the accuracy/threshold surface, the theorem tables, the threshold.

Run by ``jaxtrail analyze`` (:mod:`jaxtrail.cli.analyze`) and by ``jaxtrail reproduce``.
Reads a fusion stage's output (``PRED_DIR/manifest.json``, ``test.npz``, and where
present ``fusion.npz``, docs/CONTRACTS.md), the threshold stage's ``threshold.json`` and,
optionally, the latency stage's ``summary.json``, and writes, atomically, into ``out_dir``:

* ``surface.json``: accuracy over thresholds x limited-view locations for every combo
  and seed, and the gate's and Theorem 1's quantities (``jaxtrail.surface.Surface``);
* ``theorems.json``: the Theorem 1 table (basic set and all locations), its condition
  checked at the run's threshold, ``analysis.theorem1_thresholds`` and 1, Theorem 1 as a
  prediction from the fusion split, and the Theorem 2 table;
* ``threshold.json``: the run's eq. 7 threshold (chosen by the threshold stage on the
  heads' training split) with its curves.

The work is :func:`analyze_predictions` (arrays in, JSON-ready dicts out), on the kernels of
:mod:`jaxtrail.analysis`, :mod:`jaxtrail.surface` and :mod:`jaxtrail.theory`; :func:`analyze_dir`
reads and writes the files.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Mapping, Sequence

import jax
import numpy as np

from jaxtrail import analysis, contracts, io, labels, paper, theory
from jaxtrail.surface import _BATCHED_FIELDS, gated_surface, limited_location_index

_log = logging.getLogger(__name__)

OUTPUT_FILES = ("surface.json", "theorems.json", "threshold.json")


_REQUIRED_KEYS = ("label", "location", "limited_view", "ground_probs", "ground_confidence")


def _tolist(x) -> Any:
    """JSON-ready nested lists; non-finite floats become None (JSON has no inf)."""
    arr = np.asarray(x)
    if np.issubdtype(arr.dtype, np.floating):
        out = np.round(arr.astype(np.float64), 7).astype(object)
        out[~np.isfinite(arr)] = None
        return out.tolist()
    return arr.tolist()


def _fused_rows(arrays: Mapping[str, np.ndarray], prefix: str, combos: list[dict], where: str) -> dict:
    out = {}
    for combo in combos:
        key = f"{prefix}{combo['name']}"
        if key in arrays:
            out[combo["name"]] = np.asarray(arrays[key]).astype(np.int32)
    return out


def _binomial_se(p: float, n: float) -> float:
    return float(np.sqrt(max(p * (1 - p), 0.0) / n)) if n > 0 else float("nan")


def _train_accuracy(manifest: Mapping[str, Any] | None) -> dict:
    """``{combo: mean in-sample training accuracy over seeds}`` from the manifest (where recorded)."""
    out = {}
    for combo in (manifest or {}).get("combos", []):
        values = combo.get("train_accuracy")
        if values:
            out[combo["name"]] = float(np.mean(values))
    return out


def _theorem1_prediction(fusion_arrays, arrays, combos, threshold: float, limited_location,
                         manifest: Mapping[str, Any] | None = None) -> list[dict]:
    """Theorem 1 as a prediction: the gate's rates and the fusion accuracies on the
    fusion split (out-of-fold), with the ground accuracy G measured on the test split
    (the theorem gives H from G), predict H on the test split; against H measured there.

    Each row also gives the heads' accuracies three ways, to show how much of the
    prediction's error is the out-of-fold heads' smaller training sets: ``F`` (the
    out-of-fold heads on the fusion split, each fitted on ``(k - 1) / k`` of its
    locations, ``n_folds`` = k from the manifest), ``F_test`` (the final heads, fitted on
    the whole fusion split, on the test split, mean over seeds) and ``train_accuracy``
    (the final heads in sample on the whole fusion split, from the manifest; None where
    absent)."""
    f_label = np.asarray(fusion_arrays["label"])
    f_conf = np.asarray(fusion_arrays["ground_confidence"], np.float32)
    f_ground_correct = analysis.first_argmax(np.asarray(fusion_arrays["ground_probs"])) == f_label
    f_limited = np.asarray(fusion_arrays["limited_view"], bool)
    t_label = np.asarray(arrays["label"])
    t_conf = np.asarray(arrays["ground_confidence"], np.float32)
    t_ground_correct = analysis.first_argmax(np.asarray(arrays["ground_probs"])) == t_label
    oof = _fused_rows(fusion_arrays, "oof__", combos, "fusion.npz")
    n_folds = (manifest or {}).get("out_of_fold_folds")
    train_accuracy = _train_accuracy(manifest)
    rows = []
    for combo in combos:
        if combo["name"] not in oof:
            continue
        for subset, f_mask, t_mask in (("basic", ~f_limited, limited_location < 0),
                                       ("all", np.ones_like(f_limited), np.ones_like(t_label, bool))):
            est = jax.device_get(theory.gate_rates(f_conf, f_ground_correct, oof[combo["name"]] == f_label,
                                                   threshold, f_mask))
            measured = jax.device_get(theory.gate_rates(t_conf, t_ground_correct, combo["pred"] == t_label[None],
                                                        threshold, t_mask))
            G = float(measured.G)
            predicted = float(theory.theorem1_two_rate(G, est.p_c, est.p_w, est.F_c, est.F_w))
            papers = float(theory.theorem1_accuracy(G, est.p_w, est.F))
            h = float(np.mean(measured.H))
            se_measured = _binomial_se(h, float(measured.n))
            se_predicted = _binomial_se(predicted, float(est.n))
            se = float(np.hypot(se_measured, se_predicted))
            rows.append({
                "combo": combo["name"], "subset": subset, "threshold": float(threshold),
                "n_fusion": int(est.n), "n_test": int(measured.n),
                "G": G, "G_fusion": float(est.G), "mu": float(est.mu), "p_c": float(est.p_c),
                "p_w": float(est.p_w),
                "F": float(est.F), "F_c": float(est.F_c), "F_w": float(est.F_w),
                "H_predicted": predicted, "H_papers": papers, "H_measured": h,
                "H_measured_seeds": _tolist(measured.H),
                "se_measured": se_measured, "se_predicted": se_predicted,
                "error": predicted - h, "z": (predicted - h) / se if se > 0 else None,
                "papers_error": papers - h,
                "n_folds": None if n_folds is None else int(n_folds),
                "F_test": float(np.mean(measured.F)),
                "train_accuracy": train_accuracy.get(combo["name"]),
            })
    return rows


def analyze_predictions(
    arrays: Mapping[str, np.ndarray],
    manifest: Mapping[str, Any] | None = None,
    *,
    thresholds: Sequence[float] | np.ndarray | None = None,
    fusion_arrays: Mapping[str, np.ndarray] | None = None,
    threshold_choice: Mapping[str, Any] | None = None,
    latency: Mapping[str, Any] | None = None,
    theorem1_thresholds: Sequence[float] = analysis.THEOREM1_THRESHOLDS,
    eq7_min_count: int = theory.EQ7_MIN_COUNT,
    eq7_smoothing: float = theory.EQ7_SMOOTHING,
) -> dict[str, dict]:
    """The surface, the theorem tables and the threshold of a fusion stage's output.

    One surface pass covers every combo and seed (their rows are stacked).

    Args:
      arrays: the arrays of ``PRED_DIR/test.npz`` (docs/CONTRACTS.md): ``pred__<name>``
        ``Int[Array, "S N"]``, ``label``, ``location``, ``limited_view``,
        ``ground_probs`` ``[N, 3]``, ``ground_confidence`` ``[N]``.
      manifest: ``PRED_DIR/manifest.json`` as a dict, or None (combos found from keys).
      thresholds: the gate thresholds of the surface; default 0.00, 0.01, ..., 1.00.
      fusion_arrays: ``PRED_DIR/fusion.npz`` (the heads' training split with each
        head's out-of-fold ``oof__<name>``), or None: no Theorem 1 prediction.
      threshold_choice: the threshold stage's ``threshold.json`` (the run's eq. 7 threshold). None:
        chosen here by :func:`jaxtrail.theory.eq7_choice` on ``fusion_arrays``, or, if
        those are absent too, on the test split (marked ``"split": "test"``).
      latency: the latency stage's ``summary.json`` (``kinds``: per input kind ``l_g``,
        ``l_extra``, ``l_f`` = the measured always-fusing mean, ``mu``, ``gated_mean``),
        or None: Theorem 2 with the papers' l_g and l_f and this run's mu.
      theorem1_thresholds: thresholds of Theorem 1's condition rows beside the chosen one
        and 1 (nearest surface value; :func:`jaxtrail.analysis.theorem1_condition`).
      eq7_min_count, eq7_smoothing: eq. 7's least count and smoothing, where the threshold
        is chosen here (no ``threshold_choice``).

    Returns:
      ``{"surface": ..., "theorems": ..., "threshold": ...}``, each a JSON-ready dict
      (lists of numbers; infinities as None).

    Raises:
      ValueError: a missing key or a shape that does not fit, naming it.
    """
    for key in _REQUIRED_KEYS:
        if key not in arrays:
            raise ValueError(f"predictions: test.npz lacks the array {key!r}")
        if fusion_arrays is not None and key not in fusion_arrays:
            raise ValueError(f"predictions: fusion.npz lacks the array {key!r}")
    label = np.asarray(arrays["label"])
    n = label.shape[0] if label.ndim == 1 else -1
    ground_probs = np.asarray(arrays["ground_probs"])
    if ground_probs.shape != (n, 3):
        raise ValueError(f"predictions: ground_probs must have shape [{n}, 3], got {ground_probs.shape}")
    confidence = np.asarray(arrays["ground_confidence"], np.float32)
    if confidence.shape != (n,):
        raise ValueError(f"predictions: ground_confidence must have shape [{n}], got {confidence.shape}")
    labels.check_labels(label, where="predictions: test.npz 'label'")
    contracts.check_probabilities(ground_probs, "predictions: test.npz 'ground_probs'")
    if not np.all(np.isfinite(confidence)):
        raise ValueError("predictions: test.npz 'ground_confidence' holds NaN or inf")
    if fusion_arrays is not None:
        labels.check_labels(fusion_arrays["label"], where="predictions: fusion.npz 'label'")
        contracts.check_probabilities(fusion_arrays["ground_probs"], "predictions: fusion.npz 'ground_probs'")
    thresholds = analysis.DEFAULT_THRESHOLDS if thresholds is None else np.asarray(thresholds, np.float64)
    limited_location, n_locations = limited_location_index(arrays["location"], arrays["limited_view"])
    location_ids = np.unique(np.asarray(arrays["location"])[np.asarray(arrays["limited_view"], bool)])
    ground_pred = analysis.first_argmax(ground_probs)
    combos = contracts.prediction_combos(arrays, manifest)
    rows = np.concatenate([c["pred"] for c in combos], axis=0).astype(np.int32)

    # The run's one threshold (DL-Cooper eq. 7), chosen on the heads' training split.
    if threshold_choice is None:
        options = {"min_count": eq7_min_count, "smoothing": eq7_smoothing, "thresholds": thresholds}
        fit_split = str((manifest or {}).get("train_split", "fusion"))  # the split fusion.npz copies
        threshold_choice = (analysis.choose_threshold(fusion_arrays, fit_split, **options) if fusion_arrays is not None
                            else analysis.choose_threshold(arrays, "test", **options))
    chosen = float(threshold_choice["threshold"])
    # The surface always holds the chosen threshold and 1 (Table 3: every pair fused).
    thresholds = np.unique(np.concatenate([thresholds, [chosen, 1.0]]))

    surface = jax.device_get(
        gated_surface(confidence, ground_pred, rows, label, limited_location, thresholds, n_locations)
    )
    gate = {
        "n_samples": _tolist(surface.n_samples),
        "ground_accuracy": _tolist(surface.ground_accuracy),
        "fusion_rate": _tolist(surface.fusion_rate),
        "gate_error_rate": _tolist(surface.gate_error_rate),
        "correct_sent_rate": _tolist(surface.correct_sent_rate),
        "wrong_kept_rate": _tolist(surface.wrong_kept_rate),
        "min_fusion_accuracy": _tolist(surface.min_fusion_accuracy),
        "share_psi_one": {"basic": float(np.mean(confidence[limited_location < 0] >= 1.0)),
                          "all": float(np.mean(confidence >= 1.0))},
    }
    per_head = ("accuracy",) + _BATCHED_FIELDS[1:]
    surface_combos, theorem1_rows = [], []
    start = 0
    for combo in combos:
        stop = start + combo["pred"].shape[0]
        entry = {k: v for k, v in combo.items() if k != "pred"}
        entry["seeds"] = int(stop - start)
        for name in per_head:
            values = np.asarray(getattr(surface, name))[start:stop]
            entry[name] = _tolist(values)
        accuracy = np.asarray(surface.accuracy)[start:stop]
        entry["accuracy_mean"] = _tolist(accuracy.mean(0))
        entry["accuracy_std"] = _tolist(accuracy.std(0))
        surface_combos.append(entry)
        # Theorem 1 table, mean over seeds, on the basic set (k = 0) and on all (k = L).
        # p is the papers' p = p_w; the two-rate H is an identity on the same samples.
        for k in sorted({0, n_locations}):
            theorem1_rows.append(
                {
                    "combo": combo["name"],
                    "locations": int(k),
                    "threshold": _tolist(thresholds),
                    "G": float(surface.ground_accuracy[k]),
                    "mu": _tolist(surface.fusion_rate[:, k]),
                    "p": _tolist(surface.wrong_kept_rate[:, k]),
                    "p_c": _tolist(surface.correct_sent_rate[:, k]),
                    "p_w": _tolist(surface.wrong_kept_rate[:, k]),
                    "F": float(np.asarray(surface.fusion_accuracy)[start:stop, k].mean()),
                    "F_c": _tolist(np.asarray(surface.fusion_accuracy_correct_sent)[start:stop, :, k].mean(0)),
                    "F_w": _tolist(np.asarray(surface.fusion_accuracy_wrong_sent)[start:stop, :, k].mean(0)),
                    "H_measured": _tolist(accuracy[:, :, k].mean(0)),
                    "H_papers": _tolist(np.asarray(surface.theorem1_papers)[start:stop, :, k].mean(0)),
                    "H_two_rate": _tolist(np.asarray(surface.theorem1_two_rate)[start:stop, :, k].mean(0)),
                    "min_fusion_accuracy": _tolist(surface.min_fusion_accuracy[:, k]),
                    "max_false_positive_rate": float(
                        np.asarray(surface.max_false_positive_rate)[start:stop, k].mean()
                    ),
                }
            )
        start = stop

    i_chosen = int(np.flatnonzero(thresholds == chosen)[0])
    theorem2 = {"threshold": chosen, "rows": []}
    kinds = (latency or {}).get("kinds") or {}
    if kinds:
        theorem2["source"] = "measured"
        for kind, values in kinds.items():
            row = analysis.theorem2_table(values["l_g"], values["l_f"], values["mu"], l_extra=values.get("l_extra"),
                                 measured_s=values.get("gated_mean"))
            theorem2["rows"].append({"input": kind, **row})
    else:
        theorem2["source"] = "paper"
        mu = float(np.asarray(surface.fusion_rate)[i_chosen, n_locations])
        row = analysis.theorem2_table(paper.THEOREM2_EXAMPLE["ground_latency_s"], paper.THEOREM2_EXAMPLE["fusion_latency_s"],
                             mu)
        theorem2["rows"].append({"input": "paper", **row})

    prediction = []
    if fusion_arrays is not None:
        prediction = _theorem1_prediction(fusion_arrays, arrays, combos, chosen, limited_location, manifest)

    return {
        "surface": {
            "thresholds": _tolist(thresholds),
            "n_locations": int(n_locations),
            "location_ids": _tolist(location_ids),
            "columns": "k = basic set + limited-view locations 0..k-1",
            "gate_rule": "fuse where psi < threshold; a threshold of one or more fuses every pair",
            "gate": gate,
            "combos": surface_combos,
        },
        "theorems": {
            "theorem1": theorem1_rows,
            "theorem1_condition": analysis.theorem1_condition(theorem1_rows, chosen, theorem1_thresholds),
            "theorem1_prediction": prediction,
            "theorem1_paper_check": {
                "G": paper.THEOREM1_EXAMPLE["G"],
                "F": paper.THEOREM1_EXAMPLE["F"],
                "max_false_positive_rate": float(theory.theorem1_max_false_positive(
                    paper.THEOREM1_EXAMPLE["G"], paper.THEOREM1_EXAMPLE["F"])),
            },
            "theorem2": theorem2,
        },
        "threshold": dict(threshold_choice),
    }


def analysis_config(analysis_cfg=None):
    """The analysis section to use: ``analysis_cfg``, else the defaults (the quick profile's)."""
    from jaxtrail import configs

    return configs.AnalysisConfig() if analysis_cfg is None else analysis_cfg


def analyze_dir(pred_dir, out_dir, *, threshold_dir=None, thresholds=None, latency_summary=None, log=None,
                analysis_cfg=None) -> dict:
    """Analyses ``pred_dir`` and writes the three JSON files into ``out_dir``; returns them.

    ``threshold_dir``: the folder of the threshold stage's ``threshold.json`` (None: the one
    in ``pred_dir`` if there is one, else eq. 7 is applied here to ``pred_dir``'s
    ``fusion.npz`` with ``analysis_cfg``'s options). ``latency_summary`` is the latency stage's
    ``summary.json`` path (None: Theorem 2 with the papers' latencies). ``analysis_cfg``: the
    analysis section (Theorem 1's extra thresholds, eq. 7's options where the threshold is
    chosen here); None: the defaults.
    """
    log = log or _log.info

    arrays, manifest = contracts.read_predictions(pred_dir)
    analysis_cfg = analysis_config(analysis_cfg)
    fusion_arrays = contracts.read_fusion_split(pred_dir)
    if threshold_dir is None and (Path(pred_dir) / contracts.THRESHOLD_FILE).is_file():
        threshold_dir = pred_dir
    choice = None if threshold_dir is None else contracts.read_threshold(threshold_dir)
    latency = None if latency_summary is None else contracts.read_latency_summary(latency_summary)
    result = analyze_predictions(arrays, manifest, thresholds=thresholds, fusion_arrays=fusion_arrays,
                                 threshold_choice=choice, latency=latency,
                                 theorem1_thresholds=analysis_cfg.theorem1_thresholds,
                                 eq7_min_count=analysis_cfg.eq7_min_count, eq7_smoothing=analysis_cfg.eq7_smoothing)
    out = Path(out_dir)
    for name, key in zip(OUTPUT_FILES, ("surface", "theorems", "threshold")):
        io.write_json(out / name, result[key], compact=True)
    combos = result["surface"]["combos"]
    n_locations = result["surface"]["n_locations"]
    log(f"analyze: {len(combos)} combos, {len(result['surface']['thresholds'])} thresholds, "
        f"{n_locations} limited-view locations -> {out}")
    for combo in combos:
        mean = np.asarray(combo["accuracy_mean"], dtype=float)
        log(f"  {combo['name']}: accuracy at the largest threshold {mean[-1, 0]:.4f} (basic), "
            f"{mean[-1, -1]:.4f} (basic + {n_locations} locations)")
    log(f"  eq. 7 threshold (chosen on {result['threshold']['split']}): {result['threshold']['threshold']:.2f}")
    return result


# The analyze stage of jaxtrail reproduce (jaxtrail.pipeline.STAGES).
INPUTS = ("fuse", "threshold", "latency")
SECTIONS = ("analysis",)


def run(cfg, inputs: dict, out, ctx) -> None:
    """:func:`analyze_dir` with the run's threshold and measured latencies."""
    analyze_dir(str(inputs["fuse"]), str(out), threshold_dir=inputs["threshold"],
                thresholds=cfg.analysis.thresholds(),
                latency_summary=str(Path(inputs["latency"]) / contracts.LATENCY_SUMMARY_FILE), log=ctx.log,
                analysis_cfg=cfg.analysis)


__all__ = ["OUTPUT_FILES", "analysis_config", "analyze_dir", "analyze_predictions"]
