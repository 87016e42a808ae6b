"""The checked, derived view of the loaded inputs that every section's ``compute`` reads.

Needs :mod:`jaxtrail.report.inputs` (``ReportInputs``), ``jaxtrail.labels``,
``jaxtrail.paper`` and ``jaxtrail.surface`` (the limited-view column order).
"""

from __future__ import annotations

from typing import Any, Mapping, NamedTuple, Sequence

import numpy as np

from jaxtrail import contracts, labels, paper
from jaxtrail.report.inputs import ReportInputs


PREDICTION_KEYS = ("label", "location", "limited_view", "ground_probs", "aerial_probs", "ground_confidence", "index")


def nearest_index(values: Sequence[float], target: float) -> int:
    values = np.asarray(values, np.float64)
    return int(np.argmin(np.abs(values - target)))


def median_seed(accuracy_per_seed: np.ndarray) -> int:
    """The seed with the median accuracy (lower median for an even count, stable)."""
    order = np.argsort(accuracy_per_seed, kind="stable")
    return int(order[(order.size - 1) // 2])


def _combos(predictions: Mapping[str, np.ndarray], manifest: Mapping[str, Any] | None) -> list[dict]:
    """``[{name, head, input, seeds, deterministic, pred [S, N]}]`` in the manifest's order.

    ``deterministic``: the head's fit ignores the seed (the manifest's ``deterministic``; a
    manifest written before it says ``fit_mode`` ``"shared"``), so its one fit is the whole
    result: ``S = 1``. A manifest written before recorded that fit once per seed, identical
    rows, which are read as the one fit they are.
    """
    combos = []
    for entry in contracts.prediction_combos(predictions, manifest):
        name = entry["name"]
        head, _, kind = name.partition("_")
        deterministic = bool(entry.get("deterministic", entry.get("fit_mode") == "shared"))
        pred = entry["pred"]
        if deterministic and np.all(pred == pred[:1]):
            pred = pred[:1]
        combos.append({
            "name": name,
            "head": entry.get("head", head),
            "input": entry.get("input", kind),
            "seeds": int(pred.shape[0]),
            "deterministic": deterministic,
            "pred": pred,
        })
    return combos


def _check_predictions(predictions: Mapping[str, np.ndarray]) -> None:
    missing = [k for k in PREDICTION_KEYS if k not in predictions]
    if missing:
        raise ValueError(f"predictions: test.npz lacks array(s) {missing}")
    n = np.asarray(predictions["label"]).shape[0]
    for key in PREDICTION_KEYS:
        shape = np.asarray(predictions[key]).shape
        if shape[:1] != (n,):
            raise ValueError(f"predictions: '{key}' has shape {shape}, expected {n} rows like 'label'")
    for key in ("ground_probs", "aerial_probs"):
        if np.asarray(predictions[key]).shape != (n, labels.NUM_CLASSES):
            raise ValueError(f"predictions: '{key}' must have shape [{n}, 3], got {predictions[key].shape}")
    if np.asarray(predictions["limited_view"]).dtype != np.bool_:
        raise ValueError(f"predictions: 'limited_view' must be bool, got {predictions['limited_view'].dtype}")


def _check_analysis(surface: Mapping[str, Any], theorems: Mapping[str, Any], threshold: Mapping[str, Any],
                    combos: list[dict], n_locations: int) -> None:
    for name, payload, keys in (
        ("surface.json", surface, ("thresholds", "n_locations", "gate", "combos")),
        ("theorems.json", theorems, ("theorem1", "theorem1_prediction", "theorem1_paper_check", "theorem2")),
        ("threshold.json", threshold, ("threshold", "threshold_exact", "thresholds", "f", "f_exact", "split")),
    ):
        if not isinstance(payload, Mapping):
            raise ValueError(f"{name}: expected a JSON object")
        missing = [k for k in keys if k not in payload]
        if missing:
            raise ValueError(f"{name}: missing key(s) {missing}")
    if int(surface["n_locations"]) != n_locations:
        raise ValueError(f"surface.json: n_locations {surface['n_locations']} but test.npz has {n_locations} "
                         "limited-view locations (stale analysis?)")
    names = [c["name"] for c in surface["combos"]]
    absent = [c["name"] for c in combos if c["name"] not in names]
    if absent:
        raise ValueError(f"surface.json: no entry for combo(s) {absent} (stale analysis?)")
    for value in (threshold["threshold"], 1.0):
        if not any(abs(float(t) - float(value)) < 1e-9 for t in surface["thresholds"]):
            raise ValueError(f"surface.json: its thresholds lack {value} (the eq. 7 threshold or 1; stale analysis?)")


class RunData(NamedTuple):
    """The loaded inputs, checked, with the arrays the sections share.

    Attributes:
      inputs: the :class:`~jaxtrail.report.inputs.ReportInputs` it was made from.
      ref: ``jaxtrail.paper.reference()``, the papers' numbers.
      label: ``Int[Array, "N"]`` the test split's true labels.
      limited_view: ``Bool[Array, "N"]``; basic: its negation.
      limited_location: ``Int[Array, "N"]`` -1 (basic) or the limited-view location's column
        0..L-1 in the surface's order; n_locations: L.
      ground_pred, aerial_pred: ``Int[Array, "N"]`` each robot's decision alone.
      ground_correct, aerial_correct: ``Bool[Array, "N"]`` whether it is right.
      combos: ``[{name, head, input, seeds, deterministic, pred [S, N], correct [S, N],
        accuracy_basic [S]}]`` in the manifest's order.
    """

    inputs: ReportInputs
    ref: Mapping[str, Any]
    label: np.ndarray
    limited_view: np.ndarray
    basic: np.ndarray
    limited_location: np.ndarray
    n_locations: int
    ground_pred: np.ndarray
    aerial_pred: np.ndarray
    ground_correct: np.ndarray
    aerial_correct: np.ndarray
    combos: list[dict]


def prepare(inputs: ReportInputs) -> RunData:
    """Checks the loaded inputs against each other and derives what the sections share (pure).

    Raises:
      ValueError: a missing array or key, or files that do not belong together,
        naming the file and the field.
    """
    predictions = inputs.predictions
    _check_predictions(predictions)
    ref = paper.reference()
    label = labels.check_labels(predictions["label"], where="predictions label")
    limited_view = np.asarray(predictions["limited_view"], bool)
    location = np.asarray(predictions["location"])
    basic = ~limited_view
    if not basic.any():
        raise ValueError("predictions: the test split has no basic (not limited-view) sample; Table 3 needs some")
    from jaxtrail.surface import limited_location_index  # the surface's own column order

    limited_location, n_locations = limited_location_index(location, limited_view)
    ground_pred = np.argmax(predictions["ground_probs"], axis=-1).astype(np.int32)
    aerial_pred = np.argmax(predictions["aerial_probs"], axis=-1).astype(np.int32)
    ground_correct, aerial_correct = ground_pred == label, aerial_pred == label
    combos = _combos(predictions, inputs.manifest)
    for combo in combos:
        combo["correct"] = combo["pred"] == label[None]
        combo["accuracy_basic"] = combo["correct"][:, basic].mean(axis=1)
    _check_analysis(inputs.surface, inputs.theorems, inputs.threshold, combos, n_locations)
    return RunData(inputs, ref, label, limited_view, basic, limited_location, n_locations, ground_pred,
                   aerial_pred, ground_correct, aerial_correct, combos)
