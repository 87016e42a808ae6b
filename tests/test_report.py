"""The report layer (jaxtrail.report, jaxtrail.figures, jaxtrail.paper) on a tiny synthetic run."""

import importlib.util
import json
import math
import os
import re
from pathlib import Path

import numpy as np
import pytest

from jaxtrail import analysis, figures, io, paper, report
from jaxtrail.stages import analyze
from jaxtrail.labels import GS, ML, MR


REPO = Path(__file__).resolve().parents[1]
HEADS, INPUTS, SEEDS = ("svm", "softmax", "dnn"), ("decision", "feature"), 3
N_BASIC, N_LOCATIONS, PER_LOCATION = 48, 4, 6
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _noisy_pred(rng, label, accuracy):
    wrong = (label + rng.integers(1, 3, size=label.shape)) % 3
    return np.where(rng.random(label.shape) < accuracy, label, wrong).astype(np.int32)


def _probs_for(rng, pred):
    """Softmax-like rows whose argmax is ``pred`` and whose max spans (0.34, 1)."""
    n = pred.shape[0]
    raw = rng.dirichlet(np.ones(3), size=n).astype(np.float32)
    top = raw.max(axis=1, keepdims=True)
    raw[np.arange(n), pred] = top[:, 0] + 1e-3
    return (raw / raw.sum(axis=1, keepdims=True)).astype(np.float32)


