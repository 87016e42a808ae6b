"""The claims table (``jaxtrail.report.sections.claims``): the verdict rule, and verdicts on constructed runs."""

import numpy as np
import pytest

from jaxtrail import bootstrap, report
from jaxtrail.stages import analyze as analyze_stage
from jaxtrail.labels import GS, ML, MR
from jaxtrail.report.context import prepare
from jaxtrail.report.inputs import ReportInputs
from jaxtrail.report.sections import claims, threshold_choice

PER_LOCATION = 10
HEADS = ("svm_decision", "dnn_feature")


def test_the_verdict_rule_on_constructed_intervals():
    v = claims.verdict
    assert v("direction", 0.01, 0.05) == "reproduced"
    assert v("direction", -0.05, -0.01) == "reversed"
    assert v("direction", -0.01, 0.02) == "not reproduced"
    assert v("direction", 0.0, 0.02) == "not reproduced"  # an interval touching zero cannot tell
    assert v("less", -0.05, -0.01) == "reproduced" and v("less", 0.01, 0.05) == "reversed"
    m = claims.HOLD_MARGIN
    assert v("holds", -m / 2, m) == "reproduced"
    assert v("holds", -3 * m, -2 * m) == "reversed"
    assert v("holds", -2 * m, 0.0) == "not reproduced"
    assert v("flat", -m / 2, m / 2) == "reproduced" and v("flat", -m / 2, 2 * m) == "not reproduced"
    assert v("direction", None, None) == "not testable here"
    with pytest.raises(ValueError, match="kind"):
        v("bigger", 0.0, 1.0)


def _pattern(n_locations, right_per_location):
    """Pair j of every location is right iff j < right_per_location: every location alike."""
    return np.tile(np.arange(PER_LOCATION) < right_per_location, n_locations)


def _run(n_basic_locations=20, n_limited_locations=4, rng_seed=0):
    rng = np.random.default_rng(rng_seed)
    nb, nl = n_basic_locations * PER_LOCATION, n_limited_locations * PER_LOCATION
    label = np.concatenate([np.resize([ML, GS, MR], nb), np.resize([ML, MR], nl)]).astype(np.int32)
    limited = np.arange(nb + nl) >= nb
    location = np.concatenate([np.repeat(np.arange(n_basic_locations), PER_LOCATION),
                               100 + np.repeat(np.arange(n_limited_locations), PER_LOCATION)]).astype(np.int32)

    def decide(right):  # right [N] bool -> predictions: the label where right, else another class
        return np.where(right, label, (label + 1) % 3).astype(np.int32)

    # Ground: 60% on basic, never right on limited view. Aerial: 80% everywhere.
    ground = decide(np.concatenate([_pattern(n_basic_locations, 6), _pattern(n_limited_locations, 0)]))
    aerial = decide(np.concatenate([_pattern(n_basic_locations, 8), _pattern(n_limited_locations, 8)]))
    ground_probs = np.full((label.size, 3), 0.1, np.float32)
    ground_probs[np.arange(label.size), ground] = 0.8
    ground_probs += rng.uniform(0, 0.05, ground_probs.shape).astype(np.float32)
    ground_probs /= ground_probs.sum(axis=1, keepdims=True)
    aerial_probs = np.eye(3, dtype=np.float32)[aerial] * 0.7 + 0.1
    # SVM decision: 90% everywhere. DNN feature: 100% on basic, 50% on limited view.
    svm = decide(np.concatenate([_pattern(n_basic_locations, 9), _pattern(n_limited_locations, 9)]))
    dnn = decide(np.concatenate([_pattern(n_basic_locations, 10), _pattern(n_limited_locations, 5)]))
    arrays = {"label": label, "location": location, "limited_view": limited, "ground_probs": ground_probs,
              "aerial_probs": aerial_probs, "ground_confidence": ground_probs.max(axis=1),
              "index": np.arange(label.size, dtype=np.int32),
              "pred__svm_decision": np.stack([svm] * 2), "pred__dnn_feature": np.stack([dnn] * 2)}
    keep = np.ones(label.size, bool) if n_limited_locations else ~limited
    arrays = {k: (v[..., keep] if k.startswith("pred__") else v[keep]) for k, v in arrays.items()}
    manifest = {"combos": [{"name": n, "head": n.split("_")[0], "input": n.split("_")[1], "seeds": 2,
                            "fit_mode": "vmapped"} for n in HEADS]}
    result = analyze_stage.analyze_predictions(arrays, manifest, thresholds=np.round(np.linspace(0.3, 1.0, 15), 6))
    inputs = ReportInputs(predictions=arrays, manifest=manifest, surface=result["surface"],
                          theorems=result["theorems"], threshold=result["threshold"])
    run = prepare(inputs)
    return run, threshold_choice.compute(run)


