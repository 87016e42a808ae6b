"""Tests for jaxtrail.latency: link arithmetic, Theorem 2 bookkeeping, gate fraction, JSON.

Timing-dependent numbers are checked with an injected deterministic clock (advanced by
each clock read and, through host callbacks, by each model and head call); no test
asserts a wall-clock time.
"""

import dataclasses
import json
import math
import types

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.experimental import io_callback

from jaxtrail import analysis, gate, latency, models
from jaxtrail.fusion import dnn, softmax
from jaxtrail.report.sections import theorem2 as theorem2_section
from jaxtrail.stages import latency as latency_stage


IMAGE_SIZE = (16, 16)
N_DECISIONS = 12
UNIT = 2.0**-10  # fake clock tick: a binary fraction, so differences are exact


class TraceCountingModel:
    """Wraps a Model; ``apply`` runs in Python only while being traced."""

    def __init__(self, model):
        self._model = model
        self.image_size = model.image_size
        self.traces = 0

    def apply(self, params, images, **kwargs):
        self.traces += 1
        return self._model.apply(params, images, **kwargs)


class FakeClock:
    """A clock that each read advances by ``read_units`` ticks; callbacks add device work."""

    def __init__(self, read_units=1):
        self.now, self.read_units = 0.0, read_units

    def advance(self, units):
        self.now += units * UNIT

    def __call__(self):
        self.advance(self.read_units)
        return self.now


class TimedModel:
    """Wraps a Model; each call advances ``clock`` by ``units[i]`` ticks, i = pixel [0, 0, 0, 0] of the frame.

    The advance is a host callback whose (zero) result feeds the outputs, so it has run by
    the time they are ready: the fake device work of decision i, inside the timed calls.
    """

    def __init__(self, model, clock, units):
        self._model, self._clock, self._units = model, clock, units
        self.image_size = model.image_size

    def _work(self, pixel):
        self._clock.advance(self._units[int(round(float(pixel) * 255))])
        return np.float32(0.0)

    def apply(self, params, images, **kwargs):
        logits, aux = self._model.apply(params, images, **kwargs)
        zero = io_callback(self._work, jax.ShapeDtypeStruct((), jnp.float32), images[0, 0, 0, 0])
        return logits, {**aux, "probs": aux["probs"] + zero, "features": aux["features"] + zero}


def timed_head(clock, units):
    """``softmax.predict`` whose every call advances ``clock`` by ``units`` ticks."""

    def work(_):
        clock.advance(units)
        return np.float32(0.0)

    def predict(params, inputs):
        return softmax.predict(params, inputs) + io_callback(work, jax.ShapeDtypeStruct((), jnp.float32),
                                                             inputs[0][0, 0])

    return predict


@pytest.fixture(scope="module")
def setup():
    model = models.create("tiny", image_size=IMAGE_SIZE)
    keys = jax.random.split(jax.random.key(0), 5)
    ground_params, aerial_params = model.init(keys[0]), model.init(keys[1])
    # Frames at another size than the model's: the timed call resizes them (as the papers do).
    ground_images = np.asarray(jax.random.randint(keys[2], (N_DECISIONS, 20, 24, 3), 0, 256), np.uint8)
    aerial_images = np.asarray(jax.random.randint(keys[3], (N_DECISIONS, 20, 24, 3), 0, 256), np.uint8)
    decision_head = softmax.init(keys[4], (3, 3))
    feature_head = dnn.init(keys[4], (model.feature_dim, model.feature_dim))
    # Frames at the model's size whose pixel [0, 0, 0, 0] is the decision's index (TimedModel).
    indexed = [np.asarray(jax.random.randint(k, (N_DECISIONS, *IMAGE_SIZE, 3), 0, 256), np.uint8)
               for k in jax.random.split(keys[3], 2)]
    for frames in indexed:
        frames[:, 0, 0, 0] = np.arange(N_DECISIONS)
    return dict(model=model, ground_params=ground_params, aerial_params=aerial_params,
                ground_images=ground_images, aerial_images=aerial_images,
                indexed_ground=indexed[0], indexed_aerial=indexed[1],
                decision_head=decision_head, feature_head=feature_head)