def _split(rng, n_basic, location_offset):
    basic_label = rng.permutation(np.resize(np.array([ML, GS, MR], np.int32), n_basic))
    limited_label = np.resize(np.array([ML, MR], np.int32), N_LOCATIONS * PER_LOCATION)
    label = np.concatenate([basic_label, limited_label]).astype(np.int32)
    n = label.size
    limited_view = np.arange(n) >= n_basic
    location = np.where(limited_view, 100 + (np.arange(n) - n_basic) // PER_LOCATION, np.arange(n) % 5)
    location = (location + location_offset).astype(np.int32)
    ground_pred = np.where(limited_view, _noisy_pred(rng, label, 0.3), _noisy_pred(rng, label, 0.75))
    ground_probs = _probs_for(rng, ground_pred)
    aerial_probs = _probs_for(rng, _noisy_pred(rng, label, 0.8))
    return {
        "label": label, "location": location, "limited_view": limited_view, "ground_probs": ground_probs,
        "aerial_probs": aerial_probs, "ground_confidence": ground_probs.max(axis=1),
        "index": np.arange(n, dtype=np.int32),
    }


#: The latency stage's summary (per kind: l_g, the fusion path, always fusing, mu, gated mean).
LATENCY_SUMMARY = {"kinds": {
    "decision": {"l_g": 0.0012, "l_extra": 0.003, "l_f": 0.0042, "mu": 0.4, "gated_mean": 0.0024},
    "feature": {"l_g": 0.0012, "l_extra": 0.005, "l_f": 0.0062, "mu": 0.4, "gated_mean": 0.0032},
}}


def make_run(root: Path, seed: int = 0, *, latency: bool = True, drive: bool = True) -> dict:
    """Writes a features dir, a predictions dir (with the fusion split), an analysis dir (and a latency
    JSON, and a drive stage's drive.json)."""
    rng = np.random.default_rng(seed)
    common = _split(rng, N_BASIC, 0)
    fusion_split = _split(rng, 2 * N_BASIC, 1000)
    label, n = common["label"], common["label"].size
    features_dir = root / "features"
    features_dir.mkdir(parents=True)
    np.savez(features_dir / "test.npz", **common, ground_features=rng.normal(size=(n, 4)).astype(np.float32),
             aerial_features=rng.normal(size=(n, 4)).astype(np.float32))
    (features_dir / "meta.json").write_text(json.dumps({
        "models": {"ground": {"model": {"name": "small_cnn"}, "feature_dim": 4},
                   "aerial": {"model": {"name": "small_cnn"}, "feature_dim": 4}},
        "data_dir": "", "accuracies": {"test": {"ground_accuracy": 0.6}},
    }))
    arrays, combos = dict(common), []
    for h, head in enumerate(HEADS):
        for kind in INPUTS:
            name = f"{head}_{kind}"
            pred = np.stack([_noisy_pred(rng, label, 0.8 + 0.03 * h) for _ in range(SEEDS)])
            seeds, extra = SEEDS, {}
            if name == "svm_decision":  # deterministic: one fit, recorded as one seed
                pred, seeds, extra = pred[:1], 1, {"deterministic": True, "seeds_requested": SEEDS}
            elif head == "svm":  # a manifest written before: the one fit repeated per seed
                pred = np.repeat(pred[:1], SEEDS, axis=0)
            arrays[f"pred__{name}"] = pred
            arrays[f"scores__{name}"] = np.eye(3, dtype=np.float32)[pred]
            fusion_split[f"oof__{name}"] = _noisy_pred(rng, fusion_split["label"], 0.8 + 0.03 * h)
            combos.append({"name": name, "head": head, "input": kind, "seeds": seeds, **extra,
                           "fit_seconds": [0.1] * seeds, "fit_mode": "shared" if head == "svm" else "vmapped"})
    pred_dir = root / "predictions"
    pred_dir.mkdir()
    np.savez(pred_dir / "test.npz", **arrays)
    np.savez(pred_dir / "fusion.npz", **fusion_split)
    manifest = {"combos": combos, "features_dir": str(features_dir), "train_split": "fusion"}
    (pred_dir / "manifest.json").write_text(json.dumps(manifest))
    result = analyze.analyze_predictions(arrays, manifest, thresholds=np.round(np.linspace(0.3, 1.0, 15), 6),
                                          fusion_arrays=fusion_split, latency=LATENCY_SUMMARY if latency else None)
    analysis_dir = root / "analysis"
    for file_name, key in zip(analyze.OUTPUT_FILES, ("surface", "theorems", "threshold")):
        io.write_json(analysis_dir / file_name, result[key], compact=True)
    if latency:
        runs = [{"name": f"{kind}_{'gated' if gated else 'always'}", "input": kind, "gated": gated,
                 "latency_s": (rng.random(30) * 0.002 + (0.004 if kind == "feature" else 0.002)).tolist(),
                 "fusion_rate": 0.4 if gated else 1.0}
                for kind in INPUTS for gated in (True, False)]
        (root / "latency.json").write_text(json.dumps({
            "ground_latency_s": 0.0012, "fusion_latency_s": {"decision": 0.0042, "feature": 0.0062},
            "extra_latency_s": {"decision": 0.003, "feature": 0.005},
            "transfer_s": {"decision": 0.0050048, "feature": 0.0051536}, "payload_bytes": {"decision": 12,
                                                                                         "feature": 384},
            "link": {"bandwidth_bps": 20e6, "round_trip_s": 0.005, "value_bytes": 4},
            "threshold": 0.8, "runs": runs}))
    if drive:
        write_fake_drive(root / "drive", rng)
    return {"arrays": arrays, "label": label, "fusion": fusion_split}


def write_fake_drive(folder: Path, rng) -> dict:
    """A drive stage's drive.json (docs/CONTRACTS.md, drive) with random episodes."""
    from jaxtrail.drive import compare, metrics

    rows_meta = [("ground", None, 0.0, "measured"), ("aerial", None, 0.0, "measured"),
                 ("always", "svm_decision", 1.0, "measured"), ("gated", "svm_decision", 0.81, "measured"),
                 ("grid", "svm_decision", 0.7, "papers"), ("ground", None, 0.0, "papers"),
                 ("gated", "svm_decision", 0.81, "papers"), ("always", "svm_decision", 1.0, "papers")]
    courses = {}
    for name, length in (("straight100", 100), ("zigzag300", 300)):
        rows = []
        for policy, combo, tau, profile in rows_meta:
            values = {k: rng.random(2) * (10 if k in ("interventions_per_100m", "blind_m") else 1)
                      for k in metrics.METRICS}
            values["metres"] = length + rng.integers(0, 5, 2).astype(float)
            values["finished"] = np.ones(2)
            values["disturbances"] = np.full(2, length / 50)
            values["recovered"] = rng.integers(0, 3, 2).astype(float)
            values["failed"] = values["disturbances"] - values["recovered"]
            values["recovery_m_total"] = values["recovered"] * 4.5
            values["interventions"] = values["failed"] + rng.integers(0, 2, 2)
            stats = metrics.summarize(values)
            rows.append({"policy": policy, "combo": combo, "threshold": tau, "latency": profile,
                         "label": f"{policy} {combo}", "episodes": {k: v.tolist() for k, v in values.items()},
                         **{k: {"mean": stats[k]["mean"], "std": stats[k]["std"]} for k in stats},
                         "recovery": metrics.recovery(values)})
        values = {k: np.asarray([r["episodes"][k] for r in rows]) for k in rows[0]["episodes"]}
        references = [0 if profile == "measured" else 5 for _, _, _, profile in rows_meta]
        for r, p in zip(rows, compare.paired(values, references, n_boot=50)):
            r["paired"] = {**p, "reference": rows[p["reference"]]["label"]}
        oracle = {"disturbances": np.full(2, length / 50), "recovered": np.full(2, length / 100),
                  "failed": np.full(2, length / 100), "recovery_m_total": np.full(2, length / 25)}
        papers = {**oracle, "recovered": np.zeros(2), "failed": np.full(2, length / 50)}
        courses[name] = {"length_m": length, "hilly": False, "rows": rows, "decisions": 7 * length,
                         "oracle": {"interventions": [0, 1], "metres": [length, length]}, "seconds": 12.5,
                         "oracle_disturbed": {"recovery": metrics.recovery(oracle), "latency_s": 0.0068,
                                              "latency": "measured"},
                         "oracle_disturbed_papers": {"recovery": metrics.recovery(papers), "latency_s": 1.92,
                                                     "latency": "papers"}}
    payload = {"format": "jaxtrail.drive/3", "threshold": 0.81, "courses": courses, "episodes": 2,
               "paired": {"method": "paired bootstrap over episodes", "n_boot": 50, "seed": 0, "level": 0.95},
               "latencies": {"main": {"ground": 0.0008, "aerial": 0.0058, "extra": {"decision": 0.006},
                                      "profile": "measured"},
                             "grid": {"ground": 0.18, "aerial": 0.185, "extra": {"decision": 1.74},
                                      "profile": "papers"}},
               "head_agreement": {"svm_decision": 1.0}, "steps_cap": 450, "figures": {},
               "config": {"width_m": 2.0, "margin_m": 0.5, "max_heading_error_deg": 60.0, "yaw_gain": 0.2,
                          "speed_gain": 1.0, "min_speed": 0.4, "turn_slowdown": 0.75, "max_cycle_s": 2.5,
                          "grid_combos": ["svm_decision"], "heading_hold_s": 5.0,
                          "disturbance_rate": 2.0, "disturbance_deg": [60.0, 90.0], "disturbance_min_gap_m": 20.0,
                          "recovery_heading_deg": 15.0, "recovery_lateral_m": 1.0},
               "seconds": 40.5}
    folder.mkdir(parents=True, exist_ok=True)
    io.write_json(folder / "drive.json", payload)
    return payload


def fake_source(label, seed=0):
    rng = np.random.default_rng(seed)
    return [{"ground": rng.integers(0, 255, (12, 16, 3), dtype=np.uint8),
             "aerial": rng.integers(0, 255, (12, 16, 3), dtype=np.uint8),
             "label": np.int32(l), "alpha_deg": np.float32(0.0)} for l in label]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("run")
    made = make_run(root)
    paths = report.find_run_paths(str(root))
    out = root / "report"
    written = report.write_report(paths, str(out), source=fake_source(made["label"]))
    return {"root": root, "paths": paths, "out": out, "written": written, **made}


# Numbers in the markdown that name a table, figure, equation, theorem or the DNN, or
# are the constant 1 of a formula ("1 - CL(t)"), or the unit "per 100 m", not a result.
_STRUCTURAL = re.compile(
    r"\b(?:Tables?|Figs?\.|Figures?|eq\.|Theorems?|sections?)\s+\d+(?:\s*(?:to|and|,|-)\s*\d+)*"
    r"|\b4-layer\b|(?<![\d.])\b1 - (?=[A-Za-z(])|(?:per|/) 100 m\b", re.I)
_LINK_TARGET = re.compile(r"\]\([^)]*\)")
_NUMBER = re.compile(r"(?<![A-Za-z_\d.])[-+]?\d+(?:\.\d+)?(?![A-Za-z_\d])")


def numbers_in(markdown: str) -> list[str]:
    text = _LINK_TARGET.sub("]()", markdown)
    text = _STRUCTURAL.sub(" ", text)
    return _NUMBER.findall(text)


def leaves(payload) -> list[float]:
    out = []
    if isinstance(payload, dict):
        for v in payload.values():
            out += leaves(v)
    elif isinstance(payload, list):
        for v in payload:
            out += leaves(v)
    elif isinstance(payload, (int, float)) and not isinstance(payload, bool):
        out.append(float(payload))
    return out


def explained(token: str, values: np.ndarray) -> bool:
    """Some value, as a fraction, a percent or milliseconds, prints as ``token``."""
    decimals = len(token.split(".")[1]) if "." in token else 0
    target, tolerance = float(token), 0.5 * 10.0**-decimals + 1e-9
    return any(np.any(np.abs(scale * values - target) <= tolerance) for scale in (1.0, 100.0, 1000.0))


def _replace_numbers(payload, value_float, value_int):
    if isinstance(payload, dict):
        return {k: _replace_numbers(v, value_float, value_int) for k, v in payload.items()}
    if isinstance(payload, list):
        return [_replace_numbers(v, value_float, value_int) for v in payload]
    if isinstance(payload, bool) or payload is None or isinstance(payload, str):
        return payload
    return value_int if isinstance(payload, int) else value_float


@pytest.mark.slow
def test_files_written_and_json_strict(run):
    out = run["out"]
    assert (out / "REPORT.md").is_file() and (out / "results.json").is_file()
    results = json.loads((out / "results.json").read_text(), parse_constant=lambda c: pytest.fail(c))
    assert results["overview"]["schema"] == report.SCHEMA
    assert {f["key"] for f in results["figures"]} == set(figures.FIGURES)
    for path in run["written"]["figures"]:
        assert Path(path).read_bytes()[:8] == PNG_MAGIC
        assert Path(path).stat().st_size > 5000
    markdown = (out / "REPORT.md").read_text()
    for fig in results["figures"]:
        assert f"]({fig['file']})" in markdown and (out / fig["file"]).is_file()
    assert not [p for p in os.listdir(out) if p.startswith(".")], "temporary files left behind"


# Where each section's numbers may come from: its own part of results.json (plus the figures'
# captions it embeds). Long curves are left out: 101 values explain almost any number.
SECTION_SOURCES = {"overview": ("overview",), "claims": ("claims",), "table3": ("table3",),
                   "error_overlap": ("error_overlap", "table3"), "confusion": ("confusion",), "limited_view": ("limited_view",),
                   "threshold_surface": ("threshold_surface",), "threshold_choice": ("threshold_choice",),
                   "confidence": ("confidence",),
                   "theorem1": ("theorem1", "overview"), "theorem2": ("theorem2",), "latency": ("latency",),
                   "samples": ("samples",), "deviations": ("deviations",), "closed_loop": ("closed_loop",),
                   "classifier_seeds": ("classifier_seeds",)}


def _short_leaves(payload, limit=12) -> list[float]:
    if isinstance(payload, list) and len(payload) > limit and not any(isinstance(v, dict) for v in payload):
        return []  # a curve or a grid, not a list of rows
    if isinstance(payload, dict):
        return [x for v in payload.values() for x in _short_leaves(v, limit)]
    if isinstance(payload, list):
        return [x for v in payload for x in _short_leaves(v, limit)]
    return leaves(payload)


def test_every_number_in_report_is_in_its_sections_results(run):
    results = json.loads((run["out"] / "results.json").read_text())
    assert set(SECTION_SOURCES) == set(report.SECTIONS)
    figures_pool = _short_leaves(results["figures"])
    total = 0
    for name, keys in SECTION_SOURCES.items():
        tokens = numbers_in(report.render_section(results, name))
        total += len(tokens)
        values = np.asarray(figures_pool + [x for k in keys for x in _short_leaves(results[k])] + [0.0])
        missing = [t for t in tokens if not explained(t, values)]
        assert not missing, f"section {name}: numbers not in its results: {missing[:20]}"
    assert total > 200


def test_theorem2_sentence_agrees_with_its_numbers():
    # l_g = 1 ms, l_extra = 3 ms, so always fusing costs l_f = 4 ms; mu = 0.8; the run measured 3.4 ms.
    row = analysis.theorem2_table(1e-3, 4e-3, 0.8, l_extra=3e-3, measured_s=3.4e-3)
    assert row["bound"] == pytest.approx(0.75) and not row["condition_holds"] and not row["predicted_faster"]
    assert row["papers_s"] == pytest.approx(4.2e-3) and row["reuse_s"] == pytest.approx(3.4e-3)
    assert row["measured_faster"] and row["follows"] == "reuse"
    text = report.render_section({"theorem2": {"threshold": 0.5, "source": "measured",
                                               "rows": [{"input": "feature", **row}]}}, "theorem2")
    assert "mu = 0.800 is not below 1 - l_g/l_f = 0.750" in text
    assert "predicts the gate is not faster than always fusing (4.20 ms against 4.00 ms per decision)" in text
    assert "the gated run took 3.40 ms per decision, faster than always fusing" in text
    assert "follows the reuse decomposition l_g + mu l_extra = 3.40 ms" in text
    assert "(0.80 ms per decision on average)" in text  # mu l_g, counted twice by the papers' formula
    # The other way round: a measurement on the papers' line is said to be so.
    row = analysis.theorem2_table(1e-3, 4e-3, 0.5, l_extra=3e-3, measured_s=3.0e-3)
    text = report.render_section({"theorem2": {"threshold": 0.5, "source": "measured",
                                               "rows": [{"input": "feature", **row}]}}, "theorem2")
    assert row["condition_holds"] and "predicts the gate is faster" in text
    assert "nearer the papers' formula" in text


def test_no_number_is_typed_in(run):
    """With every number of results.json replaced, none of the report's numbers survives."""
    results = json.loads((run["out"] / "results.json").read_text())
    sentinel = _replace_numbers(results, 0.123456, 7)
    markdown = report.render_report(sentinel)
    values = np.asarray([0.123456, 7.0])
    stray = [t for t in numbers_in(markdown) if not explained(t, values)]
    assert not stray, f"numbers typed into the renderer: {sorted(set(stray))}"


def test_table3_values(run):
    results = json.loads((run["out"] / "results.json").read_text())
    arrays, label = run["arrays"], run["label"]
    basic = ~arrays["limited_view"]
    rows = {r["name"]: r for r in results["table3"]["rows"]}
    pred = arrays["pred__dnn_feature"]
    per_seed = (pred[:, basic] == label[basic]).mean(axis=1)
    assert rows["dnn_feature"]["mean"] == pytest.approx(per_seed.mean(), abs=1e-6)
    assert rows["dnn_feature"]["std"] == pytest.approx(per_seed.std(), abs=1e-6)
    # The SVM ignores the seed: one fit, no spread, and the table says so instead of "± 0.00"
    # (svm_feature's manifest is one written before, its one fit repeated per seed: read as one).
    for name in ("svm_decision", "svm_feature"):
        assert rows[name]["deterministic"] and rows[name]["std"] is None and rows[name]["runs"] == 1, name
        assert len(rows[name]["per_seed"]) == 1
    assert not rows["dnn_feature"]["deterministic"] and rows["dnn_feature"]["runs"] == SEEDS
    table3 = (run["out"] / "REPORT.md").read_text().split("## Table 3")[1].split("\n## ")[0]
    for label_text in ("SVM decision fusion", "SVM feature fusion"):
        line = next(t for t in table3.splitlines() if t.startswith(f"| {label_text} |"))
        assert "(one fit, deterministic)" in line and "±" not in line.split("|")[2], line
    assert "are deterministic (the fit ignores the seed)" in table3
    assert "± 0.00" not in table3.split("| 4-layer DNN")[0]
    assert results["overview"]["deterministic"] == ["svm_decision", "svm_feature"]
    ground = (arrays["ground_probs"].argmax(1) == label)[basic].mean()
    assert rows["ground"]["mean"] == pytest.approx(ground, abs=1e-6)
    assert rows["ground"]["paper_mean"] == pytest.approx(0.775)
    assert rows["dnn_feature"]["difference"] == pytest.approx(per_seed.mean() - 0.952, abs=1e-6)
    # Table 3 ("threshold 1") is the surface's t = 1 column, seed by seed.
    assert results["table3"]["summary"]["surface_at_one_max_difference"] == pytest.approx(0.0, abs=1e-7)
    # The head's own accuracy equals the analysis' F on the basic set (every sample fused).
    surf = json.loads((run["root"] / "analysis" / "surface.json").read_text())
    f_basic = np.asarray(next(c for c in surf["combos"] if c["name"] == "dnn_feature")["fusion_accuracy"])[:, 0]
    np.testing.assert_allclose(f_basic, per_seed, atol=1e-6)


def test_limited_view_and_confusion(run):
    results = json.loads((run["out"] / "results.json").read_text())
    arrays, label = run["arrays"], run["label"]
    lv = results["limited_view"]
    assert lv["locations"] == list(range(N_LOCATIONS + 1))
    assert lv["n_samples"] == [N_BASIC + k * PER_LOCATION for k in range(N_LOCATIONS + 1)]
    ground = next(m for m in lv["methods"] if m["name"] == "ground")
    right = arrays["ground_probs"].argmax(1) == label
    assert ground["end"] == pytest.approx(right.mean(), abs=1e-6)
    assert ground["mean"][2] == pytest.approx(right[: N_BASIC + 2 * PER_LOCATION].mean(), abs=1e-6)
    by_key = {(m["combo"], m["subset"]): m for m in results["confusion"]}
    assert set(by_key) == {(c, s) for c in ("svm_decision", "dnn_feature") for s in ("basic", "limited_view")}
    m = by_key[("dnn_feature", "limited_view")]
    assert set(m["rows"]) == {"ML", "MR"} and m["order"] == ["ML", "MR", "GS"]
    pred = arrays["pred__dnn_feature"][m["seed"]]
    lim = arrays["limited_view"]
    assert m["rows"]["ML"] == [int(np.sum(pred[lim & (label == ML)] == c)) for c in (ML, MR, GS)]
    assert m["paper"]["table"] == 7 and m["paper"]["rows"]["ML"] == [457, 58, 85]
    assert by_key[("svm_decision", "basic")]["paper"]["accuracy"] == pytest.approx((1114 + 1086 + 1139) / 3608,
                                                                                   abs=1e-6)


def test_theorems_and_latency(run):
    from jaxtrail import theory

    results = json.loads((run["out"] / "results.json").read_text())
    t1 = results["theorem1"]
    assert t1["summary"]["max_two_rate_error"] < 1e-5  # the exact split is an identity (a check, not a result)
    assert t1["paper_check"]["max_false_positive_rate"] == pytest.approx(0.852, abs=5e-4)
    assert {r["which"] for r in t1["rows"]} == {"chosen", "extra", "one"}
    assert t1["summary"]["n_trivial"] + t1["summary"]["n_nontrivial"] == t1["summary"]["n_rows"]
    # The papers' p is p_w, the rate of wrong ground decisions not sent.
    assert all(r["p"] == r["p_w"] for r in t1["rows"])
    # Theorem 1 as a prediction: rates from the fusion split's out-of-fold decisions, at the one threshold.
    fusion = run["fusion"]
    t = results["threshold_choice"]["chosen"]
    ground_correct = fusion["ground_probs"].argmax(1) == fusion["label"]
    est = theory.gate_rates(fusion["ground_confidence"], ground_correct, fusion["oof__svm_decision"] == fusion["label"],
                            t, ~fusion["limited_view"])
    row = next(r for r in t1["prediction"] if r["combo"] == "svm_decision" and r["subset"] == "basic")
    arrays, label = run["arrays"], run["label"]
    basic = ~arrays["limited_view"]
    test_G = float(np.mean((arrays["ground_probs"].argmax(1) == label)[basic]))  # G is the test split's own
    assert row["G"] == pytest.approx(test_G, abs=1e-6) and row["G_fusion"] == pytest.approx(float(est.G), abs=1e-6)
    assert row["H_predicted"] == pytest.approx(float(theory.theorem1_two_rate(test_G, est.p_c, est.p_w, est.F_c,
                                                                                est.F_w)), abs=1e-6)
    assert row["n_fusion"] == 2 * N_BASIC and row["n_test"] == N_BASIC
    assert row["se_measured"] == pytest.approx(math.sqrt(row["H_measured"] * (1 - row["H_measured"]) / N_BASIC),
                                               abs=1e-6)
    # Theorem 2: the papers' l_f is the always-fusing mean, beside the reuse decomposition.
    t2 = {r["input"]: r for r in results["theorem2"]["rows"]}
    assert results["theorem2"]["source"] == "measured"
    assert t2["feature"]["papers_s"] == pytest.approx(0.0012 + 0.4 * 0.0062, abs=1e-9)
    assert t2["feature"]["reuse_s"] == pytest.approx(0.0012 + 0.4 * 0.005, abs=1e-9)
    assert t2["feature"]["follows"] == "reuse"
    assert results["latency"]["available"] and len(results["latency"]["series"]) == 4
    assert results["threshold_choice"]["paper_threshold"] == paper.DL_COOPER_THRESHOLD
    assert results["threshold_choice"]["split"] == "fusion"


def _latency_report(kind, m=5, seed=0):
    """A ``jaxtrail.latency`` report of one input kind, every field filled."""
    from jaxtrail import latency

    rng = np.random.default_rng(seed)
    fused = rng.random(m) < 0.5
    ground_s, aerial_s, head_s = (rng.random(m) * 1e-3 for _ in range(3))
    values = {name.name: 0.001 for name in __import__("dataclasses").fields(latency.LatencyReport)}
    values.update(input_kind=kind, threshold=0.8, link={}, payload_values=3, payload_bytes=12, n_warmup=1,
                  n_repeats=3, mu=float(fused.mean()), confidence=rng.random(m).tolist(), fused=fused.tolist(),
                  ground_decision=[0] * m, fused_decision=[1] * m, decision=[1] * m,
                  ground_seconds=ground_s.tolist(), aerial_seconds=aerial_s.tolist(), head_seconds=head_s.tolist(),
                  gated_latency=(ground_s + fused * 0.002).tolist(), ungated_latency=(ground_s + 0.002).tolist())
    return latency.LatencyReport(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})


