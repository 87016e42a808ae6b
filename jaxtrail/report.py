"""The report of a run: ``results.json`` from the stage outputs, ``REPORT.md`` from it.

Three layers, each testable alone:

* :func:`load_inputs` reads the cached stage outputs (docs/CONTRACTS.md): the
  features' ``meta.json``, the predictions' ``manifest.json`` + ``test.npz``, the
  analysis' ``surface.json``, ``theorems.json``, ``threshold.json``
  (``jaxtrail analyze``), when present the predictions' ``fusion.npz`` (the heads'
  training split) and the latency JSON. :func:`find_run_paths`
  finds them under a run directory by their contents.
* :func:`build_results` (pure) turns those into one JSON-ready dict. Every number the
  report prints is computed here, including every difference and count a sentence
  states, and the papers' numbers (``jaxtrail.paper``) are copied in, so the markdown
  needs no arithmetic beyond a change of unit.
* :func:`render_report` (pure) formats that dict as markdown; :func:`render_section`
  formats one table. A "what this shows" paragraph follows each table; its wording
  is chosen from the numbers (signs, counts), never typed-in claims.

:func:`write_report` does all of it and writes ``REPORT.md``, ``results.json`` and the
figures (``jaxtrail.figures``) atomically.

Conventions. Accuracies and rates are fractions in [0, 1] in ``results.json`` and
percent (or 3-decimal fractions for the theorems' rates) in the markdown; latencies
are seconds in JSON and milliseconds in the markdown. "Mean +- std" is over the fusion
seeds, std the population std (divisor S). Table 3 is taken "at threshold 1", which the
papers use to mean every test sample fused: it is the head's own accuracy on the basic
test set. Column ``k`` of a limited-view curve is the basic test set plus the
limited-view samples of the first ``k`` limited-view locations (SF-Cooper Fig. 5).

Latency JSON read (optional; ``jaxtrail.latency`` writes it)::

    {"ground_latency_s": l_g, "fusion_latency_s": {"decision": l_f, "feature": l_f},
     "transfer_s": {kind: modelled link seconds} (optional), "payload_bytes": {kind: bytes}
     (optional), "link": {"bandwidth_bps", "round_trip_s", "value_bytes"} (optional),
     "runs": [{"name": .., "input": "decision"|"feature", "gated": bool,
               "latency_s": [seconds per decision, ...], "fusion_rate": mu (optional)}]}

Theorem 2's numbers come from ``theorems.json`` (the analysis reads the latency stage's
``summary.json``); the latency JSON gives Fig. 12 and the link model.

``runs`` may also be a mapping name -> that object or name -> list of seconds (then
the input and the gate are read from the name: "decision"/"feature", and "gated" /
"gate" / "threshold" versus "always" / "no_gate" / "ungated"); ``series`` is accepted
for ``runs`` and ``l_g`` / ``l_f`` for the two latencies.
"""

from __future__ import annotations

import dataclasses
import json
import os
from typing import Any, Mapping, NamedTuple, Sequence

import numpy as np

from jaxtrail import atomic, labels, paper

__all__ = [
    "ReportInputs",
    "RunPaths",
    "SECTIONS",
    "build_results",
    "find_run_paths",
    "load_inputs",
    "load_sample_images",
    "render_report",
    "render_section",
    "write_report",
]

SCHEMA = "jaxtrail-results-v1"
HEAD_LABELS = {"svm": "SVM", "softmax": "SOFTMAX", "dnn": "4-layer DNN"}
SINGLE_LABELS = {"ground": "ground robot alone", "aerial": "aerial robot alone"}
# The papers' confusion-matrix order (SF-Cooper Tables 4 to 7), as our class ids.
PAPER_ORDER_IDS = tuple(labels.CLASS_NAMES.index(name) for name in paper.PAPER_CLASS_ORDER)
# Which (combo, subset) confusion matrices to report: SF-Cooper Tables 4 to 7.
CONFUSION_COMBOS = ("svm_decision", "dnn_feature")
# Pairs per category in the sample mosaic (the papers' Figs. 8 to 10).
SAMPLE_CATEGORIES = (
    ("fusion_corrected", "fusion corrected the ground robot (basic view)"),
    ("fusion_corrected_limited_view", "fusion corrected the ground robot (limited view)"),
    ("both_right", "ground robot and fusion both right"),
    ("fusion_wrong", "fusion wrong"),
)
SAMPLES_PER_CATEGORY = 4
PREDICTION_KEYS = ("label", "location", "limited_view", "ground_probs", "aerial_probs", "ground_confidence", "index")
ANALYSIS_FILES = ("surface.json", "theorems.json", "threshold.json")


# ---------------------------------------------------------------------------------
# Finding and loading the stage outputs.


@dataclasses.dataclass(frozen=True)
class RunPaths:
    """Where a run's stage outputs are.

    Attributes:
      predictions_dir: PRED_DIR of ``jaxtrail fuse`` (``manifest.json``, ``test.npz``).
      analysis_dir: output of ``jaxtrail analyze`` (``surface.json``, ...).
      features_dir: FEATURES_DIR of ``jaxtrail extract`` (for ``meta.json``), or None.
      latency_file: the latency JSON, or None (the latency parts say it is missing).
      data_dir: the data dir of the test split (for the sample mosaic), or None
        (then ``meta.json``'s ``data_dir`` is tried).
    """

    predictions_dir: str
    analysis_dir: str
    features_dir: str | None = None
    latency_file: str | None = None
    data_dir: str | None = None


def _walk(root: str, max_depth: int = 4):
    root = os.path.abspath(root)
    base_depth = root.rstrip(os.sep).count(os.sep)
    for folder, subdirs, files in os.walk(root):
        subdirs[:] = sorted(d for d in subdirs if not d.startswith("."))
        if folder.count(os.sep) - base_depth >= max_depth:
            subdirs[:] = []
        yield folder, set(files)


def find_run_paths(run_dir: str, *, predictions_dir: str | None = None, analysis_dir: str | None = None,
                   features_dir: str | None = None, latency_file: str | None = None,
                   data_dir: str | None = None) -> RunPaths:
    """Finds the stage outputs under ``run_dir`` by their files; arguments override.

    A predictions dir holds ``manifest.json`` and ``test.npz``; an analysis dir the
    three ``jaxtrail analyze`` files; a features dir ``meta.json`` and ``test.npz``;
    the latency file is a ``latency*.json`` or ``fig12*.json`` (a file with every input
    kind before one kind's ``latency_<kind>.json``). Hidden folders (a stage's temporary
    output) are skipped; with several candidates the most recently written wins.

    Raises:
      ValueError: ``run_dir`` is not a folder, or no predictions / analysis dir.
    """
    if not os.path.isdir(run_dir):
        raise ValueError(f"run dir {run_dir!r} is not a folder")
    found: dict[str, list[tuple[float, str]]] = {"predictions": [], "analysis": [], "features": [], "latency": []}
    for folder, files in _walk(run_dir):
        if {"manifest.json", "test.npz"} <= files:
            found["predictions"].append((os.path.getmtime(os.path.join(folder, "manifest.json")), folder))
        if set(ANALYSIS_FILES) <= files:
            found["analysis"].append((os.path.getmtime(os.path.join(folder, "surface.json")), folder))
        if {"meta.json", "test.npz"} <= files and "manifest.json" not in files:
            found["features"].append((os.path.getmtime(os.path.join(folder, "meta.json")), folder))
        for name in sorted(files):
            if name.startswith(("latency", "fig12")) and name.endswith(".json"):
                path = os.path.join(folder, name)
                # A combined file (every input kind) wins over one kind's report.
                combined = not name.startswith("latency_")
                found["latency"].append((combined, os.path.getmtime(path), path))

    def newest(kind):
        return max(found[kind])[-1] if found[kind] else None

    predictions_dir = predictions_dir or newest("predictions")
    analysis_dir = analysis_dir or newest("analysis")
    if predictions_dir is None:
        raise ValueError(f"{run_dir}: no predictions dir (manifest.json + test.npz from `jaxtrail fuse`) found; "
                         "pass it explicitly")
    if analysis_dir is None:
        raise ValueError(f"{run_dir}: no analysis dir ({', '.join(ANALYSIS_FILES)} from `jaxtrail analyze`) "
                         "found; pass it explicitly")
    return RunPaths(predictions_dir=predictions_dir, analysis_dir=analysis_dir,
                    features_dir=features_dir or newest("features"),
                    latency_file=latency_file or newest("latency"), data_dir=data_dir)


class ReportInputs(NamedTuple):
    """Everything :func:`build_results` reads, already loaded.

    Attributes:
      predictions: arrays of ``PRED_DIR/test.npz``: ``pred__<name>`` int [S, N],
        ``scores__<name>`` [S, N, 3], ``label`` [N], ``location`` [N],
        ``limited_view`` [N], ``ground_probs`` / ``aerial_probs`` [N, 3],
        ``ground_confidence`` [N], ``index`` [N].
      manifest: ``PRED_DIR/manifest.json`` or None (combos are then found from keys).
      surface: ``surface.json``. theorems: ``theorems.json``. threshold: ``threshold.json``.
      meta: the features' ``meta.json`` or None.
      latency: the latency JSON or None.
      paths: where each came from (strings or None), recorded in the results.
      fusion_split: arrays of ``PRED_DIR/fusion.npz`` (the heads' training split:
        ``label``, ``limited_view``, ``ground_probs``, ``aerial_probs``, ...) or None.
    """

    predictions: Mapping[str, np.ndarray]
    manifest: Mapping[str, Any] | None
    surface: Mapping[str, Any]
    theorems: Mapping[str, Any]
    threshold: Mapping[str, Any]
    meta: Mapping[str, Any] | None = None
    latency: Mapping[str, Any] | None = None
    paths: Mapping[str, str | None] | None = None
    fusion_split: Mapping[str, np.ndarray] | None = None


def _read_json(path: str) -> Any:
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: no such file")
    try:
        with open(path) as handle:
            return json.load(handle)
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not valid JSON ({err})") from None


def _load_latency(path: str) -> dict:
    """The latency JSON in the form the report reads (module doc).

    ``path`` may also be one ``jaxtrail.latency.save_report`` file (one input kind):
    then every ``latency_*.json`` report beside it is read too and the set is turned
    into that form with ``jaxtrail.latency.fig12_summary``.
    """
    payload = _read_json(path)
    if not (isinstance(payload, Mapping) and "runs" not in payload and "series" not in payload
            and "input_kind" in payload):
        return payload
    from jaxtrail import latency as latency_module

    folder = os.path.dirname(os.path.abspath(path))
    reports = {}
    for name in sorted(os.listdir(folder)):
        candidate = os.path.join(folder, name)
        if not (name.startswith("latency_") and name.endswith(".json")) and candidate != os.path.abspath(path):
            continue
        sibling = _read_json(candidate)
        if isinstance(sibling, Mapping) and sibling.get("format") == payload.get("format"):
            loaded = latency_module.load_report(candidate)
            reports.setdefault(loaded.input_kind, loaded)
    return latency_module.fig12_summary(list(reports.values()))