def batched_reference(s, head_predict, head_params, payload):
    """psi, ground class and fused class of every frame, by one batched forward pass."""
    model = s["model"]
    _, ground = model.apply(s["ground_params"], models.prepare_images(s["ground_images"], IMAGE_SIZE))
    _, aerial = model.apply(s["aerial_params"], models.prepare_images(s["aerial_images"], IMAGE_SIZE))
    scores = head_predict(head_params, (ground[payload], aerial[payload]))
    return (np.asarray(gate.confidence(ground["probs"])), np.asarray(jnp.argmax(ground["probs"], -1)),
            np.asarray(jnp.argmax(scores, -1)))


def measure(s, kind="decision", threshold=0.5, **kwargs):
    head_predict, head = (softmax.predict, s["decision_head"]) if kind == "decision" else \
        (dnn.predict, s["feature_head"])
    kwargs = {"n_warmup": 2, "n_repeats": 3, **kwargs}
    return latency_stage.measure_latency(
        kwargs.pop("ground_model", s["model"]), s["ground_params"],
        kwargs.pop("aerial_model", s["model"]), s["aerial_params"],
        kwargs.pop("head_predict", head_predict), head,
        kwargs.pop("ground_images", s["ground_images"]), kwargs.pop("aerial_images", s["aerial_images"]),
        input_kind=kind, threshold=threshold, **kwargs)


def test_link_arithmetic_exact():
    link = latency.WifiLink()
    assert (link.bandwidth_bps, link.round_trip_s, link.value_bytes) == (20e6, 5e-3, 4)
    # Decision: 3 float32 = 12 bytes = 96 bits -> 4.8 us on top of the 5 ms round trip.
    assert link.payload_bytes(3) == 12
    assert math.isclose(link.transfer_seconds(3), 5e-3 + 96 / 20e6, rel_tol=1e-15)
    assert math.isclose(link.transfer_seconds(3), 0.0050048, rel_tol=1e-12)
    # AlexNet FC7: 4,096 float32 = 16,384 bytes = 131,072 bits -> 6.5536 ms + 5 ms.
    assert link.payload_bytes(4096) == 16384
    assert math.isclose(link.transfer_seconds(4096), 0.0115536, rel_tol=1e-12)
    slow = latency.WifiLink(bandwidth_bps=1e6, round_trip_s=0.0, value_bytes=2)
    assert slow.transfer_seconds(4096) == 8 * 8192 / 1e6
    # The array form, elementwise.
    np.testing.assert_allclose(latency.transfer_seconds(np.array([12.0, 16384.0]), 20e6, 5e-3),
                               [0.0050048, 0.0115536], rtol=1e-12)


@pytest.mark.parametrize("field, value", [("bandwidth_bps", 0.0), ("bandwidth_bps", math.inf),
                                          ("round_trip_s", -1e-3), ("value_bytes", 0)])
def test_link_rejects_bad_values(field, value):
    with pytest.raises(ValueError, match=field):
        latency.WifiLink(**{field: value})


def timed_run(s, threshold, clock, ground_units, aerial_units, head_units, **kwargs):
    """A decision run whose fake device work per decision is ``ground_units[i]`` etc. ticks."""
    return measure(s, threshold=threshold, clock=clock,
                   ground_model=TimedModel(s["model"], clock, ground_units),
                   aerial_model=TimedModel(s["model"], clock, aerial_units),
                   head_predict=timed_head(clock, head_units),
                   ground_images=s["indexed_ground"], aerial_images=s["indexed_aerial"], **kwargs)