def test_reads_per_kind_latency_reports(tmp_path):
    from jaxtrail import latency

    make_run(tmp_path, seed=2, latency=False)
    folder = tmp_path / "latency-abc"
    for kind in INPUTS:
        latency.save_report(_latency_report(kind), folder / f"latency_{kind}.json")
    paths = report.find_run_paths(str(tmp_path))
    assert os.path.basename(paths.latency_file).startswith("latency_")
    results = report.build_results(report.load_inputs(paths))
    series = {(s["input"], s["gated"]) for s in results["latency"]["series"]}
    assert series == {(k, g) for k in INPUTS for g in (True, False)}
    # A combined file beside them is preferred.
    latency.save_fig12([_latency_report(k) for k in INPUTS], folder / "fig12.json")
    assert os.path.basename(report.find_run_paths(str(tmp_path)).latency_file) == "fig12.json"


@pytest.mark.slow
def test_without_latency_or_images(tmp_path):
    make_run(tmp_path, seed=1, latency=False)
    paths = report.find_run_paths(str(tmp_path))
    assert paths.latency_file is None
    written = report.write_report(paths, str(tmp_path / "out"))  # meta.json has no data dir
    markdown = Path(written["report"]).read_text()
    assert "No latency JSON was found" in markdown and "The mosaic was not drawn" in markdown
    names = {os.path.basename(p) for p in written["figures"]}
    assert names == {s.filename for k, s in figures.FIGURES.items() if s.needs is None}
    results = json.loads(Path(written["results"]).read_text())
    assert results["theorem2"]["source"] == "paper"
    assert "l_g and l_f are the papers' values" in markdown