def load_inputs(paths: RunPaths) -> ReportInputs:
    """Reads every stage output :func:`build_results` needs (no pickles).

    Raises:
      FileNotFoundError: a required file is missing.
      ValueError: a file cannot be read.
    """
    npz_path = os.path.join(paths.predictions_dir, "test.npz")
    predictions = atomic.read_npz(npz_path)
    manifest_path = os.path.join(paths.predictions_dir, "manifest.json")
    manifest = _read_json(manifest_path) if os.path.isfile(manifest_path) else None
    surface, theorems, threshold = (_read_json(os.path.join(paths.analysis_dir, n)) for n in ANALYSIS_FILES)
    meta = None
    if paths.features_dir is not None:
        meta_path = os.path.join(paths.features_dir, "meta.json")
        meta = _read_json(meta_path) if os.path.isfile(meta_path) else None
    latency = _load_latency(paths.latency_file) if paths.latency_file else None
    recorded = {k: (os.path.abspath(v) if v else None) for k, v in dataclasses.asdict(paths).items()}
    fusion_path = os.path.join(paths.predictions_dir, "fusion.npz")
    fusion_split = atomic.read_npz(fusion_path) if os.path.isfile(fusion_path) else None
    return ReportInputs(predictions, manifest, surface, theorems, threshold, meta, latency, recorded, fusion_split)


# ---------------------------------------------------------------------------------
# Small pure helpers.


def _num(x) -> float | None:
    """A JSON-ready float (7 decimals), None for NaN / inf / None."""
    if x is None:
        return None
    x = float(x)
    return round(x, 7) if np.isfinite(x) else None


def _nums(x) -> list:
    arr = np.asarray(x, np.float64)
    out = np.round(arr, 7).astype(object)
    out[~np.isfinite(arr)] = None
    return out.tolist()


def _combo_label(combo: Mapping[str, Any]) -> str:
    return f"{HEAD_LABELS.get(combo['head'], combo['head'])} {combo['input']} fusion"


def _nearest_index(values: Sequence[float], target: float) -> int:
    values = np.asarray(values, np.float64)
    return int(np.argmin(np.abs(values - target)))


