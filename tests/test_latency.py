"""Tests for jaxtrail.latency: link arithmetic, Theorem 2 bookkeeping, gate fraction, JSON.

Timing-dependent numbers are checked with an injected deterministic clock; no test
asserts a wall-clock time.
"""

import itertools
import json
import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtrail import gate, latency, models
from jaxtrail.fusion import dnn, softmax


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


def stage_clock(ground_units, aerial_units, head_units):
    """A clock whose consecutive (start, end) pairs measure ground, aerial, head in turn."""
    increments = itertools.cycle([1, ground_units, 1, aerial_units, 1, head_units])
    now = [0.0]

    def clock():
        now[0] += next(increments) * UNIT
        return now[0]

    return clock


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
    return dict(model=model, ground_params=ground_params, aerial_params=aerial_params,
                ground_images=ground_images, aerial_images=aerial_images,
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
    return latency.measure_latency(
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


def test_fake_clock_theorem2_exact(setup):
    link = latency.WifiLink(bandwidth_bps=8 * 12 / (5 * UNIT), round_trip_s=7 * UNIT)  # 12 bytes: 5 units
    report = measure(setup, threshold=0.5, link=link, clock=stage_clock(3, 11, 2))
    assert report.l_g == 3 * UNIT and report.aerial_s == 11 * UNIT and report.head_s == 2 * UNIT
    assert report.payload_values == 3 and report.payload_bytes == 12
    assert math.isclose(report.transfer_s, 12 * UNIT, rel_tol=1e-12)
    assert math.isclose(report.l_extra, 25 * UNIT, rel_tol=1e-12)
    fused = np.asarray(report.fused)
    expected = np.where(fused, 28 * UNIT, 3 * UNIT)
    np.testing.assert_allclose(report.gated_latency, expected, rtol=1e-12)
    np.testing.assert_allclose(report.ungated_latency, 28 * UNIT, rtol=1e-12)
    assert report.mu == fused.mean()
    # The papers' l_f is the always-fusing system's latency, the measured ungated mean.
    assert report.l_f == report.ungated_mean and math.isclose(report.l_f, 28 * UNIT, rel_tol=1e-12)
    # The run reuses the ground output: its mean is l_g + mu l_extra, and the papers' Theorem 2
    # (l_g + mu l_f) counts l_g once more per fused decision.
    assert math.isclose(report.gated_mean, report.reuse_gated, rel_tol=1e-6)
    assert math.isclose(report.theorem2_gated, (3 + report.mu * 28) * UNIT, rel_tol=1e-6)
    assert math.isclose(report.theorem2_gated - report.gated_mean, report.mu * report.l_g, rel_tol=1e-6)
    assert math.isclose(report.max_fusion_rate, 1 - 3 / 28, rel_tol=1e-6)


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
    # Structure only: every latency is positive and composes as documented.
    assert len(report.gated_latency) == N_DECISIONS and min(report.ground_seconds) > 0
    np.testing.assert_allclose(
        report.gated_latency,
        np.asarray(report.ground_seconds) + np.where(report.fused, report.fusion_seconds, 0.0), rtol=1e-12)
    assert report.l_extra == report.aerial_s + report.transfer_s + report.head_s


def test_threshold_edges(setup):
    never = measure(setup, threshold=0.0, clock=stage_clock(1, 1, 1))
    always = measure(setup, threshold=1.5, clock=stage_clock(1, 1, 1))
    assert never.mu == 0.0 and never.gated_mean == never.l_g
    assert never.decision == never.ground_decision
    assert always.mu == 1.0 and always.gated_latency == always.ungated_latency
    assert always.decision == always.fused_decision


def test_feature_payload_and_override(setup):
    dim = setup["model"].feature_dim
    report = measure(setup, kind="feature", threshold=0.6, clock=stage_clock(2, 2, 2))
    assert report.input_kind == "feature" and report.payload_values == dim
    assert math.isclose(report.transfer_s, latency.DEFAULT_LINK.transfer_seconds(dim), rel_tol=1e-15)
    # The papers' AlexNet payload, configured explicitly.
    alexnet = measure(setup, kind="feature", threshold=0.6, payload_values=4096, clock=stage_clock(2, 2, 2))
    assert alexnet.payload_bytes == 16384 and math.isclose(alexnet.transfer_s, 0.0115536, rel_tol=1e-12)
    assert alexnet.l_extra - report.l_extra == pytest.approx(alexnet.transfer_s - report.transfer_s, rel=1e-9)


def test_no_retrace_across_calls(setup):
    ground, aerial = TraceCountingModel(setup["model"]), TraceCountingModel(setup["model"])
    head = chex.assert_max_traces(lambda params, inputs: softmax.predict(params, inputs), n=1)
    for _ in range(2):
        measure(setup, ground_model=ground, aerial_model=aerial, head_predict=head,
                clock=stage_clock(1, 1, 1))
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


def test_report_curve_matches_run(setup):
    report = measure(setup, threshold=0.5, clock=stage_clock(4, 9, 1))
    curve = report.curve(jnp.array([report.threshold, 2.0]))
    np.testing.assert_allclose(curve["mean_latency"], [report.gated_mean, report.ungated_mean], rtol=1e-6)
    np.testing.assert_allclose(curve["mu"][0], report.mu)
    # The fake clock makes every stage constant, so both models are exact.
    np.testing.assert_allclose(curve["theorem2"][0], report.theorem2_gated, rtol=1e-6)
    np.testing.assert_allclose(curve["reuse"][0], report.reuse_gated, rtol=1e-6)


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
        measure(setup, kind=kind, clock=stage_clock(1, 1, 1), **override)


def test_fig12_summary(setup, tmp_path):
    decision = measure(setup, threshold=0.5, clock=stage_clock(1, 2, 3))
    feature = measure(setup, kind="feature", threshold=0.5, clock=stage_clock(1, 4, 3))
    summary = latency.fig12_summary([decision, feature])
    assert summary["ground_latency_s"] == UNIT
    assert summary["fusion_latency_s"] == {"decision": decision.l_f, "feature": feature.l_f}
    assert summary["extra_latency_s"] == {"decision": decision.l_extra, "feature": feature.l_extra}
    assert summary["transfer_s"]["feature"] > summary["transfer_s"]["decision"]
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