def test_bad_inputs_name_the_field(tmp_path, run):
    inputs = report.load_inputs(run["paths"])
    broken = dict(inputs.predictions)
    del broken["ground_confidence"]
    with pytest.raises(ValueError, match="ground_confidence"):
        report.build_results(inputs._replace(predictions=broken))
    stale = dict(inputs.surface, n_locations=N_LOCATIONS + 1)
    with pytest.raises(ValueError, match="n_locations"):
        report.build_results(inputs._replace(surface=stale))
    with pytest.raises(ValueError, match="'runs'"):
        report.build_results(inputs._replace(latency={"ground_latency_s": 0.1}))
    with pytest.raises(ValueError, match="no predictions dir"):
        report.find_run_paths(str(tmp_path))
    with pytest.raises(ValueError, match="label"):
        rows = [{"index": 0, "label": (int(run["label"][0]) + 1) % 3}]
        report.load_sample_images(fake_source(run["label"]), rows)
    with pytest.raises(ValueError, match="section"):
        report.render_section({}, "table9")


def test_build_is_deterministic_and_json_ready(run):
    inputs = report.load_inputs(run["paths"])
    first, second = report.build_results(inputs), report.build_results(inputs)
    assert json.dumps(first, allow_nan=False) == json.dumps(second, allow_nan=False)