def test_constructed_run_gives_reproduced_reversed_and_untestable_verdicts():
    run, choice = _run()
    gated = [0.004] * 30
    latency = {"series": [{"input": "decision", "gated": True, "latency_s": gated},
                          {"input": "decision", "gated": False, "latency_s": [0.006] * 30}]}
    out = claims.compute(run, choice, latency)
    rows = {r["id"]: r for r in out["rows"]}
    # Every location alike: the location bootstrap collapses each interval onto the point.
    assert rows["ground_falls_with_limited_view"]["value"] == pytest.approx(0.5 - 0.6, abs=1e-6)
    assert rows["ground_falls_with_limited_view"]["verdict"] == "reproduced"
    assert rows["svm_decision_holds"]["value"] == pytest.approx(0.0, abs=1e-6)
    assert rows["svm_decision_holds"]["verdict"] == "reproduced"
    assert rows["feature_better_on_basic"]["value"] == pytest.approx(0.1, abs=1e-6)
    assert rows["feature_better_on_basic"]["verdict"] == "reproduced"
    assert rows["decision_better_on_limited_view"]["value"] == pytest.approx(0.4, abs=1e-6)
    # All pairs: SVM 90% against DNN (200 + 20) / 240: the papers' ranking reversed.
    assert rows["best_head_all"]["value"] == pytest.approx(0.9 - 220 / 240, abs=1e-6)
    assert rows["best_head_all"]["verdict"] == "reversed"
    assert rows["fusion_beats_ground_basic"]["value"] == pytest.approx(0.9 - 0.6, abs=1e-6)  # the smaller gain, SVM's
    assert rows["aerial_more_stable"]["value"] == pytest.approx(0.0 - (0.5 - 0.6), abs=1e-6)
    assert rows["eq7_threshold"]["verdict"] == "not testable here"
    assert rows["gate_faster_decision"]["value"] == pytest.approx(0.004 / 0.006 - 1, abs=1e-6)
    assert rows["gate_faster_decision"]["verdict"] == "reproduced"
    assert rows["gate_faster_feature"]["verdict"] == "not testable here"  # no feature timings
    for row in out["rows"]:  # each verdict follows its interval by the rule
        assert row["verdict"] == claims.verdict(row["kind"], row["lo"], row["hi"])
    assert sum(out["counts"].values()) == len(out["rows"]) == out["n_claims"]
    text = report.render_section({"claims": out}, "claims")
    assert "**reversed**" in text and "**reproduced**" in text and "**not testable here**" in text


def test_without_limited_view_pairs_the_limited_view_claims_are_not_testable():
    run, choice = _run(n_limited_locations=0)
    rows = {r["id"]: r for r in claims.compute(run, choice)["rows"]}
    for cid in ("ground_falls_with_limited_view", "svm_decision_holds", "decision_better_on_limited_view",
                "aerial_more_stable", "best_head_all", "gate_faster_decision"):
        assert rows[cid]["verdict"] == "not testable here", cid
    assert rows["feature_better_on_basic"]["verdict"] == "reproduced"


def test_interval_of_a_noisy_run_matches_a_direct_bootstrap():
    """The accuracy table's interval is the bootstrap's own, over (location, kind) units."""
    run, choice = _run()
    rng = np.random.default_rng(4)
    noisy = run.ground_correct & (rng.random(run.label.size) < 0.8)  # alike no more
    run = run._replace(ground_correct=noisy)
    out = claims.compute(run, choice)
    location = np.asarray(run.inputs.predictions["location"]).astype(np.int64)
    boot = bootstrap.location_bootstrap(location * 2 + run.limited_view, run.limited_view)
    lo, hi = bootstrap.interval(boot.mean(noisy.astype(float), run.basic))
    ground = next(r for r in out["accuracy"] if r["name"] == "ground")
    assert ground["basic"]["lo"] == pytest.approx(lo, abs=1e-6) and ground["basic"]["hi"] == pytest.approx(hi, abs=1e-6)
    assert ground["basic"]["lo"] < ground["basic"]["mean"] < ground["basic"]["hi"]


def test_two_readings_side_by_side(tmp_path):
    """experiments/limited_view_readings.py on two runs' results: both readings, every claim."""
    import importlib.util
    import json

    from jaxtrail import io

    run, choice = _run()
    out = claims.compute(run, choice)
    for name, reading in (("quick", "basic"), ("quick-turned", "turned")):
        io.write_json(tmp_path / name / "results.json",
                      {"claims": out, "deviations": {"world": {"limited_view_aerial": reading}}})
    spec = importlib.util.spec_from_file_location("readings", "experiments/limited_view_readings.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    assert script.main(["--runs", str(tmp_path / "quick"), str(tmp_path / "quick-turned")]) == 0
    text = (tmp_path / "quick" / "tables" / "limited_view_readings.md").read_text()
    assert "quick (basic): basic" in text and "quick-turned (turned): verdict" in text
    assert text.count("| ground robot alone |") == 1 and text.count("reversed") >= 2
    io.write_json(tmp_path / "old" / "results.json", {"overview": {}})
    with pytest.raises(ValueError, match="no 'claims' section"):
        script.main(["--runs", str(tmp_path / "old")])
    assert json.loads((tmp_path / "quick" / "results.json").read_text())["claims"]["n_claims"] == len(out["rows"])