def _median_seed(accuracy_per_seed: np.ndarray) -> int:
    """The seed with the median accuracy (lower median for an even count, stable)."""
    order = np.argsort(accuracy_per_seed, kind="stable")
    return int(order[(order.size - 1) // 2])


def nested_accuracy(correct: np.ndarray, limited_location: np.ndarray, n_locations: int):
    """Accuracy on the nested subsets "basic + limited-view locations 0..k-1".

    Args:
      correct: ``Bool[Array, "... N"]`` whether each decision is right.
      limited_location: ``Int[Array, "N"]`` -1 (basic) or 0..L-1.
      n_locations: L.

    Returns:
      ``(accuracy Float[Array, "... L+1"], n_samples Int[Array, "L+1"])``; an empty
      subset has accuracy 0.
    """
    groups = np.arange(n_locations + 1)
    one_hot = (limited_location[:, None] + 1 == groups[None, :]).astype(np.float64)  # [N, L+1]
    hits = np.cumsum(np.asarray(correct, np.float64) @ one_hot, axis=-1)
    n_samples = np.cumsum(one_hot.sum(axis=0))
    return hits / np.where(n_samples == 0, 1.0, n_samples), n_samples.astype(np.int64)


def _combos(predictions: Mapping[str, np.ndarray], manifest: Mapping[str, Any] | None) -> list[dict]:
    """``[{name, head, input, seeds, deterministic, pred [S, N]}]`` in the manifest's order."""
    if manifest is not None and manifest.get("combos"):
        entries = [dict(c) for c in manifest["combos"]]
    else:
        entries = [{"name": k[len("pred__"):]} for k in sorted(predictions) if k.startswith("pred__")]
    if not entries:
        raise ValueError("predictions: no combo (no 'pred__<name>' array in test.npz and no manifest combos)")
    n = predictions["label"].shape[0]
    combos = []
    for entry in entries:
        name = entry.get("name")
        key = f"pred__{name}"
        if key not in predictions:
            raise ValueError(f"predictions: manifest names combo {name!r} but test.npz has no {key!r}")
        pred = np.asarray(predictions[key])
        if pred.ndim == 1:
            pred = pred[None]
        if pred.ndim != 2 or pred.shape[1] != n or not np.issubdtype(pred.dtype, np.integer):
            raise ValueError(f"predictions: {key} must be integer [S, {n}], got {pred.dtype} {pred.shape}")
        head, _, kind = name.partition("_")
        combos.append({
            "name": name,
            "head": entry.get("head", head),
            "input": entry.get("input", kind),
            "seeds": int(pred.shape[0]),
            "deterministic": entry.get("fit_mode") == "shared",
            "pred": labels.check_labels(pred, where=f"predictions {key}"),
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


# ---------------------------------------------------------------------------------
# The sections of results.json.


def _table3(combos, ground_correct, aerial_correct, basic, ref) -> dict:
    """SF-Cooper Table 3 in kind: basic test set, every sample fused (threshold 1)."""
    rows = []
    for name, correct in (("ground", ground_correct), ("aerial", aerial_correct)):
        mean = float(correct[basic].mean())
        pap = ref["table3"][name]
        rows.append({"name": name, "label": SINGLE_LABELS[name], "kind": "single", "input": None,
                     "mean": _num(mean), "std": None, "runs": 1, "per_seed": [_num(mean)],
                     "deterministic": True, "paper_mean": pap["mean"], "paper_std": pap["std"],
                     "paper_runs": pap["runs"], "difference": _num(mean - pap["mean"])})
    for combo in combos:
        per_seed = combo["accuracy_basic"]
        pap = ref["table3"].get(combo["name"])
        rows.append({
            "name": combo["name"], "label": _combo_label(combo), "kind": "fusion", "head": combo["head"],
            "input": combo["input"], "mean": _num(per_seed.mean()), "std": _num(per_seed.std()),
            "runs": combo["seeds"], "per_seed": _nums(per_seed), "deterministic": combo["deterministic"],
            "paper_mean": pap["mean"] if pap else None, "paper_std": pap["std"] if pap else None,
            "paper_runs": pap["runs"] if pap else None,
            "difference": _num(per_seed.mean() - pap["mean"]) if pap else None,
        })
    by_name = {r["name"]: r for r in rows}
    fusion_rows = [r for r in rows if r["kind"] == "fusion"]
    best = max(fusion_rows, key=lambda r: r["mean"])
    paper_fusion = {k: v for k, v in ref["table3"].items() if k not in SINGLE_LABELS}
    paper_best = max(paper_fusion, key=lambda k: paper_fusion[k]["mean"])
    heads = [h for h in dict.fromkeys(c["head"] for c in combos)
             if f"{h}_decision" in by_name and f"{h}_feature" in by_name]
    feature_vs_decision = []
    for head in heads:
        ours = by_name[f"{head}_feature"]["mean"] - by_name[f"{head}_decision"]["mean"]
        theirs = None
        if f"{head}_feature" in paper_fusion and f"{head}_decision" in paper_fusion:
            theirs = paper_fusion[f"{head}_feature"]["mean"] - paper_fusion[f"{head}_decision"]["mean"]
        feature_vs_decision.append({
            "head": head, "label": HEAD_LABELS.get(head, head), "difference": _num(ours),
            "paper_difference": _num(theirs),
            "same_sign": None if theirs is None else bool(np.sign(ours) == np.sign(theirs)),
        })
    ground = by_name["ground"]["mean"]
    compared = [f for f in feature_vs_decision if f["same_sign"] is not None]
    return {
        "subset": "basic",
        "threshold": 1.0,
        "rows": rows,
        "summary": {
            "n_fusion": len(fusion_rows),
            "n_beat_ground": sum(r["mean"] > ground for r in fusion_rows),
            "best": best["name"], "best_label": best["label"], "best_mean": best["mean"],
            "best_gain_over_ground": _num(best["mean"] - ground),
            "aerial_minus_ground": _num(by_name["aerial"]["mean"] - ground),
            "paper_best": paper_best,
            "paper_best_label": f"{HEAD_LABELS[paper_best.split('_')[0]]} {paper_best.split('_')[1]} fusion",
            "paper_best_mean": paper_fusion[paper_best]["mean"],
            "paper_best_gain_over_ground": _num(paper_fusion[paper_best]["mean"] - ref["table3"]["ground"]["mean"]),
            "feature_vs_decision": feature_vs_decision,
            "n_heads_compared": len(compared),
            "n_feature_wins": sum(f["difference"] > 0 for f in compared),
            "paper_n_feature_wins": sum(f["paper_difference"] > 0 for f in compared),
            "n_same_sign": sum(bool(f["same_sign"]) for f in compared),
        },
    }


def _confusion_counts(label, pred) -> dict:
    """Counts in the papers' order (rows = true, columns = predicted ML, MR, GS)."""
    rows = {}
    for true_id in PAPER_ORDER_IDS:
        mask = label == true_id
        if mask.any():
            rows[labels.CLASS_NAMES[true_id]] = [int(np.sum(pred[mask] == p)) for p in PAPER_ORDER_IDS]
    return rows


def _most_confused(rows: Mapping[str, Sequence[int]]) -> dict:
    best = {"true": None, "predicted": None, "count": 0}
    for true, counts in rows.items():
        for predicted, count in zip(paper.PAPER_CLASS_ORDER, counts):
            if predicted != true and count > best["count"]:
                best = {"true": true, "predicted": predicted, "count": int(count)}
    return best


def _matrix_summary(rows: Mapping[str, Sequence[int]]) -> dict:
    total = sum(sum(c) for c in rows.values())
    right = sum(c[paper.PAPER_CLASS_ORDER.index(t)] for t, c in rows.items())
    gs = paper.PAPER_CLASS_ORDER.index("GS")
    return {
        "row_totals": {t: int(sum(c)) for t, c in rows.items()},
        "total": int(total),
        "accuracy": _num(right / total) if total else None,
        "most_confused": _most_confused(rows),
        "predicted_gs": int(sum(c[gs] for t, c in rows.items() if t != "GS")),
    }


def _confusion(combos, label, limited_view, ref) -> list[dict]:
    """SF-Cooper Tables 4 to 7 in kind, for the median seed of each combo."""
    by_name = {c["name"]: c for c in combos}
    paper_tables = {(e["combo"], e["subset"]): e for e in ref["confusion"]}
    out = []
    for name in CONFUSION_COMBOS:
        if name not in by_name:
            continue
        combo = by_name[name]
        seed = _median_seed(combo["accuracy_basic"])
        for subset, mask in (("basic", ~limited_view), ("limited_view", limited_view)):
            if not mask.any():
                continue
            rows = _confusion_counts(label[mask], combo["pred"][seed][mask])
            entry = {"combo": name, "label": _combo_label(combo), "subset": subset, "seed": seed,
                     "seeds": combo["seeds"], "order": list(paper.PAPER_CLASS_ORDER), "rows": rows,
                     **_matrix_summary(rows)}
            pap = paper_tables.get((name, subset))
            if pap is not None:
                entry["paper"] = {"table": pap["table"], "rows": pap["rows"], **_matrix_summary(pap["rows"])}
            out.append(entry)
    return out


def _limited_view(combos, ground_correct, aerial_correct, limited_location, n_locations, ref) -> dict:
    """SF-Cooper Figs. 5 and 6: accuracy against limited-view locations added."""
    methods = []
    end_points = ref["limited_view_end_points"]
    series = [("ground", SINGLE_LABELS["ground"], ground_correct[None], None),
              ("aerial", SINGLE_LABELS["aerial"], aerial_correct[None], None)]
    series += [(c["name"], _combo_label(c), c["correct"], c) for c in combos]
    n_samples = None
    for name, label_text, correct, combo in series:
        accuracy, n_samples = nested_accuracy(correct, limited_location, n_locations)  # [S, L+1]
        mean = accuracy.mean(axis=0)
        pap = end_points.get(name)
        methods.append({
            "name": name, "label": label_text, "kind": "single" if combo is None else "fusion",
            "input": None if combo is None else combo["input"],
            "mean": _nums(mean), "std": None if combo is None else _nums(accuracy.std(axis=0)),
            "start": _num(mean[0]), "end": _num(mean[-1]), "change": _num(mean[-1] - mean[0]),
            "paper_start": pap["start"] if pap else None, "paper_end": pap["end"] if pap else None,
            "paper_change": _num(pap["end"] - pap["start"]) if pap else None,
            "paper_locations": pap["locations"] if pap else None,
        })
    fusion = [m for m in methods if m["kind"] == "fusion"]
    most_robust = max(fusion, key=lambda m: m["change"])
    best_at_all = max(fusion, key=lambda m: m["end"])
    paper_fusion = {m["name"]: m for m in fusion if m["paper_change"] is not None}
    paper_most_robust = max(paper_fusion.values(), key=lambda m: m["paper_change"]) if paper_fusion else None
    fig5 = ["ground", "aerial"] + [c["name"] for c in combos if c["input"] == "decision"]
    return {
        "locations": list(range(n_locations + 1)),
        "n_locations": n_locations,
        "n_samples": [int(v) for v in n_samples],
        "methods": methods,
        "figures": {"fig5": fig5, "fig6": [c["name"] for c in combos]},
        "summary": {
            "most_robust": most_robust["name"], "most_robust_label": most_robust["label"],
            "most_robust_change": most_robust["change"],
            "best_at_all": best_at_all["name"], "best_at_all_label": best_at_all["label"],
            "best_at_all_end": best_at_all["end"],
            "min_fusion_change": _num(min(m["change"] for m in fusion)),
            "max_fusion_change": _num(max(m["change"] for m in fusion)),
            "paper_most_robust": paper_most_robust["name"] if paper_most_robust else None,
            "paper_most_robust_label": paper_most_robust["label"] if paper_most_robust else None,
            "paper_most_robust_change": paper_most_robust["paper_change"] if paper_most_robust else None,
        },
    }


def _surface_combo(surface: Mapping[str, Any]) -> Mapping[str, Any]:
    by_name = {c["name"]: c for c in surface["combos"]}
    for name in ("svm_decision", "svm_feature"):
        if name in by_name:
            return by_name[name]
    return surface["combos"][0]


def _threshold_surface(surface, ref) -> dict:
    """SF-Cooper Fig. 7: the SVM's accuracy over thresholds x limited-view locations."""
    combo = _surface_combo(surface)
    thresholds = np.asarray(surface["thresholds"], np.float64)
    accuracy = np.asarray(combo["accuracy_mean"], np.float64)  # [T, L+1]
    low, high = ref["fig7"]["threshold_range"]
    shown = np.flatnonzero((thresholds >= low - 1e-9) & (thresholds <= high + 1e-9))
    if shown.size < 2:  # the run's grid misses the paper's range: show all of it
        shown = np.arange(thresholds.size)
    shown = shown[np.argsort(thresholds[shown], kind="stable")]
    marks = {}
    for name, target in (("flat_start", ref["fig7"]["flat_range"][0]), ("flat_end", ref["fig7"]["flat_range"][1]),
                         ("rise_end", ref["fig7"]["rise_range"][1]), ("top", high)):
        marks[name] = int(shown[_nearest_index(thresholds[shown], target)])
    subsets = {}
    for subset, k in (("basic", 0), ("all", accuracy.shape[1] - 1)):
        at = {name: float(accuracy[i, k]) for name, i in marks.items()}
        cell = accuracy[shown, k]
        subsets[subset] = {
            "locations": int(k),
            "accuracy": {name: _num(v) for name, v in at.items()},
            "flat_change": _num(at["flat_end"] - at["flat_start"]),
            "rise_change": _num(at["rise_end"] - at["flat_end"]),
            "max_accuracy": _num(cell.max()),
            "argmax_threshold": _num(thresholds[shown][int(np.argmax(cell))]),
        }
    return {
        "combo": combo["name"],
        "label": _combo_label({"head": combo.get("head", combo["name"].split("_")[0]),
                               "input": combo.get("input", combo["name"].partition("_")[2])}),
        "thresholds": _nums(thresholds[shown]),
        "locations": list(range(accuracy.shape[1])),
        "accuracy_mean": _nums(accuracy[shown]),
        "mark_thresholds": {name: _num(thresholds[i]) for name, i in marks.items()},
        "subsets": subsets,
    }


def _threshold_choice(surface, threshold, combos, ref) -> dict:
    """DL-Cooper eq. 7: the run's one threshold, chosen on the heads' training split."""
    thresholds = np.asarray(surface["thresholds"], np.float64)
    chosen = float(threshold["threshold"])
    i_chosen = _nearest_index(thresholds, chosen)
    i_one = _nearest_index(thresholds, 1.0)
    last = int(surface["n_locations"])
    gate_mu = np.asarray(surface["gate"]["fusion_rate"], np.float64)  # [T, L+1]
    by_name = {c["name"]: c for c in surface["combos"]}
    per_combo = []
    for combo in combos:
        accuracy = np.asarray(by_name[combo["name"]]["accuracy_mean"], np.float64)
        per_combo.append({
            "name": combo["name"], "label": _combo_label(combo),
            "basic_at_chosen": _num(accuracy[i_chosen, 0]), "basic_at_one": _num(accuracy[i_one, 0]),
            "all_at_chosen": _num(accuracy[i_chosen, last]), "all_at_one": _num(accuracy[i_one, last]),
            "basic_change": _num(accuracy[i_chosen, 0] - accuracy[i_one, 0]),
            "all_change": _num(accuracy[i_chosen, last] - accuracy[i_one, last]),
        })
    f_exact = threshold["f_exact"]
    recommended = ref["threshold"]["sf_cooper_recommended"]
    share_one = surface["gate"].get("share_psi_one", {})
    return {
        "split": str(threshold["split"]),
        "thresholds": _nums(threshold["thresholds"]),
        "f": [None if v is None else _num(v) for v in threshold["f"]],
        "f_exact": [None if v is None else _num(v) for v in f_exact],
        "smoothing": _num(threshold.get("smoothing", 0.0)),
        "used": str(threshold.get("used", "smoothed")),
        "n_interior": threshold.get("n_interior"),
        "n_infinite": int(sum(v is None for v in f_exact)),
        "n_thresholds": int(len(threshold["thresholds"])),
        "chosen": _num(thresholds[i_chosen]),
        "chosen_exact": _num(threshold["threshold_exact"]),
        "exact_equals_used": bool(abs(float(threshold["threshold_exact"]) - chosen) < 1e-9),
        "one": _num(thresholds[i_one]),
        "index_chosen": i_chosen,
        "index_one": i_one,
        "paper_threshold": ref["threshold"]["dl_cooper_eq7"],
        "paper_recommended": recommended,
        "in_paper_recommended": bool(recommended[0] <= thresholds[i_chosen] <= recommended[1]),
        "chosen_minus_paper": _num(thresholds[i_chosen] - ref["threshold"]["dl_cooper_eq7"]),
        "fusion_rate_basic": _num(gate_mu[i_chosen, 0]),
        "fusion_rate_all": _num(gate_mu[i_chosen, last]),
        "fusion_rate_basic_at_one": _num(gate_mu[i_one, 0]),
        "share_psi_one_test": _num(share_one.get("all")),
        "share_psi_one_split": _num(threshold.get("share_psi_one")),
        "combos": per_combo,
    }


def _theorem1(theorems, choice, combos, n_locations, ref) -> dict:
    """Theorem 1 with the papers' p = p_w on the test split, and as a prediction."""
    rows = []
    wanted = {c["name"]: c for c in combos}
    for row in theorems["theorem1"]:
        if row["combo"] not in wanted:
            continue
        subset = "basic" if int(row["locations"]) == 0 else "all"
        for which, index in (("chosen", choice["index_chosen"]), ("one", choice["index_one"])):
            def at(key):
                return float(row[key][index]) if row[key][index] is not None else float("nan")
            G, F = float(row["G"]), float(row["F"])
            p, p_max = at("p_w"), float(row["max_false_positive_rate"])
            H = at("H_measured")
            rows.append({
                "combo": row["combo"], "label": _combo_label(wanted[row["combo"]]), "subset": subset,
                "locations": int(row["locations"]), "which": which, "threshold": _num(at("threshold")),
                "G": _num(G), "F": _num(F), "p": _num(p), "p_c": _num(at("p_c")), "p_w": _num(p),
                "mu": _num(at("mu")), "H_measured": _num(H), "H_papers": _num(at("H_papers")),
                "H_two_rate": _num(at("H_two_rate")), "max_false_positive_rate": _num(p_max),
                "papers_error": _num(at("H_papers") - H), "two_rate_error": _num(at("H_two_rate") - H),
                "predicted_gain": bool(p <= p_max), "measured_gain": bool(H >= G),
            })
    if not rows:
        raise ValueError("theorems.json: no Theorem 1 row for any combo of the predictions")
    prediction = []
    for row in theorems.get("theorem1_prediction", []):
        if row["combo"] not in wanted:
            continue
        prediction.append({
            "combo": row["combo"], "label": _combo_label(wanted[row["combo"]]), "subset": row["subset"],
            "threshold": _num(row["threshold"]), "n_fusion": int(row["n_fusion"]), "n_test": int(row["n_test"]),
            **{k: _num(row[k]) for k in ("G", "G_fusion", "mu", "p_c", "p_w", "F", "F_c", "F_w", "H_predicted",
                                          "H_papers",
                                          "H_measured", "se_measured", "se_predicted", "error", "papers_error")},
            "z": _num(row["z"]) if row.get("z") is not None else None,
            "within_2se": bool(row.get("z") is not None and abs(row["z"]) <= 2.0),
        })
    check = theorems["theorem1_paper_check"]
    papers = [abs(r["papers_error"]) for r in rows if r["papers_error"] is not None]
    two = [abs(r["two_rate_error"]) for r in rows if r["two_rate_error"] is not None]
    errors = [abs(r["error"]) for r in prediction if r["error"] is not None]
    papers_pred = [abs(r["papers_error"]) for r in prediction if r["papers_error"] is not None]
    return {
        "rows": rows,
        "prediction": prediction,
        "summary": {
            "n_rows": len(rows),
            "n_agree": sum(r["predicted_gain"] == r["measured_gain"] for r in rows),
            "n_measured_gain": sum(r["measured_gain"] for r in rows),
            "max_papers_error": _num(max(papers)) if papers else None,
            "max_two_rate_error": _num(max(two)) if two else None,
            "n_predicted": len(prediction),
            "n_within_2se": sum(r["within_2se"] for r in prediction),
            "n_below": sum(r["error"] is not None and r["error"] < 0 for r in prediction),
            "max_prediction_error": _num(max(errors)) if errors else None,
            "mean_prediction_error": _num(np.mean(errors)) if errors else None,
            "mean_papers_prediction_error": _num(np.mean(papers_pred)) if papers_pred else None,
        },
        "paper_check": {
            "G": _num(check["G"]), "F": _num(check["F"]),
            "max_false_positive_rate": _num(check["max_false_positive_rate"]),
            "paper_max_false_positive_rate": ref["theorem1_example"]["max_false_positive_rate"],
        },
    }


def _error_overlap(predictions, fusion_split) -> dict:
    """How often both robots are wrong, against independence, and the oracle ceiling."""
    rows = []
    for split, arrays in (("fusion", fusion_split), ("test", predictions)):
        if arrays is None:
            continue
        label = np.asarray(arrays["label"])
        ground_wrong = np.argmax(arrays["ground_probs"], axis=-1) != label
        aerial_wrong = np.argmax(arrays["aerial_probs"], axis=-1) != label
        limited = np.asarray(arrays["limited_view"], bool)
        for subset, mask in (("basic", ~limited), ("all", np.ones_like(limited))):
            if not mask.any():
                continue
            g, a = float(ground_wrong[mask].mean()), float(aerial_wrong[mask].mean())
            both = float((ground_wrong & aerial_wrong)[mask].mean())
            product = g * a
            rows.append({"split": split, "subset": subset, "n": int(mask.sum()),
                         "ground_error": _num(g), "aerial_error": _num(a), "both_wrong": _num(both),
                         "independent": _num(product), "ratio": _num(both / product) if product > 0 else None,
                         "oracle_ceiling": _num(1.0 - both)})
    return {"rows": rows}


def _deviations(predictions, fusion_split, manifest, meta, latency, choice) -> dict:
    """The numbers behind the report's list of deviations from the papers."""
    n_test = int(np.asarray(predictions["label"]).shape[0])
    n_fusion = int(np.asarray(fusion_split["label"]).shape[0]) if fusion_split is not None else None
    link = (latency or {}).get("link")
    models = {view: str(info.get("model", {}).get("name", "?")) for view, info in ((meta or {}).get("models")
                                                                                   or {}).items()}
    return {
        "train_split": (manifest or {}).get("train_split"),
        "n_fusion": n_fusion, "n_test": n_test,
        "fusion_to_test": _num(n_fusion / n_test) if n_fusion else None,
        "paper_fusion_ratio": [6, 4],
        "smoothing": choice["smoothing"], "threshold": choice["chosen"], "threshold_exact": choice["chosen_exact"],
        "link": link, "bandwidth_mbps": _num(link["bandwidth_bps"] / 1e6) if link else None, "models": models,
        "dnn": dict(paper.DNN_HPARAMS),
        "effective_lambda": _num(paper.DNN_HPARAMS["lambda"] * n_fusion) if n_fusion else None,
        "alexnet": dict(paper.ALEXNET),
    }


def _name_flags(name: str) -> tuple[str | None, bool | None]:
    lowered = name.lower()
    kind = "feature" if "feature" in lowered else "decision" if "decision" in lowered else None
    if any(w in lowered for w in ("always", "no_gate", "nogate", "ungated", "without")):
        gated = False
    elif any(w in lowered for w in ("gate", "threshold", "with")):
        gated = True
    else:
        gated = None
    return kind, gated


def _latency_series(latency: Mapping[str, Any], where: str) -> list[dict]:
    runs = latency.get("runs", latency.get("series"))
    if runs is None:
        raise ValueError(f"{where}: no 'runs' (or 'series') of per-decision latencies")
    items = list(runs.items()) if isinstance(runs, Mapping) else [(r.get("name"), r) for r in runs]
    out = []
    for position, (name, run) in enumerate(items):
        if not isinstance(run, Mapping):
            run = {"latency_s": run}
        name = str(name or run.get("name") or f"run {position}")
        kind, gated = _name_flags(name)
        kind = run.get("input", kind)
        gated = run.get("gated", gated)
        values = np.asarray(run.get("latency_s", run.get("latencies_s", [])), np.float64)
        if kind not in ("decision", "feature") or gated is None:
            raise ValueError(f"{where}: run {name!r} needs 'input' (decision/feature) and 'gated' (bool)")
        if values.ndim != 1 or values.size == 0 or not np.all(np.isfinite(values)) or np.any(values < 0):
            raise ValueError(f"{where}: run {name!r} 'latency_s' must be a non-empty list of seconds >= 0")
        out.append({
            "name": name, "input": kind, "gated": bool(gated),
            "label": f"{kind} fusion, {'with' if gated else 'without'} the gate",
            "latency_s": _nums(values), "n_decisions": int(values.size),
            "mean_s": _num(values.mean()), "median_s": _num(np.median(values)), "max_s": _num(values.max()),
            "fusion_rate": _num(run["fusion_rate"]) if run.get("fusion_rate") is not None else None,
        })
    return out


def _latency_value(latency: Mapping[str, Any], keys: Sequence[str], kind: str | None, where: str):
    for key in keys:
        if key in latency:
            value = latency[key]
            if isinstance(value, Mapping):
                value = value.get(kind) if kind else None
            if value is None:
                return None
            value = float(value)
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"{where}: {key!r} must be seconds >= 0, got {value!r}")
            return value
    return None


def _latency_and_theorem2(latency, latency_path, theorems, choice) -> tuple[dict, dict]:
    """Fig. 12 (measured latency per decision) and Theorem 2 (computed by the analysis)."""
    where = latency_path or "latency JSON"
    if latency is None:
        lat = {"available": False, "source": None, "series": [], "summary": {}, "link": None, "transfer": []}
    else:
        if not isinstance(latency, Mapping):
            raise ValueError(f"{where}: expected a JSON object")
        series = _latency_series(latency, where)
        summary = {}
        means = {(s["input"], s["gated"]): s["mean_s"] for s in series}
        if ("decision", False) in means and ("feature", False) in means and means[("decision", False)] > 0:
            summary["feature_over_decision"] = _num(means[("feature", False)] / means[("decision", False)])
            gap = means[("feature", False)] - means[("decision", False)]
            transfer = latency.get("transfer_s") or {}
            if gap > 0 and "feature" in transfer and "decision" in transfer:
                summary["link_share_of_gap"] = _num((transfer["feature"] - transfer["decision"]) / gap)
        for kind in ("decision", "feature"):
            if (kind, True) in means and (kind, False) in means and means[(kind, False)] > 0:
                summary[f"gated_over_always_{kind}"] = _num(means[(kind, True)] / means[(kind, False)])
        transfer = [{"input": kind, "transfer_s": _num(value),
                     "payload_bytes": (latency.get("payload_bytes") or {}).get(kind)}
                    for kind, value in sorted((latency.get("transfer_s") or {}).items())]
        link = latency.get("link")
        lat = {"available": True, "source": where, "series": series, "summary": summary, "link": link,
               "bandwidth_mbps": _num(link["bandwidth_bps"] / 1e6) if link else None, "transfer": transfer}
    t2 = theorems["theorem2"]
    rows = []
    for row in t2["rows"]:
        rows.append({k: (_num(v) if isinstance(v, float) else v) for k, v in row.items()})
    theorem2 = {"threshold": _num(t2.get("threshold", choice["chosen"])), "source": t2.get("source"), "rows": rows}
    return lat, theorem2


def _samples(combos, table3, label, limited_view, ground_pred, aerial_pred, index) -> dict:
    """Pairs for the mosaic (the papers' Figs. 8 to 10) and how often fusion corrected."""
    best = next(c for c in combos if c["name"] == table3["summary"]["best"])
    seed = _median_seed(best["accuracy_basic"])
    fused = best["pred"][seed]
    ground_right, fused_right = ground_pred == label, fused == label
    masks = {
        "fusion_corrected": ~ground_right & fused_right & ~limited_view,
        "fusion_corrected_limited_view": ~ground_right & fused_right & limited_view,
        "both_right": ground_right & fused_right,
        "fusion_wrong": ~fused_right,
    }
    n = label.shape[0]
    categories, rows = [], []
    for key, title in SAMPLE_CATEGORIES:
        candidates = np.flatnonzero(masks[key])
        take = min(SAMPLES_PER_CATEGORY, candidates.size)
        # Evenly spaced through the test set, so the pairs come from different scenes.
        picked = candidates[np.linspace(0, candidates.size - 1, take).round().astype(int)] if take else candidates
        categories.append({"key": key, "title": title, "count": int(candidates.size),
                           "fraction": _num(candidates.size / n), "shown": int(take)})
        for row in picked:
            rows.append({"category": key, "row": int(row), "index": int(index[row]), "label": int(label[row]),
                         "ground_pred": int(ground_pred[row]), "aerial_pred": int(aerial_pred[row]),
                         "fused_pred": int(fused[row]), "limited_view": bool(limited_view[row])})
    broke = ground_right & ~fused_right
    corrected = ~ground_right & fused_right
    return {
        "combo": best["name"], "label": _combo_label(best), "seed": seed, "seeds": best["seeds"],
        "n_test": int(n), "categories": categories, "rows": rows, "n_shown": len(rows),
        "n_corrected": int(corrected.sum()), "fraction_corrected": _num(corrected.mean()),
        "n_corrected_limited_view": int((corrected & limited_view).sum()),
        "n_broken": int(broke.sum()), "fraction_broken": _num(broke.mean()),
        "images": None,
    }


def build_results(inputs: ReportInputs) -> dict:
    """Every number of the report, from the loaded stage outputs (pure).

    Args:
      inputs: see :class:`ReportInputs`.

    Returns:
      A JSON-serialisable dict (no NaN or inf; missing values are None) with the
      sections ``overview``, ``table3``, ``confusion``, ``limited_view``,
      ``threshold_surface``, ``threshold_choice``, ``theorem1``, ``theorem2``,
      ``latency``, ``samples`` and ``paper`` (the papers' numbers, ``jaxtrail.paper``);
      ``figures`` is filled by :func:`write_report`.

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

    table3 = _table3(combos, ground_correct, aerial_correct, basic, ref)
    choice = _threshold_choice(inputs.surface, inputs.threshold, combos, ref)
    # Table 3 ("threshold 1": every pair fused) is the surface's t = 1 column, seed by seed.
    by_name = {c["name"]: c for c in inputs.surface["combos"]}
    table3["summary"]["surface_at_one_max_difference"] = _num(max(
        float(np.max(np.abs(np.asarray(by_name[c["name"]]["accuracy"], np.float64)[:, choice["index_one"], 0]
                            - c["accuracy_basic"]))) for c in combos))
    table3["summary"]["share_psi_one"] = _num(float(np.mean(np.asarray(predictions["ground_confidence"])[basic]
                                                            >= 1.0)))
    latency_path = (inputs.paths or {}).get("latency_file")
    latency, theorem2 = _latency_and_theorem2(inputs.latency, latency_path, inputs.theorems, choice)
    seeds = sorted({c["seeds"] for c in combos})
    meta = inputs.meta or {}
    models = {view: {"name": str(info.get("model", {}).get("name", "?")),
                     "feature_dim": info.get("feature_dim")}
              for view, info in (meta.get("models") or {}).items()}
    overview = {
        "schema": SCHEMA,
        "inputs": dict(inputs.paths or {}),
        "n_test": int(label.size),
        "n_basic": int(basic.sum()),
        "n_limited_view": int(limited_view.sum()),
        "n_locations": n_locations,
        "class_counts_basic": {name: int(np.sum(label[basic] == i)) for i, name in enumerate(labels.CLASS_NAMES)},
        "n_combos": len(combos),
        "combos": [c["name"] for c in combos],
        "seeds": seeds[0] if len(seeds) == 1 else seeds,
        "n_thresholds": int(len(inputs.surface["thresholds"])),
        "threshold_min": _num(min(inputs.surface["thresholds"])),
        "threshold_max": _num(max(inputs.surface["thresholds"])),
        "gate_rule": str(inputs.surface.get("gate_rule", "fuse where psi < threshold")),
        "table3_threshold": 1.0,
        "models": models,
        "features_meta_accuracies": (meta.get("accuracies") or {}).get("test"),
        "paper_test_set": ref["test_set"],
    }
    return {
        "overview": overview,
        "table3": table3,
        "confusion": _confusion(combos, label, limited_view, ref),
        "limited_view": _limited_view(combos, ground_correct, aerial_correct, limited_location, n_locations, ref),
        "threshold_surface": _threshold_surface(inputs.surface, ref),
        "threshold_choice": choice,
        "theorem1": _theorem1(inputs.theorems, choice, combos, n_locations, ref),
        "theorem2": theorem2,
        "latency": latency,
        "error_overlap": _error_overlap(predictions, inputs.fusion_split),
        "deviations": _deviations(predictions, inputs.fusion_split, inputs.manifest, meta, inputs.latency, choice),
        "samples": _samples(combos, table3, label, limited_view, ground_pred, aerial_pred,
                            np.asarray(predictions["index"])),
        "paper": ref,
        "figures": [],
    }


# ---------------------------------------------------------------------------------
# Markdown. Formatting only: every number below is a field of ``results`` (times 100
# for percent, times 1000 for milliseconds).


def _pct(x, digits: int = 1, sign: bool = False) -> str:
    if x is None:
        return "n/a"
    return f"{100 * x:+.{digits}f}" if sign else f"{100 * x:.{digits}f}"


def _frac(x, digits: int = 3, sign: bool = False) -> str:
    if x is None:
        return "n/a"
    return f"{x:+.{digits}f}" if sign else f"{x:.{digits}f}"


def _ms(x) -> str:
    return "n/a" if x is None else f"{1000 * x:.2f} ms"


def _pairs(count: int) -> str:
    return f"{count} pair" if count == 1 else f"{count} pairs"


def _pm(mean, std) -> str:
    return f"{_pct(mean)} ± {_pct(std, 2)}" if std is not None else f"{_pct(mean)} (one run)"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def _compare(x, word_more: str, word_less: str, word_same: str = "the same as") -> str:
    if x is None:
        return "not comparable to"
    return word_more if x > 0 else word_less if x < 0 else word_same


def _figure(results, key: str) -> str:
    for fig in results.get("figures", []):
        if fig["key"] == key:
            return f"\n![{fig['title']}]({fig['file']})\n\n*{fig['title']}.* {fig['caption']}\n"
    return ""


def _overview(results) -> str:
    o = results["overview"]
    pt = o["paper_test_set"]
    models = ", ".join(f"{view}: {m['name']}" for view, m in o["models"].items()) or "not recorded"
    counts = ", ".join(f"{k} {v}" for k, v in o["class_counts_basic"].items())
    paper_counts = ", ".join(f"{k} {v}" for k, v in pt["basic"].items())
    seeds = o["seeds"] if not isinstance(o["seeds"], list) else ", ".join(str(s) for s in o["seeds"])
    return "\n".join([
        "# jaxtrail: the papers' experiments on the synthetic world",
        "",
        "Every number in this report is read from `results.json` beside it, which is computed from "
        "this run's cached stage outputs. Columns marked *paper* are DL-Cooper's and SF-Cooper's "
        "published numbers on their own data (`jaxtrail.paper`), shown for comparison only.",
        "",
        f"- Test set: {o['n_test']} pairs, {o['n_basic']} basic ({counts}) and {o['n_limited_view']} "
        f"limited-view pairs from {o['n_locations']} locations. Paper: basic {paper_counts}; limited view "
        f"{', '.join(f'{k} {v}' for k, v in pt['limited_view'].items())} from "
        f"{pt['limited_view_locations']} locations.",
        f"- Classifiers: {models}. Fusion heads: {o['n_combos']} (head x input), {seeds} seed(s) each.",
        f"- Gate: {o['gate_rule']}; {o['n_thresholds']} thresholds from {_frac(o['threshold_min'], 2)} to "
        f"{_frac(o['threshold_max'], 2)}.",
        "- Mean ± std is over the fusion seeds (population std); accuracies in percent.",
    ])


def _section_table3(results) -> str:
    t = results["table3"]
    s = t["summary"]
    softmax = [r for r in t["rows"] if r.get("head") == "softmax" and r["std"] is not None]
    softmax_note = ""
    if softmax:
        spread = max(r["std"] for r in softmax)
        softmax_note = (f"SOFTMAX's spread over seeds is at most {_pct(spread, 2)} points: its problem is "
                        "convex, so every initialisation reaches the same optimum (the papers average over "
                        "runs because their initialisation mattered).")
    rows = []
    for r in t["rows"]:
        note = " (the fit ignores the seed)" if r["kind"] == "fusion" and r["deterministic"] else ""
        paper_cell = _pm(r["paper_mean"], r["paper_std"]) if r["paper_mean"] is not None else "n/a"
        rows.append([r["label"], _pm(r["mean"], r["std"]) + note, paper_cell, _pct(r["difference"], sign=True)])
    fvd = s["feature_vs_decision"]
    differing = [f["label"] for f in fvd if f["same_sign"] is False]
    thr = _frac(t["threshold"], 0)
    text = [
        f"## Table 3: accuracy on the basic test set at threshold {thr}",
        "",
        f"Threshold {thr} means every basic test pair is sent to fusion, so a fusion row is the head's own "
        "accuracy. The ground and aerial rows are the single classifiers (one trained model each).",
        "",
        _table(["method", "jaxtrail (%)", "paper (%)", "jaxtrail - paper (points)"], rows),
        "",
        "**What this shows.** "
        f"The best head here is {s['best_label']} at {_pct(s['best_mean'])}%, "
        f"{_pct(s['best_gain_over_ground'], sign=True)} points over the ground robot alone; "
        f"{s['n_beat_ground']} of {s['n_fusion']} heads beat the ground robot. The aerial robot alone is "
        f"{_pct(s['aerial_minus_ground'], sign=True)} points from the ground robot. "
        f"In the paper the best is {s['paper_best_label']} at {_pct(s['paper_best_mean'])}% "
        f"({_pct(s['paper_best_gain_over_ground'], sign=True)} points over its ground robot). "
        f"Feature fusion beats decision fusion for {s['n_feature_wins']} of {s['n_heads_compared']} heads "
        f"here and for {s['paper_n_feature_wins']} of {s['n_heads_compared']} in the paper"
        + (f"; the sign of that difference differs for {', '.join(differing)}." if differing
           else "; the sign agrees for every head.")
        + " The synthetic world is not the papers' data, so the difference column compares two settings, "
        "not two implementations. "
        f"These are the surface's t = {thr} column, seed by seed (largest difference "
        f"{_frac(s['surface_at_one_max_difference'], 6)}); {_pct(s['share_psi_one'], 2)}% of the basic test "
        f"pairs have psi = {thr} exactly in float32 and are fused at t = {thr} like every other."
        + (f" {softmax_note}" if softmax_note else ""),
    ]
    return "\n".join(text)


def _section_error_overlap(results) -> str:
    rows = [[r["split"], r["subset"], r["n"], _pct(r["ground_error"]), _pct(r["aerial_error"]),
             _pct(r["both_wrong"]), _pct(r["independent"]), _frac(r["ratio"], 2) if r["ratio"] is not None else "n/a",
             _pct(r["oracle_ceiling"])] for r in results["error_overlap"]["rows"]]
    text = ["## When both robots are wrong", "",
            "Fusion can only be right where at least one robot is, unless a head guesses: 1 - (both wrong) is the "
            "oracle ceiling of any head. If the two robots' errors were independent, both would be wrong on "
            "(ground error) x (aerial error) of the pairs.", "",
            _table(["split", "subset", "pairs", "ground wrong (%)", "aerial wrong (%)", "both wrong (%)",
                    "if independent (%)", "both / independent", "oracle ceiling (%)"], rows)]
    test = next((r for r in results["error_overlap"]["rows"] if r["split"] == "test" and r["subset"] == "basic"),
                None)
    if test is not None:
        best = results["table3"]["summary"]
        text += ["", "**What this shows.** "
                 f"On the basic test pairs both robots are wrong on {_pct(test['both_wrong'])}%, "
                 f"{_frac(test['ratio'], 2)} times the {_pct(test['independent'])}% of independent errors, which "
                 f"caps fusion at {_pct(test['oracle_ceiling'])}%; the best head reaches {_pct(best['best_mean'])}%."]
    return "\n".join(text)


def _section_deviations(results) -> str:
    d = results["deviations"]
    models = ", ".join(f"{v} ({k})" for k, v in d["models"].items()) or "not recorded"
    link = d["link"]
    ratio = (f"{d['n_fusion']} fusion-split pairs against {d['n_test']} test pairs (ratio "
             f"{_frac(d['fusion_to_test'], 2)}; DL-Cooper's fusion heads use a train:test ratio of "
             f"{d['paper_fusion_ratio'][0]}:{d['paper_fusion_ratio'][1]})"
             if d["n_fusion"] else f"{d['n_test']} test pairs")
    dnn, alexnet = d["dnn"], d["alexnet"]
    items = [
        f"- **Held-out fusion split.** The heads train on the `{d['train_split']}` split, which the classifiers "
        f"never saw, and are tested on the test split: {ratio}. The papers do not say which images their fusion "
        "heads were trained on; training them on the classifiers' own training images would feed them "
        "over-confident probabilities.",
        "- **DNN loss.** The four-layer DNN averages the classification loss over samples where the papers' "
        f"eq. 2 sums it, so the papers' lambda = {dnn['lambda']:g} acts on a mean: against a summed loss the "
        "effective lambda is lambda x n"
        + (f" = {d['effective_lambda']:.3g} for the {d['n_fusion']} training pairs" if d["n_fusion"] else "")
        + f", and the learning rate {dnn['learning_rate']:g} applies to the mean gradient.",
        "- **Input standardisation.** The DNN standardises each input with the training split's mean and "
        f"standard deviation (the papers do not say; the {alexnet['feature_dim']} FC7 values and the "
        f"{alexnet['decision_dim']} probabilities have very different scales). The SVM and SOFTMAX see the raw "
        "values.",
        f"- **Eq. 7 smoothing.** The threshold maximises eq. 7 with {d['smoothing']} added to each count, "
        "among the thresholds that send some but not all of the correct and of the wrong ground decisions "
        f"(t = {_frac(d['threshold'], 2)}; eq. 7 as written picks {_frac(d['threshold_exact'], 2)}).",
        ("- **Modelled link.** The link between the robots is a model, not a measurement: "
         f"{_frac(d['bandwidth_mbps'], 1)} Mbit/s and a {_ms(link['round_trip_s'])} round trip "
         f"({link['value_bytes']} bytes per value). The papers measured Wi-Fi to a cloud server."
         if link else "- **Link.** No latency was measured in this run."),
        "- **Synthetic world.** The images are rendered by jaxtrail's own trail world (trees, canopies, "
        "shadows, lighting and camera geometry after SF-Cooper's setup), not the papers' forest footage; "
        "accuracies compare settings, not implementations.",
        f"- **Classifiers.** This profile uses {models}; the papers train AlexNet on images rescaled to "
        f"{alexnet['input_size']} x {alexnet['input_size']} (the `paper` profile).",
    ]
    return "\n".join(["## Deviations from the papers", "", *items])


def _section_confusion(results) -> str:
    parts = ["## Confusion matrices (SF-Cooper Tables 4 to 7 in kind)", ""]
    if not results["confusion"]:
        return "\n".join(parts + ["No SVM-decision or DNN-feature predictions in this run."])
    parts.append("Rows are true labels, columns predicted labels in the papers' order; counts of one seed "
                 "(the one with the median basic accuracy), the paper's counts after the slash.")
    for m in results["confusion"]:
        pap = m.get("paper")
        header = ["true \\ predicted"] + list(m["order"]) + ["total"]
        rows = []
        for true, counts in m["rows"].items():
            paper_counts = pap["rows"].get(true) if pap else None
            cells = [f"{c} / {paper_counts[j]}" if paper_counts else f"{c}" for j, c in enumerate(counts)]
            total = f"{m['row_totals'][true]}" + (f" / {pap['row_totals'][true]}" if paper_counts else "")
            rows.append([true] + cells + [total])
        subset = "basic" if m["subset"] == "basic" else "limited-view"
        title = f"### {m['label']}, {subset} test pairs (seed {m['seed']}, counting from 0, of {m['seeds']})"
        mc = m["most_confused"]
        sentence = (f"**What this shows.** {_pct(m['accuracy'])}% of these pairs are right")
        if pap:
            pmc = pap["most_confused"]
            sentence += f" (paper, Table {pap['table']}: {_pct(pap['accuracy'])}%)"
        sentence += "; the most frequent error is " + (
            f"true {mc['true']} predicted {mc['predicted']} ({_pairs(mc['count'])})" if mc["true"] else "none")
        if pap:
            sentence += f", in the paper true {pmc['true']} predicted {pmc['predicted']} ({_pairs(pmc['count'])})"
        sentence += "."
        if m["subset"] == "limited_view":
            sentence += (f" GS, a label no limited-view pair has, is predicted for {m['predicted_gs']} of "
                         f"{m['total']} pairs" + (f" (paper: {pap['predicted_gs']} of {pap['total']})" if pap else "")
                         + ".")
        parts += ["", title, "", _table(header, rows), "", sentence]
    return "\n".join(parts)


def _section_limited_view(results) -> str:
    lv = results["limited_view"]
    s = lv["summary"]
    rows = []
    for m in lv["methods"]:
        paper_cell = (f"{_pct(m['paper_start'])} → {_pct(m['paper_end'])} ({_pct(m['paper_change'], sign=True)})"
                      if m["paper_start"] is not None else "n/a")
        rows.append([m["label"], _pct(m["start"]), _pct(m["end"]), _pct(m["change"], sign=True), paper_cell])
    ground = next(m for m in lv["methods"] if m["name"] == "ground")
    paper_locations = next((m["paper_locations"] for m in lv["methods"] if m["paper_locations"]), None)
    text = [
        "## Accuracy as limited-view locations are added (SF-Cooper Figs. 5 and 6)",
        "",
        f"Column k adds the limited-view pairs of the first k of {lv['n_locations']} limited-view test "
        f"locations to the basic test set ({lv['n_samples'][0]} pairs at k = {lv['locations'][0]}, "
        f"{lv['n_samples'][-1]} at k = {lv['locations'][-1]}); fusion heads at threshold "
        f"{_frac(results['table3']['threshold'], 0)} (every pair fused).",
        "",
        _table(["method", f"k = {lv['locations'][0]} (%)", f"k = {lv['locations'][-1]} (%)", "change (points)",
                f"paper, {paper_locations} locations (%)"], rows),
        _figure(results, "fig5"),
        _figure(results, "fig6"),
        "**What this shows.** "
        f"Adding all {lv['n_locations']} limited-view "
        f"locations {_compare(ground['change'], 'raises', 'lowers', 'leaves unchanged')} the ground robot's "
        f"accuracy ({_pct(ground['change'], sign=True)} points, {_pct(ground['start'])}% → {_pct(ground['end'])}%)"
        + (f"; in the paper, with {ground['paper_locations']} locations, {_pct(ground['paper_start'])}% → "
           f"{_pct(ground['paper_end'])}% ({_pct(ground['paper_change'], sign=True)} points)"
           if ground["paper_start"] is not None else "")
        + f". The fusion heads change by {_pct(s['min_fusion_change'], sign=True)} to "
        f"{_pct(s['max_fusion_change'], sign=True)} points; the one that holds up best is "
        f"{s['most_robust_label']} ({_pct(s['most_robust_change'], sign=True)}), and the most accurate with "
        f"every location added is {s['best_at_all_label']} ({_pct(s['best_at_all_end'])}%)."
        + (f" Of the heads the paper gives end points for, {s['paper_most_robust_label']} holds up best there "
           f"({_pct(s['paper_most_robust_change'], sign=True)} points)." if s["paper_most_robust"] else ""),
    ]
    return "\n".join(text)


def _section_threshold_surface(results) -> str:
    ts = results["threshold_surface"]
    marks = ts["mark_thresholds"]
    fig7 = results["paper"]["fig7"]
    rows = []
    for subset in ("basic", "all"):
        sub = ts["subsets"][subset]
        acc = sub["accuracy"]
        rows.append([f"basic + {sub['locations']} locations", _pct(acc["flat_start"]), _pct(acc["flat_end"]),
                     _pct(acc["rise_end"]), _pct(acc["top"]), _pct(sub["flat_change"], sign=True),
                     _pct(sub["rise_change"], sign=True)])
    header = ["subset"] + [f"t = {_frac(marks[k], 2)} (%)" for k in ("flat_start", "flat_end", "rise_end", "top")]
    header += [f"{_frac(marks['flat_start'], 2)} → {_frac(marks['flat_end'], 2)} (points)",
               f"{_frac(marks['flat_end'], 2)} → {_frac(marks['rise_end'], 2)} (points)"]
    basic, every = ts["subsets"]["basic"], ts["subsets"]["all"]
    text = [
        f"## Accuracy over thresholds and limited-view locations, {ts['label']} (SF-Cooper Fig. 7)",
        "",
        "Gated system: the ground decision where psi ≥ t, the head's where psi < t; mean over seeds.",
        "",
        _table(header, rows),
        _figure(results, "fig7"),
        "**What this shows.** "
        f"On the basic set the accuracy changes by {_pct(basic['flat_change'], sign=True)} points from "
        f"t = {_frac(marks['flat_start'], 2)} to {_frac(marks['flat_end'], 2)} and by "
        f"{_pct(basic['rise_change'], sign=True)} from {_frac(marks['flat_end'], 2)} to "
        f"{_frac(marks['rise_end'], 2)} (with every location: {_pct(every['flat_change'], sign=True)} and "
        f"{_pct(every['rise_change'], sign=True)}); its maximum on the grid shown is "
        f"{_pct(basic['max_accuracy'])}% at t = {_frac(basic['argmax_threshold'], 2)}. SF-Cooper describes its "
        f"Fig. 7 as flat from {_frac(fig7['flat_range'][0], 2)} to {_frac(fig7['flat_range'][1], 2)} with a "
        f"sharp rise from {_frac(fig7['rise_range'][0], 2)} to {_frac(fig7['rise_range'][1], 2)}; where the "
        "rise here sits depends on how the synthetic classifiers' confidences are spread.",
    ]
    return "\n".join(text)


def _section_threshold_choice(results) -> str:
    c = results["threshold_choice"]
    rows = [[m["label"], _pct(m["basic_at_chosen"]), _pct(m["basic_at_one"]), _pct(m["basic_change"], sign=True),
             _pct(m["all_at_chosen"]), _pct(m["all_at_one"]), _pct(m["all_change"], sign=True)]
            for m in c["combos"]]
    t, one = _frac(c["chosen"], 2), _frac(c["one"], 2)
    rec = c["paper_recommended"]
    text = [
        "## The threshold by DL-Cooper's eq. 7",
        "",
        "f(t) = (1 - CL(t)) WL(t) / (CL(t) (1 - WL(t))), with CL(t) / WL(t) the fraction of correct / wrong "
        f"ground decisions the gate sends at t (psi < t), on every pair of the {c['split']} split (the split the "
        "heads train on, never the test split). Candidates are the thresholds that send some but not all of "
        f"the correct and of the wrong decisions ({c['n_interior']} of {c['n_thresholds']}), where eq. 7 is "
        "finite as written; the first maximum wins. "
        f"The threshold used adds {c['smoothing']} to each of the four counts (the Haldane-Anscombe correction), "
        "so that a threshold sending one or two wrong decisions and no correct one does not win on a single "
        "sample. This one threshold is used everywhere below (the latency run, the theorem tables, the figures).",
        "",
        _table(["method", f"basic, t = {t} (%)", f"basic, t = {one} (%)", "change", f"all, t = {t} (%)",
                f"all, t = {one} (%)", "change"], rows),
        _figure(results, "threshold"),
        "**What this shows.** "
        f"Eq. 7 with smoothing picks t = {t}; eq. 7 as written picks t = {_frac(c['chosen_exact'], 2)}"
        f"{' (the same)' if c['exact_equals_used'] else ''}, and t = {t} is used. DL-Cooper found "
        f"{_frac(c['paper_threshold'], 2)} ({_frac(c['chosen_minus_paper'], 2, sign=True)} here) and SF-Cooper "
        f"recommends {_frac(rec[0], 2)} to {_frac(rec[1], 2)}, which t = {t} is "
        f"{'inside' if c['in_paper_recommended'] else 'outside'}. At t = {t} the gate sends "
        f"{_pct(c['fusion_rate_basic'])}% of the basic test pairs ({_pct(c['fusion_rate_all'])}% of all test "
        f"pairs) to fusion, against {_pct(c['fusion_rate_basic_at_one'])}% at t = {one}. "
        f"{_pct(c['share_psi_one_test'], 2)}% of the test pairs have psi = {one} exactly in float32 "
        f"({_pct(c['share_psi_one_split'], 2)}% on the {c['split']} split); t = {one} fuses them too.",
    ]
    return "\n".join(text)


def _section_theorem1(results) -> str:
    t1 = results["theorem1"]
    s, chk = t1["summary"], t1["paper_check"]
    rows = [[r["label"], f"basic + {r['locations']}", _frac(r["threshold"], 2), _frac(r["G"]), _frac(r["F"]),
             _frac(r["p_w"]), _frac(r["p_c"]), _frac(r["H_measured"]), _frac(r["H_papers"]),
             _frac(r["max_false_positive_rate"])] for r in t1["rows"]]
    text = [
        "## Theorem 1: accuracy of the gated system",
        "",
        "G ground accuracy, F fusion accuracy (every pair fused), p_w = wrong ground decisions not sent to "
        "fusion / wrong ground decisions (the papers' p), p_c = correct ground decisions sent / correct ones "
        "(for which the papers reuse the same p). H by the papers' Theorem 1 uses p = p_w for both; "
        "p_max: H ≥ G iff p ≤ p_max. Test split, means over seeds, at the eq. 7 threshold and at "
        f"{_frac(results['overview']['table3_threshold'], 0)}.",
        "",
        _table(["method", "subset", "t", "G", "F", "p_w (papers' p)", "p_c", "H measured", "H Theorem 1",
                "p_max"], rows),
        "",
        "**What this shows.** "
        f"With the papers' p, Theorem 1 is off the measured H by up to {_frac(s['max_papers_error'], 4)}, "
        f"because the gate's two errors are not one rate (p_c ≠ p_w). Its condition p ≤ p_max says correctly "
        f"whether H ≥ G in {s['n_agree']} of {s['n_rows']} rows (H ≥ G holds in {s['n_measured_gain']}). Keeping "
        f"the two rates and the fusion accuracies on the two subsets sent apart gives H exactly (largest "
        f"difference {_frac(s['max_two_rate_error'], 4)}, rounding). The papers' example G = {_frac(chk['G'])}, "
        f"F = {_frac(chk['F'])} gives p ≤ {_frac(chk['max_false_positive_rate'])} with jaxtrail's formula, "
        f"{_frac(chk['paper_max_false_positive_rate'])} in the paper.",
    ]
    if t1["prediction"]:
        prows = [[r["label"], r["subset"], _frac(r["G"]), _frac(r["G_fusion"]), _frac(r["p_c"]), _frac(r["p_w"]),
                  _frac(r["F_c"]),
                  _frac(r["F_w"]), _frac(r["H_predicted"]), _frac(r["H_papers"]), _frac(r["H_measured"]),
                  _frac(r["se_measured"]), _frac(r["error"], 4, sign=True),
                  _frac(r["z"], 2, sign=True) if r["z"] is not None else "n/a"] for r in t1["prediction"]]
        text += [
            "",
            "### Theorem 1 as a prediction",
            "",
            "The gate's rates p_c, p_w and the fusion accuracies F_c, F_w (and F for the papers' form) are "
            f"estimated on the split the heads train on ({max(r['n_fusion'] for r in t1['prediction'])} pairs in "
            "all; the heads' decisions there are out-of-fold: each location's pairs are predicted by a head "
            "fitted on the other half of the locations, one seed). With the ground accuracy G measured on the "
            "test split, Theorem 1 then predicts H on the test split at the same threshold, compared with the H "
            "measured there (mean over seeds). G on the fusion split is shown for comparison. se: the binomial "
            "standard error of the measured H; z: the error over the combined binomial standard error of both "
            "(pairs of one location are alike, so binomial errors understate the spread between splits).",
            "",
            _table(["method", "subset", "G (test)", "G (fusion)", "p_c", "p_w", "F_c", "F_w", "H predicted (two rates)",
                    "H predicted (Theorem 1)", "H measured", "se", "error", "z"], prows),
            "",
            "**What this shows.** "
            f"The two-rate prediction is within two standard errors of the measured H in "
            f"{s['n_within_2se']} of {s['n_predicted']} rows (mean absolute error "
            f"{_frac(s['mean_prediction_error'], 4)}, largest {_frac(s['max_prediction_error'], 4)}) and below it "
            f"in {s['n_below']} of {s['n_predicted']}; the "
            f"papers' single-rate formula with the same estimates is off by {_frac(s['mean_papers_prediction_error'], 4)} "
            "on average.",
        ]
    return "\n".join(text)


def _section_theorem2(results) -> str:
    t2 = results["theorem2"]
    rows = [[f"{r['input']} fusion", _ms(r["l_g"]), _ms(r["l_extra"]) if r["l_extra"] is not None else "n/a",
             _ms(r["l_f"]), _frac(r["mu"]), _frac(r["bound"]), _ms(r["papers_s"]),
             _ms(r["reuse_s"]) if r["reuse_s"] is not None else "n/a",
             _ms(r["measured_s"]) if r["measured_s"] is not None else "n/a"] for r in t2["rows"]]
    sentences = []
    for r in t2["rows"]:
        sentence = (f"For {r['input']} fusion, mu = {_frac(r['mu'])} is "
                    f"{'below' if r['condition_holds'] else 'not below'} 1 - l_g/l_f = {_frac(r['bound'])}, so the "
                    f"papers' Theorem 2 predicts the gate {'is' if r['predicted_faster'] else 'is not'} faster than "
                    f"always fusing ({_ms(r['papers_s'])} against {_ms(r['l_f'])} per decision)")
        if r["measured_s"] is not None:
            sentence += (f"; measured, the gated run took {_ms(r['measured_s'])} per decision, "
                         f"{'faster' if r['measured_faster'] else 'not faster'} than always fusing")
            if r["follows"] == "reuse":
                sentence += (f". The measurement follows the reuse decomposition l_g + mu l_extra = "
                             f"{_ms(r['reuse_s'])} (error {_ms(r['reuse_error_s'])}, against "
                             f"{_ms(r['papers_error_s'])} for the papers' formula): a fused decision here reuses "
                             "the ground robot's output and costs l_g + l_extra once, while the papers' formula "
                             f"counts l_g again for each fused decision ({_ms(r['double_counted_s'])} per "
                             "decision on average)")
            elif r["follows"] == "papers":
                sentence += (f". The measurement is nearer the papers' formula (error {_ms(r['papers_error_s'])}) "
                             f"than the reuse decomposition {_ms(r['reuse_s'])} (error {_ms(r['reuse_error_s'])} "
                             ")")
        sentences.append(sentence + ".")
    if t2["source"] != "measured":
        sentences.append("No latency was measured in this run, so l_g and l_f are the papers' values and only "
                         "mu comes from this run.")
    text = [
        "## Theorem 2: latency of the gated system",
        "",
        f"As the papers state it: l_s = l_g + mu l_f, with l_f the latency per decision of the system that always "
        f"fuses (here the measured mean of the ungated run), and the gate beats always fusing iff mu < 1 - l_g / "
        f"l_f. Beside it, the decomposition this pipeline implements: a fused decision reuses the ground output "
        f"and adds the fusion path l_extra (aerial classifier, link, head), so l_s = l_g + mu l_extra. mu is the "
        f"fraction fused in the timed run, at the run's eq. 7 threshold t = {_frac(t2['threshold'], 2)}.",
        "",
        _table(["input", "l_g", "l_extra", "l_f (always fusing)", "mu", "1 - l_g/l_f", "l_g + mu l_f",
                "l_g + mu l_extra", "l_s measured"], rows),
        "",
        "**What this shows.** " + " ".join(sentences),
    ]
    return "\n".join(text)


def _section_latency(results) -> str:
    lat = results["latency"]
    head = "## Latency per decision over a run (SF-Cooper Fig. 12)"
    if not lat["available"]:
        return "\n".join([head, "", "No latency JSON was found for this run, so there is no latency figure. "
                          "Run the latency stage to measure it."])
    rows = [[s["label"], s["n_decisions"], _ms(s["mean_s"]), _ms(s["median_s"]), _ms(s["max_s"]),
             _frac(s["fusion_rate"]) if s["fusion_rate"] is not None else "n/a"] for s in lat["series"]]
    sm = lat["summary"]
    sentences = []
    if "feature_over_decision" in sm:
        sentences.append(f"Without the gate, feature fusion takes {_frac(sm['feature_over_decision'], 2)} times "
                         "as long per decision as decision fusion (the paper: longer, as the feature vectors "
                         "cross the link).")
    for kind in ("decision", "feature"):
        key = f"gated_over_always_{kind}"
        if key in sm:
            sentences.append(f"With the gate, {kind} fusion takes {_frac(sm[key], 2)} times its ungated time.")
    link = lat.get("link")
    if link:
        transfer = ", ".join(f"{_ms(t['transfer_s'])} for {t['input']} fusion ({t['payload_bytes']} bytes)"
                             for t in lat.get("transfer", []))
        sentences.append(
            f"The link is modelled, not measured: {_frac(lat['bandwidth_mbps'], 1)} Mbit/s and a "
            f"{_ms(link['round_trip_s'])} round trip give {transfer}."
            + (f" That model accounts for {_pct(sm['link_share_of_gap'])}% of the gap between feature and "
               "decision fusion without the gate." if "link_share_of_gap" in sm else ""))
    text = [head, "", _table(["run", "decisions", "mean", "median", "max", "fraction fused"], rows),
            _figure(results, "latency"), "**What this shows.** " + (" ".join(sentences) or
                                                                     "The runs measured are listed above.")]
    return "\n".join(text)


def _section_samples(results) -> str:
    s = results["samples"]
    rows = [[c["title"], c["count"], _pct(c["fraction"]), c["shown"]] for c in s["categories"]]
    text = [
        f"## Sample pairs (the papers' Figs. 8 to 10 in kind), {s['label']}",
        "",
        f"Seed {s['seed']} (counting from 0) of {s['seeds']}, every pair fused; the ground decision is the ground "
        "robot alone.",
        "",
        _table(["category", "test pairs", "share (%)", "shown"], rows),
        _figure(results, "samples") if s.get("images") == "shown" else
        f"\nThe mosaic was not drawn: {s.get('images') or 'no images'}.\n",
        "**What this shows.** "
        f"Fusion corrects the ground robot on {s['n_corrected']} of {s['n_test']} test pairs "
        f"({_pct(s['fraction_corrected'])}%, {s['n_corrected_limited_view']} of them limited-view) and turns a "
        f"right ground decision wrong on {s['n_broken']} ({_pct(s['fraction_broken'])}%).",
    ]
    return "\n".join(text)


SECTIONS = {
    "overview": _overview,
    "table3": _section_table3,
    "error_overlap": _section_error_overlap,
    "confusion": _section_confusion,
    "limited_view": _section_limited_view,
    "threshold_surface": _section_threshold_surface,
    "threshold_choice": _section_threshold_choice,
    "theorem1": _section_theorem1,
    "theorem2": _section_theorem2,
    "latency": _section_latency,
    "samples": _section_samples,
    "deviations": _section_deviations,
}


def render_section(results: Mapping[str, Any], name: str) -> str:
    """One section of the report as markdown (``name`` in :data:`SECTIONS`)."""
    if name not in SECTIONS:
        raise ValueError(f"section {name!r} is not one of {sorted(SECTIONS)}")
    return SECTIONS[name](results).rstrip() + "\n"


def render_report(results: Mapping[str, Any]) -> str:
    """The whole ``REPORT.md`` from a :func:`build_results` dict (pure formatting)."""
    return "\n".join(render_section(results, name) for name in SECTIONS)


# ---------------------------------------------------------------------------------
# Writing.


def write_text(path: str, text: str) -> str:
    """Writes text atomically (temporary file beside it, then ``os.replace``)."""
    return atomic.write_bytes(path, text.encode())


def write_json(path: str, payload) -> str:
    """Writes strict JSON (no NaN) atomically."""
    return atomic.write_bytes(path, json.dumps(payload, indent=1, allow_nan=False).encode())


def load_sample_images(source, rows: Sequence[Mapping[str, Any]]) -> dict[str, np.ndarray]:
    """The ground/aerial images of the mosaic's pairs, from a random-access source.

    Args:
      source: ``jaxtrail.data.load(data_dir, "test")`` or any sequence of example
        dicts (``ground``, ``aerial`` uint8 [H, W, 3], ``alpha_deg``, ``label``).
      rows: ``results["samples"]["rows"]`` (their ``index`` is the position in the split).

    Returns:
      ``{"ground", "aerial": UInt8[Array, "n H W 3"], "alpha_deg": Float[Array, "n"]}``.

    Raises:
      ValueError: an index outside the source, a label that disagrees (the data is
        not the one the predictions were made on), or an example without an aerial image.
    """
    ground, aerial, alpha = [], [], []
    for row in rows:
        if not 0 <= row["index"] < len(source):
            raise ValueError(f"sample index {row['index']} is outside the test split ({len(source)} examples)")
        example = source[row["index"]]
        if "aerial" not in example:
            raise ValueError(f"test example {row['index']} has no aerial image")
        if int(example["label"]) != row["label"]:
            raise ValueError(f"test example {row['index']} has label {int(example['label'])} but the predictions "
                             f"say {row['label']}: the data dir is not the one the run used")
        ground.append(np.asarray(example["ground"], np.uint8))
        aerial.append(np.asarray(example["aerial"], np.uint8))
        alpha.append(float(example.get("alpha_deg", np.nan)))
    return {"ground": np.stack(ground), "aerial": np.stack(aerial), "alpha_deg": np.asarray(alpha, np.float32)}


def write_report(paths: RunPaths, out_dir: str, *, source=None, figures_subdir: str = "figures") -> dict:
    """Loads the stage outputs, writes ``REPORT.md``, ``results.json`` and the figures.

    Args:
      paths: the stage outputs (:func:`find_run_paths`).
      out_dir: where the report goes (figures in ``out_dir/figures_subdir``).
      source: the test split's examples for the mosaic; None opens
        ``jaxtrail.data.load(data_dir, "test")`` with ``paths.data_dir`` or the
        features' recorded data dir. Without images the mosaic is skipped and the
        report says why.
      figures_subdir: folder of the PNGs, relative to ``out_dir``.

    Returns:
      ``{"report": path, "results": path, "figures": [paths]}``.
    """
    from jaxtrail import figures  # matplotlib is imported only when drawing

    inputs = load_inputs(paths)
    results = build_results(inputs)
    images = None
    try:
        if source is None:
            data_dir = paths.data_dir or (inputs.meta or {}).get("data_dir")
            if not data_dir:
                raise ValueError("no data dir given or recorded in the features' meta.json")
            source = open_test_source(data_dir)
        if results["samples"]["rows"]:
            images = load_sample_images(source, results["samples"]["rows"])
            results["samples"]["images"] = "shown"
    except (ValueError, FileNotFoundError, OSError) as err:
        results["samples"]["images"] = f"the test images could not be read ({err})"
    figure_dir = os.path.join(out_dir, figures_subdir)
    written = figures.write_figures(results, images, figure_dir)
    results["figures"] = [
        {"key": key, "file": os.path.relpath(path, out_dir), "title": figures.FIGURES[key].title,
         "caption": figures.FIGURES[key].caption}
        for key, path in written.items()
    ]
    results_path = write_json(os.path.join(out_dir, "results.json"), results)
    report_path = write_text(os.path.join(out_dir, "REPORT.md"), render_report(results))
    return {"report": report_path, "results": results_path, "figures": list(written.values())}


def open_test_source(data_dir: str):
    """``jaxtrail.data.load(data_dir, "test")`` (imported lazily: it pulls in TFDS)."""
    from jaxtrail import data

    return data.load(data_dir, "test")


def experiment_arguments(parser) -> None:
    """The arguments every ``experiments/`` script shares (run dir, overrides, destination)."""
    parser.add_argument("--out", required=True, help="the run directory (`jaxtrail reproduce --out`)")
    parser.add_argument("--dest", default=None, help="where to write (default: --out; tables in "
                        "DEST/tables, figures in DEST/figures)")
    parser.add_argument("--predictions", default=None, help="PRED_DIR (default: found under --out)")
    parser.add_argument("--analysis", default=None, help="analysis dir (default: found under --out)")
    parser.add_argument("--features", default=None, help="FEATURES_DIR (default: found under --out)")
    parser.add_argument("--latency", default=None, help="latency JSON (default: found under --out)")
    parser.add_argument("--data-dir", default=None, help="data dir (default: the features' meta.json)")


def paths_from_arguments(args) -> RunPaths:
    """:class:`RunPaths` from :func:`experiment_arguments`' parsed arguments."""
    return find_run_paths(args.out, predictions_dir=args.predictions, analysis_dir=args.analysis,
                          features_dir=args.features, latency_file=args.latency, data_dir=args.data_dir)


def run_experiment(argv, *, name: str, doc: str, sections: Sequence[str] = (),
                   figure_keys: Sequence[str] = ()) -> int:
    """The body of an ``experiments/`` script: one table and/or figures of a run.

    Builds the results from the run's cached stage outputs, writes each section to
    ``DEST/tables/<name>.md`` (and prints it) and draws the figures into
    ``DEST/figures``. A figure whose input is missing (latency, images) is skipped
    with a message; its section says why.

    Args:
      argv: command-line arguments (None: ``sys.argv``).
      name: the script's name (the table file's stem).
      doc: the script's docstring (its first paragraph is the usage line).
      sections: :data:`SECTIONS` keys to render.
      figure_keys: ``jaxtrail.figures.FIGURES`` keys to draw.

    Returns:
      The exit code (0).
    """
    import argparse

    from jaxtrail import figures

    parser = argparse.ArgumentParser(prog=f"experiments/{name}.py", description=doc.strip().split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    experiment_arguments(parser)
    args = parser.parse_args(argv)
    paths = paths_from_arguments(args)
    inputs = load_inputs(paths)
    results = build_results(inputs)
    dest = args.dest or args.out
    images = None
    if "samples" in figure_keys:
        data_dir = paths.data_dir or (inputs.meta or {}).get("data_dir")
        try:
            if not data_dir:
                raise ValueError("no data dir given (--data-dir) or recorded in the features' meta.json")
            images = load_sample_images(open_test_source(data_dir), results["samples"]["rows"])
            results["samples"]["images"] = "shown"
        except (ValueError, FileNotFoundError, OSError) as err:
            results["samples"]["images"] = f"the test images could not be read ({err})"
    for key in figure_keys:
        spec = figures.FIGURES[key]
        if (spec.needs == "latency" and not results["latency"]["available"]) or (
                spec.needs == "images" and images is None):
            print(f"{name}: {spec.filename} not drawn ({spec.needs} missing)")
            continue
        path = spec.draw(results, images, os.path.join(dest, "figures", spec.filename))
        # Relative to the table file, which links it.
        results["figures"].append({"key": key, "file": os.path.relpath(path, os.path.join(dest, "tables")),
                                   "title": spec.title,
                                   "caption": spec.caption})
        print(f"{name}: wrote {path}")
    if sections:
        text = "\n".join(render_section(results, section) for section in sections)
        path = write_text(os.path.join(dest, "tables", f"{name}.md"), text)
        print(text)
        print(f"{name}: wrote {path}")
    return 0