def test_paper_reference_matches_spec():
    ref = paper.reference()
    assert ref["table3"]["dnn_feature"] == {"mean": 0.952, "std": 0.0105, "runs": 5}
    tables = {(e["combo"], e["subset"]): e for e in ref["confusion"]}
    assert tables[("svm_decision", "basic")]["row_totals"] == {"ML": 1198, "MR": 1188, "GS": 1222}
    assert tables[("svm_decision", "limited_view")]["row_totals"] == {"ML": 600, "MR": 600}
    # SPEC section 7: basic + 15 limited-view locations gives 92.8% (SVM) and 90.7% (DNN feature).
    for combo, end in (("svm_decision", 0.928), ("dnn_feature", 0.907)):
        right = sum(e["rows"][t][e["order"].index(t)] for s in ("basic", "limited_view")
                    for e in [tables[(combo, s)]] for t in e["rows"])
        assert right / (3608 + 1200) == pytest.approx(end, abs=5e-4)
        assert ref["limited_view_end_points"][combo]["end"] == end
    g, f = ref["theorem1_example"]["G"], ref["theorem1_example"]["F"]
    assert f * (1 - g) / (g * (1 - f) + f * (1 - g)) == pytest.approx(0.852, abs=5e-4)
    assert math.isclose(ref["threshold"]["dl_cooper_eq7"], 0.75)