def median_threshold(s):
    """A threshold between the indexed frames' confidences, fusing about half of them."""
    _, aux = s["model"].apply(s["ground_params"], models.prepare_images(s["indexed_ground"], IMAGE_SIZE))
    psi = np.sort(np.asarray(gate.confidence(aux["probs"])))
    return float((psi[N_DECISIONS // 2 - 1] + psi[N_DECISIONS // 2]) / 2)


@pytest.mark.slow
def test_theorem2_terms_are_means_of_end_to_end_decisions(setup):
    """Constructed per-decision times: every Theorem 2 term is their mean; the runs are timed end to end."""
    ground_units = np.arange(N_DECISIONS) % 4 + 3  # 3..6 ticks of device work per decision
    aerial_units = 2 * (np.arange(N_DECISIONS) % 3) + 9  # 9, 11, 13
    head_units, read = 2, 1  # every clock read costs a tick too, so call structure shows
    link = latency.WifiLink(bandwidth_bps=8 * 12 / (5 * UNIT), round_trip_s=7 * UNIT)  # 12 bytes: 12 ticks
    report = timed_run(setup, median_threshold(setup), FakeClock(read), ground_units, aerial_units,
                       head_units, link=link, n_repeats=5)
    transfer = report.transfer_s
    assert math.isclose(transfer, 12 * UNIT, rel_tol=1e-12)
    assert (report.statistic, report.timing) == ("mean", "end_to_end")
    fused = np.asarray(report.fused)
    assert 0 < fused.sum() < N_DECISIONS
    np.testing.assert_array_equal(fused, gate.fuse_mask(jnp.asarray(report.confidence), np.float32(report.threshold)))
    # Staged: each stage's own work plus one clock read.
    g, a, h = (ground_units + read) * UNIT, (aerial_units + read) * UNIT, (head_units + read) * UNIT
    np.testing.assert_array_equal(report.ground_seconds, g)
    np.testing.assert_array_equal(report.aerial_seconds, a)
    np.testing.assert_array_equal(report.head_seconds, np.full(N_DECISIONS, h))
    # End to end: the whole decision's work plus one read, the modelled link added where fused.
    work_fused = (aerial_units + head_units) * UNIT + transfer
    np.testing.assert_allclose(report.ungated_latency, (ground_units + read) * UNIT + work_fused, rtol=1e-12)
    np.testing.assert_allclose(report.gated_latency, (ground_units + read) * UNIT + fused * work_fused, rtol=1e-12)
    # ... so not assembled from the staged times (those count the reads inside a decision).
    assembled = np.asarray(report.ground_seconds) + fused * report.fusion_seconds
    assert not np.allclose(report.gated_latency, assembled, rtol=1e-9)
    # Every Theorem 2 term is the mean over the same decisions.
    assert report.l_g == pytest.approx(float(np.mean(g)), rel=1e-12)
    assert report.aerial_s == pytest.approx(float(np.mean(a)), rel=1e-12) and report.head_s == pytest.approx(h)
    assert report.l_extra == pytest.approx(float(np.mean(report.fusion_seconds)), rel=1e-12)
    assert report.l_f == report.ungated_mean == pytest.approx(float(np.mean(report.ungated_latency)), rel=1e-12)
    assert report.gated_mean == pytest.approx(float(np.mean(report.gated_latency)), rel=1e-12)
    assert report.mu == fused.mean()
    assert report.theorem2_gated == pytest.approx(report.l_g + report.mu * report.l_f, rel=1e-12)
    assert report.reuse_gated == pytest.approx(report.l_g + report.mu * report.l_extra, rel=1e-12)
    assert report.max_fusion_rate == pytest.approx(1 - report.l_g / report.l_f, rel=1e-6)  # float32 in theory
    # The medians are a diagnostic of n_repeats staged calls, on frames 0..4, and no Theorem 2 term.
    assert report.stage_medians["l_g"] == float(np.median(g[:5]))
    assert report.stage_medians["l_extra"] == pytest.approx(float(np.median(a[:5])) + transfer + h, rel=1e-12)
    # The Fig. 12 summary carries the same means, and its series average to them.
    summary = latency.fig12_summary([report])
    assert (summary["statistic"], summary["timing"]) == ("mean", "end_to_end")
    runs = {r["gated"]: r["latency_s"] for r in summary["runs"]}
    assert summary["ground_latency_s"] == report.l_g and summary["extra_latency_s"]["decision"] == report.l_extra
    assert summary["fusion_latency_s"]["decision"] == pytest.approx(float(np.mean(runs[False])), rel=1e-12)
    assert report.gated_mean == pytest.approx(float(np.mean(runs[True])), rel=1e-12)


def test_gate_fraction_and_decisions_match_batched_reference(setup):
    psi, ground_class, fused_class = batched_reference(setup, softmax.predict, setup["decision_head"], "probs")
    # A threshold in the widest gap between confidences: batch-1 rounding cannot flip a sample.
    ordered = np.sort(psi)
    widest = int(np.argmax(np.diff(ordered)))
    threshold = float((ordered[widest] + ordered[widest + 1]) / 2)
    report = measure(setup, threshold=threshold)  # the real clock
    expected_mu = float(np.mean(np.asarray(gate.fuse_mask(jnp.asarray(psi), threshold))))
    assert 0 < report.mu < 1 and report.mu == expected_mu
    np.testing.assert_allclose(report.confidence, psi, atol=1e-5)
    np.testing.assert_array_equal(report.ground_decision, ground_class)
    np.testing.assert_array_equal(report.fused_decision, fused_class)
    np.testing.assert_array_equal(report.decision, np.where(report.fused, fused_class, ground_class))
    # Structure only: every latency is positive (no timing is asserted: the machine is shared).
    assert len(report.gated_latency) == len(report.ungated_latency) == N_DECISIONS
    assert min(report.ground_seconds) > 0 and min(report.gated_latency) > 0 and min(report.ungated_latency) > 0
    assert (report.statistic, report.timing) == (latency.STATISTIC, latency.TIMING)
    assert report.l_extra == report.aerial_s + report.transfer_s + report.head_s


def test_threshold_edges(setup):
    never = measure(setup, threshold=0.0, clock=FakeClock())
    always = measure(setup, threshold=1.5, clock=FakeClock())
    assert never.mu == 0.0 and never.gated_mean == never.l_g
    assert never.decision == never.ground_decision
    assert always.mu == 1.0 and always.gated_latency == always.ungated_latency
    assert always.decision == always.fused_decision


def test_feature_payload_and_override(setup):
    dim = setup["model"].feature_dim
    report = measure(setup, kind="feature", threshold=0.6, clock=FakeClock(2))
    assert report.input_kind == "feature" and report.payload_values == dim
    assert math.isclose(report.transfer_s, latency.DEFAULT_LINK.transfer_seconds(dim), rel_tol=1e-15)
    # The papers' AlexNet payload, configured explicitly.
    alexnet = measure(setup, kind="feature", threshold=0.6, payload_values=4096, clock=FakeClock(2))
    assert alexnet.payload_bytes == 16384 and math.isclose(alexnet.transfer_s, 0.0115536, rel_tol=1e-12)
    assert alexnet.l_extra - report.l_extra == pytest.approx(alexnet.transfer_s - report.transfer_s, rel=1e-9)


def test_no_retrace_across_calls(setup):
    ground, aerial = TraceCountingModel(setup["model"]), TraceCountingModel(setup["model"])
    head = chex.assert_max_traces(lambda params, inputs: softmax.predict(params, inputs), n=1)
    for _ in range(2):
        measure(setup, ground_model=ground, aerial_model=aerial, head_predict=head,
                clock=FakeClock())
    assert (ground.traces, aerial.traces) == (1, 1)


def test_json_round_trip(setup, tmp_path):
    report = measure(setup, threshold=0.4)
    text = report.to_json()
    assert json.loads(text)["format"] == latency.REPORT_FORMAT
    assert latency.LatencyReport.from_json(text) == report
    path = tmp_path / "out" / "latency_decision.json"
    latency.save_report(report, path)
    assert latency.load_report(path) == report
    assert [p.name for p in path.parent.iterdir()] == ["latency_decision.json"]  # no temp left
    values = report.to_dict()
    del values["l_f"]
    with pytest.raises(ValueError, match="l_f"):
        latency.LatencyReport.from_dict(values)
    with pytest.raises(ValueError, match="lengths|differ"):
        latency.LatencyReport.from_dict({**report.to_dict(), "fused": [True]})
    with pytest.raises(ValueError, match="not valid JSON"):
        latency.LatencyReport.from_json("{")


def test_gated_latency_and_curve_pure():
    ground = np.array([1.0, 1.0, 2.0, 1.0], np.float32)
    fusion = np.array([10.0, 12.0, 10.0, 14.0], np.float32)
    psi = np.array([0.5, 0.9, 0.7, 0.7], np.float32)
    single, fused = latency.gated_latency(ground, fusion, psi, 0.7)  # 0.7 ties are not fused
    np.testing.assert_array_equal(fused, [True, False, False, False])
    np.testing.assert_allclose(single, [11.0, 1.0, 2.0, 1.0])
    thresholds = jnp.array([0.0, 0.7, 0.8, 1.0])
    grid, _ = jax.jit(latency.gated_latency)(ground, fusion, psi, thresholds)
    assert grid.shape == (4, 4)
    curve = latency.latency_curve(ground, fusion, psi, thresholds)
    np.testing.assert_allclose(curve["mu"], [0.0, 0.25, 0.75, 1.0])
    np.testing.assert_allclose(curve["mean_latency"], [1.25, 3.75, 9.75, 12.75])
    # With the run's mean stage times, l_g = 1.25 and l_extra = 11.5: the reuse decomposition, and
    # the papers' Theorem 2 with l_f = l_g + l_extra = 12.75 (the always-fusing mean).
    mu = np.array([0.0, 0.25, 0.75, 1.0])
    np.testing.assert_allclose(curve["reuse"], 1.25 + mu * 11.5)
    np.testing.assert_allclose(curve["theorem2"], 1.25 + mu * 12.75)
    np.testing.assert_allclose(curve["reuse"][-1], curve["mean_latency"][-1])


def test_report_curve_recomposes_staged_times(setup):
    report = measure(setup, threshold=0.5, clock=FakeClock())
    curve = report.curve(jnp.array([report.threshold, 2.0]))
    np.testing.assert_allclose(curve["mu"], [report.mu, 1.0])
    # The curve is assembled from the staged times (every stage one tick here): l_g + mu l_extra
    # at the run's threshold, l_g + l_extra when always fusing; the run itself is timed end to end.
    np.testing.assert_allclose(curve["mean_latency"], [report.reuse_gated, report.l_g + report.l_extra], rtol=1e-6)
    np.testing.assert_allclose(curve["reuse"][0], report.reuse_gated, rtol=1e-6)
    np.testing.assert_allclose(curve["theorem2"][0], report.l_g + report.mu * (report.l_g + report.l_extra),
                               rtol=1e-6)
    # End to end, always fusing pays one clock read per decision, the staged sum three.
    assert report.l_f == pytest.approx(report.l_g + report.l_extra - 2 * UNIT, rel=1e-9)


@pytest.mark.parametrize("override, match", [
    ({"kind": "pixels"}, "input_kind"),
    ({"threshold": -0.1}, "threshold"),
    ({"threshold": math.nan}, "threshold"),
    ({"threshold": "high"}, "threshold"),
    ({"n_warmup": 0}, "n_warmup"),
    ({"n_repeats": 0}, "n_repeats"),
    ({"payload_values": 0}, "payload_values"),
    ({"link": {"bandwidth_bps": 1e6}}, "link"),
    ({"aerial_images": np.zeros((3, 20, 24, 3), np.uint8)}, "aerial_images"),
    ({"ground_images": np.zeros((N_DECISIONS, 20, 24), np.uint8)}, "ground_images"),
    ({"ground_images": np.zeros((0, 20, 24, 3), np.uint8)}, "ground_images"),
    ({"head_predict": lambda params, inputs: jnp.zeros((1, 4))}, r"\[1, 3\]"),
])
def test_bad_input_raises(setup, override, match):
    override = dict(override)
    kind = override.pop("kind", "decision")
    with pytest.raises(ValueError, match=match):
        measure(setup, kind=kind, clock=FakeClock(), **override)


def test_fig12_summary(setup, tmp_path):
    decision = measure(setup, threshold=0.5, clock=FakeClock())
    feature = measure(setup, kind="feature", threshold=0.5, clock=FakeClock())
    summary = latency.fig12_summary([decision, feature])
    assert summary["ground_latency_s"] == UNIT
    assert summary["fusion_latency_s"] == {"decision": decision.l_f, "feature": feature.l_f}
    assert summary["extra_latency_s"] == {"decision": decision.l_extra, "feature": feature.l_extra}
    assert summary["transfer_s"]["feature"] > summary["transfer_s"]["decision"]
    assert (summary["statistic"], summary["timing"]) == ("mean", "end_to_end")
    assert summary["link"] == latency.DEFAULT_LINK.to_dict()
    runs = {(r["input"], r["gated"]): r for r in summary["runs"]}
    assert set(runs) == {("decision", True), ("decision", False), ("feature", True), ("feature", False)}
    assert runs[("feature", True)]["latency_s"] == list(feature.gated_latency)
    assert runs[("decision", False)]["latency_s"] == list(decision.ungated_latency)
    assert runs[("decision", True)]["fusion_rate"] == decision.mu
    latency.save_fig12([decision, feature], tmp_path / "latency.json")
    assert json.loads((tmp_path / "latency.json").read_text()) == summary
    with pytest.raises(ValueError, match="one report per input kind"):
        latency.fig12_summary([decision, decision])
    with pytest.raises(ValueError, match="at least one"):
        latency.fig12_summary([])
    with pytest.raises(ValueError, match="different statistics"):
        latency.fig12_summary([decision, dataclasses.replace(feature, statistic="median")])


def theorem2_section_for(rows, latency_json, threshold=0.5):
    """``(results, markdown)`` of the report's Theorem 2 section for analysis rows and a latency JSON."""
    inputs = types.SimpleNamespace(theorems={"theorem2": {"threshold": threshold, "source": "measured",
                                                          "rows": rows}}, latency=latency_json)
    results = {"theorem2": theorem2_section.compute(types.SimpleNamespace(inputs=inputs), {"chosen": threshold})}
    return results["theorem2"], theorem2_section.render(results)


def test_theorem2_section_follows_the_measured_means(setup):
    # A heavy ground classifier: the papers' formula counts it again per fused decision.
    report = timed_run(setup, median_threshold(setup), FakeClock(1), np.full(N_DECISIONS, 40),
                       np.arange(N_DECISIONS) % 3 + 5, 3)
    # What the analysis does with the stage's summary.json (jaxtrail.stages.analyze.analyze_predictions).
    row = analysis.theorem2_table(report.l_g, report.l_f, report.mu, l_extra=report.l_extra,
                                  measured_s=report.gated_mean)
    results, text = theorem2_section_for([{"input": "decision", **row}], latency.fig12_summary([report]))
    assert (results["statistic"], results["timing"]) == ("mean", "end_to_end")
    assert "Every term is the mean over the timed run's decisions" in text
    assert "timed end to end" in text and "a measured result, not an identity" in text
    # The sentence follows the numbers: the nearer model, computed here from the means.
    reuse = report.l_g + report.mu * report.l_extra
    papers = report.l_g + report.mu * report.l_f
    assert abs(reuse - report.gated_mean) < abs(papers - report.gated_mean)
    assert f"follows the reuse decomposition l_g + mu l_extra = {1000 * reuse:.2f} ms" in text
    assert f"the gated run took {1000 * report.gated_mean:.2f} ms per decision, faster" in text
    assert f"({1000 * papers:.2f} ms against {1000 * report.l_f:.2f} ms per decision)" in text


def test_theorem2_section_says_how_the_series_were_built():
    fig12 = {"fusion_latency_s": {"feature": 4e-3}, "statistic": "mean", "timing": "end_to_end"}
    # Measured on the papers' line (4.2 ms with l_g = 1 ms, l_f = 4 ms, mu = 0.8).
    row = {"input": "feature", **analysis.theorem2_table(1e-3, 4e-3, 0.8, l_extra=3e-3, measured_s=4.1e-3)}
    assert row["follows"] == "papers"
    _, text = theorem2_section_for([row], fig12)
    assert "nearer the papers' formula (error 0.10 ms) than the reuse decomposition 3.40 ms (error -0.70 ms)" in text
    # Assembled series follow the reuse decomposition by construction, and the text says so.
    row = {"input": "feature", **analysis.theorem2_table(1e-3, 4e-3, 0.8, l_extra=3e-3, measured_s=3.4e-3)}
    results, text = theorem2_section_for([row], {**fig12, "timing": "assembled"})
    assert results["timing"] == "assembled" and "close to trivial" in text and "as it must" in text
    # A latency JSON of another run (its l_f differs) or without the fields says nothing about these numbers.
    for other in ({**fig12, "fusion_latency_s": {"feature": 5e-3}}, {"fusion_latency_s": {"feature": 4e-3}}, None):
        results, text = theorem2_section_for([row], other)
        assert (results["statistic"], results["timing"]) == (None, None)
        assert "do not record which statistic" in text and "as it must" not in text