def _load_script(name):
    spec = importlib.util.spec_from_file_location(f"experiment_{name}", REPO / "experiments" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("script", ["table3", "confusion", "fig_limited_view", "fig_threshold_surface",
                                    "fig_latency", "fig_threshold_choice", "fig_samples"])
def test_experiment_scripts(run, script, tmp_path, monkeypatch, capsys):
    module = _load_script(script)
    assert module.__doc__.startswith(f"python experiments/{script}.py --run ")
    monkeypatch.setattr(report.write, "open_test_source", lambda data_dir: fake_source(run["label"]))
    assert module.main(["--run", str(run["root"]), "--dest", str(tmp_path), "--data-dir", "unused"]) == 0
    table = tmp_path / "tables" / f"{script}.md"
    assert table.is_file() and table.read_text() in capsys.readouterr().out
    for name in os.listdir(tmp_path / "figures") if (tmp_path / "figures").exists() else []:
        assert (tmp_path / "figures" / name).read_bytes()[:8] == PNG_MAGIC
        assert f"](../figures/{name})" in table.read_text()
    if script.startswith("fig_"):
        assert os.listdir(tmp_path / "figures")


def test_the_closed_loop_gives_each_rows_recovery_from_disturbances(run):
    results = json.loads((run["out"] / "results.json").read_text())
    text = report.render_section(results, "closed_loop")
    assert "Disturbances: 2 per 100 m of course on average (at least 20 m apart)" in text
    assert "| disturbances | recovered | metres to recover |" in text and "held for 5 s" in text
    assert "Recovered from disturbances (recovered / resolved): ground alone " in text and "the oracle 2/4 (50%)" in text
    # A drive without disturbances (an older drive.json) has no recovery columns.
    section = results["closed_loop"]
    section["disturbance_rate"] = 0.0
    for course in section["courses"]:
        for row in course["rows"]:
            row["recovery"] = None
    text = report.render_section(results, "closed_loop")
    assert "recovered" not in text and "Disturbances:" not in text and "without disturbances" not in text


def test_deviations_name_the_worlds_calibration_and_the_controller(run):
    import dataclasses

    from jaxtrail import configs, world
    from jaxtrail.report.sections import deviations

    results = json.loads((run["out"] / "results.json").read_text())
    d = results["deviations"]
    d["world"] = deviations._world(dataclasses.asdict(world.WorldConfig()))
    d["drive"] = deviations._drive(dataclasses.asdict(configs.DriveConfig()))
    text = report.render_section(results, "deviations")
    assert "no pose within 6 degrees of a class boundary" in text
    assert "foliage by the drone's lens on 25%" in text and "a bush in front of the ground robot on 30%" in text
    assert "the aerial robot keeps a basic move-left / move-right pose" in text
    assert "heading error beyond 60 degrees held for 5 s" in text and "one-hot" not in text
    assert "each turning the ground robot 60 to 90 degrees from the trail" in text
    assert "for the SVM, which gives decision values, the softmax of its values times one slope" in text
    values = np.asarray(_short_leaves(d) + [0.0])
    missing = [t for t in numbers_in(text) if not explained(t, values)]
    assert not missing, missing
    d["world"]["limited_view_aerial"] = "turned"
    assert "which the papers did not do" in report.render_section(results, "deviations")


@pytest.mark.parametrize("f_exact, scale", [([0.0, 0.0, None], "log"), ([0.0, -1.0, None], "linear")])
def test_threshold_choice_figure_keeps_one_scale_without_warnings(tmp_path, f_exact, scale):
    import warnings

    import matplotlib.image

    f = [0.5, 2.0, 4.0] if scale == "log" else [0.0, 0.0, -2.0]
    choice = {"thresholds": [0.6, 0.7, 0.8], "f_exact": f_exact, "f": f, "smoothing": 0.5, "chosen": 0.7,
              "paper_threshold": 0.75, "paper_recommended": [0.65, 0.8]}
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # matplotlib's "no positive values" on a log axis fails the test
        path = figures.plot_threshold_choice({"threshold_choice": choice}, str(tmp_path / "choice.png"))
    assert matplotlib.image.imread(path).shape[2] in (3, 4)
